"""LIBERO's camera frames in MJX-Warp against C MuJoCo's and LIBERO's own (issue 24).

    python -m bench.libero_frames [--suites spatial,object,goal,long] [--task 0] [--init 0]
                                  [--resolutions 128,256] [--out DIR] [--cache DIR] [--no-libero]
                                  [--no-unedited] [--json] [--results PATH]

For one task per suite, its scene is exported from LIBERO's OffScreenRenderEnv (``scene.export_task``)
and one init state is rendered at each resolution (LIBERO's default 128 and OpenVLA-OFT's 256) by
``envs.libero.render``: ``WarpRenderer`` (MJX-Warp's ray tracer, from ``MjxStepper.reset``'s data) and
``ReferenceRenderer`` (``mujoco.Renderer`` set up as robosuite's offscreen renderer), both in the
orientation eval/libero.py hands a policy. Per camera: the mean absolute difference of Warp against
the reference (0-255 levels per channel), its largest pixel difference and the share of pixels
whose mean difference exceeds 16 levels; Warp with none of ``render.warp_edits``' changes, for scale
(``--no-unedited`` skips it); and, unless ``--no-libero``, the reference against LIBERO's own
observation of the same state (``set_init_state``, the export's fixture poses written in first).

Writes to ``--out`` (default a folder under the system's temporary directory), per suite, size and
camera, ``<suite>-taskT-initI-<px>px-<camera>.png``: Warp (left) and the reference (right) side by
side, and ``...-diff.png``: the mean absolute difference x4 as grey. Prints a table and writes JSON
(atomically, default ``bench/results/libero-frames-<device>.json``; ``--results``) with the device,
the commit, the package versions, the model edits per task and the timings. Needs the ``libero`` extra.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time

import numpy as np

from bench import emit
from runtime.provenance import commit, device_name, load_average

DIFF_LEVEL = 16


def _mae(a, b) -> float:
    return float(np.abs(np.asarray(a, np.int32) - np.asarray(b, np.int32)).mean())


def _stats(w: np.ndarray, r: np.ndarray) -> dict:
    d = np.abs(w.astype(np.int32) - r.astype(np.int32))
    return dict(mae=round(float(d.mean()), 3), max=int(d.max()),
                pct_over=round(100.0 * float((d.mean(-1) > DIFF_LEVEL).mean()), 2))


def _write_pngs(out: str, stem: str, w: np.ndarray, r: np.ndarray) -> list[str]:
    from PIL import Image

    gap = np.full((w.shape[0], 2, 3), 255, np.uint8)
    pair = os.path.join(out, f"{stem}.png")
    Image.fromarray(np.concatenate([w, gap, r], axis=1)).save(pair)
    diff = np.clip(np.abs(w.astype(np.int32) - r.astype(np.int32)).mean(-1) * 4, 0, 255).astype(np.uint8)
    heat = os.path.join(out, f"{stem}-diff.png")
    Image.fromarray(diff).save(heat)
    return [pair, heat]


def _timed(fn, *args, repeat: int = 3):
    import jax

    t0 = time.perf_counter()
    out = jax.block_until_ready(fn(*args))
    first = time.perf_counter() - t0
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        jax.block_until_ready(fn(*args))
        times.append(time.perf_counter() - t0)
    return np.asarray(out), first, float(np.median(times))


def run_suite(suite: str, task: int, init: int, resolutions, cache, out: str, libero: bool = True,
              unedited: bool = True, log=print) -> list[dict]:
    from envs.libero import render, scene
    from envs.libero.mjx_stepper import MjxStepper

    # one LIBERO env at a time, as eval/libero.py's workers hold them
    t0 = time.perf_counter()
    lib, cams, ts = {}, {}, None
    for res in resolutions if libero else ():
        env = render.build_offscreen_env(suite, task, res)
        try:
            ts = ts or scene.export_task(suite, task, cache, env=env)
            cams[res] = render.camera_differences(env.sim.model._model, ts.model())
            lib[res] = render.libero_observation(env, ts, init)
        finally:
            env.close()
    ts = ts or scene.export_task(suite, task, cache)
    st = MjxStepper(ts)
    d = st.reset(np.array([init]))[0]
    setup_s = time.perf_counter() - t0
    rows, edits = [], None
    for res in resolutions:
        wr = render.WarpRenderer(ts, 1, res, model=st.model, mx=st.mx)
        edits = edits or dict(texture_texels=res, **wr.edits.summary())
        w, first_s, steady_s = _timed(wr, d)
        plain = render.WarpRenderer(ts, 1, res, model=st.model, mx=st.mx, edits=False) if unedited else None
        raw = np.asarray(plain(d)) if unedited else None
        with render.ReferenceRenderer(ts, res, model=st.model) as rr:
            t1 = time.perf_counter()
            ref = rr(d)
            ref_s = time.perf_counter() - t1
            state = rr.render_state(*ts.init_state(init)) if libero else None
        for k, cam in enumerate(render.CAMERAS):
            stem = f"{ts.suite}-task{task}-init{init}-{res}px-{cam}"
            row = dict(suite=suite, libero_suite=ts.suite, task=task, init=init, px=res, camera=cam,
                       warp=_stats(w[0, k], ref[0, k]),
                       unedited_mae=round(_mae(raw[0, k], ref[0, k]), 3) if raw is not None else None,
                       ref_vs_libero_mae=round(_mae(state[k], lib[res][k]), 4) if libero else None,
                       ref_mjx_vs_libero_mae=round(_mae(ref[0, k], lib[res][k]), 4) if libero else None,
                       camera_differences=cams.get(res), warp_first_s=round(first_s, 2),
                       warp_ms=round(1e3 * steady_s, 1), reference_ms=round(1e3 * ref_s, 1),
                       samples_per_pixel=wr.samples_per_pixel, pngs=_write_pngs(out, stem, w[0, k], ref[0, k]))
            rows.append(row)
        log(f"{suite} task {task} init {init} {res}px: Warp against C MuJoCo "
            + ", ".join(f"{r['camera']} {r['warp']['mae']}" for r in rows[-2:])
            + (f"; unedited {', '.join(str(r['unedited_mae']) for r in rows[-2:])}" if unedited else "")
            + (f"; C against LIBERO {', '.join(str(r['ref_vs_libero_mae']) for r in rows[-2:])}" if libero else ""))
    for r in rows:
        r["setup_s"] = round(setup_s, 1)
    rows[0]["edits"] = edits
    return rows


def table(res: dict) -> str:
    lines = [f"LIBERO's cameras, MJX-Warp against C MuJoCo (robosuite's renderer) on {res['device']}, commit "
             f"{res['commit']}, mean absolute difference in 0-255 levels per channel, init state {res['init']}, "
             f"frames in eval/libero.py's orientation; load {res['loadavg_before']} -> {res['loadavg_after']}; "
             f"PNGs in {res['out']}",
             "", f"| suite | task | px | camera | Warp vs C | max | px > {DIFF_LEVEL} (%) | Warp unedited vs C "
             "| C vs LIBERO | Warp ms (B=1) | C ms |", "|---|---|---|---|---|---|---|---|---|---|---|"]
    fmt = lambda v: "—" if v is None else f"{v:g}"          # noqa: E731
    for r in res["rows"]:
        lines.append(f"| {r['suite']} | {r['task']} | {r['px']} | {r['camera']} | {r['warp']['mae']:.2f} "
                     f"| {r['warp']['max']} | {r['warp']['pct_over']:.1f} | {fmt(r['unedited_mae'])} "
                     f"| {fmt(r['ref_vs_libero_mae'])} | {r['warp_ms']} | {r['reference_ms']} |")
    for px in sorted({r["px"] for r in res["rows"]}):
        sel = [r for r in res["rows"] if r["px"] == px]
        lines.append(f"\n{px} px, mean over suites: " + ", ".join(
            f"{c} {np.mean([r['warp']['mae'] for r in sel if r['camera'] == c]):.2f}" for c in res["cameras"]))
    return "\n".join(lines)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m bench.libero_frames", description=__doc__.split("\n")[0])
    p.add_argument("--suites", default="spatial,object,goal,long")
    p.add_argument("--task", type=int, default=0)
    p.add_argument("--init", type=int, default=0)
    p.add_argument("--resolutions", default="128,256")
    p.add_argument("--out", default=None, help="folder for the PNGs (default: a new one in the temporary directory)")
    p.add_argument("--cache", default=None, help="scene cache directory (default: a temporary one)")
    p.add_argument("--no-libero", action="store_true", help="skip the comparison with LIBERO's own observation")
    p.add_argument("--no-unedited", action="store_true", help="skip Warp without the model edits")
    p.add_argument("--json", action="store_true")
    p.add_argument("--results", default=None, help="JSON path (default bench/results/libero-frames-<device>.json)")
    a = p.parse_args(argv)
    from envs.libero import real as lib
    from envs.libero import render

    suites = [s.strip() for s in a.suites.split(",")]
    bad = [s for s in suites if s not in lib.LIBERO_SUITES]
    if bad:
        raise SystemExit(f"--suites: expected names from {sorted(lib.LIBERO_SUITES)}, got {bad}")
    try:
        resolutions = [int(x) for x in a.resolutions.split(",")]
    except ValueError:
        raise SystemExit(f"--resolutions: expected a comma-separated list of ints, got {a.resolutions!r}")
    if not resolutions or not all(32 <= r <= 1024 for r in resolutions):
        raise SystemExit(f"--resolutions: expected render sizes in 32..1024, got {a.resolutions!r}")
    if not 0 <= a.task <= 9:
        raise SystemExit(f"--task: expected a task index in 0..9, got {a.task}")
    if not 0 <= a.init <= 49:
        raise SystemExit(f"--init: expected an init state index in 0..49, got {a.init}")
    why = lib.missing_libero()
    if why:
        print(f"bench.libero_frames: {why}", file=sys.stderr)
        return 2
    os.environ.setdefault("MUJOCO_GL", "egl")
    out = a.out or tempfile.mkdtemp(prefix="libero-frames-")
    os.makedirs(out, exist_ok=True)
    import mujoco
    import warp

    log = lambda s: print(s, file=sys.stderr, flush=True)   # noqa: E731
    res = dict(bench="libero-frames", device=device_name(), cpus=os.cpu_count(), commit=commit(),
               command="python -m bench.libero_frames " + " ".join(argv if argv is not None else sys.argv[1:]),
               versions={**lib.versions(), "mujoco": mujoco.__version__, "warp": warp.__version__},
               mujoco_gl=os.environ.get("MUJOCO_GL"), cameras=list(render.CAMERAS), task=a.task, init=a.init,
               resolutions=resolutions, out=os.path.abspath(out), diff_level=DIFF_LEVEL, loadavg_before=load_average(),
               rows=[])
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory() as tmp:
        for s in suites:
            res["rows"] += run_suite(s, a.task, a.init, resolutions, a.cache or tmp, out, libero=not a.no_libero,
                                     unedited=not a.no_unedited, log=log)
    res["wall_s"], res["loadavg_after"] = round(time.perf_counter() - t0, 1), load_average()
    return emit("libero-frames", res, a.results, a.json, table)


if __name__ == "__main__":
    sys.exit(main())
