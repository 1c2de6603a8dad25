"""Benchmarks: each prints a table and writes JSON under bench/results/.

  bench/sim.py    simulation throughput (cogvla bench sim)
  bench/model.py  model latency, throughput, FLOPs, memory and the training step (cogvla bench model)
  bench/libero.py real LIBERO's env build, step and render times, and a 50-episode evaluation

What they share is here (``default_out``, ``emit``, ``bench_params``); the device's name and the
commit they record are ``runtime.provenance``'s. ``cogvla bench`` is bench/cli.py.
"""

from __future__ import annotations

import json
import os
import re
import sys


def default_out(kind: str, device: str) -> str:
    """bench/results/<kind>-<device, file-name safe>.json"""
    return os.path.join("bench", "results", f"{kind}-" + re.sub(r"[^A-Za-z0-9.]+", "-", device).strip("-") + ".json")


def emit(kind: str, res: dict, out: str | None, as_json: bool, table, indent: int = 2) -> int:
    """A benchmark's ending: the JSON written atomically (``out``, default ``default_out``), then the
    JSON or ``table(res)`` on stdout and the path on stderr."""
    from runtime.atomic import write_json

    out = out or default_out(kind, res["device"])
    write_json(out, res)
    print(json.dumps(res, indent=indent) if as_json else table(res))
    print(f"wrote {out}", file=sys.stderr)
    return 0


def bench_params(cfg, seed: int = 0, shapes=None):
    """Random parameters of the model's exact tree, drawn fast: N(0, 0.02) for matrices and
    embeddings, 1 + N(0, 0.02) for norm weights, N(0, 0.02) for biases (never zeros, which can time
    faster than real data). One small compiled sampler per distinct shape, against the model
    initializers' per-parameter compiles (``init_params``), which take tens of seconds at 7B.
    ``shapes``: ``param_shapes(cfg)`` where the caller has it."""
    import functools

    import jax
    import jax.numpy as jnp

    from cogvla_jax.model import param_shapes

    @functools.partial(jax.jit, static_argnums=(1, 2, 3))
    def draw(key, shape, dtype, offset):
        return (offset + 0.02 * jax.random.normal(key, shape, jnp.float32)).astype(dtype)

    shapes = param_shapes(cfg) if shapes is None else shapes
    flat, tree = jax.tree_util.tree_flatten_with_path(shapes)
    key = jax.random.PRNGKey(seed)
    out = []
    for i, (path, s) in enumerate(flat):
        name = str(getattr(path[-1], "key", path[-1]))
        norm = len(s.shape) == 1 and name in ("scale", "weight")
        out.append(draw(jax.random.fold_in(key, i), tuple(s.shape), s.dtype, 1.0 if norm else 0.0))
    return jax.tree_util.tree_unflatten(tree, out)
