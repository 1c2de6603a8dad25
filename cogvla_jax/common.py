"""Small pieces shared by the towers, the decoder and the heads."""

from __future__ import annotations

import functools
import math

import flax.linen as nn
import jax
import jax.numpy as jnp

INIT_STD = 0.02  # HF / timm default init range; imported weights overwrite it anyway

# A one-row product x (1, K) @ W (K, N) with K * N under 10M elements is what XLA's GPU compiler
# rewrites into a multiply and a reduction over W's major axis, which reads W at about a quarter of
# the memory bandwidth a matrix kernel reaches (the LFP routers' FiLM MLPs at batch 1: 2.5 ms of the
# 18.5 ms an H100 was busy per forward, bench/NOTES.md). Such products get a second row ("dup": a copy of the
# first; "zero": zeros), which keeps them matrix products; the extra row is dropped. "off" disables
# it. The rows are independent, so the values are the same either way.
SINGLE_ROW_PAD = {"mode": "dup", "min_weights": 1 << 20}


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
        lead = x.shape[:-1]
        pad = SINGLE_ROW_PAD["mode"]
        if pad != "off" and math.prod(lead) == 1 and kernel.size >= SINGLE_ROW_PAD["min_weights"]:
            row = x.reshape(1, x.shape[-1])
            x = jnp.concatenate([row, row if pad == "dup" else jnp.zeros_like(row)], axis=0)
        contract = (((x.ndim - 1,), (0,)), ((), ()))
        y = jax.lax.dot_general(x, kernel, contract)
        if self.has_variable("lora", "a"):
            a = self.get_variable("lora", "a").astype(x.dtype)
            b = self.get_variable("lora", "b").astype(x.dtype)
            y = y + jax.lax.dot_general(jax.lax.dot_general(x, a, contract), b, contract)
        if y.shape[:-1] != lead:
            y = y[:1].reshape(lead + (self.features,))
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


def attention_backend(impl: str, dtype, head_dim: int) -> str:
    """``impl`` resolved: "auto" is cuDNN's fused attention where it applies (a GPU, bf16 or fp16,
    head dim a multiple of 8 up to 128), else XLA's. Numerically both are softmax(q k^T / sqrt(d)) v
    with float32 accumulation."""
    if impl != "auto":
        return impl
    ok = (jax.default_backend() == "gpu" and jnp.dtype(dtype) in (jnp.bfloat16, jnp.float16)
          and head_dim % 8 == 0 and head_dim <= 128)
    return "cudnn" if ok else "xla"


# cuDNN's training kernels need an even sequence length; its inference kernels do not. "train": an
# odd-length call runs unpadded and only its gradient goes through the padded call (``_odd_length``);
# "always": the forward is padded too (the way every call ran before; bench.profile's ``odd=always``).
# The padding token is never a key, so the values are the same either way.
CUDNN_ODD_PAD = {"mode": "train"}


def attention(q, k, v, mask, impl: str):
    """Multi-head attention on (B, S, H, Dh) inputs; ``mask`` is (B, S, S) bool or None.

    On cuDNN an odd-length sequence is padded by one token (never a key; its own row sees token 0 and
    is dropped) where a gradient is taken: cuDNN's training kernels need even lengths, and the towers'
    325 and the decoder's 251 tokens are odd. The forward alone runs unpadded (``CUDNN_ODD_PAD``):
    at batch 1 the pads were about 120 of a chunk's 2,127 kernels (bench/NOTES.md). The result is
    the same function either way."""
    backend = attention_backend(impl, q.dtype, q.shape[-1])
    if backend == "cudnn" and q.shape[1] % 2:
        if CUDNN_ODD_PAD["mode"] == "always":
            return _padded_attention(q, k, v, mask, backend)
        return _odd_length(q, k, v, mask, backend)
    return _plain_attention(q, k, v, mask, backend)


def _plain_attention(q, k, v, mask, backend: str):
    return jax.nn.dot_product_attention(q, k, v, mask=None if mask is None else mask[:, None], implementation=backend)


def _padded_attention(q, k, v, mask, backend: str):
    """``_plain_attention`` on the sequence padded by one token (an even length): the pad is never a
    key, and its own query row, which attends to token 0 alone, is dropped."""
    s = q.shape[1]
    pad = lambda a: jnp.pad(a, ((0, 0), (0, 1), (0, 0), (0, 0)))
    q, k, v = pad(q), pad(k), pad(v)
    if mask is None:
        lengths = jnp.full((q.shape[0],), s, jnp.int32)
        out = jax.nn.dot_product_attention(q, k, v, key_value_seq_lengths=lengths, implementation=backend)
    else:
        mask = jnp.pad(mask, ((0, 0), (0, 1), (0, 1))).at[:, s, 0].set(True)
        out = jax.nn.dot_product_attention(q, k, v, mask=mask[:, None], implementation=backend)
    return out[:, :s]


@functools.partial(jax.custom_vjp, nondiff_argnums=(4,))
def _odd_length(q, k, v, mask, backend: str):
    """Attention on an odd-length sequence: unpadded, and differentiated through the padded call."""
    return _plain_attention(q, k, v, mask, backend)


def _odd_length_fwd(q, k, v, mask, backend):
    out, vjp = jax.vjp(lambda q, k, v: _padded_attention(q, k, v, mask, backend), q, k, v)
    return out, vjp


def _odd_length_bwd(backend, vjp, g):
    return (*vjp(g), None)      # the mask is bool: no cotangent


_odd_length.defvjp(_odd_length_fwd, _odd_length_bwd)


def masked_mean(x, mask):
    """Mean of x (B, T, D) over the tokens where mask (B, T) is True, in float32."""
    m = mask.astype(jnp.float32)[..., None]
    return (x.astype(jnp.float32) * m).sum(1) / jnp.maximum(m.sum(1), 1.0)
