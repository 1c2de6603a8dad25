"""``cogvla plot-train RUN_DIR``: the loss curves of a training run as one PNG (matplotlib, Agg).

Panels: the L1 loss (log scale) with a moving average, the L1 per action dimension, the learning
rate and gradient norm, and throughput. Written to a temporary file, then renamed.
"""

from __future__ import annotations

import json
import os

import numpy as np

from runtime.atomic import atomic_path

DIMS = ("x", "y", "z", "roll", "pitch", "yaw", "gripper")


class PlotError(ValueError):
    """The run directory has no metrics to plot; the message says what is missing."""


def _number(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def read_metrics(run_dir: str) -> list[dict]:
    """The rows of ``run_dir``'s metrics.jsonl; PlotError naming the file and line for a damaged one
    (a last line cut short by a killed run is dropped)."""
    path = os.path.join(run_dir, "metrics.jsonl")
    if not os.path.isfile(path):
        raise PlotError(f"{run_dir}: no metrics.jsonl (expected a `cogvla train` run directory)")
    try:
        with open(path, encoding="utf-8") as f:
            lines = f.read().splitlines()
    except UnicodeDecodeError:
        raise PlotError(f"{path}: not a metrics log (its bytes are not UTF-8 text)") from None
    rows, width = [], None
    for i, line in enumerate(lines):
        if not line.strip():
            continue
        try:
            r = json.loads(line)
        except ValueError:
            if i == len(lines) - 1:
                break   # a last line cut short by a killed run
            raise PlotError(f"{path}: line {i + 1} is not JSON (expected one JSON object per step)") from None
        if not (isinstance(r, dict) and _number(r.get("step")) and _number(r.get("loss"))):
            raise PlotError(f"{path}: line {i + 1} must be a JSON object with numbers 'step' and 'loss'; got {line[:80]!r}")
        bad = [k for k in ("lr", "grad_norm", "samples_per_s") if r.get(k) is not None and not _number(r[k])]
        per_dim = r.get("l1_per_dim")
        if per_dim is not None:
            if not (isinstance(per_dim, list) and per_dim and all(_number(v) for v in per_dim)
                    and len(per_dim) == (width or len(per_dim))):
                bad.append("l1_per_dim")
            width = width or (len(per_dim) if isinstance(per_dim, list) else None)
        if bad:
            raise PlotError(f"{path}: line {i + 1}: {', '.join(bad)} must be numbers (l1_per_dim: one list of "
                            f"the same length on every line)")
        rows.append(r)
    if not rows:
        raise PlotError(f"{path}: no steps logged yet")
    return rows


def _title(run_dir: str) -> str:
    meta_path = os.path.join(run_dir, "run.json")
    if not os.path.exists(meta_path):
        return os.path.basename(os.path.abspath(run_dir))
    try:
        with open(meta_path) as f:
            meta = json.load(f)
        return f"{meta['config']['model']['name']} ({meta['config']['train']['mode']}) on {meta.get('device', '?')}"
    except (ValueError, KeyError, TypeError) as e:   # JSONDecodeError, UnicodeDecodeError, a missing member
        raise PlotError(f"{meta_path}: not a training run's run.json ({type(e).__name__}: {e})") from None


def _smooth(y: np.ndarray, n: int) -> np.ndarray:
    if len(y) < 3 or n <= 1:
        return y
    n = min(n, len(y))
    c = np.cumsum(np.insert(y, 0, 0.0))
    head = c[1:n] / np.arange(1, n)
    return np.concatenate([head, (c[n:] - c[:-n]) / n])


def plot_run(run_dir: str, out: str | None = None) -> str:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    if out is not None and os.path.isdir(out):
        raise PlotError(f"--out {out} is a directory; expected a PNG file path")
    rows = read_metrics(run_dir)
    title = _title(run_dir)
    step = np.asarray([r["step"] for r in rows])
    loss = np.asarray([r["loss"] for r in rows], float)
    per_dim = np.asarray([r.get("l1_per_dim") or [np.nan] * len(DIMS) for r in rows], float)
    lr = np.asarray([r.get("lr", np.nan) for r in rows], float)
    gn = np.asarray([r.get("grad_norm", np.nan) for r in rows], float)
    sps = np.asarray([r.get("samples_per_s", np.nan) for r in rows], float)

    fig, ax = plt.subplots(2, 2, figsize=(12, 8))
    win = max(1, len(step) // 50)
    ax[0, 0].plot(step, loss, color="0.75", lw=0.8, label="L1 per step")
    ax[0, 0].plot(step, _smooth(loss, win), color="C0", lw=1.6, label=f"moving mean ({win})")
    ax[0, 0].set_yscale("log")
    ax[0, 0].set_title("L1 loss (normalized actions)")
    ax[0, 0].legend()
    for i in range(per_dim.shape[1]):
        ax[0, 1].plot(step, _smooth(per_dim[:, i], win), lw=1.2, label=DIMS[i] if i < len(DIMS) else str(i))
    ax[0, 1].set_yscale("log")
    ax[0, 1].set_title("L1 per action dimension")
    ax[0, 1].legend(ncol=4, fontsize=8)
    ax[1, 0].plot(step, lr, color="C2")
    ax[1, 0].set_title("learning rate (green), gradient norm (red)")
    tw = ax[1, 0].twinx()
    tw.plot(step, gn, color="C3", lw=0.8)
    ax[1, 1].plot(step, sps, color="C4", lw=0.8)
    ax[1, 1].set_title("samples/s")
    for a in ax.flat:
        a.set_xlabel("step")
        a.grid(alpha=0.3)
    fig.suptitle(title)
    fig.tight_layout()
    out = out or os.path.join(run_dir, "loss.png")
    save_figure(fig, out)
    return out


def save_figure(fig, out: str, dpi: int = 110) -> None:
    """Save a matplotlib figure atomically and close it."""
    import matplotlib.pyplot as plt

    try:
        with atomic_path(out) as tmp:
            fig.savefig(tmp, dpi=dpi, format=os.path.splitext(out)[1][1:] or "png")
    finally:
        plt.close(fig)
