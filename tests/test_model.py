import dataclasses

import jax
import numpy as np
import pytest

import configs
from cogvla_jax.config import ConfigError
from cogvla_jax.model import make_apply
from cogvla_jax.tokenizer import ByteTokenizer, tokenize_instructions
from cogvla_jax.types import InputError, Observation

from conftest import INSTRUCTIONS, make_obs, model_bundle


@pytest.mark.parametrize("name,images,chunk,dim", [("tiny-1img", 1, 8, 7), ("tiny", 2, 8, 7), ("tiny-3img", 3, 8, 7),
                                                   ("tiny-aloha", 3, 25, 14)])
def test_output_shapes(name, images, chunk, dim):
    cfg, params, apply = model_bundle(name)
    assert cfg.num_images == images
    out = np.asarray(apply(params, make_obs(cfg, batch=2)))
    assert out.shape == (2, chunk, dim) and out.dtype == np.float32
    assert np.isfinite(out).all()


def test_compiles_once_across_contents_and_instruction_lengths(tiny):
    cfg, params, _ = tiny
    apply = make_apply(cfg)  # a fresh jit, so the count is this test's own
    outs = []
    for seed, instrs in enumerate([INSTRUCTIONS[:2], ["go", "put both the alphabet soup and the cream cheese box in the basket"],
                                   ["turn on the stove", "x" * 60]]):
        outs.append(np.asarray(apply(params, make_obs(cfg, batch=2, seed=seed, instructions=instrs))))
    assert apply.jitted._cache_size() == 1
    assert not np.allclose(outs[0], outs[1])


def test_padding_is_invisible(tiny):
    cfg, params, apply = tiny
    obs = make_obs(cfg, batch=2, seed=5)
    tokens = np.array(obs.prompt_tokens)
    tokens[~np.asarray(obs.prompt_mask)] = 77  # rewrite every padded slot
    other = dataclasses.replace(obs, prompt_tokens=tokens)
    np.testing.assert_allclose(np.asarray(apply(params, obs)), np.asarray(apply(params, other)), rtol=1e-6, atol=1e-6)


def test_samples_do_not_interact(tiny):
    cfg, params, apply = tiny
    obs = make_obs(cfg, batch=2, seed=6)
    both = np.asarray(apply(params, obs))
    for i in range(2):
        one = jax.tree_util.tree_map(lambda a: a[i:i + 1], obs)
        np.testing.assert_allclose(np.asarray(apply(params, one))[0], both[i], rtol=1e-5, atol=1e-5)


@pytest.mark.parametrize("name", ["tiny-causal", "tiny-bidirectional", "tiny-no-agg", "tiny-no-gate", "tiny-no-lfp",
                                  "tiny-untargeted-pruning", "tiny-no-stage1", "tiny-dense", "tiny-fastv"])
def test_ablations_build_run_and_change_the_output(tiny, name):
    cfg, params, apply = model_bundle(name)
    obs = make_obs(cfg, batch=2, seed=7)
    out = np.asarray(apply(params, obs))
    assert out.shape == (2, cfg.action.chunk, cfg.action.dim) and np.isfinite(out).all()
    base_params = tiny[1]
    if name == "tiny-no-gate":
        # At the 0.02 init scale the gate's logits are ~0, i.e. already 0.5/0.5; sharpen it.
        base_params = {**base_params, "gate": jax.tree_util.tree_map(lambda a: 100 * a, base_params["gate"])}
    base = np.asarray(tiny[2](base_params, obs))
    assert not np.allclose(out, base, atol=1e-5), f"{name} computes the same function as tiny"


def test_bf16_compute_is_close_to_fp32(tiny):
    cfg, params, apply = tiny
    obs = make_obs(cfg, batch=2, seed=9)
    a32 = np.asarray(apply(params, obs))
    a16 = np.asarray(make_apply(configs.get("tiny", {"dtype": "bfloat16"}))(params, obs))
    assert a16.dtype == np.float32
    assert np.linalg.norm(a16 - a32) / np.linalg.norm(a32) < 5e-2


def test_readout_offset_minus_one():
    cfg = configs.get("tiny", {"action.readout_offset": "-1"})
    _, params, _ = model_bundle("tiny")
    obs = make_obs(cfg, batch=2, seed=8)
    a = np.asarray(make_apply(cfg)(params, obs))
    assert a.shape == (2, 8, 7) and not np.allclose(a, np.asarray(model_bundle("tiny")[2](params, obs)))


# ----------------------------------------------------------------------------- bad inputs


def _bad(obs, **kw):
    return dataclasses.replace(obs, **kw)


def test_bad_inputs_raise_before_jit(tiny):
    cfg, params, _ = tiny
    apply = make_apply(cfg)
    obs = make_obs(cfg, batch=2)
    cases = [
        (_bad(obs, images=obs.images[:, :1]), r"'images'.*N=2"),
        (_bad(obs, images=np.zeros((2, 2, 64, 64, 3), np.uint8)), r"'images'.*56x56"),
        (_bad(obs, images=obs.images.astype(np.float32)), r"'images'.*uint8"),
        (_bad(obs, images=obs.images[0]), r"'images'.*5-D"),
        (_bad(obs, proprio=np.zeros((2, 7), np.float32)), r"'proprio'.*\(B=2, 8\)"),
        (_bad(obs, prompt_mask=np.zeros_like(obs.prompt_mask)), r"'prompt_mask'.*empty"),
        (_bad(obs, prompt_tokens=obs.prompt_tokens[:, :10]), r"'prompt_tokens'.*T=160"),
        (_bad(obs, prompt_mask=obs.prompt_mask[:, ::-1].copy()), r"right-aligned"),
    ]
    for bad, pattern in cases:
        with pytest.raises(InputError, match=pattern):
            apply(params, bad)
    assert apply.jitted._cache_size() == 0, "a bad input reached the compiler"


def test_empty_or_overlong_instruction_and_unknown_config():
    tok = ByteTokenizer()
    with pytest.raises(InputError, match="non-empty"):
        tokenize_instructions(tok, ["put the bowl", "  "], 128)
    with pytest.raises(InputError, match="max_prompt_tokens=128"):
        tokenize_instructions(tok, ["a" * 200], 128)
    with pytest.raises(ConfigError, match="unknown config name 'tiny-huge'"):
        configs.get("tiny-huge")


def test_blockwise_init_matches_the_model_tree_and_initializers(tiny):
    # Deep configs initialize block by block (one compile per repeated unit); check that path on tiny.
    cfg, mono, _ = tiny
    from cogvla_jax.model import init_params

    block = init_params(cfg, jax.random.PRNGKey(1), blockwise=True)
    assert jax.tree_util.tree_structure(block) == jax.tree_util.tree_structure(mono)
    for (path, a), b in zip(jax.tree_util.tree_flatten_with_path(mono)[0], jax.tree_util.tree_leaves(block)):
        name = jax.tree_util.keystr(path)
        a, b = np.asarray(a), np.asarray(b)
        assert a.shape == b.shape and a.dtype == b.dtype, name
        if a.std() == 0:  # constant initializers (zeros, ones, LayerScale) agree exactly
            np.testing.assert_array_equal(a, b, err_msg=name)
        else:  # random ones: same distribution (sample std within 5 sigma), different draws
            assert not np.array_equal(a, b), name
            assert abs(b.std() / a.std() - 1) < 5 / np.sqrt(2 * a.size) + 0.02, name


def test_small_shapes_budget_and_compile_once():
    """`small` (the from-scratch config of docs/model.md): its parameter budget (a bf16 checkpoint
    of at most 25 MB for every allocation), 256 patches per 128-px image, the (B, 8, 7) chunk,
    and one compilation across contents and instructions."""
    from cogvla_jax.model import param_shapes

    cfg = configs.get("small")
    assert cfg.image_size == 128 and cfg.num_patches == 256 and cfg.num_visual_tokens == 128
    for v in ("", "-alloc1x8", "-alloc8x1", "-alloc2x4", "-alloc4x2", "-alloc2x2", "-alloc4x4", "-dense"):
        total = sum(int(np.prod(x.shape)) for x in jax.tree.leaves(param_shapes(configs.get("small" + v))))
        assert 8e6 < total <= 12e6, f"small{v}: {total} parameters"
    rng = np.random.default_rng(0)   # host random weights: the forward's compile is the test's only one
    params = jax.tree.map(lambda x: (0.05 * rng.standard_normal(x.shape)).astype(x.dtype), param_shapes(cfg))
    apply = make_apply(cfg)
    outs = [np.asarray(apply(params, make_obs(cfg, batch=2, seed=s, instructions=ins)))
            for s, ins in enumerate([INSTRUCTIONS[:2], ["turn on the stove", "x" * 60]])]
    assert outs[0].shape == (2, 8, 7) and np.isfinite(outs[0]).all() and not np.allclose(outs[0], outs[1])
    assert apply.jitted._cache_size() == 1
