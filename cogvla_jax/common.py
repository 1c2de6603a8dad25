"""Small pieces shared by the towers, the decoder and the heads."""

from __future__ import annotations

import functools

import flax.linen as nn
import jax
import jax.numpy as jnp

INIT_STD = 0.02  # HF / timm default init range; imported weights overwrite it anyway


def dtype_of(name: str):
    return jnp.dtype(name)


def dense(features: int, name: str, dtype, param_dtype, use_bias: bool = True) -> nn.Dense:
    return nn.Dense(features, use_bias=use_bias, dtype=dtype, param_dtype=param_dtype,
                    kernel_init=nn.initializers.normal(INIT_STD), name=name)


# Exact (erf) GELU, as timm, OpenVLA's projectors and the FiLM MLPs use; not the tanh approximation.
gelu = functools.partial(jax.nn.gelu, approximate=False)


class GeluMLP(nn.Module):
    """Linear (``fc1``), exact GELU, Linear (``fc2``): the tower MLPs, the per-tower projectors,
    the FiLM MLPs, the gate and the proprio projector all have this shape and these names."""

    hidden: int
    out: int
    dtype: object
    param_dtype: object

    @nn.compact
    def __call__(self, x):
        x = gelu(dense(self.hidden, "fc1", self.dtype, self.param_dtype)(x))
        return dense(self.out, "fc2", self.dtype, self.param_dtype)(x)


def attention(q, k, v, mask, impl: str):
    """Multi-head attention on (B, S, H, Dh) inputs; ``mask`` is (B, S, S) bool or None."""
    if mask is not None:
        mask = mask[:, None, :, :]
    return jax.nn.dot_product_attention(q, k, v, mask=mask, implementation=impl)


def masked_mean(x, mask):
    """Mean of x (B, T, D) over the tokens where mask (B, T) is True, in float32."""
    m = mask.astype(jnp.float32)[..., None]
    return (x.astype(jnp.float32) * m).sum(1) / jnp.maximum(m.sum(1), 1.0)
