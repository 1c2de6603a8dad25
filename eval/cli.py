"""The evaluation package's subcommands: ``cogvla experts``, ``ladder``, ``demos``, ``eval``,
``trace``, ``serve``, ``demo`` and ``grid``. ``experts``, ``demos`` and ``eval`` take ``--sim
libero`` (real LIBERO, eval/libero*.py), which is why they live here and not beside the MJX suites
(envs/) or the RLDS writer (train/data/). Each ``add_*`` adds one parser to the entry point's
subparsers (cli/); the handlers import what they run when called, so that ``cogvla --help`` stays
cheap."""

from __future__ import annotations

import json
import os
import sys

from runtime.compile_cache import use_compile_cache
from runtime.console import UsageError, check_out_file, parse_sets, parse_tasks, stdout_to_stderr
from train.cli import demo_noise_of, train_sources


def _check_positive(flag: str, value) -> None:
    """None (the default) or a positive int."""
    if value is None:
        return
    if not (isinstance(value, int) and value >= 1):
        raise UsageError(f"{flag} expects a positive int; got {value!r}")


def _libero_only_defaults(args, flags) -> None:
    """--sim libero refuses the MJX-only flags that were given (ValueError naming them)."""
    given = [f for f, default in flags if getattr(args, f.lstrip("-").replace("-", "_")) != default]
    if given:
        raise ValueError(f"{', '.join(given)}: MJX-only; --sim libero runs LIBERO's robosuite sim in --workers processes")


def _suites(arg: str, cmd: str):
    """--suite NAME|all -> the suites, or None after printing the usage error."""
    from envs.tasks import SUITES

    suites = SUITES if arg == "all" else (arg,)
    if any(x not in SUITES for x in suites):
        print(f"cogvla {cmd}: --suite expects one of {list(SUITES)} or 'all'; got {arg!r}", file=sys.stderr)
        return None
    return suites


def cmd_experts_libero(args) -> int:
    from eval import libero as L
    from eval.libero_demos import expert_success_libero

    try:
        _libero_only_defaults(args, [("--physics", "auto"), ("--batch-size", None)])
        tasks = parse_tasks(args.tasks)
        _check_positive("--workers", args.workers)
        check_out_file("--out", args.out)
        suites = tuple(L.LIBERO_SUITES) if args.suite == "all" else (L.suite_name(args.suite),)
        if tasks is not None and len(suites) != 1:
            raise ValueError("--tasks needs one --suite, not 'all'")
        L.require_libero()
    except ValueError as e:
        print(f"cogvla experts: {e}", file=sys.stderr)
        return 2
    provenance = {}
    if args.out:
        from runtime.provenance import commit
        provenance = {"commit": commit()}
    try:
        with stdout_to_stderr(args.json):
            r = expert_success_libero(suites, tasks=tasks, episodes_per_task=args.episodes_per_task,
                                      workers=args.workers, progress=not args.json)
    except ValueError as e:
        print(f"cogvla experts: {e}", file=sys.stderr)
        return 2
    if not args.json:
        for s, sr in r["suites"].items():
            rate = "n/a" if sr["success"] is None else f"{sr['successes']}/{sr['episodes']} = {sr['success']:.3f}"
            bp = sr["buffer_peaks"]
            print(f"{s} in LIBERO: {rate} on LIBERO's init states ({r['wall_s']} s in all); at most {bp['ncon']} "
                  f"contacts and {bp['nefc']} constraint rows in a physics step")
            for t in sr["tasks"]:
                if t["success"] is None:
                    print(f"  {t['index']}  not implemented ({', '.join(t['not_implemented'])})  {t['instruction']}")
                    continue
                fails = " ".join(f"{f['init']}@{f['prim']}.{f['phase']}" for f in t["failed"])
                print(f"  {t['index']}  {t['success']:.2f}  steps {t['mean_steps']:>5}  {t['instruction']}"
                      + (f"\n       failed (init@primitive.phase): {fails}" if fails else ""))
    if args.out:
        from eval.evaluate import command_line
        from runtime.atomic import write_json
        from runtime.provenance import device_name

        write_json(args.out, {"bench": "experts", "command": command_line(args.argv), **provenance,
                              "device": device_name(), **r})
        print(f"wrote {args.out}", file=sys.stderr)
    if args.json:
        print(json.dumps(r, indent=2))
    return 0


def cmd_experts(args) -> int:
    from envs.expert_eval import expert_success

    if args.sim == "libero":
        return cmd_experts_libero(args)

    suites = _suites(args.suite, "experts")
    if suites is None:
        return 2
    try:
        tasks = parse_tasks(args.tasks)
        _check_positive("--batch-size", args.batch_size)
        check_out_file("--out", args.out)
    except ValueError as e:
        print(f"cogvla experts: {e}", file=sys.stderr)
        return 2
    if tasks is not None and len(suites) != 1:
        print("cogvla experts: --tasks needs one --suite, not 'all'", file=sys.stderr)
        return 2
    results = []
    if args.out:
        from runtime.provenance import commit
        provenance = {"commit": commit()}        # the tree that runs, before anything can change it
    for s in suites:
        try:
            with stdout_to_stderr(args.json):
                r = expert_success(s, args.episodes_per_task, physics=args.physics, batch_size=args.batch_size,
                                   tasks=tasks, flag="--episodes-per-task")
        except ValueError as e:
            print(f"cogvla experts: {e}", file=sys.stderr)
            return 2
        results.append(r)
        if not args.json:
            print(f"{s}: {r['success']:.3f} over {len(r['tasks']) * r['episodes_per_task']} episodes "
                  f"({r['physics']} on {r['device']}, {r['wall_s']} s, {r['diverged']} diverged)")
            for t in r["tasks"]:
                fails = " ".join(f"{f['init']}@{f['prim']}.{f['phase']}" for f in t["failed"])
                print(f"  {t['index']}  {t['success']:.2f}  still {t['longest_still']:>2}  {t['instruction']}"
                      + (f"\n       failed (init@primitive.phase): {fails}" if fails else ""))
    if args.out:
        from eval.evaluate import command_line
        from runtime.atomic import write_json
        from runtime.provenance import device_name

        write_json(args.out, {"bench": "experts", "command": command_line(args.argv), **provenance,
                              "device": device_name(), "suites": results})
        print(f"wrote {args.out}", file=sys.stderr)
    if args.json:
        print(json.dumps(results[0] if len(results) == 1 else results, indent=2))
    return 0


def cmd_demos_libero(args) -> int:
    from eval import libero as L
    from eval.libero_demos import check_mapped, collect_libero_demos
    from train.data import rlds

    try:
        _libero_only_defaults(args, [("--physics", "auto"), ("--batch-size", None), ("--seed", 0)])
        if args.split != "train":
            raise ValueError("--split eval: LIBERO's 50 init states per task are what a policy is scored on; "
                             "demonstrations in LIBERO start from layouts its sampler draws (the train split)")
        tasks = parse_tasks(args.tasks)
        _check_positive("--workers", args.workers)
        _check_positive("--episodes-per-task", args.episodes_per_task)
        _check_positive("--resolution", args.resolution)
        suite = L.suite_name(args.suite)
        check_mapped(suite, tasks)
        L.require_libero()
    except (ValueError, NotImplementedError) as e:
        print(f"cogvla demos: {e}", file=sys.stderr)
        return 2
    try:
        with stdout_to_stderr():
            demos = collect_libero_demos(suite, tasks=tasks, episodes_per_task=args.episodes_per_task,
                                         resolution=args.resolution, workers=args.workers, progress=not args.quiet)
            path = rlds.write_demos(demos, args.out, name=args.name or f"libero_{suite}_cogvla", overwrite=args.overwrite)
    except (ValueError, NotImplementedError) as e:
        print(f"cogvla demos: {e}", file=sys.stderr)
        return 2
    _print_demos(path, demos.summary, "LIBERO episodes from layouts of LIBERO's sampler", "robosuite's physics and renderer")
    return 0


def _print_demos(path: str, s: dict, episodes: str, engines: str) -> None:
    print(f"wrote {path}: {s['episodes_kept']}/{s['episodes_attempted']} {episodes} kept (expert success "
          f"{s['expert_success']:.3f}), {s['steps']} steps at {s['resolution']}x{s['resolution']} "
          f"({engines}); summary in {path}/summary.json")
    for t in s["tasks"]:
        print(f"  task {t['index']}: {t['succeeded']}/{t['attempted']} episodes, {t['steps']} steps, "
              f"{t['noops_dropped']} no-ops dropped  {t['instruction']}")


def cmd_demos(args) -> int:
    from envs.demos import collect_demos, init_ids_for
    from envs.env import EnvInputError, episode_grid, make_env
    from envs.tasks import SUITES
    from train.data import rlds
    from train.data.spec import DataError

    # what both simulators' datasets need: an output that is new (or --overwrite) and a builder name
    if os.path.exists(args.out) and not args.overwrite:
        print(f"cogvla demos: --out {args.out} exists; pass --overwrite to replace it", file=sys.stderr)
        return 2
    if args.name is not None and not rlds.NAME_RE.match(args.name):
        print(f"cogvla demos: --name {args.name!r}: expected lowercase letters, digits and '_' (a TFDS builder name)",
              file=sys.stderr)
        return 2
    if args.sim == "libero":
        return cmd_demos_libero(args)

    if args.suite not in SUITES:
        print(f"cogvla demos: --suite expects one of {list(SUITES)}; got {args.suite!r}", file=sys.stderr)
        return 2
    try:
        tasks = parse_tasks(args.tasks)
        _check_positive("--batch-size", args.batch_size)
        iids = init_ids_for(args.episodes_per_task, args.seed, split=args.split, flag="--episodes-per-task")
        env = make_env(args.suite, physics=args.physics, resolution=args.resolution)
    except (ValueError, EnvInputError) as e:
        print(f"cogvla demos: {e}", file=sys.stderr)
        return 2
    tid, iid = episode_grid(range(len(env.tasks)) if tasks is None else tasks, iids)
    with stdout_to_stderr():
        demos = collect_demos(env, tid, iid, split=args.split, batch_size=args.batch_size, progress=not args.quiet)
        try:
            path = rlds.write_demos(demos, args.out, name=args.name, overwrite=args.overwrite)
        except DataError as e:
            print(f"cogvla demos: {e}", file=sys.stderr)
            return 2
    s = demos.summary
    _print_demos(path, s, f"episodes from {s['split']} initial states", f"{s['physics']} physics, {s['render']} renderer")
    return 0


def cmd_ladder(args) -> int:
    from cogvla_jax.config import ConfigError
    from eval import ladder
    from eval.evaluate import command_line
    from runtime.provenance import commit
    from train.checkpoint import CheckpointError
    from train.data.spec import DataError
    from train.trainer import RunDirError

    if args.rung not in ("replay", "state"):
        print(f"cogvla ladder: the rungs are 'replay' and 'state' (the vision rung is `cogvla train --config small`, "
              f"then `cogvla eval`); got {args.rung!r}", file=sys.stderr)
        return 2
    suites = _suites(args.suite, "ladder")
    if suites is None:
        return 2
    try:
        tasks = parse_tasks(args.tasks)
        check_out_file("--out", args.out)
    except ValueError as e:
        print(f"cogvla ladder: {e}", file=sys.stderr)
        return 2
    provenance = {"command": command_line(args.argv), "commit": commit()}
    episodes = args.episodes_per_task            # None: the rung's default (0 is refused, not a default)
    try:
        if tasks is not None and len(suites) != 1:
            raise ValueError("--tasks needs one --suite, not 'all'")
        if args.rung == "state" and args.seed:
            raise ValueError("the state rung trains from the first training states of each task (no --seed)")
        noise, noise_every = demo_noise_of(args)
        results = []
        log = lambda m: print(m, file=sys.stderr, flush=True)  # noqa: E731
        for s in suites:
            with stdout_to_stderr():
                if args.rung == "replay":
                    results.append(ladder.replay(s, 10 if episodes is None else episodes, tasks=tasks, physics=args.physics,
                                                 seed=args.seed, log=log))
                    continue
                sets = parse_sets(args.set)
                if args.steps is not None:
                    sets["train.steps"] = str(args.steps)
                run_dir = args.run_dir or os.path.join("runs", "ladder", f"state-{s}")
                if len(suites) > 1 and args.run_dir:
                    run_dir = os.path.join(args.run_dir, s)
                results.append(ladder.state(s, run_dir, 50 if episodes is None else episodes, args.eval_episodes_per_task,
                                            sets=sets, physics=args.physics, resume=args.resume,
                                            noise=noise, noise_every=noise_every, log=log, tasks=tasks))
    except (ValueError, ConfigError, DataError, RunDirError, CheckpointError) as e:
        print(f"cogvla ladder: {e}", file=sys.stderr)
        return 2
    res = {**provenance, **results[0]} if len(results) == 1 else {**provenance, "suites": results}
    if args.out:
        from runtime.atomic import write_json

        write_json(args.out, res)
        print(f"wrote {args.out}", file=sys.stderr)
    print(json.dumps(res, indent=2) if args.json else "\n".join(ladder.table(r) for r in results))
    return 0 if all(r["met"] for r in results) else 1


def _without_sim(argv: list[str]) -> list[str]:
    """``argv`` without its ``--sim X`` / ``--sim=X``."""
    out, skip = [], False
    for a in argv:
        if skip:
            skip = False
        elif a == "--sim":
            skip = True
        elif not a.startswith("--sim="):
            out.append(a)
    return out


def _int_arg(name: str, text: str) -> int:
    try:
        return int(text)
    except ValueError:
        raise UsageError(f"{name} expects an int or 'auto'; got {text!r}") from None


def cmd_eval(args) -> int:
    from envs.env import EnvInputError
    from eval.evaluate import EvalConfig, EvalError, command_line, evaluate
    from eval.policy import PolicyError
    from train.checkpoint import CheckpointError

    if args.sim in ("libero", "libero-mjx"):   # eval/libero.py's own parser: it refuses the MJX-only flags
        from eval import libero

        rest = _without_sim(args.argv[1:])
        if args.sim == "libero-mjx":
            from eval import libero_mjx

            return libero_mjx.main(rest, prog="cogvla eval")
        return libero.main(rest, prog="cogvla eval --sim libero")
    try:
        for flag, value, sims in (("--workers", args.workers, "libero (real LIBERO)"),
                                  ("--jpeg", args.jpeg or None, "libero (real LIBERO)"),
                                  ("--random-chunk", args.random_chunk, "libero or --sim libero-mjx"),
                                  ("--scene-cache", args.scene_cache, "libero-mjx (LIBERO's scenes in MJX)")):
            if value is not None:
                raise UsageError(f"{flag}: only with --sim {sims}")
        if args.ckpt and args.server:
            raise UsageError("give either --ckpt DIR or --server HOST:PORT, not both")
        policy = "ckpt" if args.ckpt else ("server" if args.server else (args.policy or "ckpt"))
        if (args.ckpt or args.server) and args.policy not in (None, policy):
            raise UsageError(f"give either --{policy} ... or --policy {args.policy}, not both")
        nenv = None if args.nenv in (None, "auto") else _int_arg("--nenv", args.nenv)
        tasks = parse_tasks(args.tasks)
        cfg = EvalConfig(policy=policy, ckpt=args.ckpt, server=args.server, step=args.step, weights=args.weights,
                         dataset=args.dataset,
                         suites=tuple(x for x in args.suites.split(",") if x), tasks=None if tasks is None else tuple(tasks),
                         episodes_per_task=args.episodes_per_task, seed=args.seed, split=args.split, nenv=nenv,
                         replan=args.replan,
                         max_steps=args.max_steps, resolution=args.resolution, physics=args.physics,
                         videos=not args.no_videos, out=args.out, overwrite=args.overwrite)
    except (UsageError, ValueError) as e:
        print(f"cogvla eval: {e}", file=sys.stderr)
        return 2
    try:
        if args.devices != 1:
            from eval.multi import evaluate_sharded

            res = evaluate_sharded(cfg, args.devices, command=command_line(args.argv),
                                   log=lambda m: print(m, file=sys.stderr))
        else:
            use_compile_cache()
            with stdout_to_stderr():
                res = evaluate(cfg, progress=not args.quiet, command=command_line(args.argv),
                               log=lambda m: print(m, file=sys.stderr))
    except (EvalError, CheckpointError, PolicyError, EnvInputError) as e:
        print(f"cogvla eval: {e}", file=sys.stderr)
        return 2
    if args.json:
        print(json.dumps({k: v for k, v in res.items() if k != "per_episode"}, indent=2))
    else:
        from eval.report import markdown

        print(markdown(res))
        print(f"report: {', '.join(res['files'].values())}; videos: {len(res['videos'])} under {os.path.join(cfg.out, 'videos')}")
    return 0


def cmd_trace(args) -> int:
    from eval import trace

    return trace.run(args)


def cmd_serve(args) -> int:
    from eval.policy import PolicyError
    from eval.serve import checkpoint_server
    from train.checkpoint import CheckpointError

    if args.host not in ("127.0.0.1", "localhost", "::1"):
        print(f"cogvla serve: binding to {args.host}: the server takes no credentials; anyone who reaches "
              f"the port can query the policy", file=sys.stderr)
    try:
        use_compile_cache()
        srv = checkpoint_server(args.ckpt, dataset=args.dataset, host=args.host, port=args.port,
                                max_batch=args.max_batch, max_message_bytes=args.max_message_bytes)
        log = lambda m: print(m, file=sys.stderr, flush=True)   # noqa: E731
        if not args.no_warmup:
            srv.warmup(srv.image_size, log=log)
    except (ValueError, CheckpointError, PolicyError) as e:
        print(f"cogvla serve: {e}", file=sys.stderr)
        return 2
    srv.on_ready = lambda port: log(
        f"cogvla serve: {srv.metadata['policy']['name']} on ws://{args.host}:{port} (chunk {srv.chunk}, "
        f"batches {srv.buckets}, frames preferred at {srv.image_size}x{srv.image_size}); Ctrl-C stops it")
    srv.serve_forever()
    log(f"cogvla serve: stopped; {json.dumps(srv.stats())}")
    return 0


def cmd_demo(args) -> int:
    from eval.demo import main_args

    use_compile_cache()
    return main_args(args)


GRID_DEFAULTS = {"base": "tiny", "variants": "base,1x8,8x1,2x4,4x2,2x2,4x4", "seeds": "0", "steps": 2000,
                 "eval_suites": None, "eval_episodes_per_task": 50, "in_memory": None, "episodes_per_task": 2,
                 "resolution": None}


def grid_preset(args) -> None:
    """Fill the grid's flags from ``--preset`` (eval.grid.PRESETS) or the defaults; a flag given beside a
    preset that differs from it is refused, naming both. ``args.seeds`` becomes a tuple of ints."""
    from eval.grid import PRESETS

    given = {k: getattr(args, k) for k in GRID_DEFAULTS if getattr(args, k) is not None}
    if args.seed is not None:
        if "seeds" in given:
            raise UsageError("give --seed N or --seeds A,B,..., not both")
        given["seeds"] = args.seeds = str(args.seed)
    fill = dict(GRID_DEFAULTS)
    if args.preset is not None:
        if args.preset not in PRESETS:
            raise UsageError(f"--preset: expected one of {', '.join(PRESETS)}; got {args.preset!r}")
        p = PRESETS[args.preset]
        want = {"base": p["base"], "variants": ",".join(p["variants"]), "seeds": ",".join(map(str, p["seeds"])),
                "steps": p["steps"], "eval_suites": ",".join(p["eval_suites"]),
                "eval_episodes_per_task": p["eval_episodes_per_task"], **p["data"]}
        for k, v in given.items():
            if str(v) != str(want[k]):
                raise UsageError(f"--{k.replace('_', '-')} {v}: the preset {args.preset} fixes it at {want[k]} "
                                 f"(drop the flag, or leave out --preset)")
        if args.data:
            raise UsageError(f"--data: the preset {args.preset} trains on --in-memory {want['in_memory']}")
        fill.update(want)
    for k, v in fill.items():
        if getattr(args, k) is None:
            setattr(args, k, v)
    try:
        args.seeds = tuple(int(x) for x in str(args.seeds).split(",") if x != "")
    except ValueError:
        raise UsageError(f"--seeds: expected comma-separated ints like 0,1; got {args.seeds!r}") from None


def cmd_grid(args) -> int:
    from cogvla_jax.config import ConfigError
    from envs.env import EnvInputError
    from eval.evaluate import EvalError, command_line
    from eval.grid import GridConfig, run_grid
    from train.checkpoint import CheckpointError
    from train.data.spec import DataError
    from train.trainer import RunDirError

    try:
        grid_preset(args)
        if bool(args.data) == bool(args.in_memory):
            raise UsageError("give exactly one of --data DIR[:weight],... and --in-memory SUITE")
        tasks = parse_tasks(args.eval_tasks)
        cfg = GridConfig(base=args.base, variants=tuple(v for v in args.variants.split(",") if v), steps=args.steps,
                         batch_size=args.batch_size, eval_suites=tuple(args.eval_suites.split(",")) if args.eval_suites else None,
                         eval_tasks=None if tasks is None else tuple(tasks),
                         eval_episodes_per_task=args.eval_episodes_per_task, eval_max_steps=args.eval_max_steps,
                         seeds=args.seeds, sets=tuple(parse_sets(args.set).items()), out=args.out)
        info = {"in_memory": {"suite": args.in_memory, "split": "train"}} if args.in_memory else {"data": args.data}
        use_compile_cache()
        with stdout_to_stderr():
            import configs

            g = run_grid(cfg, lambda: train_sources(args, configs.get(args.base)), info,
                         log=lambda m: print(m, file=sys.stderr, flush=True), progress=not args.quiet,
                         command=command_line(args.argv))
    except (UsageError, ValueError, ConfigError, EvalError, CheckpointError, DataError, RunDirError, EnvInputError) as e:
        print(f"cogvla grid: {e}", file=sys.stderr)
        return 2
    from eval.grid import markdown

    print(markdown(g))
    print(f"wrote {os.path.join(args.out, 'grid.json')}, grid.md and grid.png")
    return 0


def add_experts(sub) -> None:
    pe = sub.add_parser("experts", help="per-task success of the scripted experts, batched")
    pe.add_argument("--suite", required=True, help="spatial | object | goal | long | all")
    pe.add_argument("--episodes-per-task", type=int, default=50)
    pe.add_argument("--tasks", default=None, help="comma-separated task indices of the one suite (default: all 10)")
    pe.add_argument("--physics", default="auto", choices=["auto", "jax", "warp", "mujoco"])
    pe.add_argument("--batch-size", type=int, default=None, help="episodes per rollout batch (default: all)")
    pe.add_argument("--sim", default="mjx", choices=["mjx", "libero"],
                    help="mjx: our suites (default); libero: real LIBERO, on its init states (the libero extra)")
    pe.add_argument("--workers", type=int, default=os.cpu_count() or 1, help="--sim libero: LIBERO worker processes")
    pe.add_argument("--json", action="store_true")
    pe.add_argument("--out", default=None, help="also write the results as JSON (atomically), with the command, "
                                                "commit and device")
    pe.set_defaults(fn=cmd_experts)


def add_ladder(sub) -> None:
    pl = sub.add_parser("ladder", help="the diagnostic ladder: `cogvla ladder replay` replays the demonstrations "
                                       "through the evaluation loop (eval/ladder.py)")
    pl.add_argument("rung", help="replay (the demonstrations, open loop) | state (a state policy, trained and "
                                 "scored on held-out states)")
    pl.add_argument("--suite", required=True, help="spatial | object | goal | long | all")
    pl.add_argument("--tasks", default=None, help="comma-separated task indices of the one suite (default: all 10)")
    pl.add_argument("--episodes-per-task", type=int, default=None,
                    help="training initial states per task (demonstrations): default 10 for replay, 50 for state")
    pl.add_argument("--eval-episodes-per-task", type=int, default=50, help="state: held-out evaluation states per task")
    pl.add_argument("--steps", type=int, default=None, help="state: training steps (default: the state-mlp preset's)")
    pl.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="state: a state-mlp or train.* override, e.g. --set hidden=1024 --set train.optim.lr=3e-4")
    pl.add_argument("--run-dir", default=None, help="state: the training run directory (default runs/ladder/state-SUITE)")
    pl.add_argument("--resume", action="store_true", help="state: continue the run in --run-dir")
    pl.add_argument("--demo-noise", type=float, default=0.0, metavar="STD",
                    help="state: DART noise on the experts' executed arm actions (cogvla train --demo-noise)")
    pl.add_argument("--demo-noise-every", type=int, default=1, metavar="M",
                    help="state: the DART noise on every M-th step only, and only the chunks that saw none trained on "
                         "(cogvla train --demo-noise-every)")
    pl.add_argument("--seed", type=int, default=0, help="which training states: 0 takes the first N, others draw N")
    pl.add_argument("--physics", default="auto", choices=["auto", "jax", "warp", "mujoco"])
    pl.add_argument("--out", default=None, help="also write the result as JSON (atomically)")
    pl.add_argument("--json", action="store_true")
    pl.set_defaults(fn=cmd_ladder)


def add_demos(sub) -> None:
    pd = sub.add_parser("demos", help="write scripted-expert demonstrations as an RLDS (TFDS) dataset")
    pd.add_argument("--suite", required=True, help="spatial | object | goal | long")
    pd.add_argument("--tasks", default=None, help="comma-separated task indices (default: all 10)")
    pd.add_argument("--episodes-per-task", type=int, default=50)
    pd.add_argument("--resolution", type=int, default=256, help="image height and width (OpenVLA's LIBERO sets: 256)")
    pd.add_argument("--out", required=True, help="dataset directory to create (<out>/1.0.0/...)")
    pd.add_argument("--name", default=None, help="TFDS builder name (default cogvla_<suite>)")
    pd.add_argument("--seed", type=int, default=0, help="which initial states: 0 takes the first N, others draw N")
    pd.add_argument("--split", default="train", choices=["train", "eval"],
                    help="initial states to start from: train (default; disjoint from what cogvla eval scores) or eval")
    pd.add_argument("--physics", default="auto", choices=["auto", "jax", "warp", "mujoco"])
    pd.add_argument("--batch-size", type=int, default=None, help="episodes per rollout batch (default: all)")
    pd.add_argument("--sim", default="mjx", choices=["mjx", "libero"],
                    help="mjx: our suites (default); libero: real LIBERO, from layouts its sampler draws (the libero extra)")
    pd.add_argument("--workers", type=int, default=os.cpu_count() or 1, help="--sim libero: LIBERO worker processes")
    pd.add_argument("--overwrite", action="store_true")
    pd.add_argument("--quiet", action="store_true", help="no progress bar")
    pd.set_defaults(fn=cmd_demos)


def add_eval(sub) -> None:
    pev = sub.add_parser("eval", help="closed-loop success rates of a checkpoint (or the expert / random policy) "
                         "on the MJX suites, with a report")
    pev.add_argument("--ckpt", default=None, help="a training run directory or a parameter checkpoint")
    pev.add_argument("--server", default=None, metavar="HOST:PORT",
                     help="score the policy behind a policy server (cogvla serve, or one of its protocol)")
    pev.add_argument("--policy", default=None, choices=["ckpt", "expert", "random", "server"],
                     help="a built-in policy instead of --ckpt: the scripted expert or uniform random actions")
    pev.add_argument("--step", type=int, default=None, help="a training run's checkpoint step (default: the newest)")
    pev.add_argument("--weights", choices=("auto", "ema", "raw"), default="auto",
                     help="which weights: auto (the moving average where the run kept one, train.ema_decay), ema, or raw")
    pev.add_argument("--dataset", default=None, help="whose statistics unnormalize actions (a multi-dataset checkpoint)")
    pev.add_argument("--suites", default="spatial,object,goal,long")
    pev.add_argument("--tasks", default=None, help="comma-separated task indices, in every suite (default: all 10)")
    pev.add_argument("--episodes-per-task", type=int, default=50)
    pev.add_argument("--nenv", default="auto", help="episodes per lockstep batch (auto: a suite at once on a GPU, 64 on a CPU)")
    pev.add_argument("--seed", type=int, default=0, help="initial states (0: the first N) and the random policy's draws")
    pev.add_argument("--split", default="eval", choices=["eval", "train", "val"],
                     help="eval: the held-out initial states (the protocol); train: the demonstrations' own, a "
                          "memorization check beside the held-out rate, never a score; val: held out from the "
                          "demonstrations too, for choosing among a run's checkpoints, never a score")
    pev.add_argument("--replan", type=int, default=None, help="actions run per query (default: the whole chunk)")
    pev.add_argument("--max-steps", type=int, default=None, help="override the suites' max steps (smoke runs only; not LIBERO's protocol)")
    pev.add_argument("--resolution", type=int, default=None, help="render size (default: the training data's)")
    pev.add_argument("--physics", default="auto", choices=["auto", "jax", "warp", "mujoco"])
    pev.add_argument("--no-videos", action="store_true")
    pev.add_argument("--out", default="runs/eval")
    pev.add_argument("--devices", type=int, default=1,
                     help="split the episodes over N processes, one per GPU, and merge their reports (eval/multi.py)")
    pev.add_argument("--overwrite", action="store_true", help="replace an earlier report in --out")
    pev.add_argument("--quiet", action="store_true", help="no progress bar")
    pev.add_argument("--json", action="store_true", help="print the results JSON instead of the table")
    pev.add_argument("--sim", default="mjx", choices=["mjx", "libero", "libero-mjx"],
                     help="mjx: our MJX suites (default); libero: real LIBERO, its robosuite scenes, init states and "
                          "success checks with OpenVLA-OFT's protocol (pip install -e '.[libero]'; eval/libero.py, "
                          "docs/fidelity.md); libero-mjx: LIBERO's scenes exported into MJX-Warp, the same protocol, "
                          "batched (eval/libero_mjx.py)")
    pev.add_argument("--scene-cache", default=None, help="with --sim libero-mjx: the exported scenes' cache")
    pev.add_argument("--workers", default=None, help="with --sim libero: LIBERO envs in parallel processes (auto: the CPU count)")
    pev.add_argument("--jpeg", action="store_true", help="with --sim libero: JPEG-round-trip the frames as OpenVLA-OFT's evaluation does")
    pev.add_argument("--random-chunk", type=int, default=None, help="with --sim libero: the random policy's chunk")
    pev.set_defaults(fn=cmd_eval)


def add_trace(sub) -> None:
    ptc = sub.add_parser("trace", help="one episode of a checkpoint and of the expert from the same evaluation state, "
                                       "per query, reduced to a pick-and-place's stages (eval/trace.py)")
    from eval.trace import add_arguments as trace_arguments     # argparse and numpy only: cheap

    trace_arguments(ptc)
    ptc.set_defaults(fn=cmd_trace)


def add_serve(sub) -> None:
    psv = sub.add_parser("serve", help="serve a checkpoint over websockets + msgpack (openpi's protocol; eval/serve.py)")
    psv.add_argument("--ckpt", required=True, help="a training run directory or a parameter checkpoint")
    psv.add_argument("--dataset", default=None, help="whose statistics unnormalize actions (a multi-dataset checkpoint)")
    psv.add_argument("--host", default="127.0.0.1", help="the address to bind (default loopback only)")
    psv.add_argument("--port", type=int, default=8000)
    psv.add_argument("--max-batch", type=int, default=8, help="the most observations run as one batch")
    psv.add_argument("--max-message-bytes", type=int, default=8 * 1024 * 1024)
    psv.add_argument("--no-warmup", action="store_true", help="compile on the first requests instead of at start")
    psv.set_defaults(fn=cmd_serve)


def add_demo(sub) -> None:
    pdm = sub.add_parser("demo", help="the whole loop: expert demos in memory -> train tiny -> batched eval -> report")
    pdm.add_argument("--preset", default="cpu", choices=["cpu", "gpu-reference"],
                     help="cpu: two spatial tasks, minutes on a CPU (make demo); gpu-reference: all of spatial")
    pdm.add_argument("--suite", default=None)
    pdm.add_argument("--tasks", default=None, help="comma-separated task indices, or 'all'")
    pdm.add_argument("--demo-episodes-per-task", type=int, default=None)
    pdm.add_argument("--resolution", type=int, default=None)
    pdm.add_argument("--config", default=None, help="a named config to train (default tiny)")
    pdm.add_argument("--steps", type=int, default=None)
    pdm.add_argument("--batch-size", type=int, default=None)
    pdm.add_argument("--eval-episodes-per-task", type=int, default=None)
    pdm.add_argument("--seed", type=int, default=None)
    pdm.add_argument("--out", default=None)
    pdm.add_argument("--shipped", default=None, metavar="PATH|none",
                     help="the trained checkpoint scored after the tiny loop (default checkpoints/small-spatial; none: skip)")
    pdm.add_argument("--shipped-episodes-per-task", type=int, default=None,
                     help="held-out evaluation states per task for --shipped (default 2)")
    pdm.add_argument("--quiet", action="store_true", help="no progress bars")
    pdm.set_defaults(fn=cmd_demo)


def add_grid(sub) -> None:
    pg = sub.add_parser("grid", help="train and evaluate ablation / sparsity-allocation variants with the same data and seeds")
    pg.add_argument("--preset", default=None, help="a named grid (eval.grid.PRESETS: paper-small), fixing the base, "
                    "variants, seeds, steps, data and evaluation")
    pg.add_argument("--base", default=None, help="the base config (tiny, cogvla-7b, ...); default tiny")
    pg.add_argument("--variants", default=None,
                    help="comma-separated: base, S1xS2 allocations, no-stage1, no-stage2, no-tg, no-catten, or any config "
                         "variant; default base,1x8,8x1,2x4,4x2,2x2,4x4")
    pg.add_argument("--data", default=None, help="RLDS datasets, as for cogvla train")
    pg.add_argument("--data-dir", default=None)
    pg.add_argument("--in-memory", default=None, metavar="SUITE", help="expert rollouts of this suite, generated once")
    pg.add_argument("--episodes-per-task", type=int, default=None, help="with --in-memory (default 2)")
    pg.add_argument("--tasks", default=None, help="with --in-memory: task indices to train on")
    pg.add_argument("--resolution", type=int, default=None, help="with --in-memory: frame size")
    pg.add_argument("--physics", default="auto", choices=["auto", "jax", "warp", "mujoco"])
    pg.add_argument("--steps", type=int, default=None, help="training steps per cell (default 2000)")
    pg.add_argument("--batch-size", type=int, default=None)
    pg.add_argument("--seeds", default=None, help="comma-separated training seeds; a cell per variant and seed (default 0)")
    pg.add_argument("--seed", type=int, default=None, help="one seed: --seeds N")
    pg.add_argument("--set", action="append", metavar="KEY=VALUE", help="an override for every variant")
    pg.add_argument("--eval-suites", default=None, help="default: the --in-memory suite, else spatial")
    pg.add_argument("--eval-tasks", default=None)
    pg.add_argument("--eval-episodes-per-task", type=int, default=None, help="default 50")
    pg.add_argument("--eval-max-steps", type=int, default=None, help="smoke runs only")
    pg.add_argument("--out", default="runs/grid")
    pg.add_argument("--quiet", action="store_true")
    pg.set_defaults(fn=cmd_grid)


COMMANDS = {"experts": add_experts, "ladder": add_ladder, "demos": add_demos, "eval": add_eval, "trace": add_trace,
            "serve": add_serve, "demo": add_demo, "grid": add_grid}
