"""Evaluation over several devices: ``cogvla eval ... --devices N``.

The episodes' (suite, task) units are cut, in suite order, into N contiguous shards of about equal
cost (episodes x the suite's max steps), so a shard holds whole tasks and builds as few suites as it
can. Each shard is one process (``python -m eval.multi SPEC.json``) pinned to one GPU through
``CUDA_VISIBLE_DEVICES``, with its own simulator, renderer and policy on that device. The parent
never starts a JAX backend, which would take memory on every GPU. The shards' reports land in
``OUT/shard<i>/``, and one report over all episodes in ``OUT``. Every episode keeps its seeded
initial state, so the set of episodes is the one a single process would run.
"""

from __future__ import annotations

import dataclasses
import json
import os
import subprocess
import sys
import time

import numpy as np

from envs import tasks as tasks_lib
from eval.evaluate import EvalConfig, EvalError, _overall, preflight, tasks_for


def plan(cfg: EvalConfig, n: int) -> list[dict[str, list[int]]]:
    """Up to ``n`` shards, each {suite: task indices}: the units in order, cut near each multiple of
    total cost / n."""
    if n < 1:
        raise EvalError(f"--devices: expected a positive int; got {n!r}")
    units = [(s, t) for s in cfg.suites for t in tasks_for(cfg, s)]
    cost = {u: cfg.max_steps or tasks_lib.MAX_STEPS[u[0]] for u in units}
    total, run, shards = sum(cost.values()), 0.0, [{}]
    for u in units:
        # a new shard where this unit would end nearer past the boundary than the last one ended before it
        if run + cost[u] / 2 > len(shards) * total / n and shards[-1] and len(shards) < n:
            shards.append({})
        shards[-1].setdefault(u[0], []).append(u[1])
        run += cost[u]
    return shards


def gpu_ids() -> list[str] | None:
    """The visible NVIDIA GPUs' ids (CUDA_VISIBLE_DEVICES, else ``nvidia-smi -L``); None without any."""
    vis = os.environ.get("CUDA_VISIBLE_DEVICES")
    if vis is not None:
        ids = [x for x in vis.split(",") if x.strip()]
        return ids or None
    try:
        out = subprocess.run(["nvidia-smi", "-L"], capture_output=True, text=True, timeout=30).stdout
    except (OSError, subprocess.SubprocessError):
        return None
    n = sum(line.startswith("GPU ") for line in out.splitlines())
    return [str(i) for i in range(n)] or None


def evaluate_sharded(cfg: EvalConfig, devices: int, *, command: str | None = None, log=None,
                     python: str = sys.executable) -> dict:
    """Run the shards at once, one per device, wait for all, and write the merged report."""
    from eval.report import write_report
    from runtime.atomic import write_json

    log = log or (lambda m: None)
    preflight(cfg)
    shards = plan(cfg, devices)
    gpus = gpu_ids()
    if gpus is not None and len(shards) > len(gpus):
        raise EvalError(f"--devices {devices}: only {len(gpus)} GPU(s) visible ({','.join(gpus)})")
    t0 = time.perf_counter()
    os.makedirs(cfg.out, exist_ok=True)
    procs = []
    for i, tasks in enumerate(shards):
        sub = dataclasses.replace(cfg, suites=tuple(tasks), tasks=tasks, out=os.path.join(cfg.out, f"shard{i}"))
        spec = os.path.join(cfg.out, f"shard{i}.json")
        write_json(spec, {"config": dataclasses.asdict(sub), "command": command})
        env = dict(os.environ)
        if gpus is not None:
            env["CUDA_VISIBLE_DEVICES"] = gpus[i]
        logf = open(os.path.join(cfg.out, f"shard{i}.log"), "w")
        log(f"cogvla eval: shard {i} on {'GPU ' + gpus[i] if gpus else 'the CPU'}: "
            + ", ".join(f"{s} tasks {v[0]}-{v[-1]}" for s, v in tasks.items()))
        procs.append((subprocess.Popen([python, "-m", "eval.multi", spec], env=env, stdout=logf,
                                       stderr=subprocess.STDOUT), logf))
    failed = []
    for i, (p, logf) in enumerate(procs):
        if p.wait() != 0:
            failed.append(f"shard {i} (exit {p.returncode}; log {logf.name})")
        logf.close()
    if failed:
        raise EvalError("evaluation shards failed: " + "; ".join(failed))
    parts = []
    for i in range(len(shards)):
        with open(os.path.join(cfg.out, f"shard{i}", "results.json")) as f:
            parts.append(json.load(f))
    res = merge(parts, cfg, command=command, wall_total=time.perf_counter() - t0,
                devices=gpus[:len(shards)] if gpus else None)
    res["files"] = write_report(res, cfg.out)
    return res


def merge(parts: list[dict], cfg: EvalConfig, *, command: str | None, wall_total: float, devices=None) -> dict:
    """One report from the shards' results: rates recomputed over all episodes; the time components
    summed over shards (device-seconds), ``total`` the wall time of the whole run."""
    from eval.report import suite_results

    order = {s: i for i, s in enumerate(cfg.suites)}
    init_pos = {int(x): i for i, x in enumerate(parts[0]["protocol"]["init_ids"])}
    episodes = sorted((e for p in parts for e in p["per_episode"]),
                      key=lambda e: (order[e["suite"]], e["task"], init_pos[e["init"]]))
    suites = {}
    for s in cfg.suites:
        eps = [e for e in episodes if e["suite"] == s]
        ep = _Episodes(np.asarray([e["task"] for e in eps]), np.asarray([e["success"] for e in eps], bool),
                       np.asarray([e["length"] for e in eps]), np.asarray([e["diverged"] for e in eps], bool))
        suites[s] = suite_results(s, tasks_lib.suite_tasks(s), ep)
    lat = [p["policy_latency"] for p in parts]
    worst = lambda k: max((x[k] for x in lat if x.get(k) is not None), default=None)
    first = parts[0]
    wall = {k: round(sum(p["wall_s"][k] for p in parts), 2) for k in ("sim", "render", "policy", "videos", "setup")}
    return {
        "command": command or "eval.multi.evaluate_sharded(...)",
        "policy": first["policy"], "device": f"{len(parts)} x {first['device']}", "platform": first["platform"],
        "physics": first["physics"], "render": first["render"], "resolution": first["resolution"],
        "episodes": len(episodes),
        "protocol": {**first["protocol"], "tasks": {s: tasks_for(cfg, s) for s in cfg.suites},
                     "max_steps": {s: cfg.max_steps or tasks_lib.MAX_STEPS[s] for s in cfg.suites}},
        **_overall(episodes), "suites": suites,
        # the slowest shard's query times (each shard queries its own policy copy on its own device)
        "policy_latency": {"queries": sum(x["queries"] for x in lat), "batch": worst("batch"),
                           "first_ms": worst("first_ms"), "median_ms": worst("median_ms"), "p90_ms": worst("p90_ms"),
                           "median_ms_per_episode": worst("median_ms_per_episode")},
        "wall_s": {**wall, "total": round(wall_total, 2)},
        "shards": [{"device": None if devices is None else devices[i], "tasks": p["protocol"]["tasks"],
                    "episodes": p["episodes"], "wall_s": p["wall_s"], "policy_latency": p["policy_latency"]}
                   for i, p in enumerate(parts)],
        "videos": [os.path.join(f"shard{i}", v) for i, p in enumerate(parts) for v in p["videos"]],
        "per_episode": episodes,
    }


@dataclasses.dataclass
class _Episodes:
    """The fields of ``eval.rollout.Episodes`` that ``suite_results`` reads."""

    task_id: np.ndarray
    success: np.ndarray
    length: np.ndarray
    diverged: np.ndarray


def _worker(spec_path: str) -> int:
    """One shard: the evaluation of its config, in this process, on its one visible device."""
    from eval.evaluate import evaluate
    from runtime import xla_flags
    from runtime.compile_cache import use_compile_cache

    xla_flags.apply()       # before this process starts a backend, as the import of cogvla_jax did here
    use_compile_cache()
    with open(spec_path) as f:
        spec = json.load(f)
    c = spec["config"]
    c["suites"] = tuple(c["suites"])
    cfg = EvalConfig(**c)
    evaluate(cfg, command=spec.get("command"), log=lambda m: print(m, file=sys.stderr, flush=True))
    return 0


if __name__ == "__main__":
    raise SystemExit(_worker(sys.argv[1]))
