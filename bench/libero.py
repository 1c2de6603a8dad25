"""Real LIBERO's speed here (eval/libero.py): env build, reset, step and render times, and a
50-episode evaluation of one task.

    python -m bench.libero [--resolutions 224,256] [--suite spatial --task 0] [--episodes 50]
                           [--workers 2] [--skip-eval] [--out bench/results/libero-<device>.json]

Per resolution, in one worker: building the task's env (the first, in a fresh process, and a
second), a reset (``env.reset()`` + ``set_init_state``), a control step without the cameras,
a control step that renders both cameras as LIBERO's env does at every step, and a query's
render (both cameras, what eval/libero.py's workers render once per action chunk).

Then the evaluation the issue targets (at most 15 minutes): ``--episodes`` episodes of one task
with ``--workers`` workers at the last resolution, through ``evaluate_libero``, with a random
8-action-chunk policy that asks for frames (so every query renders, as a camera policy's does)
and never succeeds (so every episode runs the suite's full max steps: the slowest case). The
policy's own inference time is not in it: a model's is added per query. An estimate for
LIBERO's own loop (cameras rendered at every step) is given beside it from the step times.
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import tempfile
import time

import numpy as np

TARGET_MIN = 15.0


def micro(resolution: int, suite: str, task: int, steps: int = 40) -> dict:
    from eval import libero as lib

    t0 = time.perf_counter()
    pool = lib.LiberoPool(1, resolution)
    start_s = time.perf_counter() - t0
    try:
        builds, resets = [], []
        for k, init in enumerate((0, 1, 2)):
            before = pool.timing()[0]
            pool.call(0, ("start", suite, task, init, lib.MAX_STEPS[suite], False))
            after = pool.timing()[0]
            if k == 0:
                builds.append(after["build"] - before["build"])
            resets.append(after["reset"] - before["reset"])
        still = np.zeros((steps, 7))
        still[:, 6] = -1
        # physics only (the cameras gated off)
        b = pool.timing()[0]
        pool.call(0, ("act", still, False))
        a = pool.timing()[0]
        step_ms = 1e3 * (a["step"] - b["step"]) / (a["steps"] - b["steps"])
        # one rendering step per chunk of 8 (the workers' way)
        b = pool.timing()[0]
        for _ in range(steps // 8):
            pool.call(0, ("act", still[:8], True))
        a = pool.timing()[0]
        render_ms = 1e3 * (a["render"] - b["render"]) / max(a["renders"] - b["renders"], 1)
        # both cameras at every step (LIBERO's env as OpenVLA-OFT runs it)
        pool.call(0, ("set", {"render_every_step": True}))
        b = pool.timing()[0]
        pool.call(0, ("act", still[:24], True))
        a = pool.timing()[0]
        cams_ms = 1e3 * (a["step"] - b["step"]) / (a["steps"] - b["steps"])
        pool.call(0, ("set", {"render_every_step": False}))
        # a second env build (another task), in the warm process
        b = pool.timing()[0]
        pool.call(0, ("start", suite, (task + 1) % lib.NUM_TASKS, 0, lib.MAX_STEPS[suite], False))
        a = pool.timing()[0]
        builds.append(a["build"] - b["build"])
    finally:
        pool.close()
    return {"resolution": resolution, "worker_start_s": round(start_s, 2), "env_build_s": [round(x, 2) for x in builds],
            "reset_s_median": round(statistics.median(resets), 2), "step_ms_no_cameras": round(step_ms, 1),
            "step_ms_both_cameras": round(cams_ms, 1), "render_ms_both_cameras": round(render_ms, 1)}


def _camera_random(chunk: int = 8, seed: int = 0):
    """RandomPolicy that asks for frames: a camera policy's rendering cost, a random floor's actions."""
    from eval.policy import RandomPolicy

    class CameraRandom(RandomPolicy):
        needs_frames = True
        name = "random (asks for frames)"

    return CameraRandom(chunk, seed)


def evaluation(suite: str, task: int, episodes: int, workers: int, resolution: int) -> dict:
    from eval import libero as lib

    out = tempfile.mkdtemp(prefix="cogvla-bench-libero-")
    t0 = time.perf_counter()
    res = lib.evaluate_libero(_camera_random(8, 0), suites=(suite,), tasks=[task], episodes_per_task=episodes,
                              resolution=resolution, workers=workers, out=out, progress=sys.stderr.isatty(),
                              videos=False, command="bench.libero")
    wall = time.perf_counter() - t0
    lengths = [e["length"] for e in res["per_episode"]]
    return {"suite": suite, "task": task, "episodes": episodes, "workers": workers, "resolution": resolution,
            "policy": res["policy"]["name"], "successes": res["successes"], "mean_length": float(np.mean(lengths)),
            "wall_s": round(wall, 1), "wall_min": round(wall / 60, 2), "per_episode_s_median":
            round(statistics.median(e["wall_s"] for e in res["per_episode"]), 2),
            "worker_s": res["libero"]["worker_s"], "step_ms": res["libero"]["step_ms"],
            "render_ms": res["libero"]["render_ms"], "policy_s": res["wall_s"]["policy"],
            "target_min": TARGET_MIN, "met": bool(wall / 60 <= TARGET_MIN), "report": out}


def estimate(m: dict, episodes: int, workers: int, steps: int, chunk: int = 8) -> dict:
    """Minutes for ``episodes`` full-length episodes on ``workers`` ideal parallel workers."""
    wait = 10
    ours = m["reset_s_median"] + (wait + steps) * m["step_ms_no_cameras"] / 1e3 \
        + (1 + -(-steps // chunk)) * m["render_ms_both_cameras"] / 1e3
    every = m["reset_s_median"] + (wait + steps) * m["step_ms_both_cameras"] / 1e3
    f = episodes / workers / 60
    return {"render_per_query_min": round(ours * f + m["env_build_s"][0] / 60, 1),
            "render_every_step_min": round(every * f + m["env_build_s"][0] / 60, 1)}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m bench.libero", description=__doc__.split("\n\n")[0])
    ap.add_argument("--resolutions", default="224,256")
    ap.add_argument("--suite", default="spatial")
    ap.add_argument("--task", type=int, default=0)
    ap.add_argument("--episodes", type=int, default=50)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--skip-eval", action="store_true", help="the step and build times only")
    ap.add_argument("--out", default=None)
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args(argv)
    from eval import libero as lib

    why = lib.missing_libero()
    if why:
        print(f"bench.libero: {why}", file=sys.stderr)
        return 2
    try:
        res_list = [int(r) for r in a.resolutions.split(",")]
        suite = lib.check_args(suites=a.suite, tasks=[a.task], episodes_per_task=a.episodes,
                               resolution=res_list[-1], workers=a.workers)[0][0]
    except (ValueError, lib.LiberoError) as e:
        print(f"bench.libero: {e}", file=sys.stderr)
        return 2
    from bench import emit
    from runtime.provenance import commit, device_name, load_average

    load0 = load_average()
    rows = [micro(r, suite, a.task) for r in res_list]
    steps = lib.MAX_STEPS[suite]
    res = {"bench": "libero", "device": device_name(), "cpus": os.cpu_count(), "commit": commit(),
           "command": "python -m bench.libero " + " ".join(argv if argv is not None else sys.argv[1:]),
           "versions": lib.versions(), "mujoco_gl": os.environ.get("MUJOCO_GL", "egl"),
           "suite": suite, "task": a.task, "loadavg_before": load0, "micro": rows,
           "estimate_50_episodes": {str(m["resolution"]): estimate(m, a.episodes, a.workers, steps) for m in rows}}
    if not a.skip_eval:
        res["evaluation"] = evaluation(suite, a.task, a.episodes, a.workers, res_list[-1])
    res["loadavg_after"] = load_average()

    def table(r):
        lines = [f"real LIBERO on {r['device']} ({r['cpus']} CPUs, MUJOCO_GL={r['mujoco_gl']}), commit {r['commit']}, "
                 f"{r['suite']} task {r['task']}, load {r['loadavg_before']} -> {r['loadavg_after']}",
                 "| px | worker start s | env build s (first, warm) | reset s | step ms, no cameras | step ms, both "
                 "cameras | render ms, both cameras | est. min, render per query | est. min, render every step |",
                 "|---|---|---|---|---|---|---|---|---|"]
        for m in r["micro"]:
            e = r["estimate_50_episodes"][str(m["resolution"])]
            lines.append(f"| {m['resolution']} | {m['worker_start_s']} | {' / '.join(map(str, m['env_build_s']))} | "
                         f"{m['reset_s_median']} | {m['step_ms_no_cameras']} | {m['step_ms_both_cameras']} | "
                         f"{m['render_ms_both_cameras']} | {e['render_per_query_min']} | "
                         f"{e['render_every_step_min']} |")
        lines.append(f"estimates: {a.episodes} full-length episodes ({steps} steps + 10 waits), "
                     f"{a.workers} ideal workers")
        if "evaluation" in r:
            ev = r["evaluation"]
            lines.append(f"measured: {ev['episodes']} episodes of {ev['suite']}/{ev['task']} at {ev['resolution']}px, "
                         f"{ev['workers']} workers, {ev['policy']}: {ev['wall_min']} min ({ev['wall_s']} s; "
                         f"mean length {ev['mean_length']}, {ev['successes']} successes); target <= {TARGET_MIN} min: "
                         f"{'met' if ev['met'] else 'missed'}")
        return "\n".join(lines)

    return emit("libero", res, a.out, a.json, table)


if __name__ == "__main__":
    sys.exit(main())
