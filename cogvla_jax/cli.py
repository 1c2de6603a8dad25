"""``cogvla``: one command line, with subcommands.

  cogvla info --config NAME [--json] [--set key.path=value ...] [--forward] [--xla-flops]
  cogvla configs
"""

from __future__ import annotations

import argparse
import json
import sys

# Subcommands the project plans but has not built yet; each exits with a clear message.
PLANNED = {
    "demos": "writing expert demonstrations as RLDS (the data issue)",
    "train": "training (the training issue)",
    "export": "exporting merged checkpoints (the training issue)",
    "eval": "batched closed-loop evaluation (the evaluation issue)",
    "grid": "ablation grids (the evaluation issue)",
    "convert": "importing OpenVLA / OFT / CogVLA weights (the weight-import issue)",
    "bench": "benchmarks (the performance issue)",
}


def _parse_sets(items: list[str]) -> dict[str, str]:
    out = {}
    for item in items or []:
        if "=" not in item:
            raise SystemExit(f"cogvla: --set expects key.path=value (e.g. lfp.eta=0.3); got {item!r}")
        k, v = item.split("=", 1)
        out[k.strip()] = v
    return out


def cmd_info(args) -> int:
    import configs
    from cogvla_jax.config import ConfigError
    from cogvla_jax.info import format_report, report, run_forward, xla_flops

    try:
        cfg = configs.get(args.config, _parse_sets(args.set))
    except ConfigError as e:
        print(f"cogvla info: {e}", file=sys.stderr)
        return 2
    r = report(cfg)
    if args.xla_flops:
        r["xla_flops_per_sample"] = xla_flops(cfg)
    if args.forward:
        r["forward"] = run_forward(cfg)
    if args.json:
        print(json.dumps(r, indent=None if args.compact else 2))
        return 0
    print(format_report(r))
    if "xla_flops_per_sample" in r:
        x, a = r["xla_flops_per_sample"], r["flops_per_sample"]
        print(f"XLA cost-analysis FLOPs per sample: {x:.4g} (analytic / XLA = {a / x:.3f})")
    if "forward" in r:
        f = r["forward"]
        print(f"\nforward on {f['device']} (random weights, batch 1): compile + first call {f['compile_and_first_s']:.1f} s, "
              f"then {f['latency_ms_median']:.1f} ms median; action chunk {tuple(f['action_chunk_shape'])}, "
              f"first action {f['first_action']}")
    return 0


def cmd_configs(args) -> int:
    import configs

    print("\n".join(configs.names()))
    return 0


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="cogvla", description="CogVLA in JAX: model, MJX suites, training and evaluation")
    sub = p.add_subparsers(dest="cmd", required=True)

    pi = sub.add_parser("info", help="parameters, visual tokens, kept counts per layer and FLOPs of a named config")
    pi.add_argument("--config", required=True, help="a named config (see `cogvla configs`)")
    pi.add_argument("--json", action="store_true", help="print one JSON object")
    pi.add_argument("--compact", action="store_true", help="with --json: on one line")
    pi.add_argument("--set", action="append", metavar="KEY=VALUE", help="override a config field, e.g. lfp.eta=0.3")
    pi.add_argument("--forward", action="store_true", help="also run one jitted forward with random weights and time it")
    pi.add_argument("--xla-flops", action="store_true", help="also compile the forward and report XLA's FLOP count")
    pi.set_defaults(fn=cmd_info)

    pc = sub.add_parser("configs", help="list the named configs")
    pc.set_defaults(fn=cmd_configs)

    for name, what in PLANNED.items():
        sp = sub.add_parser(name, help=f"not implemented yet: {what}", add_help=False)
        sp.set_defaults(fn=lambda a, name=name, what=what: _planned(name, what))
    args, extra = p.parse_known_args(argv)
    if extra and args.cmd not in PLANNED:
        p.error(f"unrecognized arguments: {' '.join(extra)}")
    return args.fn(args)


def _planned(name: str, what: str) -> int:
    print(f"cogvla {name}: not implemented yet; it arrives with {what}.", file=sys.stderr)
    return 2


if __name__ == "__main__":
    sys.exit(main())
