"""ViT towers in timm's structure and parameter names: DINOv2-reg4 (class + register tokens,
LayerScale) and SigLIP (no prefix tokens). Exact GELU, LayerNorm eps 1e-6, fused qkv.

A tower builds and runs its blocks only through the feature block (the second-to-last by default,
as OpenVLA's featurizer reads it); ``full=True`` builds timm's whole trunk (every block and the
final norm) for reference counts and parity checks.
"""

from __future__ import annotations

import flax.linen as nn
import jax.numpy as jnp

from .common import INIT_STD, GeluMLP, attention, dense
from .config import VisionTowerConfig
from .efa import EncoderFiLM


class PatchProj(nn.Module):
    """timm's ``patch_embed.proj``, a stride-``patch`` convolution with kernel (p, p, 3, W) and a
    bias, computed as one matrix product over the flattened patches. The parameters (names, shapes,
    initializers) are ``nn.Conv``'s. A convolution would run as a library call that XLA keeps out
    of its CUDA graphs, and on a GPU each such break cost about 1.5 ms of idle device (bench/NOTES.md)."""

    width: int
    patch: int
    dtype: object
    param_dtype: object

    @nn.compact
    def __call__(self, x):
        p, c = self.patch, x.shape[-1]
        kernel = self.param("kernel", nn.initializers.lecun_normal(), (p, p, c, self.width), self.param_dtype)
        bias = self.param("bias", nn.initializers.zeros, (self.width,), self.param_dtype)
        b, h, w = x.shape[0], x.shape[1] // p, x.shape[2] // p
        x = x[:, : h * p, : w * p].reshape(b, h, p, w, p, c).transpose(0, 1, 3, 2, 4, 5).reshape(b, h * w, p * p * c)
        x, kernel, bias = nn.dtypes.promote_dtype(x, kernel, bias, dtype=self.dtype)
        return x @ kernel.reshape(p * p * c, self.width) + bias


class PatchEmbed(PatchProj):
    """timm's ``patch_embed``: its ``proj`` (the same fields), under that name."""

    @nn.compact
    def __call__(self, x):
        return PatchProj(self.width, self.patch, self.dtype, self.param_dtype, name="proj")(x)


class ViTAttention(nn.Module):
    width: int
    heads: int
    dtype: object
    param_dtype: object
    impl: str

    @nn.compact
    def __call__(self, x):
        b, s, _ = x.shape
        qkv = dense(3 * self.width, "qkv", self.dtype, self.param_dtype)(x)
        qkv = qkv.reshape(b, s, 3, self.heads, self.width // self.heads)
        out = attention(qkv[:, :, 0], qkv[:, :, 1], qkv[:, :, 2], None, self.impl)
        return dense(self.width, "proj", self.dtype, self.param_dtype)(out.reshape(b, s, self.width))


class LayerScale(nn.Module):
    param_dtype: object
    init_value: float = 1e-5

    @nn.compact
    def __call__(self, x):
        g = self.param("gamma", nn.initializers.constant(self.init_value), (x.shape[-1],), self.param_dtype)
        return x * g.astype(x.dtype)


class ViTBlock(nn.Module):
    cfg: VisionTowerConfig
    film: bool
    dtype: object
    param_dtype: object
    impl: str

    @nn.compact
    def __call__(self, x, t):
        c = self.cfg
        ln = lambda name: nn.LayerNorm(c.ln_eps, dtype=self.dtype, param_dtype=self.param_dtype, name=name)
        a = ViTAttention(c.width, c.num_heads, self.dtype, self.param_dtype, self.impl, name="attn")(ln("norm1")(x))
        x = x + (LayerScale(self.param_dtype, name="ls1")(a) if c.layer_scale else a)
        if self.film:
            x = EncoderFiLM(c.width, self.dtype, self.param_dtype, name="film")(x, t)
        m = GeluMLP(c.mlp_dim, c.width, self.dtype, self.param_dtype, name="mlp")(ln("norm2")(x))
        return x + (LayerScale(self.param_dtype, name="ls2")(m) if c.layer_scale else m)


class VisionTower(nn.Module):
    """pixels (B, H, W, 3), normalized for this tower; t (B, D_llm) or None.

    Returns the aggregation-token outputs (B, num_agg, W) when ``num_agg`` > 0, else the patch
    tokens (B, P, W), both taken at the feature block. ``full`` returns timm's
    ``forward_features`` instead: every block, then the final norm, all tokens.
    """

    cfg: VisionTowerConfig
    num_agg: int
    film: bool
    dtype: object
    param_dtype: object
    impl: str = "xla"
    remat: bool = False
    full: bool = False

    @nn.compact
    def __call__(self, pixels, t=None):
        c = self.cfg
        if self.film and t is None:
            raise ValueError(f"tower '{c.name}': Encoder-FiLM needs the instruction embedding t")
        x = PatchEmbed(c.width, c.patch_size, self.dtype, self.param_dtype, name="patch_embed")(pixels.astype(self.dtype))
        b, n_patch, _ = x.shape
        init = nn.initializers.normal(INIT_STD)
        x = x + self.param("pos_embed", init, (1, n_patch, c.width), self.param_dtype).astype(self.dtype)
        prefix = []
        if c.class_token:
            prefix.append(self.param("cls_token", init, (1, 1, c.width), self.param_dtype))
        if c.num_reg_tokens:
            prefix.append(self.param("reg_token", init, (1, c.num_reg_tokens, c.width), self.param_dtype))
        if self.num_agg:
            agg = self.param("agg_tokens", init, (self.num_agg, c.width), self.param_dtype)
            suffix = [agg[None]]
        else:
            suffix = []
        parts = [jnp.broadcast_to(p.astype(self.dtype), (b,) + p.shape[1:]) for p in prefix] + [x] + \
                [jnp.broadcast_to(p.astype(self.dtype), (b,) + p.shape[1:]) for p in suffix]
        x = jnp.concatenate(parts, axis=1)

        block_cls = nn.remat(ViTBlock) if self.remat else ViTBlock
        n_blocks = c.depth if self.full else c.blocks_used
        for i in range(n_blocks):
            x = block_cls(c, self.film, self.dtype, self.param_dtype, self.impl, name=f"blocks_{i}")(x, t)
        if self.full:
            return nn.LayerNorm(c.ln_eps, dtype=self.dtype, param_dtype=self.param_dtype, name="norm")(x)
        if self.num_agg:
            return x[:, -self.num_agg:]
        return x[:, c.num_prefix_tokens: c.num_prefix_tokens + n_patch]
