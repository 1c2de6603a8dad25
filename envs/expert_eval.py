"""Batched expert success: every (task, initial state) of a suite in one closed-loop rollout."""

from __future__ import annotations

import time

import jax
import numpy as np

from envs import tasks as tasks_lib
from envs.env import make_env, rollout_expert


def expert_success(suite: str, episodes_per_task: int = tasks_lib.NUM_INIT_STATES, *, physics: str = "auto",
                   batch_size: int | None = None, tasks: list[int] | None = None) -> dict:
    """Roll the expert out on ``episodes_per_task`` initial states of each task; per-task rates."""
    if not 1 <= episodes_per_task <= tasks_lib.NUM_INIT_STATES:
        raise ValueError(f"episodes_per_task: expected 1..{tasks_lib.NUM_INIT_STATES}, got {episodes_per_task}")
    env = make_env(suite, physics=physics)
    task_list = list(range(len(env.tasks))) if tasks is None else tasks
    tid = np.repeat(np.asarray(task_list, np.int32), episodes_per_task)
    iid = np.tile(np.arange(episodes_per_task, dtype=np.int32), len(task_list))
    n = len(tid)
    bs = n if batch_size is None else batch_size
    solved, diverged, steps = np.zeros(n, bool), np.zeros(n, bool), np.zeros(n, np.int32)
    where = np.zeros((n, 2), np.int32)   # the expert's (primitive, phase) when the episode ended
    goals = np.zeros((n, 0), bool)       # each goal at the last step
    t0 = time.perf_counter()
    for lo in range(0, n, bs):
        sl = slice(lo, min(lo + bs, n))
        t_ids, i_ids = tid[sl], iid[sl]
        if len(t_ids) < bs:  # keep one compiled batch size: pad with repeats, drop them after
            pad = bs - len(t_ids)
            t_ids, i_ids = np.concatenate([t_ids, t_ids[:1].repeat(pad)]), np.concatenate([i_ids, i_ids[:1].repeat(pad)])
        st = rollout_expert(env, t_ids, i_ids)
        k = sl.stop - sl.start
        solved[sl] = np.asarray(st.solved)[:k]
        diverged[sl] = np.asarray(st.diverged)[:k]
        steps[sl] = np.asarray(st.t)[:k]
        where[sl] = np.stack([np.asarray(st.expert.prim), np.asarray(st.expert.phase)], -1)[:k]
        g = np.asarray(env.goal_status(st))[:k]
        goals = np.zeros((n, g.shape[1]), bool) if goals.shape[1] != g.shape[1] else goals
        goals[sl] = g
    wall = time.perf_counter() - t0
    rows = []
    for t in task_list:
        m = tid == t
        rows.append({"suite": suite, "index": int(t), "instruction": env.tasks[t].instruction,
                     "episodes": int(m.sum()), "success": float(solved[m].mean()),
                     "diverged": int(diverged[m].sum()),
                     # for diagnosis: which initial states failed, and where the expert stood then
                     "failed": [{"init": int(i), "prim": int(p), "phase": int(f),
                                 "goals_at_end": [bool(x) for x in gl[:len(env.tasks[t].goals)]]}
                                for i, (p, f), gl in zip(iid[m & ~solved], where[m & ~solved], goals[m & ~solved])]})
    return {"suite": suite, "physics": env.physics, "device": str(jax.devices()[0].device_kind),
            "episodes_per_task": episodes_per_task, "max_steps": env.max_steps, "wall_s": round(wall, 2),
            "success": float(solved.mean()), "diverged": int(diverged.sum()), "tasks": rows}
