"""End-to-end checks of the suites, run in one process and reported as JSON.

    python -m envs.selfcheck [--suites spatial,object,goal,long] [--physics auto] [--render]
                             [--equivalence] [--json]

For each suite it builds the model, resets a batch of two episodes, rolls the scripted expert out
closed-loop for the suite's max steps (after LIBERO's 10 wait steps) and records success, and it
checks that a NaN in one environment marks only that one diverged. With ``--render`` it renders
both cameras of two tasks; with ``--equivalence`` it replays the same actions under C MuJoCo and
MJX-Warp (on Warp's CPU device without a GPU) and reports how far the trajectories drift apart
(``check_equivalence``; ``reference="jax"`` compares with MJX-JAX). The test suite's
background check (eval/selfcheck.py) calls these functions.
"""

from __future__ import annotations

import argparse
import functools
import json
import sys
import time

import jax
import jax.numpy as jnp
import numpy as np

# Two representative tasks per suite for the CPU sample (all 40 run on the GPU).
SAMPLE = {"spatial": (0, 3), "object": (0, 6), "goal": (0, 8), "long": (3, 5)}


def check_suite(suite: str, tasks=None, physics: str = "auto") -> dict:
    from envs.env import make_env, rollout_expert

    t0 = time.perf_counter()
    env = make_env(suite, physics=physics)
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


def check_divergence(suite: str = "spatial", env=None, step=None, physics: str = "auto", value=float("nan")) -> dict:
    """Poison env 0's velocities with ``value`` (NaN, or a finite blow-up such as 1e12): it must be
    marked diverged and frozen; env 1 runs on. ``env`` and ``step(state, action) -> state`` default
    to the suite's Env and ``env.step``."""
    from envs.env import make_env

    env = env or make_env(suite, physics=physics)
    step = step or env.step
    tids = np.asarray(SAMPLE[suite], np.int32)
    st = env.reset(jax.random.PRNGKey(0), tids, np.zeros(2, np.int32))
    st = st.replace(data=st.data.replace(qvel=st.data.qvel.at[0].set(value)))
    q0 = np.asarray(st.data.qpos)
    act = jnp.zeros((2, 7), jnp.float32).at[:, 0].set(0.5)
    st = step(st, act)
    return {"diverged": np.asarray(st.diverged).tolist(), "finite": bool(np.isfinite(np.asarray(st.data.qpos)).all()),
            "env0_frozen": bool(np.allclose(np.asarray(st.data.qpos)[0], q0[0])),
            "env1_moved": bool(not np.allclose(np.asarray(st.data.qpos)[1], q0[1])),
            "success": np.asarray(env.success(st)).tolist()}


def check_render(suite: str = "object", resolution: int = 64, env=None) -> dict:
    from envs.env import make_env

    env = env or make_env(suite, resolution=resolution)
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


EQUIV_STEPS = 50


def replay(env, task_ids, init_ids, actions) -> dict:
    """Open-loop replay of (T, B, 7) ``actions`` from evaluation initial states ``init_ids``, after
    LIBERO's wait steps (``WAIT_ACTION`` rows in front, in the same scan, so one compilation
    serves both); per control step (T, B, ...) host arrays: ``eef`` position, ``objects`` (every
    body with a free joint: (T, B, nfree, 3)) and ``diverged``."""
    from envs.env import WAIT_ACTION
    from envs.tasks import NUM_WAIT_STEPS

    fn = _replay_fn(env, tuple(_free_bodies(env)))
    st = env.reset(jax.random.PRNGKey(0), task_ids, init_ids)
    wait = np.broadcast_to(np.asarray(WAIT_ACTION, np.float32), (NUM_WAIT_STEPS, len(task_ids), 7))
    out = fn(st, jnp.asarray(np.concatenate([wait, np.asarray(actions, np.float32)])))
    return {k: np.asarray(v)[NUM_WAIT_STEPS:] for k, v in out.items()}


def _free_bodies(env) -> list[int]:
    import mujoco
    m = env.model
    return [int(m.jnt_bodyid[j]) for j in range(m.njnt) if m.jnt_type[j] == mujoco.mjtJoint.mjJNT_FREE]


@functools.lru_cache(maxsize=None)
def _replay_fn(env, free: tuple[int, ...]):
    idx = jnp.asarray(free, jnp.int32)

    def run(state, actions):
        def body(s, a):
            s = env._step_impl(s, a)
            return s, {"eef": env.proprio(s)[:, :3], "objects": s.data.xpos[:, idx], "diverged": s.diverged}
        return jax.lax.scan(body, state, actions)[1]

    return jax.jit(run)


def check_equivalence(suite: str = "spatial", tasks=None, steps: int = EQUIV_STEPS, reference: str = "warp",
                      other: str = "mujoco") -> dict:
    """The same actions from the same initial states under two physics backends.

    The actions are the scripted expert's, recorded closed loop under ``other`` for ``steps``
    control steps after the wait steps (so they reach, descend and close the gripper: free motion
    and first contacts), then replayed open loop under both. Reports, per control step, the largest
    distance between the two end-effector positions and between the two positions of any free
    object (m), and the finals."""
    from envs.demos import record_expert
    from envs.env import make_env

    tids = np.asarray(tasks or SAMPLE[suite], np.int32)
    iids = np.zeros(len(tids), np.int32)
    t0 = time.perf_counter()
    env_o, env_r = make_env(suite, physics=other), make_env(suite, physics=reference)
    actions = record_expert(env_o, tids, iids, num_steps=steps, split="eval")["action"]   # replay() resets to eval states
    a, b = replay(env_o, tids, iids, actions), replay(env_r, tids, iids, actions)
    eef = np.linalg.norm(a["eef"] - b["eef"], axis=-1).max(-1)                  # (T,)
    obj = np.linalg.norm(a["objects"] - b["objects"], axis=-1).max((-1, -2))    # (T,)
    moved = np.linalg.norm(a["objects"] - a["objects"][:1], axis=-1).max((-1, -2))
    return {"suite": suite, "tasks": tids.tolist(), "init_ids": iids.tolist(), "steps": int(steps),
            "backends": [other, reference], "eef_dev_m": np.round(eef, 5).tolist(),
            "object_dev_m": np.round(obj, 5).tolist(), "max_eef_dev_m": float(eef.max()),
            "max_object_dev_m": float(obj.max()), "max_object_moved_m": float(moved.max()),
            "eef_travel_m": float(np.linalg.norm(a["eef"][-1] - a["eef"][0], axis=-1).max()),
            "diverged": bool(a["diverged"].any() or b["diverged"].any()),
            "wall_s": round(time.perf_counter() - t0, 1)}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m envs.selfcheck")
    p.add_argument("--suites", default="spatial,object,goal,long")
    p.add_argument("--physics", default="auto")
    p.add_argument("--render", action="store_true")
    p.add_argument("--equivalence", action="store_true", help="C MuJoCo against MJX-Warp on each suite's sample")
    p.add_argument("--json", action="store_true")
    p.add_argument("--out", default=None, help="also write the JSON here")
    a = p.parse_args(argv)
    res: dict = {"suites": {}}
    for s in [x for x in a.suites.split(",") if x]:
        res["suites"][s] = check_suite(s, physics=a.physics)
        print(f"selfcheck {s}: {res['suites'][s]}", file=sys.stderr, flush=True)
        if a.equivalence:
            res.setdefault("equivalence", {})[s] = check_equivalence(s, reference="warp")
            print(f"equivalence {s}: {res['equivalence'][s]}", file=sys.stderr, flush=True)
    res["divergence"] = check_divergence(physics=a.physics)
    if a.render:
        res["render"] = check_render()
    text = json.dumps(res, indent=2)
    if a.out:
        from runtime.atomic import write_text
        write_text(a.out, text)
    print(text if a.json else "\n".join(f"{k}: {v}" for k, v in res.items()))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
