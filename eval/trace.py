"""One episode of a checkpoint and of the expert from the same initial state, logged per query.

    cogvla trace --ckpt checkpoints/small-spatial --suite spatial --task 4 --init 0   (or python -m eval.trace)

A failing task says only "0/50". This runs the policy and the scripted expert through the
evaluation loop (``eval.rollout.run_batch``: the same wait steps, chunks and max steps) from one
evaluation initial state, records at every query the hand (eef position, finger opening), the
bodies the task's goals name and whether the goals hold, and reduces each run to the stages of a
pick-and-place: how close the hand came to the object, when (if ever) the object left its support,
how high it went, and how close it came to where the goal wants it. Side by side, the first stage
the policy misses is where to look (docs/eval.md, *What the vision rung found*).

The JSON (``--out``) holds every query's row for both runs; the table prints the two summaries
and, with ``--rows``, the per-query rows. ``--steps`` records every control step as well (the
finger opening, and each free body's position and tilt from upright): an object that tips in the
grasp or catches a wall between two queries shows there.
"""

from __future__ import annotations

import argparse
import json
import os
import sys

import numpy as np

LIFT = 0.02      # m: the object counts as lifted once its centre is this far above where it settled


class TraceError(ValueError):
    """A bad argument; the message names it."""


def _goal_bodies(task) -> list[str]:
    """The instances the task's goals name, object first (``"plate_1/region"`` -> ``plate_1``)."""
    out = []
    for g in task.goals:
        for name in (g.a, getattr(g, "b", None)):
            if name and name.partition("/")[0] not in out:
                out.append(name.partition("/")[0])
    return out


def step_rows(env, qpos: np.ndarray, bodies: list[str]) -> list[dict]:
    """Per-step rows from an episode's recorded (T + 1, nq) qpos: t, the finger opening (m) and, for
    each body of ``bodies`` that has a free joint, its position and its tilt (degrees between its z
    axis and the world's). Bodies without a free joint (fixtures) are left out."""
    m = env.model
    q = np.asarray(qpos, np.float64)
    if q.ndim != 2 or q.shape[1] != m.nq:
        raise TraceError(f"qpos: expected shape (T, {m.nq}); got {q.shape}")
    free = {int(a) for a in env.scene.free_qpos_adr}
    adr = {}
    for b in bodies:
        j = int(m.body_jntadr[env.scene.body(b)])
        if j >= 0 and int(m.jnt_qposadr[j]) in free:
            adr[b] = int(m.jnt_qposadr[j])
    fingers = np.abs(q[:, np.asarray(env.scene.finger_qpos_adr)]).sum(-1)
    rows = []
    for t in range(len(q)):
        row = {"t": t, "fingers": round(float(fingers[t]), 4), "bodies": {}}
        for b, a in adr.items():
            w, x, y, z = q[t, a + 3:a + 7] / max(np.linalg.norm(q[t, a + 3:a + 7]), 1e-12)
            tilt = np.degrees(np.arccos(np.clip(1.0 - 2.0 * (x * x + y * y), -1.0, 1.0)))
            row["bodies"][b] = {"pos": q[t, a:a + 3].round(4).tolist(), "tilt_deg": round(float(tilt), 1)}
        rows.append(row)
    return rows


def run_one(env, policy, task: int, init: int, bodies: list[str], replan: int | None = None,
            steps: list | None = None) -> list[dict]:
    """Per-query rows of one episode: t, hand (3), fingers (opening, m), each body's position, solved,
    and the chunk the policy returned (K, 7). ``steps``, a list, receives the per-step rows of
    ``step_rows`` too (the episode's every pose is then recorded, as for a video)."""
    from eval.rollout import run_batch

    ids = {b: env.scene.body(b) for b in bodies}
    rows: list[dict] = []

    def on_query(q, state, chunk):
        prop = np.asarray(env.proprio(state))[0]
        xpos = np.asarray(state.data.xpos)[0]
        rows.append({"q": q, "t": int(np.asarray(state.t)[0]), "hand": prop[:3].round(4).tolist(),
                     "fingers": round(float(abs(prop[6]) + abs(prop[7])), 4),
                     "bodies": {b: xpos[i].round(4).tolist() for b, i in ids.items()},
                     "solved": bool(np.asarray(state.solved)[0]),
                     "chunk": np.asarray(chunk, np.float32)[0].round(3).tolist()})

    rec = steps is not None
    out = run_batch(env, policy, np.asarray([task], np.int32), np.asarray([init], np.int32),
                    replan=replan or policy.chunk, max_steps=env.max_steps, on_query=on_query,
                    video=[0] if rec else (), video_slots=1 if rec else 0)
    if rec:
        steps.extend(step_rows(env, out["poses"][0][0], bodies))
    rows.append({"q": len(rows), "t": int(out["length"][0]) if out["success"][0] else env.max_steps,
                 "final": True, "success": bool(out["success"][0])})
    return rows


def summarize(rows: list[dict], obj: str, target: str | None) -> dict:
    """The pick-and-place stages of one run's rows: the closest approach, the first gripper close,
    the lift (the object ``LIFT`` above where it settled), the largest lift command of the chunks
    queried while the object was held but not yet lifted, the first open after the lift, and how
    near the goal's target the object came."""
    live = [r for r in rows if "hand" in r]
    hand = np.array([r["hand"] for r in live])
    o = np.array([r["bodies"][obj] for r in live])
    d_hand = np.linalg.norm(hand - o, axis=1)
    z0 = o[0, 2]
    t = [r["t"] for r in live]
    grip = [r["chunk"][0][6] for r in live]
    closed = next((i for i, g in enumerate(grip) if g > 0), None)
    lifted = next((i for i in range(len(live)) if o[i, 2] > z0 + LIFT), None)
    held = range(closed, lifted if lifted is not None else len(live)) if closed is not None else range(0)
    opened = next((i for i in range(lifted, len(live)) if grip[i] < 0), None) if lifted is not None else None
    s = {"success": rows[-1]["success"], "steps": rows[-1]["t"],
         "closest_hand_to_object_m": round(float(d_hand.min()), 4), "closest_at_t": t[int(d_hand.argmin())],
         "gripper_closed_at_t": t[closed] if closed is not None else None,
         "hand_at_close": live[closed]["hand"] if closed is not None else None,
         "max_lift_command_while_held": round(max((max(c[2] for c in live[i]["chunk"]) for i in held), default=0.0), 3),
         "lifted_at_t": t[lifted] if lifted is not None else None,
         "max_object_rise_m": round(float(o[:, 2].max() - z0), 4),
         "opened_after_lift_at_t": t[opened] if opened is not None else None,
         "object_rise_at_open_m": round(float(o[opened, 2] - z0), 4) if opened is not None else None,
         "fingers_min_m": round(float(min(r["fingers"] for r in live)), 4),
         "final_object": live[-1]["bodies"][obj]}
    if target is not None:
        tg = np.array([r["bodies"][target] for r in live])
        dxy = np.linalg.norm((o - tg)[:, :2], axis=1)
        s["closest_object_to_target_xy_m"] = round(float(dxy.min()), 4)
        s["final_object_to_target_xy_m"] = round(float(dxy[-1]), 4)
    return s


def trace(ckpt: str, suite: str, task: int, init: int, *, physics: str = "mujoco", bodies: list[str] | None = None,
          resolution: int | None = None, replan: int | None = None, steps: bool = False) -> dict:
    from envs import tasks as tasks_lib
    from envs.env import make_env
    from eval import policy as policy_lib
    from eval.evaluate import EvalConfig, resolution_for
    from train.checkpoint import load

    if suite not in tasks_lib.SUITES:
        raise TraceError(f"--suite: expected one of {list(tasks_lib.SUITES)}; got {suite!r}")
    n = len(tasks_lib.suite_tasks(suite))
    if not 0 <= task < n:
        raise TraceError(f"--task: expected a task index in [0, {n}) of suite {suite!r}; got {task}")
    if not 0 <= init < tasks_lib.NUM_INIT_STATES:
        raise TraceError(f"--init: expected an evaluation initial state in [0, {tasks_lib.NUM_INIT_STATES}); got {init}")
    loaded = load(ckpt)
    res = resolution_for(EvalConfig(ckpt=ckpt, resolution=resolution), loaded)
    env = make_env(suite, physics=physics, resolution=res)
    spec = env.tasks[task]
    names = bodies or _goal_bodies(spec)
    for b in names:
        env.scene.body(b)        # a SceneError naming the body and the suite
    per = {"policy": [], "expert": []} if steps else {"policy": None, "expert": None}
    runs = {"policy": run_one(env, policy_lib.CheckpointPolicy(loaded), task, init, names, replan, per["policy"]),
            "expert": run_one(env, policy_lib.ExpertPolicy(env), task, init, names, steps=per["expert"])}
    obj, target = names[0], (names[1] if len(names) > 1 else None)
    out = {"ckpt": os.path.abspath(ckpt), "suite": suite, "task": task, "init": init, "split": "eval",
           "instruction": spec.instruction, "physics": env.physics, "resolution": res, "bodies": names,
           "summary": {k: summarize(v, obj, target) for k, v in runs.items()}, "rows": runs}
    if steps:
        out["steps"] = per
    return out


def format_table(r: dict, rows: bool = False) -> str:
    s = r["summary"]
    keys = list(s["policy"])
    lines = [f"{r['suite']} {r['task']} ({r['instruction']}), evaluation state {r['init']}, {r['physics']} physics, "
             f"{r['resolution']}px; object {r['bodies'][0]}" + (f", target {r['bodies'][1]}" if len(r["bodies"]) > 1 else ""),
             f"{'':34s} {'policy':>22s} {'expert':>22s}"]
    lines += [f"{k:34s} {str(s['policy'][k]):>22s} {str(s['expert'][k]):>22s}" for k in keys]
    if rows:
        for name in ("policy", "expert"):
            lines.append(f"\n{name}: t, hand, fingers, {r['bodies'][0]}, first action")
            lines += [f"  {x['t']:4d} {x['hand']} {x['fingers']:.3f} {x['bodies'][r['bodies'][0]]} {x['chunk'][0]}"
                      for x in r["rows"][name] if "hand" in x]
    for name, per in (r.get("steps") or {}).items() if rows else ():
        lines.append(f"\n{name}, every step: t, fingers, then per body: position, tilt (degrees)")
        lines += [f"  {x['t']:4d} {x['fingers']:.4f} " + "  ".join(f"{b} {v['pos']} {v['tilt_deg']:5.1f}" for b, v in x["bodies"].items())
                  for x in per]
    return "\n".join(lines)


def add_arguments(ap: argparse.ArgumentParser) -> None:
    """The arguments of ``cogvla trace`` (and of ``python -m eval.trace``)."""
    ap.add_argument("--ckpt", required=True, help="a training run directory or a parameter checkpoint")
    ap.add_argument("--suite", required=True)
    ap.add_argument("--task", type=int, required=True)
    ap.add_argument("--init", type=int, default=0, help="the evaluation initial state (default 0)")
    ap.add_argument("--physics", default="mujoco", choices=["auto", "jax", "warp", "mujoco"])
    ap.add_argument("--bodies", default=None, help="comma-separated body names (default: the goals' instances)")
    ap.add_argument("--resolution", type=int, default=None)
    ap.add_argument("--replan", type=int, default=None)
    ap.add_argument("--rows", action="store_true", help="print every query's row too (and every step's, with --steps)")
    ap.add_argument("--steps", action="store_true",
                    help="record every control step too: the finger opening and each free body's position and tilt")
    ap.add_argument("--out", default=None, help="write the JSON here (atomically)")


def run(args) -> int:
    from envs.env import EnvInputError
    from envs.scene import SceneError
    from train.checkpoint import CheckpointError

    try:
        if args.out and os.path.isdir(args.out):
            raise TraceError(f"--out {args.out} is a directory; expected a JSON file path")
        r = trace(args.ckpt, args.suite, args.task, args.init, physics=args.physics,
                  bodies=args.bodies.split(",") if args.bodies else None, resolution=args.resolution, replan=args.replan,
                  steps=args.steps)
    except (TraceError, EnvInputError, SceneError, CheckpointError) as e:
        print(f"cogvla trace: {e}", file=sys.stderr)
        return 2
    print(format_table(r, args.rows))
    if args.out:
        from runtime.atomic import write_text

        write_text(args.out, json.dumps(r, indent=1))
    return 0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="cogvla trace", description=__doc__.splitlines()[0])
    add_arguments(ap)
    return run(ap.parse_args(argv))


if __name__ == "__main__":
    sys.exit(main())
