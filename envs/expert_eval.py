"""Batched expert success: every (task, initial state) of a suite in one closed-loop rollout."""

from __future__ import annotations

import time

import jax
import numpy as np

from envs import tasks as tasks_lib
from envs.env import episode_grid, make_env, padded_batches, rollout_expert_stats


def expert_success(suite: str, episodes_per_task: int = tasks_lib.NUM_INIT_STATES, *, physics: str = "auto",
                   batch_size: int | None = None, tasks: list[int] | None = None, flag: str = "episodes_per_task") -> dict:
    """Roll the expert out on ``episodes_per_task`` initial states of each task; per-task rates.
    ``flag``: how the caller names the count, for the error (a command-line flag)."""
    if not 1 <= episodes_per_task <= tasks_lib.NUM_INIT_STATES:
        raise ValueError(f"{flag}: expected 1..{tasks_lib.NUM_INIT_STATES}, got {episodes_per_task}")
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
    for lo, k, t_ids, i_ids in padded_batches(tid, iid, bs):
        sl = slice(lo, lo + k)
        st, best = rollout_expert_stats(env, t_ids, i_ids)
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
