"""Our scripted experts in real LIBERO: their success on LIBERO's init states, and their rollouts
as demonstrations (issue 23, part 3).

    r = expert_success_libero("spatial", tasks=None, episodes_per_task=10, workers=2)
    demos = collect_libero_demos("spatial", episodes_per_task=20, resolution=128, workers=2)
    train.data.rlds.write_demos(demos, "/data/libero_spatial_cogvla")    # OpenVLA's RLDS layout

Each episode runs inside a LIBERO worker process (``eval.libero.Worker.expert``), beside the
sim the expert reads. Episode k of a task on LIBERO's init states follows LIBERO's protocol as
``cogvla eval --sim libero`` does: state k, after the k-th ``env.reset()`` since ``env.seed(0)``
(the fixtures' placement depends on it), then 10 wait steps and the suite's max steps.

Demonstrations never start from those 50 states. They start from layouts that LIBERO's own
placement sampler draws at ``env.reset()``, with numpy's global RNG seeded from a stream that
begins at ``TRAIN_SEED`` (the training split): a policy trained on them can be scored on all 50
evaluation states. The frames are upright (rotated 180 degrees from robosuite's, as OpenVLA's
``modified_libero_rlds`` release stores them); the no-op filter is ``envs.demos.noop_mask``.
"""

from __future__ import annotations

import contextlib
import sys
import time

import numpy as np

from envs.demos import Demos, noop_mask
from envs.tasks import suite_tasks
from eval import libero as L
from eval.libero_expert import unmapped
from eval.report import wilson

TRAIN_SEED = 1_000_000      # numpy seeds of the training layouts: TRAIN_SEED + 1000 * task + episode


def _tasks_of(suites, tasks) -> list[tuple[str, int]]:
    names, per = L.check_args(suites=suites, tasks=tasks, episodes_per_task=1, resolution=L.DEFAULT_RESOLUTION,
                              workers=1)
    return [(s, t) for s in names for t in per[s]]


def _run(jobs, workers: int, resolution: int, record: bool, progress: bool, label: str, pool=None):
    """jobs: [(suite, task, [(init or None, rng or None), ...])], one task's episodes in order on
    one worker -> {(suite, task): [(success, steps, info), ...]}. ``pool``: a LiberoPool to use (at
    the frames' resolution) instead of starting one."""
    out = {}
    total = sum(len(j[2]) for j in jobs)
    done = 0
    t0 = time.perf_counter()
    queue = list(jobs)
    if not jobs:
        return out
    if pool is not None and record and pool.resolution != resolution:
        raise L.LiberoError(f"resolution {resolution}: the pool given renders at {pool.resolution}")
    with (contextlib.nullcontext(pool) if pool is not None else
          L.LiberoPool(min(workers, len(jobs)), resolution)) as pool:
        busy = {}                      # worker -> (job, next episode index)

        def feed(i, job, k):
            """Send worker i episode k of job (a new job when k is 0), or retire it when none is left."""
            if job is None:
                del busy[i]
                return
            suite, task, eps = job
            if k == 0:
                out[(suite, task)] = []
            busy[i] = (job, k)
            init, rng = eps[k]
            if rng is None and k > 0 and init is not None:
                rng = out[(suite, task)][-1][2]["rng_after"]          # LIBERO's reset sequence
            pool.send(i, ("expert", suite, task, init, L.MAX_STEPS[suite], rng, record))

        for i in range(min(pool.n, len(queue))):
            feed(i, queue.pop(0), 0)
        while busy:
            for i in pool.ready(list(busy)):
                _, success, steps, info = pool.recv(i)
                job, k = busy[i]
                out[(job[0], job[1])].append((success, steps, info))
                done += 1
                if progress:
                    print(f"\r{label}: {done}/{total} episodes, {time.perf_counter() - t0:.0f} s", end="",
                          file=sys.stderr, flush=True)
                if k + 1 < len(job[2]):
                    feed(i, job, k + 1)
                else:
                    feed(i, queue.pop(0) if queue else None, 0)
    if progress:
        print(file=sys.stderr)
    return out


def expert_success_libero(suites=("spatial",), tasks=None, episodes_per_task: int = 10, workers: int = 2,
                          progress: bool = True, pool=None) -> dict:
    """Our experts on LIBERO's first ``episodes_per_task`` init states of each task, in LIBERO
    (``pool``: an open ``eval.libero.LiberoPool`` to run in, else one of ``workers`` is started)."""
    if not (isinstance(episodes_per_task, int) and 1 <= episodes_per_task <= L.NUM_INIT_STATES):
        raise L.LiberoError(f"--episodes-per-task: expected an int in 1..{L.NUM_INIT_STATES} (LIBERO has "
                            f"{L.NUM_INIT_STATES} init states per task), got {episodes_per_task!r}")
    pairs = _tasks_of(suites, tasks)
    skipped = {p: kinds for p in pairs if (kinds := unmapped(suite_tasks(p[0])[p[1]].program))}
    runnable = [p for p in pairs if p not in skipped]
    t0 = time.perf_counter()
    jobs = [(s, t, [(k, None) for k in range(episodes_per_task)]) for s, t in runnable]
    runs = _run(jobs, workers, 64, False, progress, "experts in LIBERO", pool)
    result = {"sim": "libero", "episodes_per_task": episodes_per_task, "versions": L.versions(),
              "wall_s": round(time.perf_counter() - t0, 1), "suites": {}}
    for s, t in pairs:
        row = {"index": t, "instruction": suite_tasks(s)[t].instruction}
        if (s, t) in skipped:
            row.update(success=None, not_implemented=skipped[(s, t)])
        else:
            eps = runs[(s, t)]
            k = sum(e[0] for e in eps)
            row.update(success=k / len(eps), successes=k, episodes=len(eps), ci95=list(wilson(k, len(eps))),
                       mean_steps=round(float(np.mean([e[1] for e in eps])), 1),
                       failed=[{"init": i, "prim": e[2]["prim"], "phase": e[2]["phase"], "error": e[2]["error"]}
                               for i, e in enumerate(eps) if not e[0]],
                       # the most contacts and constraint rows a physics step of these episodes had
                       buffer_peaks={"ncon": max(e[2]["ncon_peak"] for e in eps), "nefc": max(e[2]["nefc_peak"] for e in eps)})
        result["suites"].setdefault(s, {"tasks": []})["tasks"].append(row)
    for s, r in result["suites"].items():
        done = [x for x in r["tasks"] if x["success"] is not None]
        k, n = sum(x["successes"] for x in done), sum(x["episodes"] for x in done)
        r.update(successes=k, episodes=n, success=(k / n if n else None), ci95=(list(wilson(k, n)) if n else None),
                 tasks_not_implemented=[x["index"] for x in r["tasks"] if x["success"] is None],
                 buffer_peaks={key: max((x["buffer_peaks"][key] for x in done), default=None) for key in ("ncon", "nefc")})
    return result


def check_mapped(suite: str, tasks=None) -> None:
    """NotImplementedError naming the tasks whose programs use primitives the LIBERO expert lacks."""
    bad = {t: kinds for s, t in _tasks_of((suite,), tasks) if (kinds := unmapped(suite_tasks(s)[t].program))}
    if bad:
        raise NotImplementedError(f"{suite}: the LIBERO expert does not implement the primitives of tasks "
                                  f"{sorted(bad)} yet ({sorted({k for v in bad.values() for k in v})}); pass --tasks")


def collect_libero_demos(suite: str, tasks=None, episodes_per_task: int = 10, resolution: int = 128,
                         workers: int = 2, progress: bool = True, pool=None) -> Demos:
    """Expert episodes in LIBERO from training layouts (``TRAIN_SEED``), kept where they succeed,
    no-ops dropped: ``envs.demos.Demos`` for ``train.data.rlds.write_demos``."""
    if not (isinstance(episodes_per_task, int) and episodes_per_task >= 1):
        raise L.LiberoError(f"--episodes-per-task: expected a positive int, got {episodes_per_task!r}")
    pairs = _tasks_of((suite,), tasks)
    check_mapped(suite, tasks)
    jobs = [(s, t, [(None, np.random.RandomState(TRAIN_SEED + 1000 * t + k).get_state()) for k in range(episodes_per_task)])
            for s, t in pairs]
    runs = _run(jobs, workers, resolution, True, progress, f"{suite}: expert demonstrations in LIBERO", pool)
    tasks_all = suite_tasks(suite)
    eps, summary_tasks = [], []
    for s, t in pairs:
        ok = kept = dropped = 0
        for k, (success, steps, info) in enumerate(runs[(s, t)]):
            if not success:
                continue
            rec = info["record"]
            keep = ~noop_mask(rec["action"])
            ok += 1
            kept += int(keep.sum())
            dropped += int((~keep).sum())
            eps.append((t, k, {key: v[keep] for key, v in rec.items()}))
        summary_tasks.append({"index": t, "instruction": tasks_all[t].instruction, "attempted": len(runs[(s, t)]),
                              "succeeded": ok, "steps": kept, "noops_dropped": dropped})
    lengths = np.asarray([len(e[2]["action"]) for e in eps], np.int64)
    cat = lambda key, shape: (np.concatenate([e[2][key] for e in eps]) if eps else np.zeros(shape))  # noqa: E731
    n = sum(x["attempted"] for x in summary_tasks)
    summary = {"suite": suite, "split": "train", "sim": "libero", "physics": "mujoco (robosuite)", "render": "robosuite",
               "resolution": int(resolution), "noise": 0.0, "train_seed": TRAIN_SEED, "episodes_attempted": n,
               "episodes_kept": len(eps), "steps": int(lengths.sum()), "expert_success": len(eps) / max(n, 1),
               "versions": L.versions(), "tasks": summary_tasks}
    return Demos(suite=suite, split="train", task_id=np.asarray([e[0] for e in eps], np.int32),
                 init_id=np.asarray([e[1] for e in eps], np.int32),
                 instruction=[tasks_all[e[0]].instruction for e in eps], lengths=lengths,
                 state=cat("state", (0, 8)).astype(np.float32), joint_state=cat("joint_state", (0, 7)).astype(np.float32),
                 action=cat("action", (0, 7)).astype(np.float32),
                 frames=cat("frames", (0, 2, resolution, resolution, 3)).astype(np.uint8), summary=summary)
