"""Evaluation reports: results.json, results.md (the paper's Table 1 layout), a bar chart of
success per task, and one GIF per task (agentview beside wrist, the instruction as caption).
Every file is written atomically (``runtime.atomic``)."""

from __future__ import annotations

import math
import os
import textwrap

import numpy as np

from runtime.atomic import atomic_path, write_json, write_text

SUITE_ORDER = ("spatial", "object", "goal", "long")
# Published LIBERO success rates (%), from the paper's Table 1, for reference beside ours.
PUBLISHED = {
    "CogVLA (paper)": {"spatial": 98.6, "object": 98.8, "goal": 96.6, "long": 95.4},
    "OpenVLA-OFT (paper)": {"spatial": 97.6, "object": 98.4, "goal": 97.9, "long": 94.5},
    "OpenVLA (paper)": {"spatial": 84.7, "object": 88.4, "goal": 79.2, "long": 53.7},
}


def wilson(k: int, n: int, z: float = 1.959964) -> tuple[float, float]:
    """Wilson score interval for k successes in n trials (95% by default)."""
    if n <= 0:
        return (0.0, 1.0)
    p = k / n
    den = 1 + z * z / n
    mid = (p + z * z / (2 * n)) / den
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / den
    return (0.0 if k == 0 else max(0.0, mid - half), 1.0 if k == n else min(1.0, mid + half))


def rate(success: np.ndarray) -> dict:
    k, n = int(np.sum(success)), int(np.size(success))
    lo, hi = wilson(k, n)
    return {"success_rate": k / n if n else float("nan"), "ci95": [round(lo, 4), round(hi, 4)], "successes": k,
            "episodes": n}


def suite_results(suite: str, tasks, ep) -> dict:
    """Per-suite and per-task rates of one suite's ``eval.rollout.Episodes``."""
    rows = []
    for t in sorted(set(ep.task_id.tolist())):
        m = ep.task_id == t
        rows.append({"index": int(t), "instruction": tasks[t].instruction, **rate(ep.success[m]),
                     "mean_length": round(float(ep.length[m].mean()), 1), "diverged": int(ep.diverged[m].sum())})
    return {**rate(ep.success), "mean_length": round(float(ep.length.mean()), 1),
            "mean_length_success": round(float(ep.length[ep.success].mean()), 1) if ep.success.any() else None,
            "diverged": int(ep.diverged.sum()), "tasks": rows}


def latency_stats(latency: list[float], batch: int) -> dict:
    """Policy query times: the first (which compiles) apart from the rest."""
    warm = np.asarray(latency[1:] if len(latency) > 1 else latency) * 1e3
    return {"queries": len(latency), "batch": batch, "first_ms": round(latency[0] * 1e3, 2) if latency else None,
            "median_ms": round(float(np.median(warm)), 3) if warm.size else None,
            "p90_ms": round(float(np.percentile(warm, 90)), 3) if warm.size else None,
            "median_ms_per_episode": round(float(np.median(warm)) / max(batch, 1), 4) if warm.size else None}


def _pct(r: dict | None) -> str:
    if r is None:
        return "—"
    lo, hi = r["ci95"]
    return f"{100 * r['success_rate']:.1f} [{100 * lo:.0f}, {100 * hi:.0f}]"


def markdown(res: dict) -> str:
    """The success table in the layout of the paper's Table 1, then per-task rows and the timing."""
    suites = res["suites"]
    name = res["policy"]["name"]
    head = "| Method | " + " | ".join(s.capitalize() for s in SUITE_ORDER) + " | Average |"
    lines = [f"# Evaluation{' in real LIBERO' if res.get('sim') == 'libero' else ''}: {name}", "",
             f"{res['episodes']} episodes on {res['device']} ({res['physics']} physics), seed {res['protocol']['seed']}, "
             f"{res['protocol']['episodes_per_task']} per task. SR % with Wilson 95% intervals.", "",
             head, "|" + "---|" * (len(SUITE_ORDER) + 2)]
    avg = (np.mean([suites[s]["success_rate"] for s in suites]) if suites else float("nan"))
    lines.append(f"| {name} (this run) | " + " | ".join(_pct(suites.get(s)) for s in SUITE_ORDER)
                 + f" | {100 * avg:.1f} |")
    for label, row in PUBLISHED.items():
        lines.append(f"| {label} | " + " | ".join(f"{row[s]:.1f}" for s in SUITE_ORDER)
                     + f" | {np.mean(list(row.values())):.1f} |")
    if res["protocol"].get("split") == "train":
        lines += ["", "**Not a score.** These episodes start from the training split's initial states, the ones "
                  "the demonstrations started from (`--split train`): a memorization check, to set beside the "
                  "rate on the held-out states."]
    elif res["protocol"].get("split") == "val":
        lines += ["", "**Not a score.** These episodes start from the validation split's initial states "
                  "(`--split val`): no demonstration started from them, and they are for choosing among a run's "
                  "checkpoints. The chosen one's score is its rate on the evaluation states."]
    if res.get("sim") == "libero":
        lines += ["", "This run is in real LIBERO (robosuite scenes, LIBERO's init states and success checks) "
                  "with OpenVLA-OFT's protocol (docs/fidelity.md); published rows are the paper's Table 1.", ""]
    else:
        lines += ["", "Published rows are LIBERO numbers (the paper's Table 1), not this harness; our suites "
                  "re-create LIBERO's tasks in MJX (docs/envs.md).", ""]
    for s in SUITE_ORDER:
        if s not in suites:
            continue
        r = suites[s]
        lines += [f"## {s}: {_pct(r)} ({r['successes']}/{r['episodes']}), mean length {r['mean_length']}, "
                  f"diverged {r['diverged']}", "", "| task | instruction | SR % | episodes | mean length |",
                  "|---|---|---|---|---|"]
        lines += [f"| {t['index']} | {t['instruction']} | {_pct(t)} | {t['episodes']} | {t['mean_length']} |"
                  for t in r["tasks"]]
        lines.append("")
    w, lat = res["wall_s"], res["policy_latency"]
    over = f" (summed over the {len(res['shards'])} shards' processes)" if res.get("shards") else ""
    lines += ["## Time", "", f"wall {w['total']:.1f} s: sim {w['sim']:.1f} s, render {w['render']:.1f} s, "
              f"policy {w['policy']:.1f} s, setup {w['setup']:.1f} s, videos {w['videos']:.1f} s{over}.",
              f"policy query (batch {lat['batch']}): median {lat['median_ms']} ms, p90 {lat['p90_ms']} ms, "
              f"first (compiles) {lat['first_ms']} ms, {lat['queries']} queries.", "",
              f"Command: `{res['command']}`", ""]
    return "\n".join(lines)


def bar_chart(res: dict, path: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from train.plot import save_figure

    labels, vals, los, his = [], [], [], []
    for s in SUITE_ORDER:
        for t in res["suites"].get(s, {}).get("tasks", []):
            labels.append(f"{s}/{t['index']}")
            vals.append(100 * t["success_rate"])
            los.append(100 * (t["success_rate"] - t["ci95"][0]))
            his.append(100 * (t["ci95"][1] - t["success_rate"]))
    fig, ax = plt.subplots(figsize=(max(6, 0.35 * len(labels) + 2), 4))
    colors = [f"C{SUITE_ORDER.index(lb.split('/')[0])}" for lb in labels]
    ax.bar(range(len(labels)), vals, yerr=[los, his], color=colors, capsize=2)
    ax.set_xticks(range(len(labels)), labels, rotation=90, fontsize=7)
    ax.set_ylim(0, 105)
    ax.set_ylabel("success %  (Wilson 95%)")
    ax.set_title(f"{res['policy']['name']}: success per task ({res['episodes']} episodes, {res['device']})", fontsize=9)
    ax.grid(axis="y", alpha=0.3)
    fig.tight_layout()
    save_figure(fig, path)


def video_frames(frames: np.ndarray, caption: str) -> list:
    """(T, 2, H, W, 3) uint8 -> PIL images: agentview | wrist, with the caption below."""
    from PIL import Image, ImageDraw

    T, _, H, W, _ = frames.shape
    lines = textwrap.wrap(caption, width=max(20, (2 * W) // 6))
    cap_h = 12 * len(lines) + 6
    out = []
    for t in range(T):
        img = Image.new("RGB", (2 * W, H + cap_h), (20, 20, 20))
        img.paste(Image.fromarray(frames[t, 0]), (0, 0))
        img.paste(Image.fromarray(frames[t, 1]), (W, 0))
        d = ImageDraw.Draw(img)
        for i, line in enumerate(lines):
            d.text((3, H + 3 + 12 * i), line, fill=(235, 235, 235))
        d.text((2 * W - 40, 3), f"t={t}", fill=(255, 255, 0))
        out.append(img)
    return out


def write_gif(path: str, frames: np.ndarray, caption: str, fps: int = 20) -> None:
    imgs = video_frames(frames, caption)
    with atomic_path(path) as tmp:
        imgs[0].save(tmp, format="GIF", save_all=True, append_images=imgs[1:], duration=int(1000 / fps), loop=0)


def write_report(res: dict, out: str) -> dict:
    """results.json, results.md and success.png under ``out``; returns their paths."""
    paths = {"json": os.path.join(out, "results.json"), "md": os.path.join(out, "results.md"),
             "plot": os.path.join(out, "success.png")}
    write_json(paths["json"], res)
    write_text(paths["md"], markdown(res))
    bar_chart(res, paths["plot"])
    return paths
