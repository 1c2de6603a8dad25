"""Two probes of a pick's grasp, behind the numbers of docs/eval.md (*The tomato sauce's hand turned a
quarter turn first*); neither is a score.

  python tools/grasp_probe.py yaw --ckpt R --suite object --task 5 --body tomato_sauce_1 --inits 4,6,9,0,1
      at each policy query (or every 3rd expert step, --expert): the hand's yaw against the body's,
      folded to a quarter turn (the cans' square boxes), the hand-to-body offset along the hand's x
      and y (closing) axes, its height above the body, and the finger opening
  python tools/grasp_probe.py kept --suite object --noise 1.0 --every 16
      the kicked experts' demonstrations kept per task, on the 50 training states per task that
      ``cogvla ladder state`` uses (the same batch and noise; the ladder reports only the total)

C MuJoCo physics on the CPU.
"""

from __future__ import annotations

import argparse
import sys

import numpy as np


def yaw(args) -> None:
    from scipy.spatial.transform import Rotation

    from envs.env import make_env
    from eval import policy as policy_lib
    from eval.rollout import run_batch
    from train.checkpoint import load

    env = make_env(args.suite, physics="mujoco", resolution=128)
    pol = policy_lib.ExpertPolicy(env) if args.expert else policy_lib.CheckpointPolicy(load(args.ckpt))
    replan = 1 if args.expert else pol.chunk
    b = env.scene.body(args.body)
    for init in (int(i) for i in args.inits.split(",")):
        rows = []

        def on_query(q, state, chunk):
            prop = np.asarray(env.proprio(state))[0]
            Ro = np.asarray(state.data.xmat)[0, b].reshape(3, 3)
            Rh = Rotation.from_rotvec(prop[3:6]).as_matrix()
            d = (np.degrees(np.arctan2(Rh[1, 0], Rh[0, 0]) - np.arctan2(Ro[1, 0], Ro[0, 0])) + 45) % 90 - 45
            off = prop[:3] - np.asarray(state.data.xpos)[0, b]
            ax, ay = (Rh[:2, i] / np.linalg.norm(Rh[:2, i]) for i in (0, 1))
            rows.append((int(np.asarray(state.t)[0]), d, off[:2] @ ax, off[:2] @ ay, off[2], abs(prop[6]) + abs(prop[7])))

        out = run_batch(env, pol, np.asarray([args.task], np.int32), np.asarray([init], np.int32), replan=replan,
                        max_steps=env.max_steps, on_query=on_query)
        print(f"init {init}: success {bool(out['success'][0])}")
        for r in rows[:45:3] if args.expert else rows[:14]:
            print("  t %3d  yaw off the faces %6.1f deg  along hand x %7.4f m  along hand y %7.4f m  "
                  "above %6.3f m  fingers %.3f m" % r)


def kept(args) -> None:
    from envs.demos import collect_demos, init_ids_for
    from envs.env import make_env

    env = make_env(args.suite, physics="mujoco")
    iid = init_ids_for(50, split="train")
    tid = np.repeat(np.arange(len(env.tasks)), len(iid)).astype(np.int32)
    d = collect_demos(env, tid, np.tile(iid, len(env.tasks)), split="train", render=False, noise=args.noise,
                      noise_every=args.every, progress=False)
    print(f"{args.suite}, noise {args.noise} every {args.every}: {d.summary['episodes_kept']} of "
          f"{d.summary['episodes_attempted']} kept; per task {[t['succeeded'] for t in d.summary['tasks']]}")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = ap.add_subparsers(dest="probe", required=True)
    y = sub.add_parser("yaw")
    y.add_argument("--ckpt", help="a training run directory or parameter checkpoint (not with --expert)")
    y.add_argument("--expert", action="store_true", help="trace the scripted expert instead")
    y.add_argument("--suite", required=True)
    y.add_argument("--task", type=int, required=True)
    y.add_argument("--body", required=True, help="the picked body, e.g. tomato_sauce_1")
    y.add_argument("--inits", default="0", help="comma-separated evaluation initial states")
    k = sub.add_parser("kept")
    k.add_argument("--suite", required=True)
    k.add_argument("--noise", type=float, default=1.0)
    k.add_argument("--every", type=int, default=16)
    args = ap.parse_args(argv)
    if args.probe == "yaw" and not (args.expert or args.ckpt):
        ap.error("yaw: expected --ckpt R or --expert")
    (yaw if args.probe == "yaw" else kept)(args)
    return 0


if __name__ == "__main__":
    sys.exit(main())
