"""GPU-only checks (skipped, with a banner, where JAX sees no GPU)."""

import jax
import numpy as np
import pytest

import configs
from cogvla_jax.model import init_params, make_apply, random_observation

from conftest import make_obs, model_bundle

pytestmark = pytest.mark.gpu


def test_cudnn_attention_matches_xla():
    cfg, params, apply = model_bundle("tiny")
    obs = make_obs(cfg, batch=2, seed=11)
    ref = np.asarray(make_apply(configs.get("tiny", {"dtype": "bfloat16", "attention_impl": "xla"}))(params, obs))
    out = np.asarray(make_apply(configs.get("tiny", {"dtype": "bfloat16", "attention_impl": "cudnn"}))(params, obs))
    assert np.linalg.norm(out - ref) / np.linalg.norm(ref) < 2e-2


def test_full_size_forward_runs_in_bf16():
    cfg = configs.get("openvla-7b")
    params = init_params(cfg, jax.random.PRNGKey(0))
    out = np.asarray(make_apply(cfg)(params, random_observation(cfg, batch=1)))
    assert out.shape == (1, 8, 7) and np.isfinite(out).all()


def test_cudnn_attention_trains_on_odd_lengths():
    """cuDNN's training kernels need even lengths with a mask; the towers' and decoder's are odd here."""
    from cogvla_jax.model import make_loss
    from cogvla_jax.types import Actions

    cfg, params, _ = model_bundle("tiny")
    obs = make_obs(cfg, batch=2, seed=3)
    acts = Actions(np.random.default_rng(0).uniform(-1, 1, (2, cfg.action.chunk, cfg.action.dim)).astype(np.float32))
    grads = {}
    for impl in ("xla", "cudnn"):
        loss = make_loss(configs.get("tiny", {"dtype": "bfloat16", "attention_impl": impl}))
        grads[impl] = jax.jit(jax.grad(loss.unchecked))(params, obs, acts)
    a, b = (np.concatenate([np.ravel(x) for x in jax.tree_util.tree_leaves(grads[k])]) for k in ("xla", "cudnn"))
    assert np.isfinite(b).all() and np.linalg.norm(a - b) / np.linalg.norm(a) < 5e-2
