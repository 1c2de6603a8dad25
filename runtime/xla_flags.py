"""XLA flags this project sets by default, each measured (bench/NOTES.md), applied when
``cogvla_jax`` or the ``cogvla`` entry point (cli/) is imported: they are added to ``XLA_FLAGS``
unless that already names the flag, and only take effect if no JAX backend has started yet
(import cogvla_jax before running anything on the device). ``COGVLA_XLA_DEFAULTS=0`` turns them
off. Kept in the bottom layer (runtime/) so that the model and the entry point apply one list.

  --xla_gpu_dot_merger_threshold_mb=0
      XLA's dot merger joins products that share an operand into one, concatenating the other
      operands at run time: the Encoder-FiLM scale and shift weights of several tower blocks (all
      applied to the same t) were copied into 75 MB buffers on every call. Off: 0.4 ms less at
      batch 1 on an H100.
"""

from __future__ import annotations

import os

DEFAULTS = ("--xla_gpu_dot_merger_threshold_mb=0",)


def apply(env=os.environ) -> str:
    """Add the defaults to ``env["XLA_FLAGS"]`` (flags already there win); returns the result."""
    flags = env.get("XLA_FLAGS", "")
    if env.get("COGVLA_XLA_DEFAULTS", "1") == "0":
        return flags
    have = {f.split("=", 1)[0] for f in flags.split()}
    extra = [f for f in DEFAULTS if f.split("=", 1)[0] not in have]
    if extra:
        env["XLA_FLAGS"] = " ".join([flags] + extra).strip()
    return env.get("XLA_FLAGS", "")
