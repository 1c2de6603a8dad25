"""``cogvla bench sim ...`` (bench/sim.py) and ``cogvla bench model ...`` (bench/model.py): the rest of
the command line goes to the benchmark's own parser. ``add_bench`` adds the parser to the entry
point's subparsers (cli/)."""

from __future__ import annotations

import argparse
import sys

from runtime.console import stdout_to_stderr


def cmd_bench(args) -> int:
    if args.what == "model":
        from bench import model
        return model.main(args.rest)
    if args.what != "sim":
        print(f"cogvla bench: expected 'sim' or 'model'; got {args.what!r}", file=sys.stderr)
        return 2
    from bench import sim
    return sim.main(args.rest, quiet_stdout=stdout_to_stderr)


def add_bench(sub) -> None:
    pb = sub.add_parser("bench", help="benchmarks: `cogvla bench sim ...` (bench/sim.py), `cogvla bench model ...` (bench/model.py)")
    pb.add_argument("what", help="sim | model")
    pb.add_argument("rest", nargs=argparse.REMAINDER)
    pb.set_defaults(fn=cmd_bench)


COMMANDS = {"bench": add_bench}
