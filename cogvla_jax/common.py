"""Small pieces shared by the towers, the decoder and the heads."""

from __future__ import annotations

import functools

import flax.linen as nn
import jax
import jax.numpy as jnp

INIT_STD = 0.02  # HF / timm default init range; imported weights overwrite it anyway


def dtype_of(name: str):
    return jnp.dtype(name)


class Dense(nn.Module):
    """``nn.Dense`` with the same parameters (``kernel`` (in, out), ``bias``) and numerics, plus
    LoRA: when the variables passed to ``apply`` hold a ``lora`` collection with ``a`` (in, r) and
    ``b`` (r, out) at this module's path, the output gains ``(x @ a) @ b``. The trainer passes ``b``
    already multiplied by alpha / r (``train/lora.py``), so the frozen ``kernel`` never needs a
    weight gradient and the merged kernel is ``kernel + a @ b``."""

    features: int
    use_bias: bool
    dtype: object
    param_dtype: object

    @nn.compact
    def __call__(self, x):
        kernel = self.param("kernel", nn.initializers.normal(INIT_STD), (x.shape[-1], self.features), self.param_dtype)
        bias = self.param("bias", nn.initializers.zeros, (self.features,), self.param_dtype) if self.use_bias else None
        x, kernel, bias = nn.dtypes.promote_dtype(x, kernel, bias, dtype=self.dtype)
        contract = (((x.ndim - 1,), (0,)), ((), ()))
        y = jax.lax.dot_general(x, kernel, contract)
        if self.has_variable("lora", "a"):
            a = self.get_variable("lora", "a").astype(x.dtype)
            b = self.get_variable("lora", "b").astype(x.dtype)
            y = y + jax.lax.dot_general(jax.lax.dot_general(x, a, contract), b, contract)
        return y if bias is None else y + bias


def dense(features: int, name: str, dtype, param_dtype, use_bias: bool = True) -> Dense:
    return Dense(features, use_bias, dtype, param_dtype, name=name)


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
