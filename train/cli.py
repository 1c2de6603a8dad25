"""The training package's subcommands: ``cogvla data``, ``train``, ``export``, ``convert`` and
``plot-train``, and ``train_sources``, the training data of ``--data`` / ``--in-memory`` that
``cogvla grid`` (eval/cli.py) shares. Each ``add_*`` adds one parser to the entry point's
subparsers (cli/); the handlers import what they run when called, so that ``cogvla --help`` stays
cheap."""

from __future__ import annotations

import functools
import json
import math
import os
import sys

from runtime.compile_cache import use_compile_cache
from runtime.console import UsageError, parse_sets, parse_tasks, stdout_to_stderr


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


def train_sources(args, cfg, lazy: bool = False):
    """-> (sources for the Loader, a description for run.json). With ``lazy``, expert rollouts
    (``--in-memory``) are not made here: the arguments are checked, and a function that makes them
    and returns that pair is returned in its place (``train.trainer.train`` calls it while the
    training step compiles). Datasets on disk (``--data``) are opened here either way, so that the
    mixture's errors come before any compile."""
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

    names = list(SUITES) if args.in_memory == "all" else args.in_memory.split(",")
    bad = [n for n in names if n not in SUITES]
    if bad or len(set(names)) != len(names):
        raise UsageError(f"--in-memory expects a suite, a comma-separated list of distinct suites or 'all' "
                         f"(suites: {list(SUITES)}); got {args.in_memory!r}")

    from envs.demos import init_ids_for

    try:
        tasks = parse_tasks(args.tasks)
        init_ids_for(args.episodes_per_task, 0, split="train", flag="--episodes-per-task")   # 1..the training states
    except ValueError as e:
        raise UsageError(str(e)) from None
    if args.resolution is not None and args.resolution < 8:
        raise UsageError(f"--resolution expects a frame size >= 8; got {args.resolution}")
    noise, every = demo_noise_of(args)
    from cogvla_jax.models import is_state_policy

    state_only = is_state_policy(cfg)      # a state policy reads the privileged state: nothing to render
    res = None if state_only else (args.resolution or cfg.image_size)
    roll = functools.partial(_roll_out, args, names, tasks, res, state_only, noise, every)
    return roll if lazy else roll()


def demo_noise_of(args) -> tuple[float, int]:
    """(--demo-noise, --demo-noise-every) of a command that rolls the experts out (cogvla train,
    cogvla ladder; cogvla grid has neither: no noise), checked."""
    noise, every = getattr(args, "demo_noise", 0.0), getattr(args, "demo_noise_every", 1)
    if not (math.isfinite(noise) and noise >= 0):
        raise UsageError(f"--demo-noise expects a finite std >= 0 (a share of the experts' largest step); got {noise!r}")
    if every < 1:
        raise UsageError(f"--demo-noise-every expects an int >= 1 (1: noise on every step); got {every}")
    return noise, every


def _roll_out(args, names, tasks, res, state_only, noise, every=1):
    """The in-memory dataset of ``train_sources``: the experts rolled out on each suite."""
    from train.data import memory

    stores = []
    for suite in names:
        print(f"cogvla train: rolling out the {suite} experts ({args.episodes_per_task} episodes per task "
              f"from training initial states, {'no frames: the privileged state' if state_only else f'{res}x{res} frames'}) "
              f"for the in-memory dataset ...", file=sys.stderr)
        with stdout_to_stderr():
            stores.append(memory.from_rollouts(suite, args.episodes_per_task, resolution=res or 32, tasks=tasks,
                                               physics=args.physics, render=not state_only, noise=noise,
                                               noise_every=every))
    info = {"split": "train", "episodes_per_task": args.episodes_per_task, "tasks": tasks, "resolution": res,
            "privileged": state_only, "noise": noise, "noise_every": every}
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
    from train.trainer import TIME_BUDGET_STOP, RunDirError, preflight, train

    try:
        sets = parse_sets(args.set)
        if args.steps is not None:
            sets["train.steps"] = str(args.steps)
        if args.batch_size is not None:
            sets["train.batch_size"] = str(args.batch_size)
        run = train_config.get(args.config, sets)
        trace = parse_trace_steps(args.trace_steps)
    except ConfigError as e:
        print(f"cogvla train: {e}", file=sys.stderr)
        return 2
    out = args.out or os.path.join("runs", args.config)
    maybe_initialize_distributed()
    use_compile_cache()
    try:
        preflight(run, out, args.resume)          # fail fast, before rolling out or reading any data
        # expert rollouts are made while the step compiles (train_sources' lazy form)
        made = train_sources(args, run.model, lazy=True)
        sources, info = (made, None) if callable(made) else made
        summary = train(run, sources, out, resume=args.resume, progress=not args.quiet, data_info=info, trace=trace,
                        log=lambda m: print(m, file=sys.stderr))
    except (ConfigError, DataError, RunDirError, CheckpointError, EnvInputError, UsageError) as e:
        print(f"cogvla train: {e}", file=sys.stderr)
        return 2
    if args.json:
        print(json.dumps(summary, indent=2))
    else:
        print(f"checkpoints in {summary['out']}: steps {summary['checkpoints']}; `cogvla plot-train {out}` draws the loss")
    # a signal's stop exits 130; the time budget's (train.time_budget_s) is the stop the run was given: 0
    return 130 if summary.get("interrupted_at") is not None and summary.get("stopped_by") != TIME_BUDGET_STOP else 0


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
    from train.checkpoint import CheckpointError
    from train.convert import ConvertError, convert
    from train.convert.source import SourceError
    from train.convert.torchfile import TorchFileError
    from train.data.stats import DataError

    try:
        report = convert(args.kind, args.src, args.out, config=args.config, overrides=parse_sets(args.set),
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


def add_data(sub) -> None:
    pdd = sub.add_parser("data", help="`cogvla data inspect DIR`: spec, counts and statistics of an RLDS dataset")
    pdd.add_argument("what", help="inspect")
    pdd.add_argument("path", help="a dataset directory (<name>/ or <name>/<version>/), or a name with --data-dir")
    pdd.add_argument("--data-dir", default=None)
    pdd.add_argument("--json", action="store_true")
    pdd.set_defaults(fn=cmd_data)


def add_train(sub) -> None:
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
                     help="with --in-memory: Gaussian noise on the experts' executed arm actions, its std this share of "
                          "the experts' largest step in each dimension (0.2: 5 mm of translation a step); the expert's "
                          "own actions are the labels (DART recovery data)")
    ptr.add_argument("--demo-noise-every", type=int, default=1, metavar="M",
                     help="with --demo-noise: the noise on every M-th step only (from a random phase per episode), "
                          "and only the action chunks that saw none trained on: an expert's action after a kick "
                          "corrects it, which the chunk's first state does not show (M >= the chunk's K)")
    ptr.add_argument("--steps", type=int, default=None)
    ptr.add_argument("--batch-size", type=int, default=None)
    ptr.add_argument("--out", default=None, help="run directory (default runs/<config>)")
    ptr.add_argument("--resume", action="store_true", help="continue the run in --out from its newest checkpoint")
    ptr.add_argument("--set", action="append", metavar="KEY=VALUE",
                     help="override a field: train.optim.lr=1e-4, train.mode=full, lfp.eta=0.3, remat=true ...")
    ptr.add_argument("--quiet", action="store_true", help="no progress bar")
    ptr.add_argument("--json", action="store_true", help="print a JSON summary at the end")
    ptr.add_argument("--trace-steps", default=None, metavar="FIRST:N",
                     help="trace the loop's steps FIRST+1..FIRST+N (loader included) with jax.profiler into "
                          "<out>/trace; python -m bench.profile --from <out>/trace summarizes them")
    ptr.set_defaults(fn=cmd_train)


def parse_trace_steps(text: str | None):
    """``--trace-steps FIRST:N`` -> (FIRST, N), or None."""
    from cogvla_jax.config import ConfigError

    if text is None:
        return None
    a, sep, b = text.partition(":")
    if not (sep and a.strip().isdigit() and b.strip().isdigit() and int(b) >= 1):
        raise ConfigError(f"--trace-steps must be FIRST:N, a step >= 0 and a count >= 1 (e.g. 1000:5); got {text!r}")
    return int(a), int(b)


def add_export(sub) -> None:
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


def add_convert(sub) -> None:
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


def add_plot_train(sub) -> None:
    ppl = sub.add_parser("plot-train", help="PNG of a training run's loss curves")
    ppl.add_argument("run_dir")
    ppl.add_argument("--out", default=None, help="PNG path (default RUN_DIR/loss.png)")
    ppl.set_defaults(fn=cmd_plot_train)


COMMANDS = {"data": add_data, "train": add_train, "export": add_export, "convert": add_convert,
            "plot-train": add_plot_train}
