"""Stage 1: EFA-Routing (Encoder-FiLM based aggregation routing).

Step 1, intra-encoder aggregation, lives in the towers (``vision.py``): each tower appends
``num_agg_tokens`` learnable aggregation tokens after its prefix and patch tokens (no positional
embedding), and every block is FiLM-wrapped by ``EncoderFiLM``:

    x = x + attn(norm1(x));  x = x * (1 + gamma(t)) + beta(t);  x = x + mlp(norm2(x))

with gamma, beta linear maps of t, the mean LLM input embedding of the instruction tokens. Only
the aggregation tokens leave the tower.

Step 2, cross-encoder aggregation, is here: each tower has its own two-layer projector to the
LLM width, and an instruction-conditioned gate alpha = softmax(Linear(GELU(Linear(t)))) mixes
them: visual = alpha_0 * siglip + alpha_1 * dino. The dense (OFT-like) baseline instead
concatenates both towers' patch features and runs OpenVLA's three-layer fused projector.
"""

from __future__ import annotations

import flax.linen as nn
import jax
import jax.numpy as jnp

from .common import GeluMLP, dense, gelu


class EncoderFiLM(nn.Module):
    """x * (1 + scale(t)) + shift(t) on every token of x (B, S, W); t is (B, D_llm)."""

    width: int
    dtype: object
    param_dtype: object

    @nn.compact
    def __call__(self, x, t):
        gamma = dense(self.width, "scale", self.dtype, self.param_dtype)(t)
        beta = dense(self.width, "shift", self.dtype, self.param_dtype)(t)
        return x * (1 + gamma[:, None, :]) + beta[:, None, :]


# Per-tower projector: Linear, GELU, Linear to the LLM width.
Projector = GeluMLP


class FusedProjector(nn.Module):
    """OpenVLA's fused projector for the dense baseline: Linear(4x), GELU, Linear, GELU, Linear."""

    vision_dim: int
    out: int
    dtype: object
    param_dtype: object

    @nn.compact
    def __call__(self, x):
        x = gelu(dense(4 * self.vision_dim, "fc1", self.dtype, self.param_dtype)(x))
        x = gelu(dense(self.out, "fc2", self.dtype, self.param_dtype)(x))
        return dense(self.out, "fc3", self.dtype, self.param_dtype)(x)


class Gate(GeluMLP):
    """Instruction-conditioned routing weights over the two towers: softmax(fc2(GELU(fc1(t)))),
    (B, 2), rows sum to 1. Column 0 weighs SigLIP, column 1 DINOv2. Build with ``out=2``."""

    def __call__(self, t):
        return jax.nn.softmax(super().__call__(t).astype(jnp.float32), axis=-1)


def mix(alpha, siglip_tokens, dino_tokens):
    """alpha (B, 2) float32; tokens (B, n, W) -> alpha_0 * siglip + alpha_1 * dino."""
    a = alpha.astype(siglip_tokens.dtype)
    return a[:, 0, None, None] * siglip_tokens + a[:, 1, None, None] * dino_tokens
