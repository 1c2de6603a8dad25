"""``cogvla eval --sim libero-mjx``: a policy on LIBERO's own scenes in MJX-Warp, batched (issue 24).

The protocol of ``--sim libero`` (eval/libero.py: LIBERO's init states, the 10 wait steps of
``DUMMY_ACTION``, chunks run open loop, success checked after every step, the suites' max steps, the
same report), with every episode of a task in one batch: each task's scene is exported once from
LIBERO (``envs.libero.scene.export_task``, cached under ``--scene-cache``) and stepped, observed,
rendered and checked in MJX-Warp (``envs.libero.env.LiberoMjxEnv``). An episode that has ended keeps
stepping with ``DUMMY_ACTION`` until its batch does (its result is fixed when it ends).

One difference from real LIBERO's protocol, which re-samples the fixtures' poses at every
``env.reset()`` (numpy's RNG seeded once per task): every episode here holds the export's fixtures,
those of the first reset after ``env.seed(0)``, which is real LIBERO's first episode of the task.
"""

from __future__ import annotations

import os
import sys
import time

import numpy as np

from envs.libero.real import require_libero, versions


def evaluate_libero_mjx(policy, *, suites=("spatial",), tasks=None, episodes_per_task: int = 50,
                        resolution: int = 128, out: str = "runs/eval-libero-mjx", seed: int = 0,
                        replan: int | None = None, max_steps: int | None = None, videos: bool = True,
                        overwrite: bool = False, command: str | None = None, scene_cache: str | None = None,
                        log=None) -> dict:
    """Evaluate ``policy`` (an ``eval.policy.Policy`` or a factory ``suite -> Policy``) on MJX-LIBERO and
    write results.json, results.md and success.png (and a GIF of each task's first episode) under ``out``."""
    import jax
    import jax.numpy as jnp

    from envs.libero.env import LiberoMjxEnv
    from envs.libero.scene import default_cache, export_task
    from eval.libero import DUMMY_ACTION, MAX_STEPS, NUM_WAIT_STEPS, check_chunk, prepare, protocol, suite_reports
    from eval.policy import PolicyInput
    from eval.report import latency_stats, rate, write_gif, write_report

    log = log or (lambda m: None)
    require_libero()
    t_all = time.perf_counter()
    suites, table, policies, names, init_ids = prepare(policy, suites=suites, tasks=tasks,
                                                       episodes_per_task=episodes_per_task, resolution=resolution,
                                                       workers=1, max_steps=max_steps, replan=replan, out=out,
                                                       overwrite=overwrite, seed=seed)
    cache = scene_cache or default_cache()
    steps = {s: max_steps or MAX_STEPS[s] for s in suites}
    dummy = np.asarray(DUMMY_ACTION, np.float32)
    B = len(init_ids)
    results, latency, vids = [], [], []
    wall = dict(setup=0.0, sim=0.0, render=0.0, policy=0.0, videos=0.0)
    setup = dict(export=0.0, build=0.0)
    for s in suites:
        pol = policies[s]
        n = replan or pol.chunk
        pol.reset(task_ids=np.repeat(np.asarray(table[s]), B), init_ids=np.tile(init_ids, len(table[s])), seed=seed)
        for task in table[s]:
            instruction = names[s][task][1]
            t0 = time.perf_counter()
            scene = export_task(s, task, cache)
            setup["export"] += time.perf_counter() - t0
            t0 = time.perf_counter()
            env = LiberoMjxEnv(scene, resolution=resolution)
            setup["build"] += time.perf_counter() - t0
            t0 = time.perf_counter()
            st = env.reset(init_ids)
            waits = jnp.asarray(np.tile(dummy, (B, 1)))
            for _ in range(NUM_WAIT_STEPS):
                st = env.step(st, waits)
            jax.block_until_ready(st.t)
            wall["sim"] += time.perf_counter() - t0
            done, success = np.zeros(B, bool), np.zeros(B, bool)
            length = np.zeros(B, np.int32)
            frames_log, t = [], 0
            while not done.all():
                t0 = time.perf_counter()
                frames = np.asarray(env.render(st)) if (pol.needs_frames or videos) else None
                wall["render"] += time.perf_counter() - t0
                if videos and frames is not None:
                    frames_log.append(frames[0])
                t0 = time.perf_counter()
                chunk = np.asarray(pol.act(PolicyInput(
                    frames=frames if pol.needs_frames else None, state=np.asarray(env.proprio(st)),
                    instructions=[instruction] * B, task_ids=np.full(B, task), env_state=None)), np.float32)
                dt = time.perf_counter() - t0
                wall["policy"] += dt
                latency.append(dt)
                check_chunk(pol, chunk, B, n)
                t0 = time.perf_counter()
                for j in range(n):
                    act = np.where(done[:, None], dummy, chunk[:, j])
                    st = env.step(st, jnp.asarray(act))
                    t += 1
                    now = np.asarray(env.success(st)) & ~done
                    success |= now
                    length[~done] = t
                    done |= now | (t >= steps[s])
                    if done.all():
                        break
                wall["sim"] += time.perf_counter() - t0
            env.check(st)
            diverged = ~np.isfinite(np.asarray(st.data.qpos)).all(axis=1)      # NaN physics: a failure
            for k, i in enumerate(init_ids):
                results.append(dict(suite=s, task=int(task), init=int(i), success=bool(success[k] & ~diverged[k]),
                                    length=int(length[k]), diverged=bool(diverged[k])))
            if videos and frames_log:
                t0 = time.perf_counter()
                path = os.path.join(out, "videos", f"{s}_task{task:02d}.gif")
                write_gif(path, np.stack(frames_log), f"MJX-LIBERO {s}/{task} init {init_ids[0]} "
                          f"({'success' if success[0] else 'failure'}): {instruction}", fps=4)
                vids.append(os.path.relpath(path, out))
                wall["videos"] += time.perf_counter() - t0
            log(f"libero-mjx {s} task {task}: {int(success.sum())}/{B}")
    res_suites = suite_reports(results, suites, table, names)
    wall["setup"] = setup["export"] + setup["build"]
    wall["total"] = time.perf_counter() - t_all
    described = policies[suites[0]].describe()
    allr = rate(np.asarray([r["success"] for r in results], bool))
    res = {
        "command": command or "eval.libero_mjx.evaluate_libero_mjx(...)", "sim": "libero-mjx",
        "policy": described, "device": str(jax.devices()[0].device_kind), "platform": jax.devices()[0].platform,
        "physics": "MJX-Warp (float32) on LIBERO's exported scenes, robosuite's OSC_POSE in JAX",
        "render": "MJX-Warp ray tracer (envs/libero/render.py)", "resolution": resolution,
        "episodes": len(results),
        "protocol": {**protocol(seed=seed, init_ids=init_ids, table=table, replan=replan or described["chunk"],
                                steps=steps, max_steps=max_steps,
                                frames="agentview + wrist, img[::-1, ::-1], at robosuite's observation substep",
                                fixture_rng="the export's fixtures (env.seed(0), one env.reset()) in every episode"),
                     "scene_cache": cache},
        "success_rate": allr["success_rate"], "ci95": allr["ci95"], "successes": allr["successes"],
        "diverged": int(sum(r["diverged"] for r in results)),
        "suites": res_suites, "policy_latency": latency_stats(latency, B),
        "wall_s": {k: round(v, 2) for k, v in wall.items()}, "libero": {"versions": versions(), "setup_s": {k: round(v, 2) for k, v in setup.items()}},
        "videos": vids, "per_episode": results,
    }
    res["files"] = write_report(res, out)
    return res


def main(argv=None, prog: str = "python -m eval.libero_mjx") -> int:
    """eval/libero.py's command line (its parser and policies) with ``--sim libero-mjx``."""
    from eval import libero

    argv = list(sys.argv[1:] if argv is None else argv)
    return libero.main(["--sim", "libero-mjx", *argv], prog=prog, evaluate_mjx=evaluate_libero_mjx)


if __name__ == "__main__":
    sys.exit(main())
