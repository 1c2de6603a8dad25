"""Batched expert success: every (task, initial state) of a suite in one closed-loop rollout."""

from __future__ import annotations

import functools
import time

import jax
import jax.numpy as jnp
import numpy as np

from envs import tasks as tasks_lib
from envs.env import Env, episode_grid, make_env, padded_batches, settle

# An expert step is "still" when every arm action is below this (action units, 1 = 5 cm or
# 0.5 rad a step) and the gripper command is unchanged. A still run longer than a gripper wait
# (8 steps) means the expert waits on something that is not in a policy's observation (the
# servos' lag behind the command); learned policies stall there (docs/eval.md, the vision rung).
STILL_ACTION = 0.05


@functools.lru_cache(maxsize=None)
def _rollout_fn(env: Env, T: int, wait_steps: int):
    """jit(state) -> (final state, longest still run per episode before it succeeded (B,))."""
    def run(state):
        state = settle(env, state, wait_steps)
        B = state.t.shape[0]

        def body(c, _):
            s, prev_grip, cur, best = c
            a, s = env._expert_impl(s)
            still = (jnp.abs(a[:, :6]).max(-1) < STILL_ACTION) & (a[:, 6] == prev_grip) & ~s.solved
            cur = jnp.where(still, cur + 1, 0)
            return (env._step_impl(s, a), a[:, 6], cur, jnp.maximum(best, cur)), None

        zeros = jnp.zeros(B, jnp.int32)
        (state, _, _, best), _ = jax.lax.scan(body, (state, jnp.full(B, jnp.nan), zeros, zeros), None, length=T)
        return state, best

    return jax.jit(run)


def expert_success(suite: str, episodes_per_task: int = tasks_lib.NUM_INIT_STATES, *, physics: str = "auto",
                   batch_size: int | None = None, tasks: list[int] | None = None) -> dict:
    """Roll the expert out on ``episodes_per_task`` initial states of each task; per-task rates."""
    if not 1 <= episodes_per_task <= tasks_lib.NUM_INIT_STATES:
        raise ValueError(f"episodes_per_task: expected 1..{tasks_lib.NUM_INIT_STATES}, got {episodes_per_task}")
    env = make_env(suite, physics=physics)
    task_list = list(range(len(env.tasks))) if tasks is None else tasks
    tid, iid = episode_grid(task_list, np.arange(episodes_per_task))
    n = len(tid)
    bs = n if batch_size is None else batch_size
    solved, diverged, steps = np.zeros(n, bool), np.zeros(n, bool), np.zeros(n, np.int32)
    where = np.zeros((n, 2), np.int32)   # the expert's (primitive, phase) when the episode ended
    goals = np.zeros((n, env.goals.kind.shape[1]), bool)   # each goal slot at the last step
    t0 = time.perf_counter()
    still = np.zeros(n, np.int32)   # the longest run of still expert steps per episode
    run = _rollout_fn(env, env.max_steps, tasks_lib.NUM_WAIT_STEPS)
    for lo, k, t_ids, i_ids in padded_batches(tid, iid, bs):
        sl = slice(lo, lo + k)
        st, best = run(env.reset(jax.random.PRNGKey(0), t_ids, i_ids))
        still[sl] = np.asarray(best)[:k]
        solved[sl] = np.asarray(st.solved)[:k]
        diverged[sl] = np.asarray(st.diverged)[:k]
        steps[sl] = np.asarray(st.t)[:k]
        where[sl] = np.stack([np.asarray(st.expert.prim), np.asarray(st.expert.phase)], -1)[:k]
        goals[sl] = np.asarray(env.goal_status(st))[:k]
    wall = time.perf_counter() - t0
    rows = []
    for t in task_list:
        m = tid == t
        rows.append({"suite": suite, "index": int(t), "instruction": env.tasks[t].instruction,
                     "episodes": int(m.sum()), "success": float(solved[m].mean()),
                     "diverged": int(diverged[m].sum()),
                     "longest_still": int(still[m].max()),
                     # for diagnosis: which initial states failed, and where the expert stood then
                     "failed": [{"init": int(i), "prim": int(p), "phase": int(f),
                                 "goals_at_end": [bool(x) for x in gl[:len(env.tasks[t].goals)]]}
                                for i, (p, f), gl in zip(iid[m & ~solved], where[m & ~solved], goals[m & ~solved])]})
    return {"suite": suite, "physics": env.physics, "device": str(jax.devices()[0].device_kind),
            "host_threads": env.host.threads if env.host is not None else None,
            "episodes_per_task": episodes_per_task, "max_steps": env.max_steps, "wall_s": round(wall, 2),
            "success": float(solved.mean()), "diverged": int(diverged.sum()), "tasks": rows}
