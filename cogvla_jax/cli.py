"""``cogvla``: one command line, with subcommands.

  cogvla info --config NAME [--json] [--set key.path=value ...] [--forward] [--xla-flops]
  cogvla configs
  cogvla tasks [--json] [--suite S]
  cogvla experts --suite S [--tasks 0,4] [--episodes-per-task N] [--physics auto|jax|warp|mujoco] [--batch-size B] [--json]
  cogvla bench sim [--nenv 1,64,1024,4096] [--json] ...   (see bench/sim.py)
  cogvla bench model [--variants ...] [--batches 1,8,32]  (see bench/model.py)
  cogvla render --suite S --task I [--out PNG] [--resolution R]
  cogvla demos --suite S [--tasks 0,4] --episodes-per-task N --resolution R --out DIR [--seed S] [--name N]
  cogvla data inspect DIR [--json]
  cogvla train --config NAME [--data DIR[:W],... | --in-memory SUITE] [--steps N] [--batch-size B] [--out DIR]
               [--resume] [--set key.path=value ...]
  cogvla export --ckpt DIR [--merge-lora] --out DIR
  cogvla convert --from openvla|openvla-oft|cogvla --src DIR [--base DIR] --out DIR [--config NAME] [--keep-lora]
  cogvla plot-train RUN_DIR [--out PNG]
  cogvla grid --base tiny --variants 1x8,8x1,2x4,no-stage1,no-tg,no-catten (--data ... | --in-memory S) --steps N --out DIR
  cogvla demo [--preset cpu|gpu-reference]   the README's main job: demos -> train tiny -> eval -> report
  cogvla trace --ckpt DIR --suite S --task I [--init N] [--rows] [--out JSON]   (eval/trace.py)
  cogvla serve --ckpt DIR [--host 127.0.0.1] [--port 8000] [--max-batch 8]   a websocket policy server (openpi's protocol)
  cogvla eval (--ckpt DIR | --server HOST:PORT | --policy expert|random) [--suites spatial,object,goal,long] [--tasks 0,3] [--devices N]
              [--episodes-per-task 50] [--nenv auto] [--seed S] [--replan K] --out DIR
  cogvla eval --sim libero (--ckpt DIR | --server HOST:PORT | --policy random) [--suites ...] [--workers N]   real LIBERO
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import sys

# Subcommands the project plans but has not built yet; each exits with a clear message.
PLANNED: dict[str, str] = {}


def _parse_sets(items: list[str]) -> dict[str, str]:
    out = {}
    for item in items or []:
        if "=" not in item:       # a usage error like the others: one line, exit code 2
            print(f"cogvla: --set expects key.path=value (e.g. lfp.eta=0.3); got {item!r}", file=sys.stderr)
            raise SystemExit(2)
        k, v = item.split("=", 1)
        out[k.strip()] = v
    return out


def _check_out_file(flag: str, path: str | None) -> None:
    """A file output (a JSON result, a PNG) is refused before any work when it cannot be written:
    an existing directory there, or a file where a directory above it should be."""
    if path is None:
        return
    if os.path.isdir(path):
        raise UsageError(f"{flag} {path} is a directory; expected a file path")
    parent = os.path.dirname(os.path.abspath(path))
    while not os.path.exists(parent):
        parent = os.path.dirname(parent)
    if not os.path.isdir(parent):
        raise UsageError(f"{flag} {path}: {parent} is a file, not a directory")


def _check_positive(flag: str, value) -> None:
    """None (the default) or a positive int."""
    if value is None:
        return
    if not (isinstance(value, int) and value >= 1):
        raise UsageError(f"{flag} expects a positive int; got {value!r}")


def cmd_info(args) -> int:
    import configs
    from cogvla_jax.config import ConfigError
    from cogvla_jax.info import format_report, report, run_forward, xla_flops

    try:
        cfg = configs.get(args.config, _parse_sets(args.set))
    except ConfigError as e:
        print(f"cogvla info: {e}", file=sys.stderr)
        return 2
    r = report(cfg)
    if args.xla_flops:
        r["xla_flops_per_sample"] = xla_flops(cfg)
    if args.forward:
        r["forward"] = run_forward(cfg)
    if args.json:
        print(json.dumps(r, indent=None if args.compact else 2))
        return 0
    print(format_report(r))
    if "xla_flops_per_sample" in r:
        x, a = r["xla_flops_per_sample"], r["flops_per_sample"]
        print(f"XLA cost-analysis FLOPs per sample: {x:.4g} (analytic / XLA = {a / x:.3f})")
    if "forward" in r:
        f = r["forward"]
        print(f"\nforward on {f['device']} (random weights, batch 1): compile + first call {f['compile_and_first_s']:.1f} s, "
              f"then {f['latency_ms_median']:.1f} ms median; action chunk {tuple(f['action_chunk_shape'])}, "
              f"first action {f['first_action']}")
    return 0


def cmd_configs(args) -> int:
    import configs

    print("\n".join(configs.names() + [f"{n}  (a state policy)" for n in configs.STATE_POLICIES]))
    return 0


@contextlib.contextmanager
def _stdout_to_stderr(enabled: bool = True):
    """Send file descriptor 1 to stderr while computing, so `--json` output stays pure JSON even
    when native code (MuJoCo Warp's solver warnings) prints to stdout."""
    if not enabled:
        yield
        return
    sys.stdout.flush()
    saved = os.dup(1)
    try:
        os.dup2(2, 1)
        yield
    finally:
        sys.stdout.flush()
        os.dup2(saved, 1)
        os.close(saved)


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


def _libero_only_defaults(args, flags) -> None:
    """--sim libero refuses the MJX-only flags that were given (ValueError naming them)."""
    given = [f for f, default in flags if getattr(args, f.lstrip("-").replace("-", "_")) != default]
    if given:
        raise ValueError(f"{', '.join(given)}: MJX-only; --sim libero runs LIBERO's robosuite sim in --workers processes")


def cmd_experts_libero(args) -> int:
    from eval import libero as L
    from eval.libero_demos import expert_success_libero

    try:
        _libero_only_defaults(args, [("--physics", "auto"), ("--batch-size", None)])
        tasks = _parse_tasks(args.tasks)
        _check_positive("--workers", args.workers)
        _check_out_file("--out", args.out)
        suites = tuple(L.LIBERO_SUITES) if args.suite == "all" else (L.suite_name(args.suite),)
        if tasks is not None and len(suites) != 1:
            raise ValueError("--tasks needs one --suite, not 'all'")
        L.require_libero()
    except ValueError as e:
        print(f"cogvla experts: {e}", file=sys.stderr)
        return 2
    provenance = {}
    if args.out:
        from bench import commit
        provenance = {"commit": commit()}
    try:
        with _stdout_to_stderr(args.json):
            r = expert_success_libero(suites, tasks=tasks, episodes_per_task=args.episodes_per_task,
                                      workers=args.workers, progress=not args.json)
    except ValueError as e:
        print(f"cogvla experts: {e}", file=sys.stderr)
        return 2
    if not args.json:
        for s, sr in r["suites"].items():
            rate = "n/a" if sr["success"] is None else f"{sr['successes']}/{sr['episodes']} = {sr['success']:.3f}"
            print(f"{s} in LIBERO: {rate} on LIBERO's init states ({r['wall_s']} s in all)")
            for t in sr["tasks"]:
                if t["success"] is None:
                    print(f"  {t['index']}  not implemented ({', '.join(t['not_implemented'])})  {t['instruction']}")
                    continue
                fails = " ".join(f"{f['init']}@{f['prim']}.{f['phase']}" for f in t["failed"])
                print(f"  {t['index']}  {t['success']:.2f}  steps {t['mean_steps']:>5}  {t['instruction']}"
                      + (f"\n       failed (init@primitive.phase): {fails}" if fails else ""))
    if args.out:
        from bench import device_name
        from cogvla_jax.atomic import write_json
        from eval.evaluate import command_line

        write_json(args.out, {"bench": "experts", "command": command_line(args.argv), **provenance,
                              "device": device_name(), **r})
        print(f"wrote {args.out}", file=sys.stderr)
    if args.json:
        print(json.dumps(r, indent=2))
    return 0


def cmd_experts(args) -> int:
    from envs.expert_eval import expert_success
    from envs.tasks import SUITES

    if args.sim == "libero":
        return cmd_experts_libero(args)

    suites = SUITES if args.suite == "all" else (args.suite,)
    if any(s not in SUITES for s in suites):
        print(f"cogvla experts: --suite expects one of {list(SUITES)} or 'all'; got {args.suite!r}", file=sys.stderr)
        return 2
    try:
        tasks = _parse_tasks(args.tasks)
        _check_positive("--batch-size", args.batch_size)
        _check_out_file("--out", args.out)
    except ValueError as e:
        print(f"cogvla experts: {e}", file=sys.stderr)
        return 2
    if tasks is not None and len(suites) != 1:
        print("cogvla experts: --tasks needs one --suite, not 'all'", file=sys.stderr)
        return 2
    results = []
    if args.out:
        from bench import commit
        provenance = {"commit": commit()}        # the tree that runs, before anything can change it
    for s in suites:
        try:
            with _stdout_to_stderr(args.json):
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
        from bench import device_name
        from cogvla_jax.atomic import write_json
        from eval.evaluate import command_line

        write_json(args.out, {"bench": "experts", "command": command_line(args.argv), **provenance,
                              "device": device_name(), "suites": results})
        print(f"wrote {args.out}", file=sys.stderr)
    if args.json:
        print(json.dumps(results[0] if len(results) == 1 else results, indent=2))
    return 0


def _parse_tasks(text):
    """'0,4,9' -> [0, 4, 9] (None for None); ValueError with the form expected otherwise."""
    if text is None:
        return None
    try:
        tasks = sorted({int(t) for t in text.split(",")})
    except ValueError:
        raise ValueError(f"--tasks expects comma-separated task indices like 0,4,9; got {text!r}") from None
    if not all(0 <= t < 10 for t in tasks):
        raise ValueError(f"--tasks expects indices in 0..9; got {text!r}")
    return tasks


def cmd_demos_libero(args) -> int:
    from eval import libero as L
    from eval.libero_demos import check_mapped, collect_libero_demos
    from train.data import rlds

    try:
        _libero_only_defaults(args, [("--physics", "auto"), ("--batch-size", None), ("--seed", 0)])
        if args.split != "train":
            raise ValueError("--split eval: LIBERO's 50 init states per task are what a policy is scored on; "
                             "demonstrations in LIBERO start from layouts its sampler draws (the train split)")
        tasks = _parse_tasks(args.tasks)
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
        with _stdout_to_stderr():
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
        tasks = _parse_tasks(args.tasks)
        _check_positive("--batch-size", args.batch_size)
        iids = init_ids_for(args.episodes_per_task, args.seed, split=args.split, flag="--episodes-per-task")
        env = make_env(args.suite, physics=args.physics, resolution=args.resolution)
    except (ValueError, EnvInputError) as e:
        print(f"cogvla demos: {e}", file=sys.stderr)
        return 2
    tid, iid = episode_grid(range(len(env.tasks)) if tasks is None else tasks, iids)
    with _stdout_to_stderr():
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
    from bench import commit
    from envs.tasks import SUITES
    from eval import ladder
    from eval.evaluate import command_line

    from cogvla_jax.config import ConfigError
    from train.checkpoint import CheckpointError
    from train.data.spec import DataError
    from train.trainer import RunDirError

    if args.rung not in ("replay", "state"):
        print(f"cogvla ladder: the rungs are 'replay' and 'state' (the vision rung is `cogvla train --config small`, "
              f"then `cogvla eval`); got {args.rung!r}", file=sys.stderr)
        return 2
    suites = SUITES if args.suite == "all" else (args.suite,)
    if any(s not in SUITES for s in suites):
        print(f"cogvla ladder: --suite expects one of {list(SUITES)} or 'all'; got {args.suite!r}", file=sys.stderr)
        return 2
    try:
        tasks = _parse_tasks(args.tasks)
        _check_out_file("--out", args.out)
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
        results = []
        log = lambda m: print(m, file=sys.stderr, flush=True)  # noqa: E731
        for s in suites:
            with _stdout_to_stderr():
                if args.rung == "replay":
                    results.append(ladder.replay(s, 10 if episodes is None else episodes, tasks=tasks, physics=args.physics,
                                                 seed=args.seed, log=log))
                    continue
                sets = _parse_sets(args.set)
                if args.steps is not None:
                    sets["train.steps"] = str(args.steps)
                run_dir = args.run_dir or os.path.join("runs", "ladder", f"state-{s}")
                if len(suites) > 1 and args.run_dir:
                    run_dir = os.path.join(args.run_dir, s)
                results.append(ladder.state(s, run_dir, 50 if episodes is None else episodes, args.eval_episodes_per_task,
                                            sets=sets, physics=args.physics, resume=args.resume,
                                            noise=args.demo_noise, log=log, tasks=tasks))
    except (ValueError, ConfigError, DataError, RunDirError, CheckpointError) as e:
        print(f"cogvla ladder: {e}", file=sys.stderr)
        return 2
    res = {**provenance, **results[0]} if len(results) == 1 else {**provenance, "suites": results}
    if args.out:
        from cogvla_jax.atomic import write_json

        write_json(args.out, res)
        print(f"wrote {args.out}", file=sys.stderr)
    print(json.dumps(res, indent=2) if args.json else "\n".join(ladder.table(r) for r in results))
    return 0 if all(r["met"] for r in results) else 1


def cmd_data(args) -> int:
    from train.data import rlds
    from train.data.spec import DataError

    if args.what != "inspect":
        print(f"cogvla data: the subcommand is 'inspect'; got {args.what!r}", file=sys.stderr)
        return 2
    try:
        r = rlds.inspect(args.path, args.data_dir)
    except DataError as e:
        print(f"cogvla data inspect: {e}", file=sys.stderr)
        return 2
    if args.json:
        print(json.dumps(r, indent=2))
        return 0
    print(f"{r['name']} (builder {r['builder']}) at {r['version_dir']}")
    print(f"  shards: {', '.join(r['shards'])}")
    print(f"  {r['episodes']} episodes, {r['steps']} steps; episode length min {r['episode_length']['min']}, "
          f"mean {r['episode_length']['mean']:.1f}, max {r['episode_length']['max']}")
    print("  spec:")
    for k, v in r["spec"].items():
        print(f"    {k:32s} {v['feature']:12s} {v['dtype']:8s} {tuple(v['shape'])}")
    print(f"  instructions ({len(r['instructions'])}):")
    for ins, c in r["instructions"].items():
        print(f"    {c['episodes']:4d} episodes {c['steps']:6d} steps  {ins}")
    st = r["statistics"][r["name"]]
    print("  statistics (standardized: gripper = 1 - clip(a, 0, 1)):")
    for g in ("action", "proprio"):
        for k in ("q01", "q99", "mean", "std"):
            print(f"    {g:7s} {k:4s} " + " ".join(f"{v:8.4f}" for v in st[g][k]))
    print(f"    action mask {st['action']['mask']}")
    return 0


def use_compile_cache(path: str | None = None) -> None:
    """XLA's persistent compilation cache (a 7B train step compiles for minutes) for every later
    compile in this process, keyed by the program, its compile options and the XLA flags: at
    ``path`` (created) if given, else JAX's own JAX_COMPILATION_CACHE_DIR if set, else
    ~/.cache/cogvla/xla. A cache JAX already set up (or found disabled) in this process is set up
    again, so a directory given after an earlier compile takes effect."""
    import jax
    from jax._src import compilation_cache

    if path is None and os.environ.get("JAX_COMPILATION_CACHE_DIR"):
        return
    path = os.path.abspath(path) if path is not None else os.path.expanduser("~/.cache/cogvla/xla")
    os.makedirs(path, exist_ok=True)
    jax.config.update("jax_compilation_cache_dir", path)
    compilation_cache.reset_cache()


class UsageError(ValueError):
    """A command-line argument of the wrong form; the message names it."""


def _train_sources(args, cfg):
    """-> (sources for the Loader, a description for run.json)."""
    if bool(args.data) == bool(args.in_memory):
        raise UsageError("give exactly one of --data DIR[:weight],... (RLDS datasets) and --in-memory SUITE (expert rollouts)")
    if args.data:
        from train.data.loader import open_mixture, parse_mixture

        items = parse_mixture(args.data)
        mix = open_mixture(items, args.data_dir)
        return mix, {"data": [{"path": os.path.abspath(p) if os.path.exists(p) else p, "weight": w, "name": e.name,
                               "episodes": int(len(e.lengths)), "steps": int(e.num_steps)}
                              for (p, w), (e, _) in zip(items, mix)],
                     # where names resolved, so that the run can be reproduced from its directory alone
                     "data_dir": os.path.abspath(args.data_dir) if args.data_dir else None}
    from envs.tasks import SUITES
    from train.data import memory

    names = list(SUITES) if args.in_memory == "all" else args.in_memory.split(",")
    bad = [n for n in names if n not in SUITES]
    if bad or len(set(names)) != len(names):
        raise UsageError(f"--in-memory expects a suite, a comma-separated list of distinct suites or 'all' "
                         f"(suites: {list(SUITES)}); got {args.in_memory!r}")
    import math

    from envs.demos import init_ids_for

    try:
        tasks = _parse_tasks(args.tasks)
        init_ids_for(args.episodes_per_task, 0, split="train", flag="--episodes-per-task")   # 1..the training states
    except ValueError as e:
        raise UsageError(str(e)) from None
    if args.resolution is not None and args.resolution < 8:
        raise UsageError(f"--resolution expects a frame size >= 8; got {args.resolution}")
    noise = getattr(args, "demo_noise", 0.0)       # cogvla grid has no --demo-noise
    if not (math.isfinite(noise) and noise >= 0):
        raise UsageError(f"--demo-noise expects a finite std >= 0 (action units); got {noise!r}")
    from cogvla_jax.models import is_state_policy

    state_only = is_state_policy(cfg)      # a state policy reads the privileged state: nothing to render
    res = None if state_only else (args.resolution or cfg.image_size)
    stores = []
    for suite in names:
        print(f"cogvla train: rolling out the {suite} experts ({args.episodes_per_task} episodes per task "
              f"from training initial states, {'no frames: the privileged state' if state_only else f'{res}x{res} frames'}) "
              f"for the in-memory dataset ...", file=sys.stderr)
        with _stdout_to_stderr():
            stores.append(memory.from_rollouts(suite, args.episodes_per_task, resolution=res or 32, tasks=tasks,
                                               physics=args.physics, render=not state_only, noise=noise))
    info = {"split": "train", "episodes_per_task": args.episodes_per_task, "tasks": tasks, "resolution": res,
            "privileged": state_only, "noise": noise}
    if len(stores) == 1:
        src = stores[0]
        return src, {"in_memory": {"suite": names[0], **info, "episodes": int(len(src.lengths)), "steps": int(src.num_steps)}}
    # one model for several suites: a mixture, each suite drawn equally often, each with its own
    # statistics (named cogvla_<suite>; cogvla eval unnormalizes each suite with its own)
    return [(s, 1.0) for s in stores], {"in_memory": {
        "suites": names, **info, "datasets": [s.name for s in stores],
        "episodes": int(sum(len(s.lengths) for s in stores)), "steps": int(sum(s.num_steps for s in stores))}}


def cmd_train(args) -> int:
    from cogvla_jax.config import ConfigError
    from envs.env import EnvInputError
    from train import config as train_config
    from train.checkpoint import CheckpointError
    from train.data.spec import DataError
    from train.mesh import maybe_initialize_distributed
    from train.trainer import RunDirError, preflight, train

    try:
        sets = _parse_sets(args.set)
        if args.steps is not None:
            sets["train.steps"] = str(args.steps)
        if args.batch_size is not None:
            sets["train.batch_size"] = str(args.batch_size)
        run = train_config.get(args.config, sets)
    except ConfigError as e:
        print(f"cogvla train: {e}", file=sys.stderr)
        return 2
    out = args.out or os.path.join("runs", args.config)
    maybe_initialize_distributed()
    use_compile_cache()
    try:
        preflight(run, out, args.resume)          # fail fast, before rolling out or reading any data
        sources, info = _train_sources(args, run.model)
        summary = train(run, sources, out, resume=args.resume, progress=not args.quiet, data_info=info,
                        log=lambda m: print(m, file=sys.stderr))
    except (ConfigError, DataError, RunDirError, CheckpointError, EnvInputError, UsageError) as e:
        print(f"cogvla train: {e}", file=sys.stderr)
        return 2
    if args.json:
        print(json.dumps(summary, indent=2))
    else:
        print(f"checkpoints in {summary['out']}: steps {summary['checkpoints']}; `cogvla plot-train {out}` draws the loss")
    return 130 if summary.get("interrupted_at") is not None else 0


def cmd_export(args) -> int:
    from train.checkpoint import CheckpointError, export

    try:
        path = export(args.ckpt, args.out, merge_lora=args.merge_lora, step=args.step, overwrite=args.overwrite,
                      dtype=args.dtype, weights=args.weights)
    except CheckpointError as e:
        print(f"cogvla export: {e}", file=sys.stderr)
        return 2
    print(f"wrote {path} ({'LoRA merged' if args.merge_lora else 'LoRA factors kept, if any'})")
    return 0


def cmd_convert(args) -> int:
    from cogvla_jax.config import ConfigError
    from cogvla_jax.convert import ConvertError, convert
    from cogvla_jax.convert.source import SourceError
    from cogvla_jax.convert.torchfile import TorchFileError
    from train.checkpoint import CheckpointError
    from train.data.stats import DataError

    try:
        report = convert(args.kind, args.src, args.out, config=args.config, overrides=_parse_sets(args.set),
                         base=args.base, keep_lora=args.keep_lora, step=args.step, seed=args.seed,
                         statistics=args.statistics, allow_new=args.allow_new, overwrite=args.overwrite)
    except (ConvertError, SourceError, TorchFileError, ConfigError, CheckpointError, DataError) as e:
        print(f"cogvla convert: {e}", file=sys.stderr)
        return 2
    print(report.text())
    return 0


def cmd_plot_train(args) -> int:
    from train.plot import PlotError, plot_run

    try:
        path = plot_run(args.run_dir, args.out)
    except PlotError as e:
        print(f"cogvla plot-train: {e}", file=sys.stderr)
        return 2
    print(f"wrote {path}")
    return 0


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


def cmd_eval(args) -> int:
    from envs.env import EnvInputError
    from eval.evaluate import EvalConfig, EvalError, command_line, evaluate
    from eval.policy import PolicyError
    from train.checkpoint import CheckpointError

    if args.sim == "libero":        # eval/libero.py's own parser: it refuses the MJX-only flags (--physics, --nenv, --devices)
        from eval import libero

        return libero.main(_without_sim(args.argv[1:]), prog="cogvla eval --sim libero")
    try:
        libero_only = [f for f, v in (("--workers", args.workers), ("--jpeg", args.jpeg or None),
                                      ("--random-chunk", args.random_chunk)) if v is not None]
        if libero_only:
            raise UsageError(f"{', '.join(libero_only)}: only with --sim libero (real LIBERO)")
        if args.ckpt and args.server:
            raise UsageError("give either --ckpt DIR or --server HOST:PORT, not both")
        policy = "ckpt" if args.ckpt else ("server" if args.server else (args.policy or "ckpt"))
        if (args.ckpt or args.server) and args.policy not in (None, policy):
            raise UsageError(f"give either --{policy} ... or --policy {args.policy}, not both")
        nenv = None if args.nenv in (None, "auto") else _int_arg("--nenv", args.nenv)
        tasks = _parse_tasks(args.tasks)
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
            with _stdout_to_stderr():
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


def cmd_grid(args) -> int:
    from cogvla_jax.config import ConfigError
    from envs.env import EnvInputError
    from eval.evaluate import EvalError, command_line
    from eval.grid import GridConfig, run_grid
    from train.checkpoint import CheckpointError
    from train.data.spec import DataError
    from train.trainer import RunDirError

    try:
        if bool(args.data) == bool(args.in_memory):
            raise UsageError("give exactly one of --data DIR[:weight],... and --in-memory SUITE")
        tasks = _parse_tasks(args.eval_tasks)
        cfg = GridConfig(base=args.base, variants=tuple(v for v in args.variants.split(",") if v), steps=args.steps,
                         batch_size=args.batch_size, eval_suites=tuple(args.eval_suites.split(",")) if args.eval_suites else None,
                         eval_tasks=None if tasks is None else tuple(tasks),
                         eval_episodes_per_task=args.eval_episodes_per_task, eval_max_steps=args.eval_max_steps,
                         seed=args.seed, sets=tuple(_parse_sets(args.set).items()), out=args.out)
        info = {"in_memory": {"suite": args.in_memory, "split": "train"}} if args.in_memory else {"data": args.data}
        use_compile_cache()
        with _stdout_to_stderr():
            import configs

            g = run_grid(cfg, lambda: _train_sources(args, configs.get(args.base)), info,
                         log=lambda m: print(m, file=sys.stderr, flush=True), progress=not args.quiet,
                         command=command_line(args.argv))
    except (UsageError, ValueError, ConfigError, EvalError, CheckpointError, DataError, RunDirError, EnvInputError) as e:
        print(f"cogvla grid: {e}", file=sys.stderr)
        return 2
    from eval.grid import markdown

    print(markdown(g))
    print(f"wrote {os.path.join(args.out, 'grid.json')}, grid.md and grid.png")
    return 0


def _int_arg(name: str, text: str) -> int:
    try:
        return int(text)
    except ValueError:
        raise UsageError(f"{name} expects an int or 'auto'; got {text!r}") from None


def cmd_bench(args) -> int:
    if args.what == "model":
        from bench import model
        return model.main(args.rest)
    if args.what != "sim":
        print(f"cogvla bench: expected 'sim' or 'model'; got {args.what!r}", file=sys.stderr)
        return 2
    from bench import sim
    return sim.main(args.rest, quiet_stdout=_stdout_to_stderr)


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
        _check_out_file("--out", args.out)
        env = make_env(args.suite, resolution=args.resolution)
        state = env.reset(jax.random.PRNGKey(0), np.array([args.task]), np.array([args.init]))
    except (EnvInputError, UsageError) as e:
        print(f"cogvla render: {e}", file=sys.stderr)
        return 2
    frames = np.asarray(env.render(state))[0]
    save_png(args.out, np.concatenate(list(frames), axis=1))
    print(f"wrote {args.out}: agentview | wrist, {env.render_backend} renderer")
    return 0


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="cogvla", description="CogVLA in JAX: model, MJX suites, training and evaluation")
    sub = p.add_subparsers(dest="cmd", required=True)

    pi = sub.add_parser("info", help="parameters, visual tokens, kept counts per layer and FLOPs of a named config")
    pi.add_argument("--config", required=True, help="a named config (see `cogvla configs`)")
    pi.add_argument("--json", action="store_true", help="print one JSON object")
    pi.add_argument("--compact", action="store_true", help="with --json: on one line")
    pi.add_argument("--set", action="append", metavar="KEY=VALUE", help="override a config field, e.g. lfp.eta=0.3")
    pi.add_argument("--forward", action="store_true", help="also run one jitted forward with random weights and time it")
    pi.add_argument("--xla-flops", action="store_true", help="also compile the forward and report XLA's FLOP count")
    pi.set_defaults(fn=cmd_info)

    pc = sub.add_parser("configs", help="list the named configs")
    pc.set_defaults(fn=cmd_configs)

    pt = sub.add_parser("tasks", help="the 40 tasks: suite, index, instruction, goal predicates, max steps")
    pt.add_argument("--json", action="store_true")
    pt.add_argument("--suite", default=None)
    pt.set_defaults(fn=cmd_tasks)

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
    pl.add_argument("--seed", type=int, default=0, help="which training states: 0 takes the first N, others draw N")
    pl.add_argument("--physics", default="auto", choices=["auto", "jax", "warp", "mujoco"])
    pl.add_argument("--out", default=None, help="also write the result as JSON (atomically)")
    pl.add_argument("--json", action="store_true")
    pl.set_defaults(fn=cmd_ladder)

    pb = sub.add_parser("bench", help="benchmarks: `cogvla bench sim ...` (bench/sim.py), `cogvla bench model ...` (bench/model.py)")
    pb.add_argument("what", help="sim | model")
    pb.add_argument("rest", nargs=argparse.REMAINDER)
    pb.set_defaults(fn=cmd_bench)

    pr = sub.add_parser("render", help="render one initial state's agentview and wrist frames to a PNG")
    pr.add_argument("--suite", required=True)
    pr.add_argument("--task", type=int, default=0)
    pr.add_argument("--init", type=int, default=0)
    pr.add_argument("--resolution", type=int, default=128)
    pr.add_argument("--out", default="frames.png")
    pr.set_defaults(fn=cmd_render)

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

    pdd = sub.add_parser("data", help="`cogvla data inspect DIR`: spec, counts and statistics of an RLDS dataset")
    pdd.add_argument("what", help="inspect")
    pdd.add_argument("path", help="a dataset directory (<name>/ or <name>/<version>/), or a name with --data-dir")
    pdd.add_argument("--data-dir", default=None)
    pdd.add_argument("--json", action="store_true")
    pdd.set_defaults(fn=cmd_data)

    ptr = sub.add_parser("train", help="train a named config (LoRA or full) on RLDS data or in-memory expert rollouts")
    ptr.add_argument("--config", required=True, help="a named config (see `cogvla configs`)")
    ptr.add_argument("--data", default=None, help="RLDS dataset directories (or names with --data-dir), "
                     "comma-separated, each with an optional :weight")
    ptr.add_argument("--data-dir", default=None)
    ptr.add_argument("--in-memory", default=None, metavar="SUITE",
                     help="train on expert rollouts of this suite, kept in memory; several suites "
                          "(spatial,goal or all): one model on an equal mixture of them")
    ptr.add_argument("--episodes-per-task", type=int, default=2, help="with --in-memory")
    ptr.add_argument("--tasks", default=None, help="with --in-memory: comma-separated task indices (default: all 10)")
    ptr.add_argument("--resolution", type=int, default=None, help="with --in-memory: frame size (default: the model's)")
    ptr.add_argument("--physics", default="auto", choices=["auto", "jax", "warp", "mujoco"], help="with --in-memory")
    ptr.add_argument("--demo-noise", type=float, default=0.0, metavar="STD",
                     help="with --in-memory: Gaussian noise (std, action units) on the experts' executed arm actions; "
                          "the expert's own actions are the labels (DART recovery data)")
    ptr.add_argument("--steps", type=int, default=None)
    ptr.add_argument("--batch-size", type=int, default=None)
    ptr.add_argument("--out", default=None, help="run directory (default runs/<config>)")
    ptr.add_argument("--resume", action="store_true", help="continue the run in --out from its newest checkpoint")
    ptr.add_argument("--set", action="append", metavar="KEY=VALUE",
                     help="override a field: train.optim.lr=1e-4, train.mode=full, lfp.eta=0.3, remat=true ...")
    ptr.add_argument("--quiet", action="store_true", help="no progress bar")
    ptr.add_argument("--json", action="store_true", help="print a JSON summary at the end")
    ptr.set_defaults(fn=cmd_train)

    pex = sub.add_parser("export", help="write a training run's checkpoint as a plain parameter checkpoint")
    pex.add_argument("--ckpt", required=True, help="a training run directory (or a parameter checkpoint)")
    pex.add_argument("--out", required=True)
    pex.add_argument("--merge-lora", action="store_true", help="fold the LoRA factors into the kernels")
    pex.add_argument("--step", type=int, default=None, help="which checkpoint (default: the newest)")
    pex.add_argument("--weights", choices=("auto", "ema", "raw"), default="auto",
                     help="which weights: auto (the moving average where the run kept one, train.ema_decay), ema, or raw")
    pex.add_argument("--overwrite", action="store_true")
    pex.add_argument("--dtype", choices=("float32", "bfloat16"), default=None,
                     help="store the parameters in this dtype (bfloat16: half the bytes, for shipping; "
                          "loading casts them back to the config's param_dtype); default: as trained")
    pex.set_defaults(fn=cmd_export)

    pcv = sub.add_parser("convert", help="import an OpenVLA / OpenVLA-OFT / CogVLA PyTorch checkpoint (docs/weights.md)")
    pcv.add_argument("--from", dest="kind", required=True, choices=["openvla", "openvla-oft", "cogvla"])
    pcv.add_argument("--src", required=True, help="the checkpoint directory (model*.safetensors, lora_adapter/, *--*_checkpoint.pt)")
    pcv.add_argument("--base", default=None,
                     help="the OpenVLA model a run was fine-tuned from, for runs saved without merged weights")
    pcv.add_argument("--out", required=True, help="the parameter checkpoint to write (cogvla eval / train load it)")
    pcv.add_argument("--config", default=None,
                     help="target config (default: openvla -> openvla-7b, openvla-oft -> dense-openvla-7b, cogvla -> cogvla-7b)")
    pcv.add_argument("--set", action="append", metavar="KEY=VALUE", help="a config override")
    pcv.add_argument("--keep-lora", action="store_true", help="keep the adapter as LoRA factors instead of merging it")
    pcv.add_argument("--step", type=int, default=None, help="pick <name>--STEP_checkpoint.pt when several are present")
    pcv.add_argument("--statistics", default=None, help="a dataset_statistics.json to use instead of --src's")
    pcv.add_argument("--allow-new", action="store_true",
                     help="initialize target parameters a fine-tuned run lacks instead of failing")
    pcv.add_argument("--seed", type=int, default=0, help="initialization seed for newly initialized parameters")
    pcv.add_argument("--overwrite", action="store_true")
    pcv.set_defaults(fn=cmd_convert)

    ppl = sub.add_parser("plot-train", help="PNG of a training run's loss curves")
    ppl.add_argument("run_dir")
    ppl.add_argument("--out", default=None, help="PNG path (default RUN_DIR/loss.png)")
    ppl.set_defaults(fn=cmd_plot_train)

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
    pev.add_argument("--split", default="eval", choices=["eval", "train"],
                     help="eval: the held-out initial states (the protocol); train: the demonstrations' own, a "
                          "memorization check beside the held-out rate, never a score")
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
    pev.add_argument("--sim", default="mjx", choices=["mjx", "libero"],
                     help="mjx: our MJX suites (default); libero: real LIBERO, its robosuite scenes, init states and "
                          "success checks with OpenVLA-OFT's protocol (pip install -e '.[libero]'; eval/libero.py, "
                          "docs/fidelity.md)")
    pev.add_argument("--workers", default=None, help="with --sim libero: LIBERO envs in parallel processes (auto: the CPU count)")
    pev.add_argument("--jpeg", action="store_true", help="with --sim libero: JPEG-round-trip the frames as OpenVLA-OFT's evaluation does")
    pev.add_argument("--random-chunk", type=int, default=None, help="with --sim libero: the random policy's chunk")
    pev.set_defaults(fn=cmd_eval)

    ptc = sub.add_parser("trace", help="one episode of a checkpoint and of the expert from the same evaluation state, "
                                       "per query, reduced to a pick-and-place's stages (eval/trace.py)")
    from eval.trace import add_arguments as trace_arguments     # argparse and numpy only: cheap

    trace_arguments(ptc)
    ptc.set_defaults(fn=cmd_trace)

    psv = sub.add_parser("serve", help="serve a checkpoint over websockets + msgpack (openpi's protocol; eval/serve.py)")
    psv.add_argument("--ckpt", required=True, help="a training run directory or a parameter checkpoint")
    psv.add_argument("--dataset", default=None, help="whose statistics unnormalize actions (a multi-dataset checkpoint)")
    psv.add_argument("--host", default="127.0.0.1", help="the address to bind (default loopback only)")
    psv.add_argument("--port", type=int, default=8000)
    psv.add_argument("--max-batch", type=int, default=8, help="the most observations run as one batch")
    psv.add_argument("--max-message-bytes", type=int, default=8 * 1024 * 1024)
    psv.add_argument("--no-warmup", action="store_true", help="compile on the first requests instead of at start")
    psv.set_defaults(fn=cmd_serve)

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

    pg = sub.add_parser("grid", help="train and evaluate ablation / sparsity-allocation variants with the same data and seeds")
    pg.add_argument("--base", default="tiny", help="the base config (tiny, cogvla-7b, ...)")
    pg.add_argument("--variants", default="base,1x8,8x1,2x4,4x2,2x2,4x4",
                    help="comma-separated: base, S1xS2 allocations, no-stage1, no-stage2, no-tg, no-catten, or any config variant")
    pg.add_argument("--data", default=None, help="RLDS datasets, as for cogvla train")
    pg.add_argument("--data-dir", default=None)
    pg.add_argument("--in-memory", default=None, metavar="SUITE", help="expert rollouts of this suite, generated once")
    pg.add_argument("--episodes-per-task", type=int, default=2, help="with --in-memory")
    pg.add_argument("--tasks", default=None, help="with --in-memory: task indices to train on")
    pg.add_argument("--resolution", type=int, default=None, help="with --in-memory: frame size")
    pg.add_argument("--physics", default="auto", choices=["auto", "jax", "warp", "mujoco"])
    pg.add_argument("--steps", type=int, default=2000)
    pg.add_argument("--batch-size", type=int, default=None)
    pg.add_argument("--seed", type=int, default=0)
    pg.add_argument("--set", action="append", metavar="KEY=VALUE", help="an override for every variant")
    pg.add_argument("--eval-suites", default=None, help="default: the --in-memory suite, else spatial")
    pg.add_argument("--eval-tasks", default=None)
    pg.add_argument("--eval-episodes-per-task", type=int, default=50)
    pg.add_argument("--eval-max-steps", type=int, default=None, help="smoke runs only")
    pg.add_argument("--out", default="runs/grid")
    pg.add_argument("--quiet", action="store_true")
    pg.set_defaults(fn=cmd_grid)

    for name, what in PLANNED.items():
        sp = sub.add_parser(name, help=f"not implemented yet: {what}", add_help=False)
        sp.set_defaults(fn=lambda a, name=name, what=what: _planned(name, what))
    args, extra = p.parse_known_args(argv)
    args.argv = sys.argv[1:] if argv is None else list(argv)
    if extra and args.cmd not in PLANNED:
        p.error(f"unrecognized arguments: {' '.join(extra)}")
    return args.fn(args)


def _planned(name: str, what: str) -> int:
    print(f"cogvla {name}: not implemented yet; it arrives with {what}.", file=sys.stderr)
    return 2


if __name__ == "__main__":
    sys.exit(main())
