"""The suites' subcommands: ``cogvla tasks`` and ``cogvla render``. Each ``add_*`` adds one parser
to the entry point's subparsers (cli/); the handlers import what they run when called, so that
``cogvla --help`` stays cheap. ``cogvla experts`` and ``cogvla demos`` are eval/cli.py's: their
``--sim libero`` runs real LIBERO (eval/libero*.py)."""

from __future__ import annotations

import json
import sys

from runtime.console import UsageError, check_out_file


def cmd_tasks(args) -> int:
    from envs import tasks

    if args.suite is not None and args.suite not in tasks.SUITES:
        print(f"cogvla tasks: --suite expects one of {list(tasks.SUITES)}; got {args.suite!r}", file=sys.stderr)
        return 2
    rows = [r for r in tasks.task_table() if args.suite in (None, r["suite"])]
    if args.json:
        print(json.dumps(rows, indent=2))
        return 0
    for r in rows:
        print(f"{r['suite']:>8} {r['index']}  [{r['max_steps']}]  {r['instruction']}\n{'':12}{r['goal']}")
    return 0


def cmd_render(args) -> int:
    import jax
    import numpy as np

    from envs import tasks as tasks_lib
    from envs.env import EnvInputError, make_env
    from envs.pictures import save_png

    try:
        if args.suite in tasks_lib.SUITES:      # an unknown suite: make_env names it
            n = len(tasks_lib.suite_tasks(args.suite))
            if not 0 <= args.task < n:
                raise EnvInputError(f"--task expects a task index in 0..{n - 1}; got {args.task}")
            if not 0 <= args.init < tasks_lib.NUM_INIT_STATES:
                raise EnvInputError(f"--init expects an initial-state index in 0..{tasks_lib.NUM_INIT_STATES - 1}; "
                                    f"got {args.init}")
        check_out_file("--out", args.out)
        env = make_env(args.suite, resolution=args.resolution)
        state = env.reset(jax.random.PRNGKey(0), np.array([args.task]), np.array([args.init]))
    except (EnvInputError, UsageError) as e:
        print(f"cogvla render: {e}", file=sys.stderr)
        return 2
    frames = np.asarray(env.render(state))[0]
    save_png(args.out, np.concatenate(list(frames), axis=1))
    print(f"wrote {args.out}: agentview | wrist, {env.render_backend} renderer")
    return 0


def add_tasks(sub) -> None:
    pt = sub.add_parser("tasks", help="the 40 tasks: suite, index, instruction, goal predicates, max steps")
    pt.add_argument("--json", action="store_true")
    pt.add_argument("--suite", default=None)
    pt.set_defaults(fn=cmd_tasks)


def add_render(sub) -> None:
    pr = sub.add_parser("render", help="render one initial state's agentview and wrist frames to a PNG")
    pr.add_argument("--suite", required=True)
    pr.add_argument("--task", type=int, default=0)
    pr.add_argument("--init", type=int, default=0)
    pr.add_argument("--resolution", type=int, default=128)
    pr.add_argument("--out", default="frames.png")
    pr.set_defaults(fn=cmd_render)


COMMANDS = {"tasks": add_tasks, "render": add_render}
