"""What the packages' subcommands (envs/cli.py, configs/cli.py, train/cli.py, eval/cli.py,
bench/cli.py) share: the usage error, ``--set`` and ``--tasks`` parsing, the check of an output
file, and stdout kept pure while native code prints. Here, below every package, so that each
package's commands use one form of these errors."""

from __future__ import annotations

import contextlib
import os
import sys


class UsageError(ValueError):
    """A command-line argument of the wrong form; the message names it."""


def parse_sets(items: list[str]) -> dict[str, str]:
    """``--set key.path=value`` items -> {key.path: value}; a malformed item exits 2 with one line."""
    out = {}
    for item in items or []:
        if "=" not in item:       # a usage error like the others: one line, exit code 2
            print(f"cogvla: --set expects key.path=value (e.g. lfp.eta=0.3); got {item!r}", file=sys.stderr)
            raise SystemExit(2)
        k, v = item.split("=", 1)
        out[k.strip()] = v
    return out


def parse_tasks(text):
    """'0,4,9' -> [0, 4, 9] (None for None); ValueError with the form expected otherwise."""
    if text is None:
        return None
    try:
        tasks = sorted({int(t) for t in text.split(",")})
    except ValueError:
        raise ValueError(f"--tasks expects comma-separated task indices like 0,4,9; got {text!r}") from None
    if not all(0 <= t < 10 for t in tasks):
        raise ValueError(f"--tasks expects indices in 0..9; got {text!r}")
    return tasks


def check_out_file(flag: str, path: str | None) -> None:
    """A file output (a JSON result, a PNG) is refused before any work when it cannot be written:
    an existing directory there, or a file where a directory above it should be."""
    if path is None:
        return
    if os.path.isdir(path):
        raise UsageError(f"{flag} {path} is a directory; expected a file path")
    parent = os.path.dirname(os.path.abspath(path))
    while not os.path.exists(parent):
        parent = os.path.dirname(parent)
    if not os.path.isdir(parent):
        raise UsageError(f"{flag} {path}: {parent} is a file, not a directory")


@contextlib.contextmanager
def stdout_to_stderr(enabled: bool = True):
    """Send file descriptor 1 to stderr while computing, so `--json` output stays pure JSON even
    when native code (MuJoCo Warp's solver warnings) prints to stdout."""
    if not enabled:
        yield
        return
    sys.stdout.flush()
    saved = os.dup(1)
    try:
        os.dup2(2, 1)
        yield
    finally:
        sys.stdout.flush()
        os.dup2(saved, 1)
        os.close(saved)
