"""End-to-end checks of the MJX suites, run in one process and reported as JSON.

    python -m envs.selfcheck [--suites spatial,object,goal,long] [--render] [--json]

For each suite it builds the model, resets a batch of two episodes, rolls the scripted expert out
closed-loop for the suite's max steps (after LIBERO's 10 wait steps) and records success, and it
checks that a NaN in one environment marks only that one diverged. With ``--render`` it renders
both cameras of two tasks. The test suite runs this in a subprocess (with XLA's default
optimisation, which the model tests turn down to compile faster) alongside the other tests.
"""

from __future__ import annotations

import argparse
import json
import sys
import time

import jax
import jax.numpy as jnp
import numpy as np

# Two representative tasks per suite for the CPU sample (all 40 run on the GPU).
SAMPLE = {"spatial": (0, 3), "object": (0, 6), "goal": (0, 8), "long": (3, 5)}


def check_suite(suite: str, tasks=None) -> dict:
    from envs.env import make_env, rollout_expert

    t0 = time.perf_counter()
    env = make_env(suite, physics="jax")
    tids = np.asarray(tasks or SAMPLE[suite], np.int32)
    iids = np.arange(len(tids), dtype=np.int32)
    st = env.reset(jax.random.PRNGKey(0), tids, iids)
    out = {"suite": suite, "tasks": tids.tolist(), "init_ids": iids.tolist(),
           "qpos_shape": list(st.data.qpos.shape), "proprio_shape": list(env.proprio(st).shape),
           "success_at_reset": np.asarray(env.success(st)).tolist()}
    st = rollout_expert(env, tids, iids)
    out.update(solved=np.asarray(st.solved).tolist(), diverged=np.asarray(st.diverged).tolist(),
               steps=np.asarray(st.t).tolist(), finite=bool(np.isfinite(np.asarray(st.data.qpos)).all()),
               wall_s=round(time.perf_counter() - t0, 1))
    return out


def check_divergence(suite: str = "spatial", env=None, step=None) -> dict:
    """Poison env 0 with NaN velocities: it must be marked diverged and frozen; env 1 runs on.
    ``env`` and ``step(state, action) -> state`` default to the suite's Env and ``env.step``."""
    from envs.env import make_env

    env = env or make_env(suite, physics="jax")
    step = step or env.step
    tids = np.asarray(SAMPLE[suite], np.int32)
    st = env.reset(jax.random.PRNGKey(0), tids, np.zeros(2, np.int32))
    st = st.replace(data=st.data.replace(qvel=st.data.qvel.at[0].set(jnp.nan)))
    q0 = np.asarray(st.data.qpos)
    act = jnp.zeros((2, 7), jnp.float32).at[:, 0].set(0.5)
    st = step(st, act)
    return {"diverged": np.asarray(st.diverged).tolist(), "finite": bool(np.isfinite(np.asarray(st.data.qpos)).all()),
            "env0_frozen": bool(np.allclose(np.asarray(st.data.qpos)[0], q0[0])),
            "env1_moved": bool(not np.allclose(np.asarray(st.data.qpos)[1], q0[1])),
            "success": np.asarray(env.success(st)).tolist()}


def check_render(suite: str = "object", resolution: int = 64, env=None) -> dict:
    from envs.env import make_env

    env = env or make_env(suite, physics="jax", resolution=resolution)
    resolution = env.cfg.resolution
    tids = np.asarray(SAMPLE[suite], np.int32)
    st = env.reset(jax.random.PRNGKey(0), tids, np.zeros(2, np.int32))
    f = np.asarray(env.render(st))
    return {"backend": env.render_backend, "shape": list(f.shape), "dtype": str(f.dtype),
            "std": [[float(f[b, c].std()) for c in range(f.shape[1])] for b in range(f.shape[0])],
            "tasks_differ": float(np.abs(f[0].astype(int) - f[1].astype(int)).mean()),
            "cameras_differ": float(np.abs(f[0, 0].astype(int) - f[0, 1].astype(int)).mean()),
            # the table top (bright) fills the lower half of an upright agentview
            "agentview_bottom_minus_top": float(f[:, 0, resolution // 2:].mean() - f[:, 0, : resolution // 8].mean())}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m envs.selfcheck")
    p.add_argument("--suites", default="spatial,object,goal,long")
    p.add_argument("--render", action="store_true")
    p.add_argument("--json", action="store_true")
    p.add_argument("--out", default=None, help="also write the JSON here")
    a = p.parse_args(argv)
    res: dict = {"suites": {}}
    for s in [x for x in a.suites.split(",") if x]:
        res["suites"][s] = check_suite(s)
        print(f"selfcheck {s}: {res['suites'][s]}", file=sys.stderr, flush=True)
    res["divergence"] = check_divergence()
    if a.render:
        res["render"] = check_render()
    text = json.dumps(res, indent=2)
    if a.out:
        from cogvla_jax.atomic import write_text
        write_text(a.out, text)
    print(text if a.json else "\n".join(f"{k}: {v}" for k, v in res.items()))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
