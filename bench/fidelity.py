"""The cameras of our MJX suites against real LIBERO's, for docs/fidelity.md's table.

    python -m bench.fidelity [--suites spatial,object,goal,long] [--out bench/results/fidelity-cameras.json]

For task 0 of each suite, both scenes are built and forwarded at their initial pose, and each camera
is described in the robot's own frame, so that the two worlds' origins and table heights do not
matter: the agentview camera's position relative to the robot base, the pitch of its optical axis
(degrees below horizontal) and its yaw, and its vertical field of view; the wrist camera's field of
view and its offset from the hand body. Prints a table and writes JSON (atomically). Needs the
``libero`` extra (``pip install -e '.[libero]'``).
"""

from __future__ import annotations

import argparse
import json
import os
import sys

import numpy as np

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
    with lib._quiet_stdout():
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


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m bench.fidelity", description=__doc__.splitlines()[0])
    ap.add_argument("--suites", default="spatial,object,goal,long")
    ap.add_argument("--out", default=None, help="the JSON to write")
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
    except LiberoError as e:
        print(f"bench.fidelity: {e}", file=sys.stderr)
        return 2
    keys = list(next(iter(rows.values()))["ours"])
    print(f"{'suite':8s} {'field':24s} {'ours':>28s} {'LIBERO':>28s}")
    for s, r in rows.items():
        for k in keys:
            print(f"{s:8s} {k:24s} {str(r['ours'][k]):>28s} {str(r['libero'][k]):>28s}")
    if args.out:
        import shlex

        from bench import commit
        from cogvla_jax.atomic import write_json

        cmd = "python -m bench.fidelity " + " ".join(shlex.quote(a) for a in (sys.argv[1:] if argv is None else argv))
        write_json(args.out, {"bench": "fidelity-cameras", "command": cmd, "commit": commit(), "task": 0, "suites": rows})
    return 0


if __name__ == "__main__":
    sys.exit(main())
