"""Benchmarks: each prints a table and writes JSON under bench/results/.

  bench/sim.py    simulation throughput (cogvla bench sim)
  bench/model.py  model latency, throughput, FLOPs, memory and the training step (cogvla bench model)
  bench/libero.py real LIBERO's env build, step and render times, and a 50-episode evaluation
"""

from __future__ import annotations

import json
import os
import platform
import re
import subprocess
import sys


def device_name() -> str:
    """The first JAX device's kind (the card), or cpu-<processor>-<cores>c."""
    import jax

    d = jax.devices()[0]
    return d.device_kind if d.platform != "cpu" else f"cpu-{platform.processor() or platform.machine()}-{os.cpu_count()}c"


def commit() -> str | None:
    """The checkout's short commit hash (None outside a git checkout), with ``+dirty`` when
    tracked files have uncommitted changes."""
    try:
        run = lambda *a: subprocess.run(["git", *a], capture_output=True, text=True, check=True).stdout.strip()  # noqa: E731
        head = run("rev-parse", "--short", "HEAD")
        return head + ("+dirty" if run("status", "--porcelain", "--untracked-files=no") else "")
    except (OSError, subprocess.CalledProcessError):
        return None


def default_out(kind: str, device: str) -> str:
    """bench/results/<kind>-<device, file-name safe>.json"""
    return os.path.join("bench", "results", f"{kind}-" + re.sub(r"[^A-Za-z0-9.]+", "-", device).strip("-") + ".json")


def emit(kind: str, res: dict, out: str | None, as_json: bool, table, indent: int = 2) -> int:
    """A benchmark's ending: the JSON written atomically (``out``, default ``default_out``), then the
    JSON or ``table(res)`` on stdout and the path on stderr."""
    from cogvla_jax.atomic import write_json

    out = out or default_out(kind, res["device"])
    write_json(out, res)
    print(json.dumps(res, indent=indent) if as_json else table(res))
    print(f"wrote {out}", file=sys.stderr)
    return 0
