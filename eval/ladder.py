"""The diagnostic ladder: rungs that each add one layer of the learning problem, so that a
policy that fails points at the layer that broke.

    cogvla ladder replay --suite spatial --episodes-per-task 10 [--out runs/ladder/replay]

1. **replay** (``replay``): the experts' demonstrations, recorded from training initial states
   exactly as the training data holds them (no-ops dropped), replayed open loop through the
   evaluation loop (``eval.rollout.run_episodes``: reset, LIBERO's wait steps, chunks of 8, the
   suite's max steps, early success) from the states they were recorded in. Success here means
   the demonstrations, the wait steps and the chunk timing agree with the environment; the
   target is at least 98%.

Rung 2 (a policy on privileged state) and rung 3 (vision) are not built yet.
"""

from __future__ import annotations

import time

import numpy as np

REPLAY_TARGET = 0.98


def replay(suite: str, episodes_per_task: int = 10, tasks=None, physics: str = "auto", seed: int = 0,
           chunk: int = 8, batch_size: int | None = None, log=None) -> dict:
    """Rung 1 on ``episodes_per_task`` training states of each task; the report as a dict."""
    import jax

    from envs.demos import collect_demos, init_ids_for
    from envs.env import episode_grid, make_env
    from eval.evaluate import auto_nenv
    from eval.policy import ReplayPolicy
    from eval.report import rate, suite_results
    from eval.rollout import run_episodes

    log = log or (lambda m: None)
    t0 = time.perf_counter()
    env = make_env(suite, physics=physics, resolution=32)     # nothing is rendered
    tid, iid = episode_grid(range(len(env.tasks)) if tasks is None else list(tasks),
                            init_ids_for(episodes_per_task, seed, split="train"))
    demos = collect_demos(env, tid, iid, split="train", batch_size=batch_size, progress=False, render=False)
    t_demos = time.perf_counter() - t0
    log(f"ladder replay: {suite}: {demos.num_episodes} of {len(tid)} expert episodes kept, "
        f"{int(demos.lengths.sum())} steps, in {t_demos:.1f} s; replaying them")
    policy = ReplayPolicy(demos.episode_actions(), chunk=chunk)
    t1 = time.perf_counter()
    nenv = batch_size or auto_nenv(demos.num_episodes)
    ep = run_episodes(env, policy, demos.task_id, demos.init_id, replan=chunk, batch_size=nenv, seed=seed,
                      videos=False, split="train")
    res = suite_results(suite, env.tasks, ep)
    out = {"rung": "replay", "suite": suite, "split": "train", "physics": env.physics,
           "device": str(jax.devices()[0].device_kind), "chunk": chunk, "episodes_per_task": episodes_per_task,
           "seed": seed, "init_ids": sorted(set(int(i) for i in iid)),
           "expert": {**rate(_kept(tid, iid, demos)),
                      "dropped_noops": int(sum(t["noops_dropped"] for t in demos.summary["tasks"]))},
           **{k: res[k] for k in ("success_rate", "ci95", "successes", "episodes", "diverged", "tasks")},
           "target": REPLAY_TARGET, "met": bool(res["success_rate"] >= REPLAY_TARGET),
           "failed": [{"task": int(t), "init": int(i), "steps": int(n)}
                      for t, i, s, n in zip(ep.task_id, ep.init_id, ep.success, ep.length) if not s],
           "wall_s": {"demonstrations": round(t_demos, 2), "replay": round(time.perf_counter() - t1, 2)}}
    log(f"ladder replay: {suite}: {out['successes']}/{out['episodes']} replayed episodes succeed "
        f"({out['success_rate']:.3f}, 95% CI {out['ci95']}); target {REPLAY_TARGET}")
    return out


def _kept(tid, iid, demos) -> np.ndarray:
    """(attempted,) bool: whether each attempted (task, init) episode's expert succeeded (was kept)."""
    kept = set(zip(demos.task_id.tolist(), demos.init_id.tolist()))
    return np.asarray([p in kept for p in zip(tid.tolist(), iid.tolist())], bool)


def table(res: dict) -> str:
    lines = [f"ladder replay: {res['suite']} ({res['physics']} physics, {res['device']}), training initial "
             f"states, chunks of {res['chunk']}",
             f"  expert: {res['expert']['successes']}/{res['expert']['episodes']} episodes kept "
             f"({res['expert']['dropped_noops']} no-op steps dropped)",
             f"  replay: {res['successes']}/{res['episodes']} succeed = {res['success_rate']:.3f} "
             f"(95% CI {res['ci95'][0]:.3f}-{res['ci95'][1]:.3f}); target >= {res['target']}: "
             f"{'met' if res['met'] else 'MISSED'}"]
    for t in res["tasks"]:
        lines.append(f"    task {t['index']}: {t['successes']}/{t['episodes']}  {t['instruction']}")
    if res["failed"]:
        lines.append("  failed (task, init): " + " ".join(f"({f['task']}, {f['init']})" for f in res["failed"]))
    return "\n".join(lines)
