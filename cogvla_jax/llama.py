"""The Llama-2 decoder (RMSNorm, RoPE with rotate-half, SwiGLU), with HF parameter names.

``DecoderLayer`` is one layer. Layers listed in the LFP schedule carry a router and run on a
gathered, shorter sequence (see ``lfp.py``); the others run densely over the whole sequence. With
``lfp.selector="fastv"`` the pruning layers have no router: the dense layer before them picks the
visual tokens from its attention weights, and the choice is passed down the stack.
Parameter names follow HF's ``LlamaForCausalLM`` (``layers_N/self_attn/q_proj`` ...) so that
imported weights map one to one.
"""

from __future__ import annotations

import flax.linen as nn
import jax
import jax.numpy as jnp

from . import lfp
from .catten import SeqLayout, build_mask
from .common import INIT_STD, attention, dense
from .config import LFPConfig, LLMConfig


class RMSNorm(nn.Module):
    eps: float
    dtype: object
    param_dtype: object

    @nn.compact
    def __call__(self, x):
        w = self.param("weight", nn.initializers.ones, (x.shape[-1],), self.param_dtype)
        x32 = x.astype(jnp.float32)
        y = x32 * jax.lax.rsqrt(jnp.mean(x32 * x32, axis=-1, keepdims=True) + self.eps)
        return (w.astype(jnp.float32) * y).astype(self.dtype)


def rope(x, positions, theta: float):
    """Rotary embedding, HF's rotate-half convention. x: (B, S, H, Dh); positions: (B, S) int."""
    dh = x.shape[-1]
    inv_freq = 1.0 / (theta ** (jnp.arange(0, dh, 2, dtype=jnp.float32) / dh))
    freqs = positions.astype(jnp.float32)[..., None] * inv_freq  # (B, S, Dh/2)
    emb = jnp.concatenate([freqs, freqs], axis=-1)[:, :, None, :]
    cos, sin = jnp.cos(emb), jnp.sin(emb)
    x32 = x.astype(jnp.float32)
    x1, x2 = x32[..., : dh // 2], x32[..., dh // 2:]
    rotated = jnp.concatenate([-x2, x1], axis=-1)
    return (x32 * cos + rotated * sin).astype(x.dtype)


class LlamaAttention(nn.Module):
    cfg: LLMConfig
    dtype: object
    param_dtype: object
    impl: str

    @nn.compact
    def __call__(self, h, positions, mask, with_qk: bool = False):
        """-> the attention's output; with ``with_qk`` also its RoPE'd (q, k) (FastV's scores)."""
        c = self.cfg
        b, s, _ = h.shape
        proj = lambda name: dense(c.width, name, self.dtype, self.param_dtype, use_bias=False)
        q = proj("q_proj")(h).reshape(b, s, c.num_heads, c.head_dim)
        k = proj("k_proj")(h).reshape(b, s, c.num_heads, c.head_dim)
        v = proj("v_proj")(h).reshape(b, s, c.num_heads, c.head_dim)
        q, k = rope(q, positions, c.rope_theta), rope(k, positions, c.rope_theta)
        out = attention(q, k, v, mask, self.impl).reshape(b, s, c.width)
        out = proj("o_proj")(out)
        return (out, (q, k)) if with_qk else out


class LlamaMLP(nn.Module):
    cfg: LLMConfig
    dtype: object
    param_dtype: object

    @nn.compact
    def __call__(self, h):
        d = lambda f, n: dense(f, n, self.dtype, self.param_dtype, use_bias=False)
        gate = d(self.cfg.mlp_dim, "gate_proj")(h)
        up = d(self.cfg.mlp_dim, "up_proj")(h)
        return d(self.cfg.width, "down_proj")(jax.nn.silu(gate) * up)


class DecoderLayer(nn.Module):
    """One Llama layer. ``keep`` is None for a dense layer, else the static number of visual
    tokens this layer keeps (LFP-Routing). ``fastv``: this dense layer picks that many visual
    tokens from its attention for the FastV layers after it (``lfp.selector="fastv"``)."""

    cfg: LLMConfig
    lfp_cfg: LFPConfig
    keep: int | None
    attention_mode: str
    layout: SeqLayout
    dtype: object
    param_dtype: object
    impl: str
    fastv: int | None = None

    def setup(self):
        c = self.cfg
        self.input_layernorm = RMSNorm(c.rms_eps, self.dtype, self.param_dtype)
        self.self_attn = LlamaAttention(c, self.dtype, self.param_dtype, self.impl)
        self.post_attention_layernorm = RMSNorm(c.rms_eps, self.dtype, self.param_dtype)
        self.mlp = LlamaMLP(c, self.dtype, self.param_dtype)
        if self.keep is not None and self.lfp_cfg.selector == "router":
            self.router = lfp.LFPRouter(c.width, self.lfp_cfg.film_hidden, self.lfp_cfg.task_guided,
                                        self.dtype, self.param_dtype, self.lfp_cfg.film_pool)

    def block(self, x, h, positions, mask, ffn_scale=None, with_qk: bool = False):
        """The layer body on a (possibly gathered) sequence: x residual stream, h its input norm
        (with ``with_qk``: and the attention's (q, k))."""
        a = self.self_attn(h, positions, mask, with_qk)
        a, qk = a if with_qk else (a, None)
        x = x + a
        m = self.mlp(self.post_attention_layernorm(x))
        if ffn_scale is not None:
            m = m * ffn_scale[..., None].astype(m.dtype)
        return (x + m, qk) if with_qk else x + m

    def route(self, h, prompt_mask):
        """LFP router on the input-normed states: (FiLM'd visual states, visual scores, other scores)."""
        return self.router(h, self.layout, prompt_mask)

    def __call__(self, x, key_valid, positions, mask, prompt_mask, kept=None):
        """-> (x, kept): ``kept`` (B, k) is FastV's choice of visual tokens, made by the layer with
        ``fastv`` set and passed on to the later layers (None where no FastV layer chose yet)."""
        h = self.input_layernorm(x)
        if self.keep is None and self.fastv is None:
            return self.block(x, h, positions, mask), kept
        if self.keep is None:
            x, (q, k) = self.block(x, h, positions, mask, with_qk=True)
            return x, lfp.select(lfp.fastv_scores(q, k, mask, self.layout, key_valid), self.fastv)
        if self.lfp_cfg.selector == "fastv":
            if kept is None:
                raise ValueError("a FastV pruning layer needs the kept visual tokens of an earlier layer "
                                 "(lfp.fastv_layer's dense layer before it)")
            return lfp.pruned_layer(self, x, h, key_valid, prompt_mask, kept), kept
        return lfp.pruned_layer(self, x, h, key_valid, prompt_mask), kept


class Llama(nn.Module):
    """Embedding table, decoder layers, final norm.

    ``with_lm_head`` builds HF's untied ``lm_head`` as well and returns logits; the action model
    never uses it (the L1 head replaces it). It exists so that the reference
    ``LlamaForCausalLM`` shape can be counted and so that a language head is available.
    """

    cfg: LLMConfig
    lfp_cfg: LFPConfig
    keep_schedule: tuple  # per layer: None or static keep count
    attention_mode: str
    layout: SeqLayout
    dtype: object
    param_dtype: object
    impl: str = "xla"
    remat: bool = False
    with_lm_head: bool = False

    def setup(self):
        c = self.cfg
        self.embed_tokens = nn.Embed(c.vocab_size, c.width, dtype=self.dtype, param_dtype=self.param_dtype,
                                     embedding_init=nn.initializers.normal(INIT_STD))
        layer_cls = nn.remat(DecoderLayer) if self.remat else DecoderLayer
        # FastV: the dense layer before lfp.fastv_layer picks the tokens that every later layer keeps
        ks, lc = self.keep_schedule, self.lfp_cfg
        pick = lc.fastv_layer - 1 if lc.use_lfp and lc.selector == "fastv" else None
        self.layers = [layer_cls(c, lc, k, self.attention_mode, self.layout, self.dtype, self.param_dtype, self.impl,
                                 ks[i + 1] if i == pick else None) for i, k in enumerate(ks)]
        self.norm = RMSNorm(c.rms_eps, self.dtype, self.param_dtype)
        if self.with_lm_head:
            self.lm_head = dense(c.vocab_size, "lm_head", self.dtype, self.param_dtype, use_bias=False)

    def embed(self, tokens):
        return self.embed_tokens(tokens)

    def __call__(self, x, key_valid, prompt_mask):
        """x: (B, S, W) input embeddings laid out as ``self.layout``; key_valid: (B, S) bool.

        Returns the final-norm hidden states (B, S, W) (and logits with ``with_lm_head``).
        """
        positions = jnp.cumsum(key_valid.astype(jnp.int32), axis=1) - 1
        mask = build_mask(self.layout.group_ids(), key_valid, self.attention_mode)
        kept = None
        for layer in self.layers:
            x, kept = layer(x, key_valid, positions, mask, prompt_mask, kept)
        h = self.norm(x)
        if self.with_lm_head:
            return h, self.lm_head(h)
        return h
