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
    ref = np.asarray(make_apply(configs.get("tiny", {"dtype": "bfloat16"}))(params, obs))
    out = np.asarray(make_apply(configs.get("tiny", {"dtype": "bfloat16", "attention_impl": "cudnn"}))(params, obs))
    assert np.linalg.norm(out - ref) / np.linalg.norm(ref) < 2e-2


def test_full_size_forward_runs_in_bf16():
    cfg = configs.get("openvla-7b")
    params = init_params(cfg, jax.random.PRNGKey(0))
    out = np.asarray(make_apply(cfg)(params, random_observation(cfg, batch=1)))
    assert out.shape == (1, 8, 7) and np.isfinite(out).all()
