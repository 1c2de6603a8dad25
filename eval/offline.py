"""A checkpoint's teacher-forced L1 on expert demonstrations from chosen initial states: the offline
half of telling memorization from a closed-loop failure.

    python -m eval.offline --ckpt checkpoints/small-spatial --suite spatial --split train \
        --states 0:10 --states 50:60 --out runs/offline.json

Each ``--states A:B`` group rolls the suite's experts out from initial states A..B-1 of ``--split``
(the training stream by default: a run trained on its first N states saw 0..N-1 and not N..), and
scores every chunk start that the trainer samples (every N-th with ``--every N``) of the
successful episodes with the training loss (the L1 on normalized actions, the whole chunk),
preprocessed as the policy sees frames at evaluation: no augmentation, the center crop where the
run trained with the random crop. A policy that memorizes shows a lower
loss on the states it was trained from than on the others; a policy whose loss is the same on
both but that fails in closed loop fails there, not in what it learned. The loss is reported per
group, per task and per action dimension.
"""

from __future__ import annotations

import argparse
import json
import sys
import time

import numpy as np


class OfflineError(ValueError):
    """A bad argument; the message names it."""


def parse_states(text: str, n_states: int) -> tuple[int, int]:
    """'A:B' -> (A, B) with 0 <= A < B <= n_states."""
    try:
        a, b = (int(x) for x in text.split(":"))
    except ValueError:
        raise OfflineError(f"--states expects A:B (initial states A..B-1), got {text!r}") from None
    if not 0 <= a < b <= n_states:
        raise OfflineError(f"--states {text}: expected 0 <= A < B <= {n_states} (the split's states per task)")
    return a, b


def demo_loss(loaded, store, task_of_episode: np.ndarray, batch_size: int = 64, every: int = 1) -> dict:
    """The mean L1 on normalized actions over every ``every``-th chunk start of ``store`` (an
    Episodes store), overall, per task and per action dimension, with the checkpoint's statistics."""
    import jax
    import jax.numpy as jnp

    from cogvla_jax import models
    from cogvla_jax.tokenizer import load_tokenizer
    from train.data.loader import Loader, LoaderConfig

    cfg = loaded.config
    lcfg = LoaderConfig.for_model(cfg, batch_size, augment=False, center_crop=loaded.augment_crop, shuffle=False)
    loader = Loader(store, lcfg, load_tokenizer(cfg.tokenizer, loaded.path), statistics=loaded.statistics)
    apply = models.make_apply(cfg)
    err_fn = jax.jit(lambda p, obs, a: jnp.abs(apply(p, obs).astype(jnp.float32) - a.astype(jnp.float32)).mean(axis=1))
    starts = np.asarray(loader.starts[0])[::every]     # the chunk starts the trainer samples from
    n = len(starts)
    errs = np.empty((n, cfg.action.dim), np.float32)
    for s in range(0, n, batch_size):
        idx = starts[s: s + batch_size]
        full = np.concatenate([idx, np.repeat(idx[-1:], batch_size - len(idx))])    # one shape: one compile
        b = loader.make_batch(np.zeros(batch_size, np.int64), full, 0)
        errs[s: s + len(idx)] = np.asarray(err_fn(loaded.params, b.observation, b.actions.values))[: len(idx)]
    task = np.asarray(task_of_episode)[store.episode_of_step()[starts]]
    per_task = {int(t): {"l1": float(errs[task == t].mean()), "steps": int((task == t).sum())} for t in np.unique(task)}
    return {"l1": float(errs.mean()), "l1_per_dim": errs.mean(0).round(5).tolist(), "steps": n,
            "episodes": int(len(store.lengths)), "tasks": per_task}


def run(ckpt: str, suite: str, groups: list[tuple[int, int]], split: str = "train", tasks=None, step=None,
        weights: str = "auto", physics: str = "auto", batch_size: int = 64, every: int = 1, log=print) -> dict:
    from envs.demos import collect_demos
    from envs.env import episode_grid, make_env
    from train.checkpoint import load
    from train.data import memory

    t0 = time.perf_counter()
    loaded = load(ckpt, step=step, weights=weights)
    res = (loaded.data or {}).get("in_memory", {}).get("resolution") or loaded.config.image_size
    env = make_env(suite, physics=physics, resolution=res)
    task_ids = list(range(len(env.tasks))) if tasks is None else list(tasks)
    out = {"ckpt": loaded.path, "step": loaded.step, "weights": loaded.weights, "suite": suite, "split": split,
           "physics": env.physics, "resolution": res, "every": every, "trained_on": loaded.data, "groups": []}
    for a, b in groups:
        tid, iid = episode_grid(task_ids, np.arange(a, b, dtype=np.int32))
        demos = collect_demos(env, tid, iid, split=split, progress=False)
        store = memory.from_demos(demos, name=f"cogvla_{suite}", device=False)
        r = demo_loss(loaded, store, demos.task_id, batch_size, every)
        r.update(states=[a, b], expert_kept=int(demos.num_episodes), expert_tried=int(len(tid)))
        log(f"states {a}..{b - 1} of {split}: L1 {r['l1']:.4f} over {r['steps']} steps of {r['episodes']} episodes; "
            f"per task " + ", ".join(f"{t}: {v['l1']:.4f}" for t, v in r["tasks"].items()))
        out["groups"].append(r)
    import jax

    out.update(device=jax.devices()[0].device_kind, platform=jax.devices()[0].platform,
               wall_s=round(time.perf_counter() - t0, 1))
    return out


def main(argv=None) -> int:
    from envs.initstates import num_states

    p = argparse.ArgumentParser(prog="python -m eval.offline", description=__doc__.split("\n\n")[0])
    p.add_argument("--ckpt", required=True)
    p.add_argument("--suite", required=True, choices=["spatial", "object", "goal", "long"])
    p.add_argument("--split", default="train", choices=["train", "eval"])
    p.add_argument("--states", action="append", required=True, metavar="A:B", help="initial states A..B-1 (repeat)")
    p.add_argument("--tasks", default=None, help="comma-separated task indices (default: all)")
    p.add_argument("--step", type=int, default=None)
    p.add_argument("--weights", default="auto", choices=["auto", "ema", "raw"])
    p.add_argument("--physics", default="auto", choices=["auto", "jax", "warp", "mujoco"])
    p.add_argument("--every", type=int, default=1, help="score every N-th chunk start (neighbours are alike; a CPU is slow)")
    p.add_argument("--out", default=None, help="write the JSON here (atomically)")
    a = p.parse_args(argv)
    try:
        groups = [parse_states(s, num_states(a.split)) for s in a.states]
        tasks = None if a.tasks is None else [int(x) for x in a.tasks.split(",") if x]
        if a.every < 1:
            raise OfflineError(f"--every expects a positive int, got {a.every}")
        if tasks is not None and not all(0 <= t < 10 for t in tasks):
            raise OfflineError(f"--tasks expects indices in 0..9, got {a.tasks!r}")
    except (OfflineError, ValueError) as e:
        print(f"python -m eval.offline: {e}", file=sys.stderr)
        return 2
    r = run(a.ckpt, a.suite, groups, a.split, tasks, a.step, a.weights, a.physics, every=a.every,
            log=lambda m: print(m, file=sys.stderr))
    r["command"] = "python -m eval.offline " + " ".join(sys.argv[1:] if argv is None else argv)
    if a.out:
        from runtime.atomic import write_json

        write_json(a.out, r)
    print(json.dumps({k: v for k, v in r.items() if k != "groups"} | {"l1": [g["l1"] for g in r["groups"]]}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
