"""What the trainer's loader costs per batch, apart from the step: the host's share and the device's.

    python -m bench.loader [--config small] [--batch 256] [--episodes 500] [--length 90] [--iters 30]
                           [--out bench/results/loader-<card>.json]

On one H200 (2026-12-24, run 6) small's training step ran at 90.6 ms median at batch 256 in
``cogvla train --in-memory``, 17 ms more than the same step alone on a fixed batch (73.4 ms,
tools/gpu_step_probe.sh). The trainer builds batch s+1 on the host while step s runs, so the
host's share is hidden while it is shorter than the step; the loader's device work (the resize,
the scatter and the augmentation transform) runs on the device's compute stream, between two
steps, and is not. This times both, on an in-memory store of random frames of the size of a
demonstration set (EPISODES x LENGTH steps, both cameras at the model's resolution):

    host_ms       next(loader) until it returns (gathers, tokens, transfers queued, kernels dispatched)
    blocked_ms    next(loader) and then until the batch is on the device: host and device, one after the other
    transform_ms  the augmentation transform alone on inputs already on the device (device time)

With ``--step-ms MS`` it also runs the trainer's loop around a stand-in step of about MS ms of
device time (a chain of matmuls that reads the batch; the calibration from one short call is
rough, so the step it reports is the one to read), two ways: on one fixed batch (alone_ms), and
with the loader called between dispatches as the trainer does (inline_ms): what the loader adds
to a step. On the H200 of run 6: 51.3 ms alone, 54.0 inline (batch 256), so the loader does not
explain the 17 ms by which the trained step was slower than the probed one.

Each is the median of ``--iters`` batches after ``--warmup`` (compiles). One table row, and the
JSON with the card, the settings and every sample.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import time


def measure(config: str, batch: int, episodes: int, length: int, iters: int, warmup: int,
            step_ms: float | None = None) -> dict:
    import jax
    import numpy as np

    from cogvla_jax.tokenizer import load_tokenizer
    from train import config as tc
    from train.data.loader import Loader, LoaderConfig
    from train.data.spec import CAMERAS
    from train.selfcheck import synthetic_episodes

    run = tc.get(config)
    cfg = run.model
    if cfg.tokenizer != "byte":
        raise SystemExit(f"bench.loader: config {config!r} uses the SentencePiece tokenizer; give a byte-tokenizer config")
    t0 = time.perf_counter()
    src = synthetic_episodes("bench", episodes, length, cfg.image_size)
    made_s = time.perf_counter() - t0
    loader = Loader(src, LoaderConfig.for_model(cfg, batch, augment=run.train.augment), load_tokenizer("byte"),
                    seed=0)
    host, blocked = [], []
    for i in range(warmup + iters):
        t0 = time.perf_counter()
        b = next(loader)
        t1 = time.perf_counter()
        jax.block_until_ready(b)
        t2 = time.perf_counter()
        if i >= warmup:
            host.append((t1 - t0) * 1e3)
            blocked.append((t2 - t0) * 1e3)
    # the transform alone, its inputs (the loader's own gather of a batch of chunk starts) on the device
    idx = loader.starts[0][np.arange(batch) % len(loader.starts[0])]
    state, actions = jax.device_put(loader._gather(np.zeros(batch, int), idx)[:2])
    images = jax.device_put(np.stack([src.images[c].take(idx) for c in CAMERAS[: cfg.num_images]], 1))
    st = {k: jax.device_put(v[np.zeros(batch, int)]) for k, v in loader._stats.items()}
    key = jax.random.PRNGKey(0)
    transform = []
    for i in range(warmup + iters):
        t0 = time.perf_counter()
        jax.block_until_ready(loader.transform(jax.random.fold_in(key, i), images, state, actions, st))
        if i >= warmup:
            transform.append((time.perf_counter() - t0) * 1e3)
    dev = jax.devices()[0]
    med = lambda xs: round(statistics.median(xs), 3)  # noqa: E731
    loop = _loop(loader, step_ms, iters) if step_ms else {}
    return {"bench": "loader", "card": dev.device_kind, "platform": dev.platform, "config": config, "batch": batch,
            "image_size": cfg.image_size, "num_images": cfg.num_images, "augment": run.train.augment,
            "episodes": episodes, "length": length, "store_gb": round(2 * src.num_steps * cfg.image_size ** 2 * 3 / 1e9, 3),
            "store_made_s": round(made_s, 1), "iters": iters, "warmup": warmup,
            "host_ms": med(host), "blocked_ms": med(blocked), "transform_ms": med(transform),
            "samples": {"host_ms": host, "blocked_ms": blocked, "transform_ms": transform}, **loop}


def _loop(loader, step_ms: float, iters: int) -> dict:
    """Per-step wall time of a stand-in step of ``step_ms`` device ms: alone, and with the loader inline."""
    import jax
    import jax.numpy as jnp

    n = 512 if jax.devices()[0].platform == "cpu" else 4096
    w = jnp.eye(n, dtype=jnp.bfloat16) * 0.5

    def make(reps):
        @jax.jit
        def step(x, batch):
            x = x + batch.observation.images[..., 0].astype(jnp.bfloat16).mean() * 1e-6
            return jax.lax.fori_loop(0, reps, lambda i, y: (y @ w).astype(jnp.bfloat16), x)
        return step

    fixed = next(loader)
    x = jnp.ones((n, n), jnp.bfloat16)
    probe = make(8)
    jax.block_until_ready(probe(x, fixed))
    t0 = time.perf_counter()
    jax.block_until_ready(probe(x, fixed))
    reps = max(1, round(8 * step_ms / max((time.perf_counter() - t0) * 1e3, 1e-3)))
    step = make(reps)
    jax.block_until_ready(step(x, fixed))

    def timed(next_batch) -> float:
        y = x
        jax.block_until_ready(step(y, next_batch()))
        t0 = time.perf_counter()
        for _ in range(iters):
            y = step(y, next_batch())
        jax.block_until_ready(y)
        return (time.perf_counter() - t0) * 1e3 / iters

    alone = timed(lambda: fixed)
    inline = timed(lambda: next(loader))
    return {"step_ms_asked": step_ms, "matmuls": reps, "alone_ms": round(alone, 3), "inline_ms": round(inline, 3)}


def table(r: dict) -> str:
    return "\n".join([
        f"loader ({r['card']}): {r['config']} at batch {r['batch']}, {r['num_images']} x {r['image_size']}^2, "
        f"augment {r['augment']}; store of {r['episodes']} x {r['length']} steps ({r['store_gb']} GB); medians of {r['iters']}",
        "| host ms | blocked ms | transform ms |", "|---|---|---|",
        f"| {r['host_ms']} | {r['blocked_ms']} | {r['transform_ms']} |"]
        + ([f"loop around a {r['step_ms_asked']} ms stand-in step ({r['matmuls']} matmuls), ms per step:",
            "| alone | loader inline |", "|---|---|",
            f"| {r['alone_ms']} | {r['inline_ms']} |"] if "alone_ms" in r else []))


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m bench.loader", description=__doc__.split("\n\n")[0])
    p.add_argument("--config", default="small")
    p.add_argument("--batch", type=int, default=256)
    p.add_argument("--episodes", type=int, default=500)
    p.add_argument("--length", type=int, default=90)
    p.add_argument("--iters", type=int, default=30)
    p.add_argument("--warmup", type=int, default=3)
    p.add_argument("--step-ms", type=float, default=None, help="also time the loop around a stand-in step of this many ms")
    p.add_argument("--out", default=None, help="default bench/results/loader-<card>.json")
    a = p.parse_args(argv)
    for name in ("batch", "episodes", "length", "iters"):
        if getattr(a, name) <= 0:
            p.error(f"--{name} must be a positive int; got {getattr(a, name)}")
    if a.warmup < 0:
        p.error(f"--warmup must be an int >= 0; got {a.warmup}")
    if a.step_ms is not None and not a.step_ms > 0:
        p.error(f"--step-ms must be a positive number; got {a.step_ms}")
    r = measure(a.config, a.batch, a.episodes, a.length, a.iters, a.warmup, a.step_ms)
    print(table(r))
    out = a.out or os.path.join("bench", "results", f"loader-{r['card'].replace(' ', '-')}.json")
    from train.checkpoint import write_json_atomic

    os.makedirs(os.path.dirname(out) or ".", exist_ok=True)
    write_json_atomic(out, r)
    print(f"wrote {out}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
