"""Where a forward pass spends its device time: one jitted forward per (variant, overrides), timed,
then traced with ``jax.profiler`` and summarized per model component and per kind of kernel.

    python -m bench.profile --runs "cogvla-7b" "cogvla-7b attention_impl=cudnn" "dense-openvla-7b"
                            [--batch 1] [--iters 30] [--trace-calls 3] [--out DIR]

Each ``--runs`` entry is a variant name followed by KEY=VALUE overrides: config fields, ``batch=N``,
``pad=dup|zero|off`` (``common.SINGLE_ROW_PAD``), ``odd=train|always`` (``common.CUDNN_ODD_PAD``),
and ``xla_...`` XLA compile options for that run's compilation alone (e.g. ``xla_gpu_dot_merger_threshold_mb=0``). For each it writes, under
``--out`` (default ``runs/profile``): ``<tag>.trace.json.gz`` (the device's trace events only),
``<tag>.hlo.txt.gz`` (the optimized HLO, whose ``op_name`` metadata attributes each kernel to a
module) and ``profile.json`` with the summaries; it prints one table per run. ``summarize`` also
reads a saved trace and HLO again (``--from DIR``), so a trace fetched from a GPU is read here.
The saved trace keeps the host's runtime events as well (JAX's dispatch, PjRt's execute, XLA's
command buffers, CUDA API calls; not the Python tracer's), summarized as ``host_top_ms``.

The summary: wall-clock latency p50, the host's dispatch time (until the call returns, before the
device starts), the device's busy time per call (the sum of kernel durations) and the XLA module
span where the trace has that line, the kernel count per call, then the busy time split by
component (dino, siglip, llm dense / pruned layers, lfp router, projectors, head, ...) and by kind
(gemm, attention, gather/scatter/sort, copy, conv, other fusions), and the longest ops.
"""

from __future__ import annotations

import argparse
import collections
import glob
import gzip
import json
import os
import re
import shutil
import sys
import tempfile
import time

# ----------------------------------------------------------------------------- attribution

_OPNAME = re.compile(r'^\s*(?:ROOT\s+)?%?([\w.\-]+) = .*?metadata=\{[^}]*op_name="([^"]*)"')


def hlo_op_names(hlo_text: str) -> dict[str, str]:
    """HLO instruction name -> its jax op_name (the Flax module path and the primitive)."""
    out = {}
    for line in hlo_text.splitlines():
        m = _OPNAME.match(line)
        if m:
            out.setdefault(m.group(1), m.group(2))
    return out


def component(op_name: str, pruning_layers: set[int]) -> str:
    """A kernel's model component from its op_name path."""
    p = op_name
    if "/router/" in p or "router" in p.split("/")[-2:-1]:
        return "lfp_router"
    m = re.search(r"layers_(\d+)", p)
    if m:
        return "llm_pruned_layer" if int(m.group(1)) in pruning_layers else "llm_dense_layer"
    for key in ("dino", "siglip", "projector", "gate", "action_head", "proprio_projector"):
        if f"/{key}" in p or p.startswith(key):
            if key in ("dino", "siglip") and "/film/" in p:
                return f"{key}_film"
            return key
    if "/llm/" in p:
        return "llm_other"
    return "other"


def kind(kernel: str, op: str, op_name: str) -> str:
    s = f"{kernel} {op} {op_name}".lower()
    if "conv" in s.replace("convert", ""):
        return "conv"
    if any(w in s for w in ("cudnn", "flash", "fmha", "dot_product_attention")):
        return "attention"
    if any(w in s for w in ("gemm", "cublas", "nvjet", "dot_general", "dot.", "matmul", "sm90_xmma", "cutlass", "wgmma")):
        return "gemm"
    if any(w in s for w in ("gather", "scatter", "sort", "top_k", "topk", "dynamic-update-slice", "dynamic_update_slice")):
        return "gather/scatter/sort"
    if any(w in s for w in ("copy", "transpose", "concatenate", "memcpy", "memset")):
        return "copy/concat"
    return "other fusion"


# ----------------------------------------------------------------------------- trace reading

def _device_pids(ev) -> set:
    """The trace's accelerator processes ("/device:GPU:0", not the host's "/host:CPU")."""
    return {e["pid"] for e in ev if e.get("ph") == "M" and e.get("name") == "process_name"
            and "/device:" in e["args"]["name"] and "CPU" not in e["args"]["name"]}


def device_events(trace: dict) -> dict:
    """The trace's events on accelerator devices, by line: {'modules': [...], 'ops': [...], 'kernels': [...]}."""
    ev = trace["traceEvents"]
    dev = _device_pids(ev)
    threads = {(e["pid"], e["tid"]): e["args"]["name"] for e in ev
               if e.get("ph") == "M" and e.get("name") == "thread_name" and e["pid"] in dev}
    out = {"modules": [], "ops": [], "kernels": [], "lines": sorted(set(threads.values()))}
    for e in ev:
        if e.get("ph") != "X" or e.get("pid") not in dev:
            continue
        line = threads.get((e["pid"], e["tid"]), "")
        if "XLA Modules" in line:
            out["modules"].append(e)
        elif "XLA Ops" in line:
            out["ops"].append(e)
        elif "Stream" in line or "stream" in line:
            out["kernels"].append(e)
    return out


def _hlo_name(kernel: str) -> str:
    """A fusion kernel's HLO instruction name: ``loop_add_fusion_12`` is ``loop_add_fusion.12``."""
    return re.sub(r"_(\d+)$", r".\1", kernel)


def phase(op_name: str) -> str:
    """A training step's kernel's phase from its op_name: "remat" (a forward recomputed inside the
    backward pass, ``rematted_computation``), "backward" (``transpose(...)``), "forward" (``jvp(...)``)
    or "update" (outside the model: the optimizer, clipping, the schedule)."""
    if "rematted_computation" in op_name:
        return "remat"
    if "transpose(" in op_name:
        return "backward"
    return "forward" if "jvp(" in op_name else "update"


def _kernel_hlo_name(e: dict) -> str:
    """A kernel event's HLO instruction: its ``hlo_op``, or inside a command buffer (whose events
    name the graph there) the instruction named by the kernel itself."""
    op = e.get("args", {}).get("hlo_op", "")
    return _hlo_name(e["name"]) if (not op or op.startswith("command_buffer")) else op


def summarize(trace: dict, hlo, calls: int, pruning_layers: set[int], top: int = 25, phases: bool = False) -> dict:
    """Per call: kernel busy time by component and kind, the kernel count, the longest ops; with
    ``phases`` (a training step's trace) also by ``phase``. ``hlo``: the optimized HLO's text, or
    its ``hlo_op_names`` already taken.

    XLA runs most kernels inside command buffers (CUDA graphs), whose events name the graph, not the
    op, in ``hlo_op``; a fusion kernel's own name is its HLO instruction's, which the HLO's op_name
    metadata attributes to a module. Library kernels (cuBLAS ``nvjet``, cuDNN) carry no HLO name:
    they are attributed to the component of the kernel just before them on the stream (the fusion
    that feeds them), and their kind comes from the library's kernel name."""
    d = device_events(trace)
    names = hlo if isinstance(hlo, dict) else hlo_op_names(hlo)
    by_mod = collections.defaultdict(list)
    for e in d["modules"]:
        by_mod[e["name"]].append(e["dur"])
    main = max(by_mod, key=lambda k: sum(by_mod[k])) if by_mod else None
    spans = sorted(by_mod[main])[-calls:] if main else []
    kernels = sorted(d["kernels"], key=lambda e: e["ts"])
    busy = sum(e["dur"] for e in kernels) / calls
    comp, kinds, per_op, ck, ph = (collections.Counter() for _ in range(5))
    last_c, last_p = "other", "update"
    for e in kernels:
        name = _kernel_hlo_name(e)
        op_name = names.get(name, "")
        c = component(op_name, pruning_layers) if op_name else last_c
        p = phase(op_name) if op_name else last_p
        last_c, last_p = c, p
        k = kind(e["name"], name, op_name)
        comp[c] += e["dur"]
        kinds[k] += e["dur"]
        ck[(c, k)] += e["dur"]
        ph[p] += e["dur"]
        per_op[(name[:60], c, k)] += e["dur"]
    ms = lambda us: round(us / calls / 1e3, 3)
    first, last = (kernels[0]["ts"], kernels[-1]["ts"] + kernels[-1]["dur"]) if kernels else (0, 0)
    out = {
        "device_span_ms_per_call": round(sum(spans) / max(len(spans), 1) / 1e3, 3) if spans else None,
        "kernel_busy_ms_per_call": round(busy / 1e3, 3),
        "kernels_per_call": round(len(kernels) / calls, 1),
        "trace_window_ms_per_call": round((last - first) / calls / 1e3, 3),
        "by_component_ms": {k: ms(v) for k, v in comp.most_common()},
        "by_kind_ms": {k: ms(v) for k, v in kinds.most_common()},
        "by_component_kind_ms": {f"{c} / {k}": ms(v) for (c, k), v in ck.most_common()},
        "top_ops_ms": [[op, c, k, ms(v)] for (op, c, k), v in per_op.most_common(top)],
        "host_top_ms": host_summary(trace, calls),
        "trace_lines": d["lines"],
    }
    if phases:
        out["by_phase_ms"] = {k: ms(v) for k, v in ph.most_common()}
    return out


def _host_event(e: dict, dev: set) -> bool:
    """A host-side runtime event (JAX's dispatch, PjRt's execute, XLA's thunks and command buffers,
    CUDA API calls): any complete event off the devices except the Python tracer's ("$file:line")."""
    return e.get("ph") == "X" and e.get("pid") not in dev and not e.get("name", "").startswith("$")


def host_summary(trace: dict, calls: int, top: int = 20) -> list:
    """The host's runtime events per call, by name: [name, ms per call (inclusive: nested events are
    counted in their parents too), count per call], longest first. Where the host's dispatch time
    goes (argument handling, command-buffer update and launch) before the device starts."""
    ev = trace["traceEvents"]
    dev = _device_pids(ev)
    tot, cnt = collections.Counter(), collections.Counter()
    for e in ev:
        if _host_event(e, dev):
            tot[e["name"][:80]] += e["dur"]
            cnt[e["name"][:80]] += 1
    return [[n, round(v / calls / 1e3, 3), round(cnt[n] / calls, 1)] for n, v in tot.most_common(top)]


def _trim(trace: dict) -> dict:
    """The device processes' events, the host's runtime events (``_host_event``) and the metadata
    naming their processes and threads: a much smaller file than the whole trace."""
    ev = trace["traceEvents"]
    dev = _device_pids(ev)
    return {"traceEvents": [e for e in ev if e.get("pid") in dev or e.get("ph") == "M" or _host_event(e, dev)]}


# ----------------------------------------------------------------------------- running

def read_names(out_dir: str, tag: str) -> dict:
    """A saved run's kernel attribution: from its optimized HLO (``<tag>.hlo.txt.gz``), or, for a
    training step whose HLO is too large to keep, the op names of its traced kernels alone
    (``<tag>.opnames.json.gz``)."""
    path = os.path.join(out_dir, f"{tag}.hlo.txt.gz")
    if os.path.exists(path):
        with gzip.open(path, "rt") as f:
            return hlo_op_names(f.read())
    with gzip.open(os.path.join(out_dir, f"{tag}.opnames.json.gz"), "rt") as f:
        return json.load(f)


def traced_names(trace: dict, names: dict) -> dict:
    """The entries of ``names`` (HLO instruction -> op_name) that the trace's kernels use."""
    used = {_kernel_hlo_name(e) for e in device_events(trace)["kernels"]}
    return {k: v for k, v in names.items() if k in used}


def capture(run_once, calls: int) -> dict:
    """``run_once()`` (which blocks until its call is done) ``calls`` times under ``jax.profiler``:
    the trace, trimmed (``_trim``)."""
    import jax

    tmp = tempfile.mkdtemp(prefix="cogvla-trace-")
    try:
        with jax.profiler.trace(tmp):
            for _ in range(calls):
                run_once()
        path, = glob.glob(os.path.join(tmp, "**", "*.trace.json.gz"), recursive=True)
        with gzip.open(path, "rt") as f:
            return _trim(json.load(f))
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def save_gz(path: str, obj) -> None:
    """``obj`` (text, or anything JSON) gzipped at ``path``, written atomically."""
    tmp = path + ".tmp"
    with gzip.open(tmp, "wt") as f:
        f.write(obj) if isinstance(obj, str) else json.dump(obj, f)
    os.replace(tmp, path)


def parse_option(v: str):
    """An XLA compile option's value from text: true/false, an int, or the string itself."""
    if v.lower() in ("true", "false"):
        return v.lower() == "true"
    try:
        return int(v)
    except ValueError:
        return v


_PARAMS: dict = {}  # the last variant's parameters, reused by a run whose parameter tree is the same


def profile_run(spec: str, batch: int, iters: int, trace_calls: int, out_dir: str, log) -> dict:
    import jax
    import numpy as np

    import configs
    from cogvla_jax.lfp import schedule_for
    from cogvla_jax.model import CogVLA, random_observation

    from runtime.provenance import device_name

    from cogvla_jax import common

    name, *sets = spec.split()
    overrides = dict(s.split("=", 1) for s in sets)
    batch = int(overrides.pop("batch", batch))
    common.SINGLE_ROW_PAD["mode"] = overrides.pop("pad", "dup")
    common.CUDNN_ODD_PAD["mode"] = overrides.pop("odd", "train")
    options = {k: parse_option(overrides.pop(k)) for k in list(overrides) if k.startswith("xla_")}
    cfg = configs.get(name, overrides)
    tag = re.sub(r"[^A-Za-z0-9.]+", "_", spec).strip("_") + f"_b{batch}"
    from cogvla_jax.model import param_shapes

    t0 = time.perf_counter()
    shapes = param_shapes(cfg)
    tree = jax.tree_util.tree_map(lambda a: (a.shape, str(a.dtype)), shapes)
    if _PARAMS.get("tree") != tree:
        _PARAMS.clear()
        from bench import bench_params

        params = bench_params(cfg, shapes=shapes)
        jax.block_until_ready(params)
        _PARAMS.update(tree=tree, params=params)
    params = _PARAMS["params"]
    init_s = time.perf_counter() - t0
    model = CogVLA(cfg)
    fwd = jax.jit(lambda p, o: model.apply({"params": p}, o))
    obs = jax.device_put(random_observation(cfg, batch, seed=batch))
    t0 = time.perf_counter()
    compiled = fwd.lower(params, obs).compile(options or None)
    compile_s = time.perf_counter() - t0
    for _ in range(3):
        jax.block_until_ready(compiled(params, obs))
    lat, disp = [], []
    for _ in range(iters):
        t1 = time.perf_counter()
        out = compiled(params, obs)
        disp.append(time.perf_counter() - t1)   # the host's own time to launch the call
        jax.block_until_ready(out)
        lat.append(time.perf_counter() - t1)
    trace = capture(lambda c=compiled, p=params: jax.block_until_ready(c(p, obs)), trace_calls)
    hlo = compiled.as_text()
    os.makedirs(out_dir, exist_ok=True)
    save_gz(os.path.join(out_dir, f"{tag}.trace.json.gz"), trace)
    save_gz(os.path.join(out_dir, f"{tag}.hlo.txt.gz"), hlo)
    pruning = {i for i, k in enumerate(schedule_for(cfg)) if k is not None}
    res = {"run": spec, "tag": tag, "batch": batch, "device": device_name(), "init_s": round(init_s, 1),
           "compile_s": round(compile_s, 1), "latency_ms_p50": round(float(np.percentile(lat, 50)) * 1e3, 3),
           "latency_ms_p90": round(float(np.percentile(lat, 90)) * 1e3, 3), "iters": iters,
           "dispatch_ms_p50": round(float(np.percentile(disp, 50)) * 1e3, 3),
           "trace_calls": trace_calls, "pruning_layers": sorted(pruning),
           **summarize(trace, hlo, trace_calls, pruning)}
    res["compile_options"] = options
    log(table(res))
    del params, compiled
    jax.clear_caches()
    return res


def table(r: dict) -> str:
    lines = [f"== {r['run']} (batch {r['batch']}, {r['device']}): p50 {r['latency_ms_p50']} ms wall, "
             f"dispatch {r.get('dispatch_ms_p50')} ms, kernel busy {r['kernel_busy_ms_per_call']} ms, "
             f"{r['kernels_per_call']} kernels/call, compile {r.get('compile_s')} s"]
    lines.append("  by component: " + ", ".join(f"{k} {v}" for k, v in r["by_component_ms"].items()))
    lines.append("  by kind: " + ", ".join(f"{k} {v}" for k, v in r["by_kind_ms"].items()))
    if r.get("by_phase_ms"):
        lines.append("  by phase: " + ", ".join(f"{k} {v}" for k, v in r["by_phase_ms"].items()))
    lines.append("  top ops (ms/call):")
    lines += [f"    {v:8.3f}  {k:20s} {c:18s} {op}" for op, c, k, v in r["top_ops_ms"][:12]]
    if r.get("host_top_ms"):
        lines.append("  host events (ms/call inclusive, count/call):")
        lines += [f"    {v:8.3f}  {n:8.1f}x  {name}" for name, v, n in r["host_top_ms"][:12]]
    return "\n".join(lines)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--runs", nargs="+", default=["cogvla-7b"], help='each: "VARIANT [KEY=VALUE ...]"')
    p.add_argument("--batch", type=int, default=1)
    p.add_argument("--iters", type=int, default=30)
    p.add_argument("--trace-calls", type=int, default=3)
    p.add_argument("--out", default=os.path.join("runs", "profile"))
    p.add_argument("--from", dest="from_dir", default=None,
                   help="summarize the traces saved in this directory again (no device needed)")
    a = p.parse_args(argv)
    if a.batch < 1 or a.iters < 1 or a.trace_calls < 1:
        p.error("--batch, --iters and --trace-calls must be positive")
    log = lambda m: print(m, flush=True)
    if a.from_dir:
        from train.checkpoint import read_json

        prev = read_json(os.path.join(a.from_dir, "profile.json"), "--from")
        for r in (r for r in prev["runs"] if "tag" in r):
            with gzip.open(os.path.join(a.from_dir, f"{r['tag']}.trace.json.gz"), "rt") as f:
                trace = json.load(f)
            r.update(summarize(trace, read_names(a.from_dir, r["tag"]), r["trace_calls"], set(r["pruning_layers"]),
                               phases="by_phase_ms" in r))
            log(table(r))
        from runtime.atomic import write_json

        write_json(os.path.join(a.from_dir, "profile.json"), prev)
        return 0
    for spec in a.runs:
        for s in spec.split()[1:]:
            if "=" not in s:
                p.error(f"--runs: overrides are KEY=VALUE; got {s!r} in {spec!r}")
            key, val = s.split("=", 1)
            allowed = {"pad": ("dup", "zero", "off"), "odd": ("train", "always")}.get(key)
            if allowed and val not in allowed:
                p.error(f"--runs: {key} must be one of {'|'.join(allowed)}; got {val!r} in {spec!r}")
    from runtime.atomic import write_json

    runs, failed = [], 0
    for spec in a.runs:
        try:
            runs.append(profile_run(spec, a.batch, a.iters, a.trace_calls, a.out, log))
        except Exception as e:  # noqa: BLE001 - one run's bad option or failed compile: the others still run
            failed += 1
            log(f"== {spec}: failed: {type(e).__name__}: {str(e)[:2000]}")
            runs.append({"run": spec, "failed": f"{type(e).__name__}: {str(e)[:2000]}"})
        write_json(os.path.join(a.out, "profile.json"), {"runs": runs})
    print(f"wrote {os.path.join(a.out, 'profile.json')}", file=sys.stderr)
    return 1 if failed else 0


if __name__ == "__main__":
    raise SystemExit(main())
