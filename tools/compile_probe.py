"""Where the time goes before a full-size model runs: eval_shape, lowering and compilation of the
forward and of the parameter init, and optionally a timed forward.

  python tools/compile_probe.py --config openvla-7b --stage forward   # compile the forward (no allocation)
  python tools/compile_probe.py --config openvla-7b --stage init      # compile a monolithic jit(init) (no allocation)
  python tools/compile_probe.py --config tiny --set llm.depth=32 --set dino.depth=24 --set siglip.depth=27 \
      --stage init-blockwise                                           # init_params block by block (allocates)
  python tools/compile_probe.py --config openvla-7b --stage run       # init, compile, time 20 calls

Prints one line per step as it finishes, so a run killed by a timeout still says how far it got.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("--config", default="openvla-7b")
    p.add_argument("--stage", choices=["forward", "init", "init-blockwise", "run"], required=True)
    p.add_argument("--set", action="append", default=[])
    p.add_argument("--iters", type=int, default=20)
    a = p.parse_args()

    import jax
    import numpy as np

    import configs
    from cogvla_jax.model import CogVLA, dummy_observation, param_shapes, random_observation

    cfg = configs.get(a.config, dict(s.split("=", 1) for s in a.set))
    model = CogVLA(cfg)
    obs = dummy_observation(cfg)
    out = {"config": a.config, "stage": a.stage, "device": jax.devices()[0].device_kind}

    def step(name, fn):
        t0 = time.perf_counter()
        r = fn()
        out[name + "_s"] = round(time.perf_counter() - t0, 2)
        print(f"{name}: {out[name + '_s']} s", flush=True)
        return r

    shapes = step("eval_shape", lambda: param_shapes(cfg))
    out["param_leaves"] = len(jax.tree_util.tree_leaves(shapes))
    fwd = jax.jit(lambda prm, o: model.apply({"params": prm}, o))
    if a.stage == "forward":
        lowered = step("lower_forward", lambda: fwd.lower(shapes, obs))
        step("compile_forward", lowered.compile)
    elif a.stage == "init":
        init = jax.jit(model.init)
        lowered = step("lower_init", lambda: init.lower(jax.random.PRNGKey(0), obs))
        step("compile_init", lowered.compile)
    elif a.stage == "init-blockwise":
        from cogvla_jax.model import init_params

        step("init_params_blockwise", lambda: jax.block_until_ready(init_params(cfg, jax.random.PRNGKey(0), blockwise=True)))
    else:
        from cogvla_jax.model import init_params

        params = step("init_params", lambda: jax.block_until_ready(init_params(cfg, jax.random.PRNGKey(0))))
        obs = random_observation(cfg, batch=1)  # time on random inputs, never on zeros
        step("compile_and_first_forward", lambda: jax.block_until_ready(fwd(params, obs)))
        times = []
        for _ in range(a.iters):
            t0 = time.perf_counter()
            jax.block_until_ready(fwd(params, obs))
            times.append(time.perf_counter() - t0)
        out["latency_ms_p50"] = round(1e3 * float(np.median(times)), 2)
        out["latency_ms_p90"] = round(1e3 * float(np.percentile(times, 90)), 2)
        print(f"latency p50 {out['latency_ms_p50']} ms, p90 {out['latency_ms_p90']} ms", flush=True)
    print(json.dumps(out), flush=True)


if __name__ == "__main__":
    main()
