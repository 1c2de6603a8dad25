import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import configs
from cogvla_jax.catten import build_mask
from cogvla_jax.config import ConfigError, LFPConfig
from cogvla_jax.lfp import keep_counts, mean_keep_fraction, schedule_summary, solve_eta
from cogvla_jax.llama import DecoderLayer
from cogvla_jax.model import make_loss, seq_layout

from conftest import make_obs, model_bundle

EXPECTED_128 = [None] * 8 + [108, 103, 97, 92, 86, 80, 73, 67, 60, 54, 47, 41, 35, 30, 24, 19] + [19] * 8


def test_kept_counts_full_schedule():
    assert list(keep_counts(32, 128, LFPConfig(eta=0.5))) == EXPECTED_128


def test_openvla_7b_config_uses_that_schedule():
    r = schedule_summary(configs.get("openvla-7b"))
    assert r["kept_per_layer"] == [128 if k is None else k for k in EXPECTED_128]
    assert r["pruning_layers"] == list(range(8, 32))


def test_no_lfp_means_no_pruning():
    assert keep_counts(32, 128, LFPConfig(use_lfp=False)) == (None,) * 32


@pytest.mark.parametrize("s1,s2", configs.ALLOCATIONS)
def test_allocation_configs(s1, s2):
    cfg = configs.get(f"openvla-7b-alloc{s1}x{s2}")
    assert cfg.efa.num_agg_tokens == 256 // s1
    assert cfg.num_visual_tokens == 2 * 256 // s1
    counts = keep_counts(32, cfg.num_visual_tokens, cfg.lfp)
    frac = mean_keep_fraction(counts, cfg.num_visual_tokens)
    # Integer kept counts: within one token per layer on average of the target 1/s2.
    assert abs(frac - 1 / s2) <= 1.0 / cfg.num_visual_tokens + 1e-9, (frac, 1 / s2)


def test_solve_eta_is_monotone_and_reports_unreachable_targets():
    lfp = LFPConfig()
    etas = [solve_eta(32, 128, t, lfp) for t in (0.25, 0.5, 0.75)]
    assert etas == sorted(etas)
    with pytest.raises(ConfigError, match="lfp.floor"):
        solve_eta(32, 128, 0.1, lfp)


# ----------------------------------------------------------------------------- pruned layer


def _layer_setup(task_guided=True, k=3, seed=0, released=False):
    cfg = configs.get("tiny")
    cfg = dataclasses.replace(cfg, lfp=dataclasses.replace(cfg.lfp, task_guided=task_guided, film_into_layer=not released,
                                                           film_pool="proprio+prompt" if released else "prompt"))
    layout = seq_layout(cfg)
    layer = DecoderLayer(cfg.llm, cfg.lfp, k, cfg.attention, layout, jnp.float32, jnp.float32, "xla")
    rng = np.random.default_rng(seed)
    b, s, w = 2, layout.length, cfg.llm.width
    x = jnp.asarray(rng.normal(size=(b, s, w)).astype(np.float32))
    obs = make_obs(cfg, batch=b, seed=seed)
    valid = np.ones((b, s), bool)
    valid[:, layout.span("prompt")] = obs.prompt_mask
    valid = jnp.asarray(valid)
    pm = jnp.asarray(obs.prompt_mask)
    positions = jnp.cumsum(valid, axis=1) - 1
    mask = build_mask(layout.group_ids(), valid, cfg.attention)
    params = jax.jit(layer.init)(jax.random.PRNGKey(seed), x, valid, positions, mask, pm)
    return cfg, layout, layer, params, x, valid, positions, mask, pm


@pytest.mark.parametrize("task_guided,released", [(True, False), (False, False), (True, True)])
def test_pruned_layer_equals_dense_masked_reference(task_guided, released):
    """``released``: the released code's LLM-FiLM (lfp.film_into_layer=false, lfp.film_pool=proprio+prompt):
    the FiLM picks the tokens, the layer reads them un-modulated."""
    cfg, layout, layer, params, x, valid, positions, mask, pm = _layer_setup(task_guided, released=released)
    out, kept = jax.jit(layer.apply)(params, x, valid, positions, mask, pm)
    assert kept is None                                        # a router layer passes no FastV choice on

    # Reference: the same layer run densely over the whole sequence, with an attention mask that
    # keeps exactly the selected visual tokens (plus every non-visual token), RoPE positions
    # counted over the kept tokens, and identity for the pruned ones.
    h = jax.jit(lambda p, x: layer.apply(p, x, method=lambda m, x: m.input_layernorm(x)))(params, x)
    hv, s_vis, s_other = jax.jit(lambda p, h, pm: layer.apply(p, h, pm, method=DecoderLayer.route))(params, h, pm)
    vs = layout.span("visual")
    sel = np.sort(np.argsort(-np.asarray(s_vis), axis=1)[:, : layer.keep], axis=1)
    keep = np.ones(x.shape[:2], bool)
    keep[:, vs] = False
    for b in range(x.shape[0]):
        keep[b, vs.start + sel[b]] = True
    keep = jnp.asarray(keep)
    pos_ref = jnp.cumsum(keep & valid, axis=1) - 1
    mask_ref = build_mask(layout.group_ids(), valid & keep, cfg.attention)
    h_ref = h if released else h.at[:, vs].set(hv)
    scale_ref = jnp.concatenate([s_other[:, : vs.start], s_vis, s_other[:, vs.start:]], axis=1)
    ref = jax.jit(lambda *a: layer.apply(*a, method=DecoderLayer.block))(params, x, h_ref, pos_ref, mask_ref, scale_ref)
    ref = jnp.where(keep[..., None], ref, x)

    np.testing.assert_allclose(np.asarray(out), np.asarray(ref), rtol=1e-5, atol=1e-5)
    # Pruned visual tokens are untouched; kept ones changed.
    pruned = ~np.asarray(keep)
    np.testing.assert_array_equal(np.asarray(out)[pruned], np.asarray(x)[pruned])
    assert not np.allclose(np.asarray(out)[np.asarray(keep)], np.asarray(x)[np.asarray(keep)])
    if released:
        # the same parameters under the paper's semantics: another pool (so other scores) and FiLM'd inputs
        paper = DecoderLayer(cfg.llm, dataclasses.replace(cfg.lfp, film_into_layer=True, film_pool="prompt"), layer.keep,
                             cfg.attention, layout, jnp.float32, jnp.float32, "xla")
        _, s_paper, _ = jax.jit(lambda p, h, pm: paper.apply(p, h, pm, method=DecoderLayer.route))(params, h, pm)
        assert not np.allclose(np.asarray(s_paper), np.asarray(s_vis))
        assert not np.allclose(np.asarray(jax.jit(paper.apply)(params, x, valid, positions, mask, pm)[0]), np.asarray(out))


def test_fastv_keeps_what_its_layer_attends_to_and_prunes_like_the_masked_reference():
    """lfp.selector="fastv": the dense layer before the first pruning layer picks the visual tokens
    that the queries after the visual group weight most (softmax over its own q, k, averaged over
    heads and valid queries, checked here in numpy); every later layer keeps exactly those, runs
    as the dense layer on the masked sequence would, with no router and no FFN scaling."""
    from cogvla_jax import lfp

    cfg, small = configs.get("small-fastv"), configs.get("small")
    # every patch of both towers in (no Stage 1), and from layer 2 on the base's mean visual tokens a layer
    assert (cfg.num_visual_tokens, cfg.efa.use_agg_tokens, cfg.efa.encoder_film, cfg.efa.use_gate) == (512, False, False, False)
    assert cfg.lfp.selector == "fastv" and lfp.schedule_for(cfg) == (None, None) + (68,) * 6
    assert int(small.num_visual_tokens * lfp.mean_keep_fraction(lfp.schedule_for(small), 128)) == 68
    tiny = configs.get("tiny")
    cfg = dataclasses.replace(tiny, lfp=dataclasses.replace(tiny.lfp, selector="fastv", fastv_layer=1, fastv_keep=0.5))
    layout, k = seq_layout(cfg), 4
    pick = DecoderLayer(cfg.llm, cfg.lfp, None, cfg.attention, layout, jnp.float32, jnp.float32, "xla", k)
    prune = DecoderLayer(cfg.llm, cfg.lfp, k, cfg.attention, layout, jnp.float32, jnp.float32, "xla")
    _, _, _, _, x, valid, positions, mask, pm = _layer_setup()
    params = jax.jit(prune.init)(jax.random.PRNGKey(1), x, valid, positions, mask, pm, jnp.zeros((2, k), jnp.int32))
    assert "router" not in params["params"]
    y, kept = jax.jit(pick.apply)(params, x, valid, positions, mask, pm)
    # the reference: the layer's own RoPE'd q and k, in numpy
    h = jax.jit(lambda p, x: pick.apply(p, x, method=lambda m, x: m.input_layernorm(x)))(params, x)
    _, (q, kk) = jax.jit(lambda p, h: pick.apply(p, h, positions, mask, True, method=lambda m, *a: m.self_attn(*a)))(params, h)
    q, kk, m, v = (np.asarray(a, np.float64) for a in (q, kk, mask, valid))
    logits = np.einsum("bqhd,bkhd->bhqk", q, kk) / np.sqrt(q.shape[-1])
    logits = np.where(m[:, None], logits, -np.inf)
    p = np.exp(logits - logits.max(-1, keepdims=True))
    p /= p.sum(-1, keepdims=True)
    vs = layout.span("visual")
    score = np.einsum("bq,bqv->bv", v[:, vs.stop:], p[:, :, vs.stop:, vs].mean(1)) / v[:, vs.stop:].sum(1, keepdims=True)
    np.testing.assert_array_equal(np.asarray(kept), np.sort(np.argsort(-score, axis=1)[:, :k], axis=1))
    np.testing.assert_allclose(np.asarray(y), np.asarray(jax.jit(pick.apply)(params, x, valid, positions, mask, pm)[0]))
    # a later layer on that choice equals the dense layer on the sequence with the rest masked out
    out, passed = jax.jit(prune.apply)(params, x, valid, positions, mask, pm, kept)
    np.testing.assert_array_equal(np.asarray(passed), np.asarray(kept))
    keep = np.ones(x.shape[:2], bool)
    keep[:, vs] = False
    for b in range(x.shape[0]):
        keep[b, vs.start + np.asarray(kept)[b]] = True
    keep = jnp.asarray(keep)
    ref = jax.jit(lambda *a: prune.apply(*a, method=DecoderLayer.block))(
        params, x, h, jnp.cumsum(keep & valid, axis=1) - 1, build_mask(layout.group_ids(), valid & keep, cfg.attention))
    ref = jnp.where(keep[..., None], ref, x)
    np.testing.assert_allclose(np.asarray(out), np.asarray(ref), rtol=1e-5, atol=1e-5)
    with pytest.raises(ValueError, match="a FastV pruning layer needs the kept visual tokens"):
        prune.apply(params, x, valid, positions, mask, pm)
    with pytest.raises(ConfigError, match="lfp.fastv_layer: expected 1..3"):
        lfp.schedule_for(dataclasses.replace(cfg, lfp=dataclasses.replace(cfg.lfp, fastv_layer=4)))


@pytest.fixture(scope="module")
def grad_case(tiny):
    cfg, params, _ = tiny
    obs = make_obs(cfg, batch=2, seed=3)
    target = np.random.default_rng(0).uniform(-1, 1, (2, cfg.action.chunk, cfg.action.dim)).astype(np.float32)
    grads = jax.jit(jax.grad(make_loss(cfg).unchecked))(params, obs, target)
    return params, obs, target, grads


def test_router_parameters_receive_gradients(tiny, grad_case):
    cfg = tiny[0]
    grads = grad_case[3]
    routers = {f"layers_{i}": grads["llm"][f"layers_{i}"]["router"] for i in schedule_summary(cfg)["pruning_layers"]}
    assert routers, "tiny config has no pruning layers"
    for layer_name, g in routers.items():
        for path, leaf in jax.tree_util.tree_flatten_with_path(g)[0]:
            name = layer_name + "/" + "/".join(str(getattr(p, "key", p)) for p in path)
            assert np.isfinite(np.asarray(leaf)).all(), name
            assert float(jnp.abs(leaf).max()) > 0, f"zero gradient at {name}"


def test_remat_gives_the_same_gradients(grad_case):
    params, obs, target, grads = grad_case
    remat = configs.get("tiny", {"remat": "true"})
    grads_remat = jax.jit(jax.grad(make_loss(remat).unchecked))(params, obs, target)
    flat, _ = jax.tree_util.tree_flatten_with_path(grads)
    other = jax.tree_util.tree_leaves(grads_remat)
    assert len(flat) == len(other)
    for (path, a), b in zip(flat, other):
        np.testing.assert_allclose(np.asarray(b), np.asarray(a), rtol=1e-4, atol=1e-7, err_msg=jax.tree_util.keystr(path))
