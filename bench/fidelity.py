"""Our MJX suites against real LIBERO's, for docs/fidelity.md's table: the cameras and the tasks.

    python -m bench.fidelity [--suites spatial,object,goal,long] [--out bench/results/fidelity.json]

Tasks: for every task, LIBERO's BDDL file (parsed by LIBERO's own ``robosuite_parse_problem``,
no scene built) against ours: the instruction, the goal predicates (names normalized: our
``"basket_1/contain_region"`` is LIBERO's ``basket_1_contain_region``, our drawer joint
``"wooden_cabinet_1/top_drawer"`` is LIBERO's ``wooden_cabinet_1_top_region``, our stove knob
is LIBERO's stove), the objects and fixtures, and the max steps.

For task 0 of each suite, both scenes are built and forwarded at their initial pose, and each camera
is described in the robot's own frame, so that the two worlds' origins and table heights do not
matter: the agentview camera's position relative to the robot base, the pitch of its optical axis
(degrees below horizontal) and its yaw, and its vertical field of view; the wrist camera's field of
view and its offset from the hand body.

Layouts (``layouts``): for every task, each movable object both scenes hold, in the robot base's
frame, ours over our first ``--layout-states`` evaluation states against LIBERO's over its init
states: the distance between the two mean positions in the table plane, and each side's spread.

Prints the tables and writes JSON (atomically). Needs the ``libero`` extra (``pip install -e '.[libero]'``).
"""

from __future__ import annotations

import argparse
import json
import os
import sys

import numpy as np

from eval.libero_expert import TABLES   # each scene's support: ours is always main_table

# (our name, LIBERO's name) of the bodies and cameras compared
BASE = ("panda_link0", "robot0_base")
HAND = ("panda_hand", "robot0_right_hand")
AGENTVIEW = ("agentview", "agentview")
WRIST = ("wrist", "robot0_eye_in_hand")


def _describe(m, d, base: str, hand: str, agent: str, wrist: str) -> dict:
    import mujoco

    def body(n):
        i = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, n)
        if i < 0:
            raise KeyError(f"no body {n!r}")
        return i

    def cam(n):
        i = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_CAMERA, n)
        if i < 0:
            raise KeyError(f"no camera {n!r}")
        return i

    b, h, a, w = body(base), body(hand), cam(agent), cam(wrist)
    axis = -d.cam_xmat[a].reshape(3, 3)[:, 2]          # a camera looks along its -z
    rel = d.cam_xpos[a] - d.xpos[b]
    wrist_off = d.xmat[h].reshape(3, 3).T @ (d.cam_xpos[w] - d.xpos[h])
    return {"agentview_from_base_m": rel.round(4).tolist(),
            "agentview_pitch_deg": round(float(np.degrees(np.arcsin(-axis[2]))), 2),
            "agentview_yaw_deg": round(float(np.degrees(np.arctan2(axis[1], axis[0]))), 2),
            "agentview_fovy_deg": float(m.cam_fovy[a]),
            "wrist_fovy_deg": float(m.cam_fovy[w]),
            "wrist_from_hand_m": wrist_off.round(4).tolist()}


def ours(suite: str) -> dict:
    import mujoco

    from envs.env import make_env

    env = make_env(suite, physics="mujoco", resolution=32)
    m = env.scene.model
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    return _describe(m, d, BASE[0], HAND[0], AGENTVIEW[0], WRIST[0])


def libero(suite: str) -> dict:
    import mujoco

    from eval import libero as lib

    lib.require_libero()
    os.environ.setdefault("MUJOCO_GL", "egl")
    with lib.quiet_stdout():
        from libero.libero import benchmark, get_libero_path
        from libero.libero.envs import OffScreenRenderEnv

        task = benchmark.get_benchmark_dict()[lib.LIBERO_SUITES[suite]]().get_task(0)
        env = OffScreenRenderEnv(bddl_file_name=os.path.join(get_libero_path("bddl_files"), task.problem_folder,
                                                             task.bddl_file), camera_heights=32, camera_widths=32)
        env.seed(0)
        env.reset()
    m, d = env.env.sim.model._model, env.env.sim.data._data
    mujoco.mj_forward(m, d)
    try:
        return _describe(m, d, BASE[1], HAND[1], AGENTVIEW[1], WRIST[1])
    finally:
        env.close()




def _table(name: str) -> str:
    """A region of the scene's table (ours is always main_table; LIBERO's differs by scene) -> table_..."""
    for t in TABLES:
        if name == t or name.startswith(t + "_"):
            return "table" + name[len(t):]
    return name


def _our_goal(g) -> tuple:
    pred, a, b = g.pred.lower(), g.a, _table(g.b.replace("/", "_"))
    if pred in ("open", "close", "turnon") and "/" in a:
        fixture, part = a.split("/", 1)        # a drawer's joint names its region (top_drawer: top); a door or knob: the fixture
        a = f"{fixture}_{part[: -len('_drawer')]}" if part.endswith("_drawer") else fixture
    return (pred, a, b) if b else (pred, a)


def _libero_goal(g: list) -> tuple:
    pred, *args = g
    args = [x[: -len("_region")] if pred in ("open", "close") and x.endswith("_region") else _table(x) for x in args]
    return (pred, *args)


def tasks(suites) -> dict:
    """Per suite, per task: does LIBERO's BDDL agree with our task (instruction, goals, objects,
    max steps), and where not, both sides."""
    from envs import tasks as tasks_lib
    from eval import libero as lib

    lib.require_libero()
    with lib.quiet_stdout():
        from libero.libero import benchmark, get_libero_path
        from libero.libero.envs.bddl_utils import robosuite_parse_problem

        out = {}
        for s in suites:
            bench = benchmark.get_benchmark_dict()[lib.LIBERO_SUITES[s]]()
            rows = []
            for i, t in enumerate(tasks_lib.suite_tasks(s)):
                lt = bench.get_task(i)
                p = robosuite_parse_problem(os.path.join(get_libero_path("bddl_files"), lt.problem_folder, lt.bddl_file))
                ours_goals = sorted(_our_goal(g) for g in t.goals)
                theirs_goals = sorted(_libero_goal(g) for g in p["goal_state"])
                theirs_objects = {n for names in list(p["objects"].values()) + list(p["fixtures"].values())
                                  for n in names} - set(TABLES)
                ours_objects = set(t.layout)
                rows.append({"task": i, "instruction": t.instruction == lt.language,
                             "goals": ours_goals == theirs_goals, "objects": ours_objects == theirs_objects,
                             "max_steps": t.max_steps == lib.MAX_STEPS[s],
                             **({} if t.instruction == lt.language else {"ours_instruction": t.instruction,
                                                                        "libero_instruction": lt.language}),
                             **({} if ours_goals == theirs_goals else {"ours_goals": ours_goals, "libero_goals": theirs_goals}),
                             **({} if ours_objects == theirs_objects else {
                                 "objects_only_ours": sorted(ours_objects - theirs_objects),
                                 "objects_only_libero": sorted(theirs_objects - ours_objects)})})
            out[s] = rows
    return out


def layouts(suites, n: int = 10, tasks_of=None) -> dict:
    """Per task, the objects both scenes hold (LIBERO's names mapped by eval.libero_expert.LIBERO_NAMES):
    where each stands in the robot base's frame, ours over our first ``n`` evaluation states and
    LIBERO's over its first ``n`` init states. ``offset_cm``: the distance in the table plane
    between the two mean positions; ``spread_cm``: each side's RMS distance from its own mean.
    ``tasks_of``: {suite: task indices} to measure (default: all)."""
    import mujoco

    from envs.env import make_env
    from eval import libero as lib
    from eval.libero_expert import libero_name

    lib.require_libero()
    os.environ.setdefault("MUJOCO_GL", "egl")
    w = lib.Worker(32)
    out = {}
    try:
        for s in suites:
            env = make_env(s, physics="mujoco", resolution=32)
            sc, m = env.scene, env.scene.model
            d = mujoco.MjData(m)
            st = env.init_states
            rows = []
            for t, task in enumerate(env.tasks):
                if tasks_of is not None and t not in tasks_of[s]:
                    continue
                names = [k for k in task.layout if not _is_fixture(k)]
                ours = {k: [] for k in names}
                obase = sc.body(BASE[0])
                for i in range(n):
                    d.qpos[:] = st.qpos[t, i]
                    d.mocap_pos[:], d.mocap_quat[:] = st.mocap_pos[t, i], st.mocap_quat[t, i]
                    mujoco.mj_forward(m, d)
                    for k in names:
                        ours[k].append(d.xpos[sc.body(k)] - d.xpos[obase])
                w._env_for(s, t)
                lm = w.env.env.sim.model._model
                body = lambda name: mujoco.mj_name2id(lm, mujoco.mjtObj.mjOBJ_BODY, name)  # noqa: E731
                lbase = body(BASE[1])
                lids = {k: b for k in names if (b := body(f"{libero_name(k)}_main")) >= 0}
                theirs = {k: [] for k in lids}
                for i in range(n):
                    w.env.set_init_state(w.states[i])
                    ld = w.env.env.sim.data._data
                    for k, b in lids.items():
                        theirs[k].append(np.asarray(ld.xpos[b]) - np.asarray(ld.xpos[lbase]))
                objs = {}
                for k in names:
                    if k not in theirs:
                        objs[k] = None                 # LIBERO's scene lacks it
                        continue
                    a, b = np.asarray(ours[k])[:, :2], np.asarray(theirs[k])[:, :2]
                    objs[k] = {"offset_cm": round(float(np.linalg.norm(a.mean(0) - b.mean(0))) * 100, 1),
                               "spread_cm": [round(_rms_cm(a), 1), round(_rms_cm(b), 1)]}
                found = [v["offset_cm"] for v in objs.values() if v]
                rows.append({"task": t, "objects": objs, "mean_offset_cm": round(float(np.mean(found)), 1) if found else None,
                             "max_offset_cm": max(found) if found else None})
            out[s] = rows
    finally:
        w.close()
    return out


def _rms_cm(x: np.ndarray) -> float:
    """(N, 2) positions in m -> their RMS distance from their mean, in cm."""
    return float(np.sqrt(((x - x.mean(0)) ** 2).sum(1).mean())) * 100


def _is_fixture(name: str) -> bool:
    from envs.objects import get as get_spec
    from envs.scene import instance_kind

    return name == "main_table" or get_spec(instance_kind(name)).fixture


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m bench.fidelity", description=__doc__.splitlines()[0])
    ap.add_argument("--suites", default="spatial,object,goal,long")
    ap.add_argument("--out", default=None, help="the JSON to write")
    ap.add_argument("--layout-states", type=int, default=10, help="init states per task for the layout distances")
    args = ap.parse_args(argv)
    from envs.tasks import SUITES
    from eval.libero import LiberoError

    suites = [s for s in args.suites.split(",") if s]
    bad = [s for s in suites if s not in SUITES]
    if bad or not suites:
        print(f"bench.fidelity: --suites expects some of {list(SUITES)}; got {args.suites!r}", file=sys.stderr)
        return 2
    try:
        rows = {s: {"ours": ours(s), "libero": libero(s)} for s in suites}
        table = tasks(suites)
        places = layouts(suites, args.layout_states)
    except LiberoError as e:
        print(f"bench.fidelity: {e}", file=sys.stderr)
        return 2
    keys = list(next(iter(rows.values()))["ours"])
    print(f"{'suite':8s} {'field':24s} {'ours':>28s} {'LIBERO':>28s}")
    for s, r in rows.items():
        for k in keys:
            print(f"{s:8s} {k:24s} {str(r['ours'][k]):>28s} {str(r['libero'][k]):>28s}")
    print(f"\n{'suite':8s} {'tasks':>5s} {'instruction':>12s} {'goals':>6s} {'objects':>8s} {'max steps':>10s}  (tasks that agree)")
    for s, r in table.items():
        print(f"{s:8s} {len(r):5d} " + " ".join(f"{sum(x[k] for x in r):>{w}d}" for k, w in
                                                 (("instruction", 12), ("goals", 6), ("objects", 8), ("max_steps", 10))))
        for x in r:
            diff = {k: v for k, v in x.items() if k not in ("task", "instruction", "goals", "objects", "max_steps")}
            if diff:
                print(f"  {s} {x['task']}: {diff}")
    print(f"\n{'suite':8s} {'task':>4s} {'mean offset cm':>15s} {'max':>6s}  (objects' mean positions from the robot base, ours vs LIBERO's)")
    for s, r in places.items():
        for x in r:
            print(f"{s:8s} {x['task']:4d} {x['mean_offset_cm']!s:>15s} {x['max_offset_cm']!s:>6s}  "
                  + ", ".join(f"{k} {v['offset_cm']}" if v else f"{k} (not in LIBERO)" for k, v in x["objects"].items()))
    if args.out:
        import shlex

        from runtime.atomic import write_json
        from runtime.provenance import commit

        cmd = "python -m bench.fidelity " + " ".join(shlex.quote(a) for a in (sys.argv[1:] if argv is None else argv))
        write_json(args.out, {"bench": "fidelity", "command": cmd, "commit": commit(), "cameras_task": 0, "suites": rows, "tasks": table,
                              "layout_states": args.layout_states, "layouts": places})
    return 0


if __name__ == "__main__":
    sys.exit(main())
