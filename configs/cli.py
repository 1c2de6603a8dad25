"""The named configs' subcommands: ``cogvla info`` (a named config's report, from
cogvla_jax/info.py) and ``cogvla configs``. Here rather than beside the model: a name is resolved
by this package, which the model does not import. Each ``add_*`` adds one parser to the entry
point's subparsers (cli/)."""

from __future__ import annotations

import json
import sys

from runtime.console import parse_sets


def cmd_info(args) -> int:
    import configs
    from cogvla_jax.config import ConfigError
    from cogvla_jax.info import format_report, report, run_forward, xla_flops

    try:
        cfg = configs.get(args.config, parse_sets(args.set))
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

    print("\n".join(configs.names() + [f"{n}  (a state policy)" for n in configs.STATE_POLICIES]))
    return 0


def add_info(sub) -> None:
    pi = sub.add_parser("info", help="parameters, visual tokens, kept counts per layer and FLOPs of a named config")
    pi.add_argument("--config", required=True, help="a named config (see `cogvla configs`)")
    pi.add_argument("--json", action="store_true", help="print one JSON object")
    pi.add_argument("--compact", action="store_true", help="with --json: on one line")
    pi.add_argument("--set", action="append", metavar="KEY=VALUE", help="override a config field, e.g. lfp.eta=0.3")
    pi.add_argument("--forward", action="store_true", help="also run one jitted forward with random weights and time it")
    pi.add_argument("--xla-flops", action="store_true", help="also compile the forward and report XLA's FLOP count")
    pi.set_defaults(fn=cmd_info)


def add_configs(sub) -> None:
    pc = sub.add_parser("configs", help="list the named configs")
    pc.set_defaults(fn=cmd_configs)


COMMANDS = {"info": add_info, "configs": add_configs}
