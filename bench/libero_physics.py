"""MJX-LIBERO's physics against real LIBERO's: the same actions from the same init state (issue 24).

    python -m bench.libero_physics [--suites spatial,object,goal,long] [--tasks 0,1] [--inits 0:10]
                                   [--steps 100] [--cache DIR] [--json] [--out PATH]

For each task, LIBERO's own env (``scene.build_env``, the physics and controller of the
OffScreenRenderEnv our evaluation uses) is exported (``scene.export_task``), then for each init state
our scripted expert (``eval.libero_expert``) runs in it after LIBERO's 10 wait steps, for ``--steps``
policy steps or until LIBERO reports success, recording every action, the end effector's position
and every free object's position. LIBERO re-samples its fixtures' poses at every ``env.reset()``, so
the export's fixture poses are written into the live model after each reset, before
``set_init_state``: both worlds hold the same scene. The recorded actions are then replayed in
MJX-Warp (``MjxStepper``), all of a task's init states in one batch, and the two trajectories
compared step by step.

Per episode: the largest end-effector distance and the largest distance of any free object over the
compared steps (the waits included), and whether both stay within the issue's targets (end effector
1 cm, objects 2 cm over 100 control steps). For scale, the same actions are also replayed in C
MuJoCo float64 (``scene.CStepper``, which matches LIBERO's env.step to ~1e-10 m before contact;
``--no-c-reference`` skips it): contact carries even that simulation mm away from LIBERO.

Prints a table per task and writes JSON (atomically, default
``bench/results/libero-physics-<device>.json``) with the device, the commit and per-episode rows.
Needs the ``libero`` extra.
"""

from __future__ import annotations

import argparse
import sys
import time

import numpy as np

from bench import emit
from runtime.provenance import commit, device_name

EE_TOL, OBJ_TOL = 0.01, 0.02          # the targets, metres
GRACE = 10                             # wait actions replayed after the longest episode ends


def _place_fixtures(env, ts) -> None:
    """The export's fixture poses written into the live model (LIBERO's reset re-samples them)."""
    m = env.sim.model._model
    for f in ts.fixtures:
        b = m.body(f.body).id
        m.body_pos[b], m.body_quat[b] = f.pos, f.quat


def _positions(m, d, site: int, free: list[int]) -> tuple[np.ndarray, np.ndarray]:
    return np.array(d.site_xpos[site]), np.array(d.xpos[free])


def record_libero(suite: str, task: int, inits, steps: int, cache) -> dict:
    """Our expert in live LIBERO from each init state: actions (N, T, 7) padded with the wait action
    after an episode ends, the positions after each step, each episode's length and success."""
    from envs.libero import scene
    from eval.libero import DUMMY_ACTION, NUM_WAIT_STEPS
    from eval.libero_expert import LiberoExpert

    env = scene.build_env(suite, task)
    try:
        ts = scene.export_task(suite, task, cache, env=env)
        m0 = env.sim.model._model
        site, free = ts.arm.eef_site_id, [m0.body(b).id for b in ts.free_bodies]
        T = NUM_WAIT_STEPS + steps
        acts = np.tile(np.asarray(DUMMY_ACTION), (len(inits), T + GRACE, 1))
        ee, obj = np.zeros((len(inits), T, 3)), np.zeros((len(inits), T, len(free), 3))
        length, success, wall = np.zeros(len(inits), int), np.zeros(len(inits), bool), []
        for n, i in enumerate(inits):
            t0 = time.perf_counter()
            env.reset()
            _place_fixtures(env, ts)
            env.set_init_state(ts.init_states[i])
            ex = None
            for t in range(T):
                if t == NUM_WAIT_STEPS:          # as eval.libero's Worker.expert: the expert starts after the waits
                    ex = LiberoExpert(env, suite, task)
                    ex.reset()
                a = np.asarray(DUMMY_ACTION) if ex is None else ex.act()
                acts[n, t] = a
                _, _, done, _ = env.step(list(map(float, a)))
                m, d = env.sim.model._model, env.sim.data._data
                ee[n, t], obj[n, t] = _positions(m, d, site, free)
                length[n] = t + 1
                if done:
                    success[n] = True
                    break
            wall.append(time.perf_counter() - t0)
    finally:
        env.close()
    T = int(length.max())                       # the longest episode: shorter ones go on with the wait action
    acts, ee, obj = acts[:, :T + GRACE], ee[:, :T], obj[:, :T]
    return dict(scene=ts, actions=acts, ee=ee, obj=obj, length=length, success=success,
                libero_s=float(np.sum(wall)))


def replay_mjx(ts, inits, actions: np.ndarray) -> dict:
    """The recorded actions replayed in MJX-Warp, all episodes in one batch."""
    import jax
    import jax.numpy as jnp

    from envs.libero.env import LiberoMjxEnv
    from eval.libero import NUM_WAIT_STEPS

    env = LiberoMjxEnv(ts)
    site, free = ts.arm.eef_site_id, [env.model.body(b).id for b in ts.free_bodies]
    N, T, _ = actions.shape
    t0 = time.perf_counter()
    state = env.reset(np.asarray(inits))
    ee, obj = np.zeros((N, T, 3)), np.zeros((N, T, len(free), 3))      # T: the actions with the grace steps
    solved = np.zeros(N, int)                   # the first step after which LIBERO's check holds, 0: never
    first = None
    for t in range(T):
        state = env.step(state, jnp.asarray(actions[:, t], jnp.float32))
        env.check(state)
        d = state.data
        ee[:, t], obj[:, t] = np.asarray(d.site_xpos[:, site]), np.asarray(d.xpos[:, free])
        now = np.asarray(env.success(state)) & (solved == 0) & (t >= NUM_WAIT_STEPS)
        solved[now] = t + 1
        if first is None:
            jax.block_until_ready(d.qpos)
            first = time.perf_counter() - t0
    return dict(ee=ee, obj=obj, solved=solved, mjx_s=time.perf_counter() - t0, first_step_s=first)


def replay_c(ts, inits, actions: np.ndarray) -> dict:
    """The same replay in C MuJoCo float64 (``scene.CStepper``, LIBERO's env.step to ~1e-10 m before
    contact): how far contact alone carries two near-identical simulations apart."""
    from envs.libero.scene import CStepper

    cs = CStepper(ts)
    site, free = ts.arm.eef_site_id, [cs.model.body(b).id for b in ts.free_bodies]
    N, T, _ = actions.shape
    ee, obj = np.zeros((N, T, 3)), np.zeros((N, T, len(free), 3))
    t0 = time.perf_counter()
    for n, i in enumerate(inits):
        c = cs.reset(int(i))
        for t in range(T):
            c = cs.step(c, actions[n, t])
            ee[n, t], obj[n, t] = _positions(cs.model, cs.data, site, free)
    return dict(ee=ee, obj=obj, c_s=time.perf_counter() - t0)


def _errors(rec: dict, rep: dict, n: int, L: int):
    e = np.linalg.norm(rec["ee"][n, :L] - rep["ee"][n, :L], axis=-1)               # (L,)
    o = np.linalg.norm(rec["obj"][n, :L] - rep["obj"][n, :L], axis=-1)             # (L, nfree)
    return e, o, (o.max(axis=1) if o.size else np.zeros(L))


def compare(rec: dict, rep: dict, inits, ref: dict | None = None) -> list[dict]:
    names = rec["scene"].free_bodies
    rows = []
    for n, i in enumerate(inits):
        L = int(rec["length"][n])
        e, o, o_step = _errors(rec, rep, n, L)
        bad = np.flatnonzero((e > EE_TOL) | (o_step > OBJ_TOL))
        worst = np.unravel_index(np.argmax(o), o.shape) if o.size else None
        rows.append(dict(init=int(i), steps=L, libero_success=bool(rec["success"][n]),
                         mjx_success=bool(rep["solved"][n] > 0), mjx_solved_step=int(rep["solved"][n]) or None,
                         ee_max_m=float(e.max()), ee_mean_m=float(e.mean()),
                         obj_max_m=float(o_step.max()), obj_mean_m=float(o.mean()) if o.size else 0.0,
                         obj_worst=dict(body=names[worst[1]], step=int(worst[0]) + 1) if worst else None,
                         within=bool(bad.size == 0), first_exceeded=int(bad[0]) + 1 if bad.size else None))
        if ref is not None:
            ce, _, co = _errors(rec, ref, n, L)
            rows[-1].update(c_ee_max_m=float(ce.max()), c_obj_max_m=float(co.max()),
                            c_within=bool(ce.max() <= EE_TOL and co.max() <= OBJ_TOL))
    return rows


def run(suites, tasks, inits, steps, cache, reference: bool = True, log=print) -> dict:
    """``steps``: policy steps after the waits, an int or "max" (each suite's, eval.libero.MAX_STEPS)."""
    from eval.libero import MAX_STEPS

    out = dict(bench="libero-physics", device=device_name(), commit=commit(), steps=steps, ee_tol_m=EE_TOL,
               obj_tol_m=OBJ_TOL, inits=list(map(int, inits)), tasks=[])
    for suite in suites:
        for task in tasks:
            rec = record_libero(suite, task, inits, MAX_STEPS[suite] if steps == "max" else int(steps), cache)
            rep = replay_mjx(rec["scene"], inits, rec["actions"])
            ref = replay_c(rec["scene"], inits, rec["actions"]) if reference else None
            rows = compare(rec, rep, inits, ref)
            entry = dict(suite=suite, task=int(task), episodes=rows, libero_s=round(rec["libero_s"], 1),
                         libero_successes=sum(r["libero_success"] for r in rows),
                         mjx_successes=sum(r["mjx_success"] for r in rows),
                         mjx_s=round(rep["mjx_s"], 1), mjx_first_step_s=round(rep["first_step_s"], 1),
                         within=sum(r["within"] for r in rows))
            if ref is not None:
                entry.update(c_s=round(ref["c_s"], 1), c_within=sum(r["c_within"] for r in rows))
            out["tasks"].append(entry)
            log(f"{suite} {task}: {entry['within']}/{len(rows)} within, EE max "
                f"{max(r['ee_max_m'] for r in rows) * 100:.2f} cm, objects max "
                f"{max(r['obj_max_m'] for r in rows) * 100:.2f} cm ({entry['libero_s']} s LIBERO, "
                f"{entry['mjx_s']} s MJX)")
    eps = [r for t in out["tasks"] for r in t["episodes"]]
    out["within"], out["episodes"] = sum(r["within"] for r in eps), len(eps)
    out["libero_successes"] = sum(r["libero_success"] for r in eps)
    out["mjx_successes"] = sum(r["mjx_success"] for r in eps)
    if reference:
        out["c_within"] = sum(r["c_within"] for r in eps)
    return out


def table(res: dict) -> str:
    lines = [f"MJX-Warp against real LIBERO: {res['steps']} expert steps after the 10 waits, device "
             f"{res['device']}, commit {res['commit']}; within = EE <= {res['ee_tol_m'] * 100:g} cm and every "
             f"object <= {res['obj_tol_m'] * 100:g} cm at every step",
             "The C columns: the same actions in C MuJoCo float64 (scene.CStepper) against LIBERO, for scale.",
             f"MJX successes: LIBERO's check (envs/libero/goals.py) in MJX-Warp on the replayed actions, by the end of "
             f"the longest episode and {GRACE} wait actions more (shorter episodes continue with the wait action).",
             "", "| suite | task | within | EE max (cm) | EE mean (cm) | objects max (cm) | C within | C objects max (cm) "
             "| LIBERO successes | MJX successes |", "|---|---|---|---|---|---|---|---|---|---|"]
    cm = lambda rows, k: f"{max(r[k] for r in rows) * 100:.3f}" if k in rows[0] else "—"   # noqa: E731
    for t in res["tasks"]:
        e = t["episodes"]
        c_within = f"{t['c_within']}/{len(e)}" if "c_within" in t else "—"
        lines.append(f"| {t['suite']} | {t['task']} | {t['within']}/{len(e)} | {cm(e, 'ee_max_m')} "
                     f"| {np.mean([r['ee_mean_m'] for r in e]) * 100:.3f} | {cm(e, 'obj_max_m')} | {c_within} "
                     f"| {cm(e, 'c_obj_max_m')} | {t['libero_successes']}/{len(e)} | {t['mjx_successes']}/{len(e)} |")
    lines.append(f"\nsuccesses: LIBERO {res['libero_successes']}/{res['episodes']}, MJX {res['mjx_successes']}/{res['episodes']}")
    lines.append(f"within: {res['within']}/{res['episodes']} episodes"
                 + (f" (C MuJoCo: {res['c_within']}/{res['episodes']})" if "c_within" in res else ""))
    return "\n".join(lines)


def _ints(text: str, what: str) -> list[int]:
    try:
        if ":" in text:
            a, b = text.split(":")
            return list(range(int(a), int(b)))
        return [int(x) for x in text.split(",")]
    except ValueError:
        raise SystemExit(f"--{what}: expected a comma-separated list of ints or A:B, got {text!r}")


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m bench.libero_physics", description=__doc__.split("\n")[0])
    p.add_argument("--suites", default="spatial,object,goal,long")
    p.add_argument("--tasks", default="0:10")
    p.add_argument("--inits", default="0:10")
    p.add_argument("--steps", default="100", help="policy steps after the waits, or 'max': the suite's max steps "
                   "(the episode runs until LIBERO's success)")
    p.add_argument("--cache", default=None, help="scene cache directory (default: a temporary one)")
    p.add_argument("--no-c-reference", action="store_true", help="skip the C-MuJoCo replay (~7 s an episode)")
    p.add_argument("--json", action="store_true")
    p.add_argument("--out", default=None)
    a = p.parse_args(argv)
    from envs.libero import real as lib

    suites = [s.strip() for s in a.suites.split(",")]
    bad = [s for s in suites if s not in lib.LIBERO_SUITES]
    if bad:
        raise SystemExit(f"--suites: expected names from {sorted(lib.LIBERO_SUITES)}, got {bad}")
    tasks, inits = _ints(a.tasks, "tasks"), _ints(a.inits, "inits")
    if not tasks or min(tasks) < 0 or max(tasks) > 9:
        raise SystemExit(f"--tasks: expected task indices in 0..9, got {a.tasks!r}")
    if not inits or min(inits) < 0 or max(inits) > 49:
        raise SystemExit(f"--inits: expected init state indices in 0..49, got {a.inits!r}")
    if a.steps != "max" and not (a.steps.isdigit() and int(a.steps) > 0):
        raise SystemExit(f"--steps: expected a positive int or 'max', got {a.steps!r}")
    lib.require_libero()
    import tempfile

    with tempfile.TemporaryDirectory() as tmp:
        res = run(suites, tasks, inits, a.steps if a.steps == "max" else int(a.steps), a.cache or tmp, reference=not a.no_c_reference, log=lambda s: print(s, file=sys.stderr, flush=True))
    res["command"] = "python -m bench.libero_physics " + " ".join(argv if argv is not None else sys.argv[1:])
    return emit("libero-physics", res, a.out, a.json, table)


if __name__ == "__main__":
    sys.exit(main())
