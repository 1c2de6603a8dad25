"""Model performance with random weights: chunk latency, throughput, FLOPs, memory, compile time and
the LoRA training step, for CogVLA against the dense OFT-style baseline, in one process.

    python -m bench.model [--variants cogvla-7b,dense-openvla-7b,cogvla-7b-no-stage1,cogvla-7b-no-stage2]
                          [--batches 1,8,32] [--iters 50] [--train-batch 8] [--train-iters 10]
                          [--set KEY=VALUE ...] [--budget-s 540] [--json] [--out PATH]
    python -m bench.model --merge A.json B.json ... --out bench/results/model-<card>.json
    python -m bench.model --train-plan --variants cogvla-7b --train-batch 8 [--set remat=true]
    python -m bench.model ... --compile-cache DIR   (JAX's persistent cache: a rerun loads, not compiles)

Per variant: random parameters (``bench_params``, the config's dtype), then for each batch size a
jitted forward compiled ahead of time (compile seconds, XLA's FLOP count), 3 warm-up calls and
``--iters`` timed calls, each waited for (latency p50 / p90, chunks/s, actions/s = chunks/s * K,
achieved TFLOP/s = XLA FLOPs / p50); the program's memory (XLA's buffer assignment) and the
device's process-wide peak; then the trainer's own LoRA step
(``train.step``, state donated, no host sync inside) on a synthetic batch: compile, step time,
samples/s and MFU (the analytic model FLOPs of ``train.metrics``). Variants run one after another
and free their arrays. A variant or stage that would start past ``--budget-s`` is skipped and
recorded as such, so a run cut short still says what it measured. The JSON (one row per variant
and batch, each with ``variant``, ``batch``, ``latency_ms_p50``, ``flops_per_chunk``,
``train_samples_per_s``, ``device``) goes to ``--out`` (default ``bench/results/model-<card>.json``),
written atomically; the table is printed.
"""

from __future__ import annotations

import argparse
import gc
import json
import os
import subprocess
import sys
import time

import jax
import numpy as np

from bench import bench_params, emit
from runtime.provenance import commit as _commit, device_name as _device_name

DEFAULT_VARIANTS = "cogvla-7b,dense-openvla-7b,cogvla-7b-no-stage1,cogvla-7b-no-stage2"


def count_flops(cfg, batch: int, shapes=None) -> float | None:
    """XLA's FLOP count (HloCostAnalysis) of the forward at ``batch``, on the program lowered for the
    CPU with XLA's attention: no arrays are allocated, and on any machine it is the same number.
    Counted here rather than on the GPU's program, where attention is a cuDNN call and GEMMs become
    library calls that the GPU's own count (``xla_backend_flops_per_call``) leaves out. ``shapes``:
    ``param_shapes(cfg)`` where the caller has it."""
    import dataclasses

    from cogvla_jax.model import CogVLA, param_shapes, random_observation

    cfg = dataclasses.replace(cfg, attention_impl="xla")
    model = CogVLA(cfg)
    obs = random_observation(cfg, batch)
    shapes = param_shapes(cfg) if shapes is None else shapes
    traced = jax.jit(lambda p, o: model.apply({"params": p}, o)).trace(shapes, obs)
    return _cost_flops(lambda: traced.lower(lowering_platforms=("cpu",)).cost_analysis())


def fill_flops(res: dict) -> dict:
    """Rows of a saved result that lack ``flops_per_chunk`` get it from ``count_flops`` (with
    ``xla_flops_per_call`` and ``tflops_achieved`` = FLOPs / p50)."""
    import configs

    for r in res["rows"]:
        if r.get("flops_per_chunk") or not r.get("batch") or "latency_ms_p50" not in r:
            continue
        run_res = res["parts"][r["part"]] if "part" in r else res   # a merged result: the row's own run's
        flops = count_flops(configs.get(r["variant"], _model_overrides(run_res.get("overrides", {}))), r["batch"])
        if flops:
            r.update(_flop_fields(flops, r["batch"], r["latency_ms_p50"] / 1e3))
    return res


def merge(results: list[tuple[str, dict]]) -> dict:
    """Several runs' results on one card as one: ``parts`` keeps each run's provenance (its file,
    source digest, overrides, compile options, XLA flags) and each row names its run in ``part``.
    A row that measured nothing (no latency, no training step: a skip) is dropped where another run
    measured that variant.
    Raises ValueError for a file that is not a bench.model result or for mixed devices."""
    for path, r in results:
        if not isinstance(r.get("rows"), list) or "device" not in r:
            raise ValueError(f"--merge: {path} holds no \"rows\" list and \"device\" (a bench.model result is expected)")
    devices = {r["device"] for _, r in results}
    if len(devices) != 1:
        raise ValueError(f"--merge: the results come from different devices {sorted(devices)}; merge one card's runs only")
    done = lambda row: "latency_ms_p50" in row or "train_step_ms" in row
    measured = {row["variant"] for _, r in results for row in r["rows"] if done(row)}
    parts, rows = [], []
    for i, (path, r) in enumerate(results):
        parts.append({"file": os.path.basename(path), **{k: v for k, v in r.items() if k not in ("rows", "parts")}})
        rows += [{**row, "part": i} for row in r["rows"] if done(row) or row["variant"] not in measured]
    return {"device": devices.pop(), "parts": parts, "rows": rows}


FLOPS_COUNTED = "HloCostAnalysis of the forward lowered for the CPU, XLA attention (bench.model.count_flops)"


def _flop_fields(flops: float | None, batch: int, p50_s: float) -> dict:
    """A forward row's FLOP fields from ``count_flops`` at ``batch`` and its p50 latency."""
    return {"flops_per_chunk": None if flops is None else flops / batch, "xla_flops_per_call": flops,
            "flops_counted": FLOPS_COUNTED, "tflops_achieved": None if flops is None else round(flops / p50_s / 1e12, 2)}


def _model_overrides(overrides: dict) -> dict:
    """The --set overrides that are model config fields (the rest, train.*, configure the training step)."""
    return {k: v for k, v in overrides.items() if not k.startswith("train.")}


def _cost_flops(analysis) -> float | None:
    """The "flops" of XLA's cost analysis (``analysis()``: a dict, or a list of one), None where it
    gives none or fails; a failure is reported on stderr, with its reason."""
    try:
        ca = analysis()
        ca = ca[0] if isinstance(ca, (list, tuple)) else ca
        return float(ca.get("flops", 0.0)) or None
    except Exception as e:  # noqa: BLE001 - informative only
        print(f"bench.model: XLA's cost analysis failed: {type(e).__name__}: {str(e)[:500]}", file=sys.stderr, flush=True)
        return None


def _backend_flops(compiled) -> float | None:
    return _cost_flops(compiled.cost_analysis)


def _footprint_bytes(ma) -> int:
    """A compiled program's footprint from its memory analysis: XLA's peak where it reports one,
    else arguments + outputs + temporaries with aliased buffers counted once."""
    return getattr(ma, "peak_memory_in_bytes", 0) or (ma.argument_size_in_bytes + ma.output_size_in_bytes
                                                      + ma.temp_size_in_bytes - ma.alias_size_in_bytes)


def _program_memory_gb(compiled) -> float | None:
    """The compiled program's own footprint (``_footprint_bytes``), in GiB: per program, unlike the
    process-wide peak."""
    try:
        return round(_footprint_bytes(compiled.memory_analysis()) / 2**30, 3)
    except Exception:  # noqa: BLE001 - informative only
        return None


def _peak_bytes() -> int | None:
    stats = jax.devices()[0].memory_stats() or {}
    return stats.get("peak_bytes_in_use")


def _timed(fn, iters: int) -> np.ndarray:
    out = []
    for _ in range(iters):
        t0 = time.perf_counter()
        jax.block_until_ready(fn())
        out.append(time.perf_counter() - t0)
    return np.asarray(out)


def _train_program(name, batch_size, overrides, platform):
    """The trainer's own step for ``name`` (LoRA unless ``train.mode`` says otherwise), built as the
    trainer builds it: (cfg, tcfg, optimizer, mesh, shapes_of(trainable, frozen) -> Shapes,
    batch() -> a synthetic host Batch, step_for(shapes) -> the jitted step)."""
    from cogvla_jax.model import random_observation
    from cogvla_jax.types import Actions
    from train import config as train_config
    from train import mesh as mesh_lib
    from train.data.loader import Batch
    from train.optim import make_optimizer
    from train.step import apply_precision, jit_train_step, make_train_step, precision_dtypes
    from train.trainer import Shapes

    run = train_config.get(name, {"train.mode": "lora", "train.batch_size": str(batch_size), **overrides})
    tcfg = run.train
    cfg = apply_precision(run.model, tcfg, platform)
    optimizer, _ = make_optimizer(tcfg.optim, tcfg.steps)   # the state tree; the step builds its own
    mesh = mesh_lib.make_mesh(tcfg.mesh.data, tcfg.mesh.fsdp)

    def shapes_of(trainable, frozen):
        return Shapes.of(trainable, frozen, optimizer, mesh, tcfg, precision_dtypes(tcfg, platform)[1])

    def batch():
        obs = random_observation(cfg, batch_size, seed=7)
        acts = np.random.default_rng(0).uniform(-1, 1, (batch_size, cfg.action.chunk, cfg.action.dim)).astype(np.float32)
        return Batch(observation=obs, actions=Actions(acts), dataset_id=np.zeros(batch_size, np.int32))

    def step_for(shapes):
        return jit_train_step(make_train_step(cfg, tcfg), shapes.state_sh, shapes.frozen_sh, mesh)

    return cfg, tcfg, optimizer, mesh, shapes_of, batch, step_for


def _train_setup(name, params, batch_size, overrides):
    """The trainer's step on a synthetic batch, placed on the devices and lowered:
    (lowered, state, frozen, batch, info)."""
    from train import mesh as mesh_lib
    from train import metrics as metrics_lib
    from train.trainer import split_params

    platform = jax.devices()[0].platform
    cfg, tcfg, optimizer, mesh, shapes_of, make_batch, step_for = _train_program(name, batch_size, overrides, platform)
    trainable, frozen = split_params(params, tcfg)
    shapes = shapes_of(trainable, frozen)
    state, frozen = shapes.place(trainable, frozen, optimizer, tcfg.seed)
    del trainable
    batch = mesh_lib.put_batch(make_batch(), mesh)
    lowered = step_for(shapes).lower(state, frozen, batch)
    peak = metrics_lib.peak_flops(jax.devices()[0].device_kind, cfg.dtype == "bfloat16")
    n_dev = mesh.devices.size
    return lowered, state, frozen, batch, {"peak": None if peak is None else peak * n_dev,
                                           "flops_sample": metrics_lib.train_flops_per_sample(cfg, tcfg.mode),
                                           "remat": cfg.remat, "mode": tcfg.mode, "devices": n_dev,
                                           "mesh": dict(zip(mesh.axis_names, mesh.devices.shape))}


def train_plan(name, batch_size, overrides, platform="gpu", compile_=True) -> dict:
    """The training step planned for ``platform`` (its precision: bf16 on a GPU) without any device
    arrays: lowered from abstract shapes on this machine's devices, and with ``compile_`` compiled
    for this machine's backend, whose buffer assignment gives the step's memory (weights and
    optimizer state as arguments, activations as temporaries). A CPU's assignment approximates a
    GPU's: the fusions differ. Also the module's size, which drives XLA's compile time."""
    from cogvla_jax.model import param_shapes
    from train.trainer import split_params

    cfg, tcfg, _, _, shapes_of, make_batch, step_for = _train_program(name, batch_size, overrides, platform)
    t0 = time.perf_counter()
    trainable, frozen = jax.eval_shape(lambda p: split_params(p, tcfg), param_shapes(cfg))
    shapes = shapes_of(trainable, frozen)
    lowered = step_for(shapes).lower(shapes.abstract_state(), shapes.abstract_frozen(), make_batch())
    text = lowered.as_text()
    out = {"variant": name, "train_batch": batch_size, "train_mode": tcfg.mode, "train_remat": cfg.remat,
           "dtype": cfg.dtype, "planned_for": platform, "lower_s": round(time.perf_counter() - t0, 1),
           "trainable_params": int(sum(x.size for x in jax.tree_util.tree_leaves(shapes.state.trainable))),
           "stablehlo_lines": text.count("\n"), "dot_generals": text.count("stablehlo.dot_general")}
    if compile_:
        t0 = time.perf_counter()
        m = lowered.compile().memory_analysis()
        total = _footprint_bytes(m)
        out.update(compile_s=round(time.perf_counter() - t0, 1), compiled_on=_device_name(),
                   argument_bytes=m.argument_size_in_bytes, temp_bytes=m.temp_size_in_bytes,
                   output_bytes=m.output_size_in_bytes, aliased_bytes=m.alias_size_in_bytes,
                   total_bytes=total, total_gb=round(total / 2**30, 2))
    return out


def _trace_train(step, state, frozen, batch, batch_size, cfg, tag, out_dir, calls=2):
    """``calls`` more training steps under ``jax.profiler``, summarized by phase (forward, remat,
    backward, update), component and kind (``bench.profile.summarize``). Saves under ``out_dir``
    ``<tag>.trace.json.gz``, ``<tag>.opnames.json.gz`` (the op names of the traced kernels: the
    step's optimized HLO is too large to keep) and a ``profile.json`` entry, which ``python -m
    bench.profile --from out_dir`` reads again. Returns (summary, the state after the steps)."""
    from bench import profile as prof
    from cogvla_jax.lfp import schedule_for

    box = [state]

    def once():
        box[0], m = step(box[0], frozen, batch)
        jax.block_until_ready(m["loss"])

    trace = prof.capture(once, calls)
    names = prof.traced_names(trace, prof.hlo_op_names(step.as_text()))
    pruning = sorted(i for i, k in enumerate(schedule_for(cfg)) if k is not None)
    summary = prof.summarize(trace, names, calls, set(pruning), phases=True)
    os.makedirs(out_dir, exist_ok=True)
    prof.save_gz(os.path.join(out_dir, f"{tag}.trace.json.gz"), trace)
    prof.save_gz(os.path.join(out_dir, f"{tag}.opnames.json.gz"), names)
    index = os.path.join(out_dir, "profile.json")
    from runtime.atomic import write_json
    from train.checkpoint import read_json

    runs = [r for r in (read_json(index, "--train-trace")["runs"] if os.path.exists(index) else []) if r.get("tag") != tag]

    write_json(index, {"runs": runs + [{"run": f"{tag} (training step)", "tag": tag, "batch": batch_size,
                                        "device": _device_name(), "trace_calls": calls, "pruning_layers": pruning,
                                        "latency_ms_p50": None, **summary}]})
    return summary, box[0]


def variant_rows(name, cfg, batches, iters, train_batch, train_iters, overrides, options, deadline, log,
                 train_trace=None) -> list[dict]:
    """One variant: parameters, every program lowered, all compiled at once (each in its own thread:
    XLA compiles outside the GIL), then each forward timed and the LoRA step timed; with
    ``train_trace`` (a directory) the step is then traced (``_trace_train``)."""
    from concurrent.futures import ThreadPoolExecutor

    from cogvla_jax.model import CogVLA, param_shapes, random_observation
    from train.step import training_attention

    base = {"variant": name, "device": _device_name(), "dtype": cfg.dtype, "attention_impl": cfg.attention_impl}
    t0 = time.perf_counter()
    shapes = param_shapes(cfg)
    params = bench_params(cfg, shapes=shapes)
    jax.block_until_ready(params)
    init_s = time.perf_counter() - t0
    n_params = int(sum(x.size for x in jax.tree_util.tree_leaves(params)))
    model = CogVLA(cfg)
    fwd = jax.jit(lambda p, o: model.apply({"params": p}, o))
    lowered, obs = {}, {}
    for b in batches:
        obs[b] = jax.device_put(random_observation(cfg, b, seed=b))
        lowered[b] = fwd.lower(params, obs[b])
    train = None
    train_impl = training_attention(cfg, overrides.get("train.attention", "xla")).attention_impl
    if train_batch and time.perf_counter() < deadline:
        try:
            train = _train_setup(name, params, train_batch, overrides)
        except NotImplementedError as e:  # a cuDNN attention pattern its training kernels lack: XLA's
            log(f"{name}: LoRA step with attention_impl={cfg.attention_impl} failed ({e}); retrying with xla")
            train_impl = "xla"
            train = _train_setup(name, params, train_batch, {**overrides, "attention_impl": "xla"})

    def compile_one(low):
        t = time.perf_counter()
        c = low.compile(options or None)
        return c, time.perf_counter() - t

    t_all = time.perf_counter()
    with ThreadPoolExecutor(max_workers=len(batches) + 1) as pool:
        futs = {b: pool.submit(compile_one, lowered[b]) for b in batches}
        tfut = pool.submit(compile_one, train[0]) if train else None
        compiled = {b: f.result() for b, f in futs.items()}
        tcomp = tfut.result() if tfut else None
    compile_wall = time.perf_counter() - t_all
    log(f"{name}: parameters {init_s:.1f} s, {len(compiled) + bool(tcomp)} programs compiled together in {compile_wall:.1f} s")

    rows = []
    for b in batches:
        row = {**base, "batch": b, "init_s": round(init_s, 1), "params": n_params, "compile_options": options}
        c, cs = compiled[b]
        row.update(compile_s=round(cs, 2), compile_wall_s_all_programs=round(compile_wall, 1),
                   program_memory_gb=_program_memory_gb(c), xla_backend_flops_per_call=_backend_flops(c))
        if time.perf_counter() > deadline:
            rows.append({**row, "skipped": "time budget"})
            continue
        for _ in range(3):
            jax.block_until_ready(c(params, obs[b]))
        lat = _timed(lambda: c(params, obs[b]), iters)
        p50, p90 = float(np.percentile(lat, 50)), float(np.percentile(lat, 90))
        # counted only for a row that was timed (a skipped row has no FLOP fields): a 7B trace takes seconds
        row.update(latency_ms_p50=round(p50 * 1e3, 3), latency_ms_p90=round(p90 * 1e3, 3), iters=iters,
                   chunks_per_s=round(b / p50, 2), actions_per_s=round(b * cfg.action.chunk / p50, 1),
                   **_flop_fields(count_flops(cfg, b, shapes), b, p50))
        rows.append(row)
        log(f"{name} batch {b}: p50 {row['latency_ms_p50']} ms, p90 {row['latency_ms_p90']} ms, "
            f"{row['actions_per_s']} actions/s, compile {row['compile_s']} s")
    del compiled
    peak_fwd = _peak_bytes()
    tr = {}
    if train and time.perf_counter() < deadline:
        low, state, frozen, batch, info = train
        step, cs = tcomp
        state, m = step(state, frozen, batch)
        jax.block_until_ready(m["loss"])
        times = []
        for _ in range(train_iters):
            t = time.perf_counter()
            state, m = step(state, frozen, batch)
            jax.block_until_ready(m["loss"])
            times.append(time.perf_counter() - t)
        dt = float(np.median(times))
        sps = train_batch / dt
        tr = {"train_batch": train_batch, "train_step_ms": round(dt * 1e3, 2), "train_samples_per_s": round(sps, 2),
              "train_compile_s": round(cs, 1),
              "train_program_memory_gb": _program_memory_gb(step), "train_model_flops_per_sample": info["flops_sample"],
              "train_mfu": None if info["peak"] is None else round(sps * info["flops_sample"] / info["peak"], 4),
              "train_remat": info["remat"], "train_attention_impl": train_impl, "train_mode": info["mode"],
              "train_devices": info["devices"], "train_mesh": info["mesh"], "train_loss_finite": bool(np.isfinite(float(m["loss"])))}
        log(f"{name} {info['mode']} step at batch {train_batch} on {info['devices']} device(s): {tr['train_step_ms']} ms, {tr['train_samples_per_s']} samples/s, "
            f"MFU {tr['train_mfu']}, compile {tr['train_compile_s']} s")
        if train_trace and time.perf_counter() < deadline:
            summary, state = _trace_train(step, state, frozen, batch, train_batch, cfg, f"{name}_train_b{train_batch}",
                                          train_trace)
            tr["train_profile"] = {k: summary[k] for k in ("kernel_busy_ms_per_call", "kernels_per_call", "trace_window_ms_per_call",
                                                           "by_phase_ms", "by_component_ms", "by_kind_ms")}
            log(f"{name} step traced: busy {summary['kernel_busy_ms_per_call']} ms, {summary['kernels_per_call']} kernels; "
                f"by phase {summary['by_phase_ms']}; by kind {summary['by_kind_ms']}")
        del state, frozen, step
    elif train_batch:   # set up but out of time, or never set up because the budget ran out first
        tr = {"train_skipped": "time budget"}
    train = tcomp = None
    peak_all = _peak_bytes()
    if not rows:  # a training-only run: one row for the step
        rows = [{**base, "batch": None, "init_s": round(init_s, 1), "params": n_params, "compile_options": options}]
    for r in rows:
        # the device's peak since the process started (earlier variants included): an upper bound
        r.update(process_peak_gb_after_forward=None if peak_fwd is None else round(peak_fwd / 2**30, 2),
                 process_peak_gb_after_train=None if peak_all is None else round(peak_all / 2**30, 2), **tr)
    return rows


def run(variants, batches, iters, train_batch, train_iters, overrides, budget_s, options=None, log=print,
        save=None, train_trace=None) -> dict:
    """All variants, one after another; ``save(partial result)`` after each, so that a run killed at
    its time limit keeps what it measured."""
    import configs

    t_start = time.perf_counter()
    deadline = t_start + budget_s
    rows = []

    provenance = {"device": _device_name(), "jax": jax.__version__, "commit": _commit(), "source_sha1": _source_digest()}

    def result():
        return {**provenance, "overrides": overrides, "compile_cache": jax.config.jax_compilation_cache_dir,
                "compile_options": options or {}, "xla_flags": os.environ.get("XLA_FLAGS", ""),
                "wall_s": round(time.perf_counter() - t_start, 1), "rows": rows}
    model_over = _model_overrides(overrides)
    for name in variants:
        cfg = configs.get(name, model_over)
        if time.perf_counter() > deadline:
            rows.append({"variant": name, "skipped": "time budget", "device": _device_name()})
            continue
        rows += variant_rows(name, cfg, batches, iters, train_batch, train_iters, overrides, options or {}, deadline, log,
                             train_trace)
        gc.collect()
        jax.clear_caches()
        if save is not None:
            save(result())
    return result()


def _source_digest() -> str:
    """sha1 of the Python sources that decide what runs (runtime, cogvla_jax, configs, train, bench): unlike the
    git HEAD, right on a copy of a working tree whose .git is stale."""
    import hashlib

    h = hashlib.sha1()
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    for top in ("runtime", "cogvla_jax", "configs", "train", "bench"):
        for dirpath, dirs, files in sorted(os.walk(os.path.join(root, top))):
            dirs.sort()
            for f in sorted(files):
                if f.endswith(".py"):
                    path = os.path.join(dirpath, f)
                    h.update(os.path.relpath(path, root).encode())
                    h.update(open(path, "rb").read())
    return h.hexdigest()[:12]


def table(res: dict) -> str:
    cols = ("variant", "batch", "latency_ms_p50", "latency_ms_p90", "actions_per_s", "flops_per_chunk", "tflops_achieved",
            "compile_s", "program_memory_gb", "train_samples_per_s", "train_mfu")
    lines = [f"device: {res['device']}", " | ".join(cols), " | ".join("---" for _ in cols)]
    for r in res["rows"]:
        vals = []
        for c in cols:
            v = r.get(c, r.get("skipped", "") if c == "latency_ms_p50" else "")
            vals.append(f"{v:.3g}" if isinstance(v, float) and c == "flops_per_chunk" else str(v))
        lines.append(" | ".join(vals))
    return "\n".join(lines)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="cogvla bench model", description=__doc__.splitlines()[0])
    p.add_argument("--variants", default=DEFAULT_VARIANTS)
    p.add_argument("--batches", default="1,8,32")
    p.add_argument("--iters", type=int, default=50)
    p.add_argument("--train-batch", type=int, default=8, help="0: no training step")
    p.add_argument("--train-iters", type=int, default=10)
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="overrides for every variant, e.g. attention_impl=cudnn, remat=true, train.optim.accum_steps=2")
    p.add_argument("--xla", action="append", default=[], metavar="KEY=VALUE",
                   help="XLA compile options for every program, e.g. xla_gpu_enable_triton_gemm=false")
    p.add_argument("--budget-s", type=float, default=540.0)
    p.add_argument("--train-trace", metavar="DIR", default=None,
                   help="after timing the LoRA step, trace two more steps into DIR, summarized by phase (forward, remat, "
                        "backward, update), component and kind; python -m bench.profile --from DIR reads it again")
    p.add_argument("--compile-cache", metavar="DIR", default=None,
                   help="JAX's persistent compilation cache in DIR: a run cut off after a compile, or a second process "
                        "with the same programs, loads them instead of compiling again (compile_s is then the load)")
    p.add_argument("--fill-flops", metavar="JSON", default=None,
                   help="no run: add XLA's FLOP count (count_flops) to the rows of a saved result that lack it")
    p.add_argument("--count-only", action="store_true",
                   help="no run: print XLA's FLOP count per chunk (count_flops, batch 1) of each variant, with --set applied")
    p.add_argument("--merge", nargs="+", metavar="JSON", default=None,
                   help="no run: several results of one card as one (--out required), each row naming its run")
    p.add_argument("--train-plan", action="store_true",
                   help="no run: the LoRA step of each variant at --train-batch, as planned for a GPU (bf16), lowered and "
                        "compiled on this machine from abstract shapes: module size, memory (XLA's buffer assignment)")
    p.add_argument("--json", action="store_true")
    p.add_argument("--out", default=None)
    a = p.parse_args(argv)
    if a.fill_flops:
        from runtime.atomic import write_json
        from train.checkpoint import read_json

        from train.checkpoint import CheckpointError

        try:
            res = read_json(a.fill_flops, "--fill-flops")
        except CheckpointError as e:
            p.error(str(e))
        if not isinstance(res.get("rows"), list):
            p.error(f"--fill-flops: {a.fill_flops} holds no \"rows\" list (a bench.model result is expected)")
        write_json(a.fill_flops, fill_flops(res))
        print(table(res))
        return 0
    if a.merge:
        from runtime.atomic import write_json
        from train.checkpoint import read_json

        if not a.out:
            p.error("--merge needs --out PATH")
        try:
            res = merge([(f, read_json(f, "--merge")) for f in a.merge])
        except ValueError as e:        # CheckpointError (a missing or damaged file) included
            p.error(str(e))
        return emit("model", res, a.out, a.json, table, indent=1)
    for s in a.set + a.xla:
        if "=" not in s:
            p.error(f"--set and --xla expect KEY=VALUE; got {s!r}")
    overrides = dict(s.split("=", 1) for s in a.set)
    if not a.budget_s >= 0:     # NaN fails this too
        p.error(f"--budget-s expects seconds >= 0 (0 skips every variant; inf: no limit); got {a.budget_s}")
    import configs
    from cogvla_jax.config import ConfigError
    from train import config as train_config

    for name in (v for v in a.variants.split(",") if v):     # every variant and override, before any compile
        try:
            configs.get(name, _model_overrides(overrides))
            if any(k.startswith("train.") for k in overrides):
                train_config.get(name, {"train.mode": "lora", **overrides})
        except ConfigError as e:
            p.error(f"--variants {name}: {e}")
    if a.count_only:
        import configs

        for name in (v for v in a.variants.split(",") if v):
            flops = count_flops(configs.get(name, _model_overrides(overrides)), 1)
            print(f"{name}: {flops / 1e12:.3f} TFLOP per chunk" if flops else f"{name}: not counted")
        return 0
    if a.train_plan:
        if a.train_batch < 1:
            p.error("--train-plan needs a positive --train-batch")
        plans = []
        for name in (v for v in a.variants.split(",") if v):
            plans.append({**train_plan(name, a.train_batch, overrides), "overrides": overrides})
            print(json.dumps(plans[-1]) if a.json else "  ".join(f"{k}={v}" for k, v in plans[-1].items()), flush=True)
        if a.out:
            from runtime.atomic import write_json

            write_json(a.out, {"jax": jax.__version__, "source_sha1": _source_digest(), "rows": plans})
        return 0
    try:
        batches = [int(b) for b in a.batches.split(",") if b]
    except ValueError:
        p.error(f"--batches expects comma-separated positive ints; got {a.batches!r}")
    if (not batches and not a.train_batch) or (batches and min(batches) < 1) or a.iters < 1:
        p.error("--batches must be positive (or empty, with --train-batch), and --iters positive")
    from bench.profile import parse_option

    options = {k: parse_option(v) for k, v in (x.split("=", 1) for x in a.xla)}
    if a.compile_cache:   # a rerun after a cut-off, or a second process with the same programs, loads them
        from runtime.compile_cache import use_compile_cache

        use_compile_cache(a.compile_cache)
    from bench import default_out
    from runtime.atomic import write_json

    out = a.out or default_out("model", _device_name())
    res = run([v for v in a.variants.split(",") if v], batches, a.iters, a.train_batch, a.train_iters, overrides,
              a.budget_s, options, log=lambda m: print(m, file=sys.stderr, flush=True), save=lambda r: write_json(out, r),
              train_trace=a.train_trace)
    return emit("model", res, out, a.json, table, indent=1)


if __name__ == "__main__":
    raise SystemExit(main())
