"""Where a result came from: the device it ran on and the commit of the tree that ran it, as the
benchmarks, ``cogvla experts --out`` and ``cogvla ladder`` record them."""

from __future__ import annotations

import os
import platform
import subprocess


def device_name() -> str:
    """The first JAX device's kind (the card), or cpu-<processor>-<cores>c."""
    import jax

    d = jax.devices()[0]
    return d.device_kind if d.platform != "cpu" else f"cpu-{platform.processor() or platform.machine()}-{os.cpu_count()}c"


def load_average() -> list[float] | None:
    """The machine's 1, 5 and 15 minute load averages (None where the OS has none): how contended a
    CPU timing was."""
    try:
        return [round(x, 2) for x in os.getloadavg()]
    except OSError:
        return None


def commit() -> str | None:
    """The checkout's short commit hash (None outside a git checkout), with ``+dirty`` when
    tracked files have uncommitted changes."""
    try:
        run = lambda *a: subprocess.run(["git", *a], capture_output=True, text=True, check=True).stdout.strip()  # noqa: E731
        head = run("rev-parse", "--short", "HEAD")
        return head + ("+dirty" if run("status", "--porcelain", "--untracked-files=no") else "")
    except (OSError, subprocess.CalledProcessError):
        return None
