"""``cogvla``: one command line, with subcommands. The entry point, above every package: it only
assembles the parsers each package defines (configs/cli.py, envs/cli.py, eval/cli.py, bench/cli.py,
train/cli.py), in the order ``cogvla --help`` lists them. ``python -m cli`` runs it too.

  cogvla info --config NAME [--json] [--set key.path=value ...] [--forward] [--xla-flops]
  cogvla configs
  cogvla tasks [--json] [--suite S]
  cogvla experts --suite S [--tasks 0,4] [--episodes-per-task N] [--physics auto|jax|warp|mujoco] [--batch-size B] [--json]
  cogvla bench sim [--nenv 1,64,1024,4096] [--json] ...   (see bench/sim.py)
  cogvla bench model [--variants ...] [--batches 1,8,32]  (see bench/model.py)
  cogvla render --suite S --task I [--out PNG] [--resolution R]
  cogvla demos --suite S [--tasks 0,4] --episodes-per-task N --resolution R --out DIR [--seed S] [--name N]
  cogvla data inspect DIR [--json]
  cogvla train --config NAME [--data DIR[:W],... | --in-memory SUITE] [--steps N] [--batch-size B] [--out DIR]
               [--resume] [--set key.path=value ...]
  cogvla export --ckpt DIR [--merge-lora] --out DIR
  cogvla convert --from openvla|openvla-oft|cogvla --src DIR [--base DIR] --out DIR [--config NAME] [--keep-lora]
  cogvla plot-train RUN_DIR [--out PNG]
  cogvla grid --base tiny --variants 1x8,8x1,2x4,no-stage1,no-tg,no-catten (--data ... | --in-memory S) --steps N --out DIR
  cogvla demo [--preset cpu|gpu-reference]   the README's main job: demos -> train tiny -> eval -> report
  cogvla trace --ckpt DIR --suite S --task I [--init N] [--rows] [--out JSON]   (eval/trace.py)
  cogvla serve --ckpt DIR [--host 127.0.0.1] [--port 8000] [--max-batch 8]   a websocket policy server (openpi's protocol)
  cogvla eval (--ckpt DIR | --server HOST:PORT | --policy expert|random) [--suites spatial,object,goal,long] [--tasks 0,3] [--devices N]
              [--episodes-per-task 50] [--nenv auto] [--seed S] [--replan K] --out DIR
  cogvla eval --sim libero (--ckpt DIR | --server HOST:PORT | --policy random) [--suites ...] [--workers N]   real LIBERO
"""

from __future__ import annotations

import argparse
import sys

from bench import cli as bench_cli
from configs import cli as configs_cli
from envs import cli as envs_cli
from eval import cli as eval_cli
from runtime import xla_flags
from train import cli as train_cli

# Every subcommand, in the order `cogvla --help` lists them; each package's COMMANDS adds its own.
ORDER = ("info", "configs", "tasks", "experts", "ladder", "bench", "render", "demos", "data", "train", "export",
         "convert", "plot-train", "eval", "trace", "serve", "demo", "grid")
COMMANDS = {**configs_cli.COMMANDS, **envs_cli.COMMANDS, **train_cli.COMMANDS, **eval_cli.COMMANDS,
            **bench_cli.COMMANDS}
assert sorted(ORDER) == sorted(COMMANDS), "ORDER must name every package's subcommands once"

# Subcommands the project plans but has not built yet; each exits with a clear message.
PLANNED: dict[str, str] = {}


def main(argv=None) -> int:
    xla_flags.apply()   # as importing cogvla_jax does, before any subcommand starts a JAX backend
    p = argparse.ArgumentParser(prog="cogvla", description="CogVLA in JAX: model, MJX suites, training and evaluation")
    sub = p.add_subparsers(dest="cmd", required=True)
    for name in ORDER:
        COMMANDS[name](sub)
    for name, what in PLANNED.items():
        sp = sub.add_parser(name, help=f"not implemented yet: {what}", add_help=False)
        sp.set_defaults(fn=lambda a, name=name, what=what: _planned(name, what))
    args, extra = p.parse_known_args(argv)
    args.argv = sys.argv[1:] if argv is None else list(argv)
    if extra and args.cmd not in PLANNED:
        p.error(f"unrecognized arguments: {' '.join(extra)}")
    return args.fn(args)


def _planned(name: str, what: str) -> int:
    print(f"cogvla {name}: not implemented yet; it arrives with {what}.", file=sys.stderr)
    return 2
