"""The diagnostic ladder: rungs that each add one layer of the learning problem, so that a
policy that fails points at the layer that broke.

    cogvla ladder replay --suite spatial --episodes-per-task 10 [--out runs/ladder/replay.json]
    cogvla ladder state --suite spatial --episodes-per-task 50 [--steps N] [--run-dir runs/ladder/state-spatial]

1. **replay** (``replay``): the experts' demonstrations, recorded from training initial states
   exactly as the training data holds them (no-ops dropped), replayed open loop through the
   evaluation loop (``eval.rollout.run_episodes``: reset, LIBERO's wait steps, chunks of 8, the
   suite's max steps, early success) from the states they were recorded in. Success here means
   the demonstrations, the wait steps and the chunk timing agree with the environment; the
   target is at least 98%.

2. **state** (``state``): the state policy (``state-mlp``, ``cogvla_jax/statemlp.py``: an MLP on
   the proprio, every object's pose and the instruction) trained by the trainer, on the loader,
   with the normalization and chunking CogVLA trains with, on the experts' demonstrations from
   training initial states (rendered never: the privileged state is all it reads), then scored
   by the evaluation loop on the held-out evaluation states through ``CheckpointPolicy``. Success
   here means the action path (normalization, gripper, chunk offset, open-loop execution) is
   right; the target is at least 90% on spatial.

Rung 3 (vision) is the ``small`` CogVLA: ``cogvla train --config small`` and ``cogvla eval``.
"""

from __future__ import annotations

import time

import numpy as np

REPLAY_TARGET = 0.98
STATE_TARGET = 0.90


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
    init_ids = init_ids_for(episodes_per_task, seed, split="train", flag="--episodes-per-task")   # checked before the build
    env = make_env(suite, physics=physics, resolution=32)     # nothing is rendered
    tid, iid = episode_grid(range(len(env.tasks)) if tasks is None else list(tasks), init_ids)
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


def state(suite: str, run_dir: str, episodes_per_task: int = 50, eval_episodes_per_task: int = 50,
          sets: dict | None = None, physics: str = "auto", resume: bool = False, batch_size: int | None = None,
          noise: float = 0.0, progress: bool = False, log=None, tasks=None, noise_every: int = 1) -> dict:
    """Rung 2: train ``state-mlp`` (its preset, then ``sets``: ``{"train.steps": "4000"}``) on
    ``episodes_per_task`` expert demonstrations per task from training states into ``run_dir``,
    then score its newest checkpoint on ``eval_episodes_per_task`` evaluation states per task
    (``noise``: DART noise on the experts' executed actions, ``envs.demos.collect_demos``;
    ``tasks``: train on and score only these task indices of the suite, default all)."""
    import jax

    from envs.demos import init_ids_for
    from envs.env import episode_grid, make_env
    from eval.evaluate import auto_nenv
    from eval.policy import CheckpointPolicy
    from eval.report import suite_results
    from eval.rollout import run_episodes
    from train import checkpoint as ckpt_lib
    from train import config as train_config
    from train.data import memory
    from train.trainer import preflight, train

    log = log or (lambda m: None)
    run = train_config.get("state-mlp", dict(sets or {}))
    preflight(run, run_dir, resume)                       # a clash with run_dir fails before any rollout
    init_ids_for(episodes_per_task, 0, split="train", flag="--episodes-per-task")   # both counts, before any rollout
    eval_ids = init_ids_for(eval_episodes_per_task, 0, split="eval", flag="--eval-episodes-per-task")
    t0 = time.perf_counter()
    src = memory.from_rollouts(suite, episodes_per_task, physics=physics, render=False, split="train",
                               batch_size=batch_size, progress=progress, noise=noise, tasks=tasks,
                               noise_every=noise_every)
    t_demos = time.perf_counter() - t0
    log(f"ladder state: {suite}: {src.num_episodes} expert episodes ({src.num_steps} steps) from training states "
        f"in {t_demos:.1f} s; training {run.train.steps} steps at batch {run.train.batch_size}")
    info = {"in_memory": {"suite": suite, "split": "train", "episodes_per_task": episodes_per_task, "tasks": tasks,
                          "episodes": src.num_episodes, "steps": src.num_steps, "privileged": True, "noise": noise,
                          "noise_every": noise_every}}
    summary = train(run, src, run_dir, resume=resume, progress=progress, data_info=info, log=log)
    loaded = ckpt_lib.load(run_dir)
    policy = CheckpointPolicy(loaded)
    env = make_env(suite, physics=physics, resolution=32)    # nothing is rendered
    task_ids = list(range(len(env.tasks))) if tasks is None else sorted(set(tasks))
    tid, iid = episode_grid(task_ids, eval_ids)
    t1 = time.perf_counter()
    ep = run_episodes(env, policy, tid, iid, replan=policy.chunk, batch_size=batch_size or auto_nenv(len(tid)),
                      videos=False, split="eval")
    res = suite_results(suite, env.tasks, ep)
    out = {"rung": "state", "suite": suite, "split": "eval", "physics": env.physics,
           "device": str(jax.devices()[0].device_kind), "config": loaded.config.name, "run_dir": run_dir,
           "step": loaded.step, "train": {k: summary[k] for k in ("steps", "first_loss", "final_loss", "wall_s", "compile_s")},
           "recipe": {"batch_size": run.train.batch_size, "lr": run.train.optim.lr, "steps": run.train.steps,
                      "hidden": run.model.hidden, "depth": run.model.depth, "chunk": run.model.action.chunk},
           "task_ids": task_ids,
           "demonstrations": {"split": "train", "episodes_per_task": episodes_per_task, "episodes": src.num_episodes,
                              "steps": src.num_steps, "noise": noise, "noise_every": noise_every},
           "eval_episodes_per_task": eval_episodes_per_task,
           **{k: res[k] for k in ("success_rate", "ci95", "successes", "episodes", "diverged", "tasks")},
           "target": STATE_TARGET, "met": bool(res["success_rate"] >= STATE_TARGET),
           "wall_s": {"demonstrations": round(t_demos, 2), "training": round(summary["wall_s"], 2),
                      "evaluation": round(time.perf_counter() - t1, 2)}}
    log(f"ladder state: {suite}: {out['successes']}/{out['episodes']} held-out episodes succeed "
        f"({out['success_rate']:.3f}, 95% CI {out['ci95']}); target {STATE_TARGET}")
    return out


def _kept(tid, iid, demos) -> np.ndarray:
    """(attempted,) bool: whether each attempted (task, init) episode's expert succeeded (was kept)."""
    kept = set(zip(demos.task_id.tolist(), demos.init_id.tolist()))
    return np.asarray([p in kept for p in zip(tid.tolist(), iid.tolist())], bool)


def table(res: dict) -> str:
    if res["rung"] == "state":
        lines = [f"ladder state: {res['suite']} ({res['physics']} physics, {res['device']}): {res['config']} step "
                 f"{res['step']}, trained on {res['demonstrations']['episodes']} demonstrations from training states",
                 f"  held-out: {res['successes']}/{res['episodes']} succeed = {res['success_rate']:.3f} "
                 f"(95% CI {res['ci95'][0]:.3f}-{res['ci95'][1]:.3f}); target >= {res['target']}: "
                 f"{'met' if res['met'] else 'MISSED'}"]
        lines += [f"    task {t['index']}: {t['successes']}/{t['episodes']}  {t['instruction']}" for t in res["tasks"]]
        return "\n".join(lines)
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
