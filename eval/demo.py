"""``cogvla demo``: the whole loop in one command. Expert demonstrations of a suite subset in
memory, the tiny config trained on them, a batched closed-loop evaluation, and the report.

    cogvla demo                         # README's main job: CPU-sized (make demo), into runs/demo/
    cogvla demo --preset gpu-reference  # the README's GPU reference run: all of spatial

Writes under --out: ``run/`` (the training run directory), ``eval/`` (results.json, results.md,
success.png, videos/), ``loss.png`` and ``demo.json`` (the stage times, card and success rates).
A tiny model trained for minutes succeeds rarely; the table prints exactly what it gets.
"""

from __future__ import annotations

import dataclasses
import json
import os
import sys
import time

import numpy as np


@dataclasses.dataclass(frozen=True)
class DemoConfig:
    suite: str = "spatial"
    tasks: tuple[int, ...] | None = (0, 1)     # None: all 10
    demo_episodes_per_task: int = 10
    resolution: int = 56                       # demonstration and evaluation frames
    config: str = "tiny"
    steps: int = 400
    batch_size: int = 16
    eval_episodes_per_task: int = 10
    seed: int = 0
    out: str = "runs/demo"
    # the committed small checkpoint (issue "Policies that learn"), scored on a few held-out
    # evaluation states per task after the tiny loop; None: skip it
    shipped: str | None = "checkpoints/small-spatial"
    shipped_episodes_per_task: int = 2


PRESETS = {
    "cpu": DemoConfig(),
    # the GPU reference run (README): every spatial task, 500 evaluation episodes
    "gpu-reference": DemoConfig(tasks=None, demo_episodes_per_task=20, resolution=128, steps=3000, batch_size=64,
                                eval_episodes_per_task=50, out="runs/reference", shipped=None),
}


def run_demo(cfg: DemoConfig, overrides: dict | None = None, log=print, progress: bool = True,
             command: str = "cogvla demo") -> dict:
    import jax

    from envs.tasks import SUITES
    from eval.evaluate import EvalConfig, evaluate, preflight_as
    from eval.report import markdown
    from train import config as train_config
    from train.data import memory
    from train.plot import plot_run
    from train.trainer import preflight as train_preflight
    from train.trainer import train

    if cfg.suite not in SUITES:
        raise ValueError(f"--suite: expected one of {list(SUITES)}, got {cfg.suite!r}")
    # every argument is checked here, before minutes of demonstrations and training
    from envs.demos import init_ids_for
    from envs.tasks import NUM_INIT_STATES
    from train import checkpoint as ckpt_lib

    init_ids_for(cfg.demo_episodes_per_task, cfg.seed, split="train", flag="--demo-episodes-per-task")
    if not (isinstance(cfg.resolution, int) and cfg.resolution >= 8):
        raise ValueError(f"--resolution: expected a frame size >= 8, got {cfg.resolution!r}")
    if cfg.shipped and os.path.isdir(cfg.shipped):
        ckpt_lib.load_config(cfg.shipped)          # its JSON (run.json or checkpoint.json) reads
        if not 1 <= cfg.shipped_episodes_per_task <= NUM_INIT_STATES:
            raise ValueError(f"--shipped-episodes-per-task: expected 1..{NUM_INIT_STATES}, got {cfg.shipped_episodes_per_task}")
    run_dir, eval_dir = os.path.join(cfg.out, "run"), os.path.join(cfg.out, "eval")
    if os.path.exists(os.path.join(cfg.out, "demo.json")):
        raise ValueError(f"--out {cfg.out}: holds a finished demo (demo.json); remove it or choose another --out")
    sets = {"train.steps": str(cfg.steps), "train.batch_size": str(cfg.batch_size), "train.seed": str(cfg.seed),
            "train.keep": "1", "train.ckpt_every": str(cfg.steps), **(overrides or {})}
    run = train_config.get(cfg.config, sets)
    ecfg = EvalConfig(policy="ckpt", ckpt=run_dir, suites=(cfg.suite,), tasks=cfg.tasks,
                      episodes_per_task=cfg.eval_episodes_per_task, seed=cfg.seed, out=eval_dir, overwrite=True)
    train_preflight(run, run_dir, resume=False)
    preflight_as(dataclasses.replace(ecfg, policy="random", ckpt=None))   # the evaluation's arguments, now
    device = str(jax.devices()[0].device_kind)
    times = {}

    n = 4 if cfg.shipped else 3     # step 4: the shipped checkpoint
    log(f"[1/{n}] demonstrations: the {cfg.suite} experts on tasks {cfg.tasks or 'all'}, "
        f"{cfg.demo_episodes_per_task} episodes per task from training initial states, "
        f"{cfg.resolution}x{cfg.resolution} frames, on {device}")
    t0 = time.perf_counter()
    src = memory.from_rollouts(cfg.suite, cfg.demo_episodes_per_task, resolution=cfg.resolution, tasks=cfg.tasks,
                               seed=cfg.seed, progress=progress)
    times["demonstrations_s"] = round(time.perf_counter() - t0, 1)
    n_eps, n_steps = int(len(src.lengths)), int(src.num_steps)
    log(f"      {n_eps} successful episodes, {n_steps} steps in {times['demonstrations_s']} s")

    log(f"[2/{n}] training {cfg.config} ({run.train.mode}) for {cfg.steps} steps at batch {cfg.batch_size}")
    t0 = time.perf_counter()
    summary = train(run, src, run_dir, progress=progress, log=log,
                    data_info={"in_memory": {"suite": cfg.suite, "split": "train",
                                             "tasks": None if cfg.tasks is None else list(cfg.tasks),
                                             "episodes_per_task": cfg.demo_episodes_per_task,
                                             "resolution": cfg.resolution, "episodes": n_eps, "steps": n_steps}})
    times["training_s"] = round(time.perf_counter() - t0, 1)
    rows = [json.loads(line) for line in open(os.path.join(run_dir, "metrics.jsonl"))]
    sps = float(np.median([r["samples_per_s"] for r in rows[1:]])) if len(rows) > 1 else float("nan")
    loss_png = plot_run(run_dir, os.path.join(cfg.out, "loss.png"))

    log(f"[3/{n}] evaluating: {cfg.eval_episodes_per_task} episodes per task, batched")
    t0 = time.perf_counter()
    res = evaluate(ecfg, progress=progress, command=command)
    times["evaluation_s"] = round(time.perf_counter() - t0, 1)
    out = {"command": command, "device": device, "config": dataclasses.asdict(cfg), "times": times,
           "demonstrations": {"episodes": n_eps, "steps": n_steps},
           "training": {"first_loss": summary["first_loss"], "final_loss": summary["final_loss"],
                        "compile_s": round(summary["compile_s"], 1), "samples_per_s_median": round(sps, 1),
                        "steps": cfg.steps, "batch_size": cfg.batch_size},
           "success_rate": res["success_rate"], "ci95": res["ci95"],
           "tasks": [{"index": t["index"], "success_rate": t["success_rate"], "episodes": t["episodes"]}
                     for t in res["suites"][cfg.suite]["tasks"]],
           "eval_wall_s": res["wall_s"], "files": {**res["files"], "loss": loss_png, "run": run_dir,
                                                    "videos": [os.path.join(eval_dir, v) for v in res["videos"]]}}
    from runtime.atomic import write_json

    if cfg.shipped:
        out["shipped"] = _shipped(cfg, log, progress, command)
    write_json(os.path.join(cfg.out, "demo.json"), out)
    out["markdown"] = markdown(res)
    if out.get("shipped"):
        out["markdown"] += "\n\n" + out["shipped"].pop("markdown")
    return out


def _shipped(cfg: DemoConfig, log, progress: bool, command: str) -> dict | None:
    """Step 4: the shipped checkpoint on ``cfg.shipped_episodes_per_task`` evaluation states of each
    task of the suite it was trained on (None, with a note, where the repository has none)."""
    from eval.evaluate import EvalConfig, evaluate
    from eval.report import markdown
    from train import checkpoint as ckpt_lib

    if not os.path.isdir(cfg.shipped):
        log(f"[4/4] no shipped checkpoint at {cfg.shipped}: skipped")
        return None
    ld = ckpt_lib.load(cfg.shipped)
    mem = (ld.data or {}).get("in_memory") or {}
    suites = tuple(mem.get("suites") or ([mem["suite"]] if mem.get("suite") else []))
    if not suites:
        raise ValueError(f"shipped checkpoint {cfg.shipped}: its params.json 'data' names no in-memory suite")
    log(f"[4/4] the shipped checkpoint {cfg.shipped} ({ld.config.name}, step {ld.step}) on "
        f"{cfg.shipped_episodes_per_task} held-out evaluation states per task of {', '.join(suites)}")
    t0 = time.perf_counter()
    res = evaluate(EvalConfig(policy="ckpt", ckpt=cfg.shipped, suites=suites,
                              episodes_per_task=cfg.shipped_episodes_per_task, seed=cfg.seed,
                              out=os.path.join(cfg.out, "shipped"), overwrite=True),
                   progress=progress, command=command)
    return {"checkpoint": cfg.shipped, "config": ld.config.name, "step": ld.step, "suite": ",".join(suites),
            "success_rate": res["success_rate"], "ci95": res["ci95"], "successes": res["successes"],
            "episodes": res["episodes"], "evaluation_s": round(time.perf_counter() - t0, 1),
            "tasks": [{"suite": s, "index": t["index"], "successes": t["successes"], "episodes": t["episodes"]}
                      for s in suites for t in res["suites"][s]["tasks"]],
            "files": res["files"], "markdown": markdown(res)}


def main_args(args) -> int:
    """The CLI body (eval/cli.py parses the arguments)."""
    from cogvla_jax.config import ConfigError
    from envs.env import EnvInputError
    from eval.evaluate import EvalError
    from train.checkpoint import CheckpointError
    from train.data.spec import DataError
    from train.trainer import RunDirError

    base = PRESETS[args.preset]
    fields = {f.name for f in dataclasses.fields(DemoConfig)}
    kw = {k: v for k, v in vars(args).items() if k in fields and v is not None}
    from runtime.console import parse_tasks, stdout_to_stderr

    try:
        if "tasks" in kw:
            kw["tasks"] = None if kw["tasks"] == "all" else tuple(parse_tasks(kw["tasks"]))
        if kw.get("shipped") == "none":
            kw["shipped"] = None
        elif "shipped" in kw and not os.path.isdir(kw["shipped"]):     # named, so not skipped quietly
            raise ValueError(f"--shipped {kw['shipped']}: no such directory (a checkpoint to score after the "
                             f"tiny loop; --shipped none skips that step)")
        cfg = dataclasses.replace(base, **kw)
        with stdout_to_stderr():    # MuJoCo Warp's native prints stay off the report
            out = run_demo(cfg, log=lambda m: print(m, file=sys.stderr, flush=True), progress=not args.quiet,
                           command="cogvla " + " ".join(args.argv))
    except (ValueError, ConfigError, EnvInputError, EvalError, CheckpointError, DataError, RunDirError) as e:
        print(f"cogvla demo: {e}", file=sys.stderr)
        return 2
    print(out["markdown"])
    t = out["times"]
    print(f"\ndemo on {out['device']}: demonstrations {t['demonstrations_s']} s, training {t['training_s']} s "
          f"({out['training']['samples_per_s_median']} samples/s), evaluation {t['evaluation_s']} s; success "
          f"{100 * out['success_rate']:.1f}% of {sum(x['episodes'] for x in out['tasks'])} episodes")
    print(f"report: {out['files']['md']}, plot {out['files']['plot']}, loss {out['files']['loss']}, "
          f"videos {', '.join(out['files']['videos'])}; summary {os.path.join(cfg.out, 'demo.json')}")
    sh = out.get("shipped")
    if sh:
        print(f"shipped checkpoint {sh['checkpoint']} ({sh['config']}, step {sh['step']}): {sh['successes']}/{sh['episodes']} "
              f"held-out {sh['suite']} episodes succeed ({100 * sh['success_rate']:.1f}%, 95% CI "
              f"{100 * sh['ci95'][0]:.1f}-{100 * sh['ci95'][1]:.1f}%) in {sh['evaluation_s']} s; report {sh['files']['md']}")
    return 0
