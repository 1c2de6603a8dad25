"""``cogvla grid``: train and evaluate ablation variants with the same data and seeds, in one table.

    cogvla grid --base tiny --variants 1x8,8x1,2x4,4x2,2x2,4x4,no-stage1,no-stage2,no-tg,no-catten \\
                --in-memory spatial --steps 2000 --out runs/grid

Variant names: ``S1xS2`` is the sparsity allocation (Stage-1 factor x Stage-2 factor, the paper's
Tables 5 and 9; ``configs`` ``alloc{S1}x{S2}``), ``no-stage1`` / ``no-stage2`` drop a stage,
``no-tg`` prunes without task guidance (``untargeted-pruning``), ``no-catten`` replaces the
hybrid attention with causal attention, ``base`` is the base config itself, and any other
``configs`` variant name (``no-film``, ``dense``, ...) is taken as is.

Layout: ``<out>/grid.json`` (the table's rows), ``<out>/grid.md``, ``<out>/grid.png`` (success
against FLOPs), and per variant ``<out>/<variant>/run`` (training) and ``<out>/<variant>/eval``.
Resumable: a variant whose evaluation is written is skipped; one whose training stopped early is
resumed from its newest checkpoint (``cogvla train --resume``'s path); one whose training finished
is evaluated.
"""

from __future__ import annotations

import dataclasses
import json
import os

import numpy as np

ALIASES = {"no-tg": "untargeted-pruning", "no-catten": "causal"}


@dataclasses.dataclass(frozen=True)
class GridConfig:
    base: str = "tiny"
    variants: tuple[str, ...] = ("base", "1x8", "8x1", "2x4", "4x2", "2x2", "4x4")
    steps: int = 2000
    batch_size: int | None = None
    eval_suites: tuple[str, ...] | None = None      # None: the training suite (in-memory), else spatial
    eval_tasks: tuple[int, ...] | None = None
    eval_episodes_per_task: int = 50
    eval_max_steps: int | None = None
    seed: int = 0
    sets: tuple[tuple[str, str], ...] = ()        # extra --set overrides, for every variant
    out: str = "runs/grid"


def config_name(base: str, variant: str) -> str:
    """The named config of a variant (see the module docstring)."""
    import configs

    if variant == "base":
        return base
    v = ALIASES.get(variant, variant)
    if "x" in v and all(p.isdigit() for p in v.split("x", 1)):
        v = f"alloc{v}"
    if v not in configs.VARIANTS:
        raise ValueError(f"--variants: unknown variant {variant!r}; expected base, S1xS2 (e.g. 2x4), "
                         f"{', '.join(ALIASES)} or one of {sorted(configs.VARIANTS)}")
    return f"{base}-{v}"


def _finished(run_dir: str, steps: int) -> bool:
    from train.checkpoint import steps_in

    return steps in steps_in(run_dir)


def run_grid(cfg: GridConfig, sources_fn, data_info: dict, *, log=print, progress: bool = True,
             command: str = "cogvla grid") -> dict:
    """``sources_fn()`` returns (training sources, their description for run.json); it is called once,
    and only if some variant still trains. ``data_info`` names the data before that (for the table
    and the evaluation suite)."""
    from cogvla_jax.info import report
    from eval.evaluate import EvalConfig, evaluate
    from eval.evaluate import preflight_as as eval_preflight
    from runtime.atomic import write_json
    from train import config as train_config
    from train.trainer import preflight as train_preflight
    from train.trainer import train

    if not cfg.variants or len(set(cfg.variants)) != len(cfg.variants):
        raise ValueError(f"--variants: expected distinct variant names, got {list(cfg.variants)}")
    plan = []
    for v in cfg.variants:                       # every check before any training
        name = config_name(cfg.base, v)
        sets = {"train.steps": str(cfg.steps), "train.seed": str(cfg.seed), "train.keep": "1", **dict(cfg.sets)}
        if cfg.batch_size:
            sets["train.batch_size"] = str(cfg.batch_size)
        run = train_config.get(name, sets)
        run_dir, eval_dir = os.path.join(cfg.out, v, "run"), os.path.join(cfg.out, v, "eval")
        done = os.path.exists(os.path.join(eval_dir, "results.json"))
        resume = os.path.exists(os.path.join(run_dir, "run.json"))
        if not done and not _finished(run_dir, cfg.steps):
            train_preflight(run, run_dir, resume)
        suites = cfg.eval_suites or (data_info.get("in_memory", {}).get("suite") and (data_info["in_memory"]["suite"],)) \
            or ("spatial",)
        ecfg = EvalConfig(policy="ckpt", ckpt=run_dir, suites=tuple(suites), tasks=cfg.eval_tasks,
                          episodes_per_task=cfg.eval_episodes_per_task, max_steps=cfg.eval_max_steps, seed=cfg.seed,
                          out=eval_dir, overwrite=True)
        if not done:       # the evaluation's arguments too, before any training (the checkpoint comes later)
            eval_preflight(dataclasses.replace(ecfg, policy="expert", ckpt=None))    # chunk 1: no chunk check
        plan.append((v, name, run, run_dir, ecfg, done, resume))
    sources = None
    rows = []
    for i, (v, name, run, run_dir, ecfg, done, resume) in enumerate(plan):
        tag = f"[{i + 1}/{len(plan)}] {v} ({name})"
        if done:
            log(f"{tag}: evaluated already, skipped")
        else:
            if not _finished(run_dir, cfg.steps):
                if sources is None:
                    sources, data_info = sources_fn()
                log(f"{tag}: training {cfg.steps} steps" + (" (resumed)" if resume else ""))
                train(run, sources, run_dir, resume=resume, progress=progress, data_info=data_info, log=log)
            log(f"{tag}: evaluating")
            evaluate(ecfg, progress=progress, command=f"{command}  # variant {v}")
        with open(os.path.join(ecfg.out, "results.json")) as f:
            res = json.load(f)
        info = report(run.model)
        rows.append({"variant": v, "config": name, "flops_per_sample": info["flops_per_sample"],
                     "visual_tokens": info.get("visual_tokens_llm"), "mean_kept_fraction": info.get("mean_keep_fraction"),
                     "success_rate": res["success_rate"], "ci95": res["ci95"], "episodes": res["episodes"],
                     "suites": {s: r["success_rate"] for s, r in res["suites"].items()}})
    out = {"command": command, "base": cfg.base, "steps": cfg.steps, "seed": cfg.seed, "data": data_info,
           "device": res["device"], "rows": rows}
    write_json(os.path.join(cfg.out, "grid.json"), out)
    from runtime.atomic import write_text

    write_text(os.path.join(cfg.out, "grid.md"), markdown(out))
    plot(out, os.path.join(cfg.out, "grid.png"))
    return out


def markdown(g: dict) -> str:
    lines = [f"# Ablation grid: {g['base']}, {g['steps']} steps, seed {g['seed']} ({g['device']})", "",
             "| variant | config | FLOPs / sample | mean kept fraction | SR % [Wilson 95%] | episodes |",
             "|---|---|---|---|---|---|"]
    for r in g["rows"]:
        lo, hi = r["ci95"]
        kept = "—" if r["mean_kept_fraction"] is None else f"{r['mean_kept_fraction']:.3f}"
        lines.append(f"| {r['variant']} | {r['config']} | {r['flops_per_sample'] / 1e6:.2f} M | {kept} | "
                     f"{100 * r['success_rate']:.1f} [{100 * lo:.0f}, {100 * hi:.0f}] | {r['episodes']} |")
    lines += ["", f"Command: `{g['command']}`", ""]
    return "\n".join(lines)


def plot(g: dict, path: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from train.plot import save_figure

    fig, ax = plt.subplots(figsize=(6, 4))
    x = np.asarray([r["flops_per_sample"] for r in g["rows"]]) / 1e6
    y = np.asarray([100 * r["success_rate"] for r in g["rows"]])
    err = np.asarray([[100 * (r["success_rate"] - r["ci95"][0]), 100 * (r["ci95"][1] - r["success_rate"])]
                      for r in g["rows"]]).T
    ax.errorbar(x, y, yerr=err, fmt="o", capsize=3)
    for xi, yi, r in zip(x, y, g["rows"]):
        ax.annotate(r["variant"], (xi, yi), textcoords="offset points", xytext=(4, 4), fontsize=8)
    ax.set_xlabel("forward FLOPs per sample (M, analytic)")
    ax.set_ylabel("success %")
    ax.set_ylim(-5, 105)
    ax.grid(alpha=0.3)
    ax.set_title(f"{g['base']}: success against FLOPs", fontsize=9)
    fig.tight_layout()
    save_figure(fig, path)
