"""The performance changes compute the same function: the patch embedding as a matrix product, the
two-row padding of one-row products, the cuDNN attention path's odd-length padding (checked here with
XLA standing in for cuDNN), the default XLA flags, and the profiler's kernel attribution."""

from __future__ import annotations

import flax.linen as nn
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from cogvla_jax import common
from cogvla_jax.vision import PatchProj
from runtime import xla_flags


@pytest.mark.parametrize("size", [28, 31])
def test_patch_projection_is_the_strided_convolution(size):
    x = jax.random.normal(jax.random.PRNGKey(1), (2, size, size, 3))
    proj = PatchProj(16, 14, jnp.float32, jnp.float32)
    conv = nn.Conv(16, (14, 14), strides=(14, 14), padding="VALID")
    v = proj.init(jax.random.PRNGKey(0), x)
    # the same parameters (names, shapes and initial values) as nn.Conv's
    assert jax.tree_util.tree_all(jax.tree_util.tree_map(lambda a, b: bool(jnp.array_equal(a, b)),
                                                         v, conv.init(jax.random.PRNGKey(0), x)))
    got, ref = proj.apply(v, x), conv.apply(v, x).reshape(2, -1, 16)
    assert got.shape == ref.shape == (2, (size // 14) ** 2, 16)
    np.testing.assert_allclose(got, ref, rtol=1e-5, atol=1e-5)


def test_single_row_padding_keeps_the_values(monkeypatch):
    layer = common.dense(24, "x", jnp.float32, jnp.float32)
    x = jax.random.normal(jax.random.PRNGKey(0), (1, 1, 40))
    v = layer.init(jax.random.PRNGKey(1), x)
    lora = {"a": jax.random.normal(jax.random.PRNGKey(2), (40, 4)), "b": jax.random.normal(jax.random.PRNGKey(3), (4, 24))}
    monkeypatch.setitem(common.SINGLE_ROW_PAD, "min_weights", 0)
    outs = {}
    for mode in ("off", "dup", "zero"):
        monkeypatch.setitem(common.SINGLE_ROW_PAD, "mode", mode)
        outs[mode] = (layer.apply(v, x), layer.apply({**v, "lora": lora}, x), layer.apply(v, x[0, 0]))
    for mode in ("dup", "zero"):
        for got, ref in zip(outs[mode], outs["off"]):
            assert got.shape == ref.shape
            np.testing.assert_allclose(got, ref, rtol=1e-5, atol=1e-5)
    assert outs["off"][0].shape == (1, 1, 24) and outs["off"][2].shape == (24,)


@pytest.mark.parametrize("masked", [False, True])
def test_odd_lengths_padded_for_cudnn_compute_the_same_attention(monkeypatch, masked):
    """cuDNN's path with XLA's kernel standing in for cuDNN's: an odd length runs unpadded in the
    forward and padded by one token (an even length, which cuDNN's training kernels need) where its
    gradient is taken; ``CUDNN_ODD_PAD["mode"] = "always"`` pads the forward too. The same values
    and gradients every way."""
    real = jax.nn.dot_product_attention
    seen = []

    def stand_in(q, k, v, mask=None, key_value_seq_lengths=None, implementation=None):
        assert implementation == "cudnn"
        seen.append(q.shape[1])
        return real(q, k, v, mask=mask, key_value_seq_lengths=key_value_seq_lengths, implementation="xla")

    monkeypatch.setattr(jax.nn, "dot_product_attention", stand_in)
    monkeypatch.setattr(common, "attention_backend", lambda impl, dtype, head_dim: "cudnn")
    r = np.random.default_rng(0)
    q, k, v = (jnp.asarray(r.normal(size=(2, 7, 3, 8)), jnp.float32) for _ in range(3))
    mask = jnp.asarray(r.random((2, 7, 7)) > 0.4).at[:, :, 0].set(True) if masked else None
    ref_fn = lambda q: real(q, k, v, mask=None if mask is None else mask[:, None], implementation="xla")
    got_fn = lambda q: common.attention(q, k, v, mask, "cudnn")
    g_ref = jax.grad(lambda q: (ref_fn(q) ** 2).sum())(q)
    for mode, fwd_len in (("train", 7), ("always", 8)):
        monkeypatch.setitem(common.CUDNN_ODD_PAD, "mode", mode)
        seen.clear()
        np.testing.assert_allclose(got_fn(q), ref_fn(q), rtol=1e-5, atol=1e-5)
        assert seen == [fwd_len]
        seen.clear()
        g_got = jax.jit(jax.grad(lambda q: (got_fn(q) ** 2).sum()))(q)
        np.testing.assert_allclose(g_got, g_ref, rtol=1e-5, atol=1e-5)
        assert seen and all(n % 2 == 0 for n in seen), seen     # a gradient only through even lengths


def test_auto_attention_is_xla_off_gpu_and_for_float32():
    assert common.attention_backend("auto", jnp.float32, 64) == "xla"
    assert common.attention_backend("xla", jnp.bfloat16, 64) == "xla"
    assert common.attention_backend("cudnn", jnp.float32, 64) == "cudnn"   # forced: the caller's choice
    if jax.default_backend() != "gpu":
        assert common.attention_backend("auto", jnp.bfloat16, 64) == "xla"


def test_default_xla_flags_never_override_the_users():
    env = {}
    assert xla_flags.apply(env) == " ".join(xla_flags.DEFAULTS)
    env = {"XLA_FLAGS": "--xla_gpu_dot_merger_threshold_mb=32 --xla_force_host_platform_device_count=8"}
    assert xla_flags.apply(env) == "--xla_gpu_dot_merger_threshold_mb=32 --xla_force_host_platform_device_count=8"
    env = {"XLA_FLAGS": "--xla_force_host_platform_device_count=8", "COGVLA_XLA_DEFAULTS": "0"}
    assert xla_flags.apply(env) == "--xla_force_host_platform_device_count=8"
    import os

    assert "--xla_gpu_dot_merger_threshold_mb" in os.environ.get("XLA_FLAGS", "") or \
        os.environ.get("COGVLA_XLA_DEFAULTS") == "0"          # applied on import of cogvla_jax


def test_profile_attributes_graph_kernels_to_modules():
    from bench.profile import summarize

    hlo = "\n".join([
        '  %fusion.12 = bf16[1,4]{1,0} fusion(%p), kind=kLoop, metadata={op_name="jit(f)/CogVLA/llm/layers_9/layers_9.block/mlp/mul"}',
        '  %input_reduce_fusion.3 = f32[4]{0} fusion(%p), kind=kInput, metadata={op_name="jit(f)/CogVLA/llm/layers_9/layers_9.route/router/film_gamma/fc1/dot_general"}',
        '  %gemm_fusion_dot.7 = bf16[4]{0} fusion(%p), kind=kCustom, metadata={op_name="jit(f)/CogVLA/CogVLA.encode_images/dino/blocks_0/attn/qkv/dot_general"}',
        '  %loop_add_fusion = bf16[4]{0} fusion(%p), kind=kLoop, metadata={op_name="jit(f)/CogVLA/llm/layers_1/layers_1.block/add"}',
    ])
    meta = [{"ph": "M", "name": "process_name", "pid": 1, "args": {"name": "/device:GPU:0"}},
            {"ph": "M", "name": "thread_name", "pid": 1, "tid": 7, "args": {"name": "Stream #7(Compute)"}}]
    ev = lambda ts, name, dur: {"ph": "X", "pid": 1, "tid": 7, "ts": ts, "dur": dur, "name": name,
                                "args": {"hlo_op": "command_buffer_1"}}
    kernels = [ev(0, "gemm_fusion_dot_7", 10.0), ev(20, "nvjet_sm90_tst_128x64", 30.0), ev(60, "fusion_12", 5.0),
               ev(70, "input_reduce_fusion_3", 8.0), ev(80, "loop_add_fusion", 2.0)]
    s = summarize({"traceEvents": meta + kernels}, hlo, calls=1, pruning_layers={9})
    assert s["kernels_per_call"] == 5 and s["kernel_busy_ms_per_call"] == pytest.approx(0.055)
    # the library kernel (no HLO name) goes to the component of the kernel before it
    assert s["by_component_ms"] == {"dino": 0.04, "llm_pruned_layer": 0.005, "lfp_router": 0.008, "llm_dense_layer": 0.002}
    assert s["by_kind_ms"]["gemm"] == pytest.approx(0.048)
    assert s["host_top_ms"] == []                       # a trace of device events only


def test_profile_sums_host_runtime_events_per_call():
    from bench.profile import _trim, host_summary

    meta = [{"ph": "M", "name": "process_name", "pid": 1, "args": {"name": "/device:GPU:0"}},
            {"ph": "M", "name": "process_name", "pid": 2, "args": {"name": "/host:CPU"}}]
    ev = lambda pid, name, dur: {"ph": "X", "pid": pid, "tid": 1, "ts": 0, "dur": dur, "name": name}
    events = [ev(2, "PjRtStreamExecutorLoadedExecutable::Execute", 3000.0), ev(2, "CommandBufferThunk::ExecuteOnStream", 2000.0),
              ev(2, "PjRtStreamExecutorLoadedExecutable::Execute", 1000.0), ev(2, "$profiler.py:307 trace", 9000.0),
              ev(1, "fusion_1", 50.0)]
    trace = {"traceEvents": meta + events}
    assert host_summary(trace, calls=2) == [["PjRtStreamExecutorLoadedExecutable::Execute", 2.0, 1.0],
                                            ["CommandBufferThunk::ExecuteOnStream", 1.0, 0.5]]
    kept = _trim(trace)["traceEvents"]
    assert len(kept) == len(meta) + 4 and not any(e["name"].startswith("$") for e in kept)


def test_training_takes_xla_attention_unless_cudnn_is_asked_for():
    import configs
    from train.step import training_attention

    assert training_attention(configs.get("tiny")).attention_impl == "xla"            # auto
    assert training_attention(configs.get("tiny", {"attention_impl": "cudnn"})).attention_impl == "cudnn"
    assert training_attention(configs.get("tiny"), "cudnn").attention_impl == "cudnn"         # train.attention
    assert configs.get("tiny").attention_impl == "auto"                                # what a checkpoint keeps


def test_profile_splits_a_training_step_by_phase():
    from bench.profile import phase, summarize, traced_names

    names = {"fusion.1": "jit(step)/jvp(CogVLA)/llm/layers_9/layers_9.block/mlp/mul",
             "fusion.2": "jit(step)/transpose(jvp(CogVLA))/llm/jvp(CogVLA)/llm/checkpoint/rematted_computation/layers_9/mlp/mul",
             "fusion.3": "jit(step)/transpose(jvp(CogVLA))/llm/jvp(CogVLA)/llm/checkpoint/layers_9/layers_9.block/mlp/mul",
             "fusion.4": "jit(step)/jit(tree_bias_correction)/div",
             "fusion.5": "jit(step)/never/traced"}
    assert [phase(names[f"fusion.{i}"]) for i in range(1, 5)] == ["forward", "remat", "backward", "update"]
    meta = [{"ph": "M", "name": "process_name", "pid": 1, "args": {"name": "/device:GPU:0"}},
            {"ph": "M", "name": "thread_name", "pid": 1, "tid": 7, "args": {"name": "Stream #7(Compute)"}}]
    ev = lambda ts, name, dur: {"ph": "X", "pid": 1, "tid": 7, "ts": ts, "dur": dur, "name": name,
                                "args": {"hlo_op": "command_buffer_1"}}
    # two steps; the cuBLAS kernel after fusion_3 takes its phase (backward)
    kernels = [ev(t0 + t, n, d) for t0 in (0, 1000) for t, n, d in
               [(0, "fusion_1", 10.0), (20, "fusion_2", 20.0), (50, "fusion_3", 30.0), (90, "nvjet_sm90_x", 40.0), (140, "fusion_4", 6.0)]]
    trace = {"traceEvents": meta + kernels}
    assert traced_names(trace, names) == {k: v for k, v in names.items() if k != "fusion.5"}
    s = summarize(trace, names, calls=2, pruning_layers={9}, phases=True)
    assert s["by_phase_ms"] == {"backward": 0.07, "remat": 0.02, "forward": 0.01, "update": 0.006}
    assert "by_phase_ms" not in summarize(trace, names, calls=2, pruning_layers={9})


def test_train_trace_saves_a_summary_that_profile_reads_again(tmp_path):
    import configs
    from bench.model import _trace_train
    from bench.profile import main as profile_main

    step = jax.jit(lambda s, f, b: (s + f * b, {"loss": jnp.sum(s)})).lower(jnp.ones(4), jnp.ones(4), 1.0).compile()
    summary, state = _trace_train(step, jnp.ones(4), jnp.ones(4), 1.0, 3, configs.get("tiny"), "t", str(tmp_path), calls=2)
    np.testing.assert_allclose(state, 3.0)                      # both traced steps ran, the state threaded
    assert set(summary) >= {"by_phase_ms", "kernel_busy_ms_per_call", "host_top_ms"}
    for f in ("t.trace.json.gz", "t.opnames.json.gz", "profile.json"):
        assert (tmp_path / f).exists()
    assert profile_main(["--from", str(tmp_path)]) == 0


def test_profile_rejects_an_unknown_padding_mode_before_running(capsys):
    from bench.profile import main as profile_main

    for spec, field in (("tiny odd=sometimes", "odd must be one of train|always"),
                        ("tiny pad=twice", "pad must be one of dup|zero|off")):
        with pytest.raises(SystemExit):
            profile_main(["--runs", spec, "--out", "/nonexistent/never-written"])
        assert field in capsys.readouterr().err
