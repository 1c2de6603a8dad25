"""``cogvla grid``: train and evaluate ablation variants with the same data and seeds, in one table.

    cogvla grid --base tiny --variants 1x8,8x1,2x4,4x2,2x2,4x4,no-stage1,no-stage2,no-tg,no-catten \\
                --in-memory spatial --steps 2000 --out runs/grid

Variant names: ``S1xS2`` is the sparsity allocation (Stage-1 factor x Stage-2 factor, the paper's
Tables 5 and 9; ``configs`` ``alloc{S1}x{S2}``), ``no-stage1`` / ``no-stage2`` drop a stage,
``no-tg`` prunes without task guidance (``untargeted-pruning``), ``no-catten`` replaces the
hybrid attention with causal attention, ``base`` is the base config itself, and any other
``configs`` variant name (``no-film``, ``dense``, ...) is taken as is.

A cell is one variant trained with one seed (``--seeds 0,1``). Layout: ``<out>/cells/<variant>-seed<k>.json``,
one small file per finished cell, written as it finishes; ``<out>/<variant>/seed<k>/run`` (training)
and ``.../eval``; then ``<out>/grid.json`` (a row per variant: successes pooled over its seeds with
a Wilson 95% interval, the seed-to-seed spread, FLOPs, the cells' cost and the paper's number),
``<out>/grid.md`` and ``<out>/grid.png`` (success against FLOPs).
Resumable: a cell whose file is written is skipped, and nothing of it is read but that file; a
cell whose evaluation is written gets its file; one whose training stopped early is resumed from
its newest checkpoint (``cogvla train --resume``'s path); one whose training finished is evaluated.

``--preset NAME`` (``PRESETS``) fixes the base, the variants, the seeds, the training budget and the
evaluation for a named grid; flags given beside it are refused where they would change it.
"""

from __future__ import annotations

import dataclasses
import json
import os
import time

import numpy as np

ALIASES = {"no-tg": "untargeted-pruning", "no-catten": "causal"}

# The paper's LIBERO-Spatial success (%) for the rows it has: Table 4 (components, all at 8x), Table 5
# and the appendix's Table 3 (allocations), Table 9 (FastV). Its full model is the 4x2 allocation. Table 4's "w/o Stage
# 3" row (92.0) does not say which attention replaced CAtten; it stands beside both. An alias
# (``ALIASES``) takes its variant's number.
PAPER_SPATIAL = {
    "base": (98.6, "Table 4, full model (4x2)"), "4x2": (98.6, "Table 5, 4x2 (the full model)"),
    "no-stage1": (91.2, "Table 4, w/o Stage 1"), "no-film": (96.0, "Table 4, w/o Stage 1 step 1 (Encoder-FiLM)"),
    "no-gate": (95.2, "Table 4, w/o Stage 1 step 2 (the cross-encoder gate)"),
    "no-stage2": (92.0, "Table 4, w/o Stage 2"),
    "untargeted-pruning": (96.2, "Table 4, pruning w/o instruction guidance"),
    "causal": (92.0, "Table 4, w/o Stage 3 (which attention replaced it is not said)"),
    "bidirectional": (92.0, "Table 4, w/o Stage 3 (which attention replaced it is not said)"),
    "1x8": (91.2, "Table 5"), "8x1": (92.0, "Table 5"), "2x4": (94.6, "Table 5"),
    "2x2": (96.4, "appendix Table 3"), "4x4": (93.2, "appendix Table 3"),
    "fastv": (88.2, "Table 9, FastV in place of Stage 1+2"),
}

# Named grids (``--preset``): issue 25's small-scale reproduction of Tables 4, 5 and 9 on one GPU.
PRESETS = {
    "paper-small": dict(base="small", variants=("base", "no-stage1", "no-film", "no-gate", "no-stage2", "no-tg",
                                                "causal", "bidirectional", "1x8", "8x1", "2x4", "4x2", "2x2", "4x4",
                                                "fastv"),
                        seeds=(0, 1), steps=3500, eval_suites=("spatial",), eval_episodes_per_task=50,
                        data=dict(in_memory="spatial", episodes_per_task=50, resolution=128)),
}
# paper-small's budget: run 7 (one H200, docs/eval.md) stepped small at a median 0.095 s at batch 256
# with cuDNN attention and compiled the step in 88 s; the 500 episodes took 30-50 s. 3,500 steps make a
# cell about 333 + 88 + 45 s = 7.8 min, inside issue 25's 8 (run 7's own 4,000 would be 8.6). The
# demonstrations (about 170 s) are rolled out once per grid process, not per cell.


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
    seeds: tuple[int, ...] = (0,)
    latency_batches: tuple[int, ...] = (1, 32)     # the trained policy's forward timed at these batches
    latency_iters: int = 20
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
    from runtime.provenance import commit
    from eval.evaluate import EvalConfig, evaluate
    from eval.evaluate import preflight_as as eval_preflight
    from runtime.atomic import write_json
    from train import config as train_config
    from train.trainer import preflight as train_preflight
    from train.trainer import train

    if not cfg.variants or len(set(cfg.variants)) != len(cfg.variants):
        raise ValueError(f"--variants: expected distinct variant names, got {list(cfg.variants)}")
    if not cfg.seeds or len(set(cfg.seeds)) != len(cfg.seeds) or any(isinstance(k, bool) or not isinstance(k, int)
                                                                    or k < 0 for k in cfg.seeds):
        raise ValueError(f"--seeds: expected distinct ints >= 0 like 0,1, got {list(cfg.seeds)}")
    suites = cfg.eval_suites or (data_info.get("in_memory", {}).get("suite") and (data_info["in_memory"]["suite"],)) \
        or ("spatial",)
    plan = []
    for v in cfg.variants:                       # every check before any training
        name = config_name(cfg.base, v)
        for seed in cfg.seeds:
            sets = {"train.steps": str(cfg.steps), "train.seed": str(seed), "train.keep": "1", **dict(cfg.sets)}
            if cfg.batch_size:
                sets["train.batch_size"] = str(cfg.batch_size)
            run = train_config.get(name, sets)
            cell_dir = os.path.join(cfg.out, v, f"seed{seed}")
            run_dir, eval_dir = os.path.join(cell_dir, "run"), os.path.join(cell_dir, "eval")
            cell_file = os.path.join(cfg.out, "cells", f"{v}-seed{seed}.json")
            done = os.path.exists(cell_file)
            resume = os.path.exists(os.path.join(run_dir, "run.json"))
            evaluated = os.path.exists(os.path.join(eval_dir, "results.json"))
            if not done and not evaluated and not _finished(run_dir, cfg.steps):
                train_preflight(run, run_dir, resume)
            ecfg = EvalConfig(policy="ckpt", ckpt=run_dir, suites=tuple(suites), tasks=cfg.eval_tasks,
                              episodes_per_task=cfg.eval_episodes_per_task, max_steps=cfg.eval_max_steps, seed=0,
                              out=eval_dir, overwrite=True)
            if not done and not evaluated:   # the evaluation's arguments too, before any training
                eval_preflight(dataclasses.replace(ecfg, policy="expert", ckpt=None))    # chunk 1: no chunk check
            plan.append((v, name, seed, run, run_dir, ecfg, cell_file, done, evaluated, resume))
    sources = None
    cells = []
    for i, (v, name, seed, run, run_dir, ecfg, cell_file, done, evaluated, resume) in enumerate(plan):
        tag = f"[{i + 1}/{len(plan)}] {v} ({name}), seed {seed}"
        if done:
            cell = read_cell(cell_file)
            if (cell.get("config"), cell.get("steps"), cell.get("seed")) != (name, cfg.steps, seed):
                raise ValueError(f"grid cell {cell_file}: it holds {cell.get('config')} trained {cell.get('steps')} steps "
                                 f"with seed {cell.get('seed')}, but this grid asks for {name}, {cfg.steps} steps, seed "
                                 f"{seed}; move it aside (or use another --out) to rerun that cell")
            log(f"{tag}: done already ({cell_file}), skipped")
            cells.append(cell)
            continue
        train_s = eval_s = 0.0
        if not evaluated:
            if not _finished(run_dir, cfg.steps):
                if sources is None:
                    sources, data_info = sources_fn()
                log(f"{tag}: training {cfg.steps} steps" + (" (resumed)" if resume else ""))
                t0 = time.perf_counter()
                train(run, sources, run_dir, resume=resume, progress=progress, data_info=data_info, log=log)
                train_s = time.perf_counter() - t0
            log(f"{tag}: evaluating")
            t0 = time.perf_counter()
            evaluate(ecfg, progress=progress, command=f"{command}  # variant {v}, seed {seed}")
            eval_s = time.perf_counter() - t0
        with open(os.path.join(ecfg.out, "results.json")) as f:
            res = json.load(f)
        info = report(run.model)
        log(f"{tag}: timing the policy at batch {', '.join(map(str, cfg.latency_batches))}")
        lat = latency(run_dir, cfg.latency_batches, cfg.latency_iters)
        cell = {"variant": v, "config": name, "seed": seed, "steps": cfg.steps, "device": res["device"],
                "commit": commit(), "flops_per_sample": info["flops_per_sample"],
                "visual_tokens": info.get("visual_tokens_llm"), "mean_kept_fraction": info.get("mean_keep_fraction"),
                "success_rate": res["success_rate"], "ci95": res["ci95"], "successes": res["successes"],
                "episodes": res["episodes"],
                "suites": {s: {"successes": r["successes"], "episodes": r["episodes"],
                               "tasks": [t["successes"] for t in r["tasks"]]} for s, r in res["suites"].items()},
                # seconds spent in this process (a cell trained or evaluated by an earlier, interrupted
                # run counts only what this one did)
                "train_s": round(train_s, 1), "eval_s": round(eval_s, 1),
                "weights": res.get("policy", {}).get("weights"), "latency_ms_p50": lat,
                "policy_latency_ms": {"median": res["policy_latency"].get("median_ms"),
                                      "batch": res["policy_latency"].get("batch")} if res.get("policy_latency") else None}
        write_json(cell_file, cell)
        log(f"{tag}: {res['successes']}/{res['episodes']} -> {cell_file}")
        cells.append(cell)
    devices = sorted({c["device"] for c in cells})
    out = {"command": command, "base": cfg.base, "steps": cfg.steps, "seeds": list(cfg.seeds), "data": data_info,
           "device": devices[0] if len(devices) == 1 else "several", "devices": devices,
           "rows": pool(cells, cfg.variants), "cells": cells}
    out["agreement"] = agreement(out["rows"])
    write_json(os.path.join(cfg.out, "grid.json"), out)
    from runtime.atomic import write_text

    write_text(os.path.join(cfg.out, "grid.md"), markdown(out))
    plot(out, os.path.join(cfg.out, "grid.png"))
    return out


def latency(run_dir: str, batches, iters: int) -> dict[str, float]:
    """The median milliseconds of one chunk's forward pass of the trained checkpoint in ``run_dir``, at
    each batch size, on this process's device (random frames and prompts; the compile and three warm
    calls are not counted)."""
    import jax

    from cogvla_jax.model import CogVLA, random_observation
    from train.checkpoint import load

    ld = load(run_dir)
    model = CogVLA(ld.config)
    fwd = jax.jit(lambda p, o: model.apply({"params": p}, o))
    out = {}
    for b in batches:
        obs = jax.device_put(random_observation(ld.config, b, seed=b))
        for _ in range(3):
            jax.block_until_ready(fwd(ld.params, obs))
        times = []
        for _ in range(iters):
            t0 = time.perf_counter()
            jax.block_until_ready(fwd(ld.params, obs))
            times.append(time.perf_counter() - t0)
        out[str(b)] = round(1e3 * float(np.median(times)), 3)
    return out


def read_cell(path: str) -> dict:
    """A finished cell's file; a damaged one raises ValueError naming it (delete it to rerun the cell)."""
    try:
        with open(path) as f:
            cell = json.load(f)
    except (OSError, json.JSONDecodeError) as e:
        raise ValueError(f"grid cell {path}: unreadable ({e}); delete it to rerun that cell") from None
    need = ("variant", "seed", "successes", "episodes", "flops_per_sample", "device")
    missing = [k for k in need if not isinstance(cell, dict) or k not in cell]
    if missing:
        raise ValueError(f"grid cell {path}: field {missing[0]!r} is missing; delete the file to rerun that cell")
    return cell


def pool(cells: list[dict], variants) -> list[dict]:
    """One row per variant: its seeds' successes pooled, a Wilson 95% interval over the pooled
    episodes, each seed's rate and their spread (max - min), and the cells' measured seconds."""
    from eval.report import wilson

    rows = []
    for v in variants:
        cs = sorted((c for c in cells if c["variant"] == v), key=lambda c: c["seed"])
        k, n = sum(c["successes"] for c in cs), sum(c["episodes"] for c in cs)
        per_seed = [c["successes"] / c["episodes"] for c in cs]
        paper = PAPER_SPATIAL.get(ALIASES.get(v, v))
        rows.append({"variant": v, "config": cs[0]["config"], "seeds": [c["seed"] for c in cs],
                     "flops_per_sample": cs[0]["flops_per_sample"], "visual_tokens": cs[0].get("visual_tokens"),
                     "mean_kept_fraction": cs[0].get("mean_kept_fraction"),
                     "success_rate": k / n, "ci95": list(wilson(k, n)), "successes": k, "episodes": n,
                     "per_seed": per_seed, "seed_spread": max(per_seed) - min(per_seed),
                     "cell_s": [round(c.get("train_s", 0.0) + c.get("eval_s", 0.0), 1) for c in cs],
                     # each batch's median over the cells (the same config on the same card)
                     "latency_ms_p50": {b: float(np.median([c["latency_ms_p50"][b] for c in cs]))
                                        for b in (cs[0].get("latency_ms_p50") or {})
                                        if all(b in (c.get("latency_ms_p50") or {}) for c in cs)},
                     "paper_spatial": paper[0] if paper else None, "paper_source": paper[1] if paper else None})
    return rows


def agreement(rows: list[dict]) -> dict | None:
    """Each row the paper scores, against the full model ("base"): the paper's difference and ours, and
    whether their signs agree and our two intervals are apart. None without a base row."""
    base = next((r for r in rows if r["variant"] == "base"), None)
    if base is None or base["paper_spatial"] is None:
        return None
    out = []
    for r in rows:
        if r is base or r["paper_spatial"] is None:
            continue
        ours = r["success_rate"] - base["success_rate"]
        theirs = (r["paper_spatial"] - base["paper_spatial"]) / 100
        apart = r["ci95"][1] < base["ci95"][0] or r["ci95"][0] > base["ci95"][1]
        out.append({"variant": r["variant"], "paper_delta": round(theirs, 4), "ours_delta": round(ours, 4),
                    "same_sign": (ours > 0) == (theirs > 0) if ours != 0 and theirs != 0 else ours == theirs,
                    "intervals_apart": apart})
    return {"against": "base", "rows": out}


def markdown(g: dict) -> str:
    seeds = ", ".join(str(k) for k in g.get("seeds", [0]))
    lines = [f"# Ablation grid: {g['base']}, {g['steps']} steps, seeds {seeds} ({g['device']})", "",
             "Success pooled over the seeds, with a Wilson 95% interval over the pooled episodes; the spread",
             "is the largest minus the smallest seed's rate. FLOPs: the analytic forward pass for one chunk.", "",
             "| variant | config | FLOPs / chunk | latency ms (p50, by batch) | mean kept fraction | SR % [Wilson 95%] | "
             "per seed % (spread) | episodes | cell time (s) | paper SR % (spatial) |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for r in g["rows"]:
        lo, hi = r["ci95"]
        kept = "—" if r["mean_kept_fraction"] is None else f"{r['mean_kept_fraction']:.3f}"
        seeds_txt = ", ".join(f"{100 * x:.1f}" for x in r["per_seed"]) + f" ({100 * r['seed_spread']:.1f})"
        paper = "—" if r["paper_spatial"] is None else f"{r['paper_spatial']:.1f}"
        lat = ", ".join(f"b{b}: {ms:.2f}" for b, ms in r.get("latency_ms_p50", {}).items()) or "—"
        lines.append(f"| {r['variant']} | {r['config']} | {r['flops_per_sample'] / 1e9:.3f} G | {lat} | {kept} | "
                     f"{100 * r['success_rate']:.1f} [{100 * lo:.0f}, {100 * hi:.0f}] | {seeds_txt} | {r['episodes']} | "
                     f"{' + '.join(f'{x:.0f}' for x in r['cell_s'])} | {paper} |")
    total = sum(sum(r["cell_s"]) for r in g["rows"])
    lines += ["", f"Measured time of the cells where they ran: {total / 60:.1f} min ({g['device']})."]
    if len(g.get("devices", [])) > 1:
        lines += ["", f"**The cells ran on {len(g['devices'])} devices ({', '.join(g['devices'])}): their latencies and "
                      "times do not compare across rows.**"]
    ag = g.get("agreement")
    if ag:
        lines += ["", "Against the full model (`base`), the paper's difference and ours:", ""]
        for a in ag["rows"]:
            verdict = ("agrees in sign" if a["same_sign"] else "disagrees in sign") + \
                      (", our intervals apart" if a["intervals_apart"] else ", our intervals overlap (not resolved)")
            lines.append(f"- {a['variant']}: paper {100 * a['paper_delta']:+.1f} points, ours "
                         f"{100 * a['ours_delta']:+.1f}: {verdict}")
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
