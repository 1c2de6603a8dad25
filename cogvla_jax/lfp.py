"""Stage 2: LFP-Routing, LLM-FiLM plus a task-guided pruning router inside the decoder.

Schedule. For layer l of L, r_l = 0.5 cos(pi l / (L-1)) + eta. A layer prunes only if
r_l <= prune_threshold; r_l is floored at ``floor``; a pruning layer keeps the static
k_l = int(N_v r_l) of the N_v visual tokens (at least one).

Router, in each pruning layer, on the layer's input-normed hidden states h:
  * LLM-FiLM: gamma, beta = MLP(mean of the prompt tokens' h); the visual tokens become
    h_v (1 + gamma) + beta (skipped when ``task_guided`` is off);
  * keep score: softmax(Linear(W, 2))[..., 1], on the FiLM'd visual tokens and on every other
    token's own h;
  * top-k over the visual scores (static k, indices sorted to keep order); the kept visual tokens
    and every non-visual token are gathered, the layer runs on that shorter sequence with the
    matching CAtten mask and RoPE positions re-indexed 0..n-1 over its valid tokens, and the
    results are scattered back. Pruned tokens keep their input state: they are neither queries
    nor keys in that layer;
  * the FFN output of every token run is multiplied by its keep score, which is how gradients
    reach the router.
Each pruning layer re-selects from all N_v tokens.
"""

from __future__ import annotations

import math

import flax.linen as nn
import jax
import jax.numpy as jnp

from .catten import build_mask
from .common import GeluMLP, dense, masked_mean
from .config import CogVLAConfig, ConfigError, LFPConfig


# ----------------------------------------------------------------------------- schedule

def keep_ratios(num_layers: int, lfp: LFPConfig) -> list[float | None]:
    """Per layer: the kept fraction r_l, or None where the layer does not prune."""
    out: list[float | None] = []
    for l in range(num_layers):
        phase = 0.0 if num_layers == 1 else math.pi * l / (num_layers - 1)
        r = 0.5 * math.cos(phase) + lfp.eta
        out.append(None if r > lfp.prune_threshold else max(r, lfp.floor))
    return out


def keep_counts(num_layers: int, num_visual: int, lfp: LFPConfig) -> tuple[int | None, ...]:
    """Static per-layer keep counts (None: dense layer) for ``num_visual`` visual tokens."""
    if not lfp.use_lfp:
        return (None,) * num_layers
    if lfp.selector == "fastv":
        if lfp.fastv_layer >= num_layers:
            raise ConfigError(f"lfp.fastv_layer: expected 1..{num_layers - 1} (a layer after the first of "
                              f"{num_layers}), got {lfp.fastv_layer}")
        k = max(1, min(num_visual, int(num_visual * lfp.fastv_keep)))
        return tuple(None if l < lfp.fastv_layer else k for l in range(num_layers))
    return tuple(None if r is None else max(1, min(num_visual, int(num_visual * r)))
                 for r in keep_ratios(num_layers, lfp))


def schedule_for(cfg: CogVLAConfig) -> tuple[int | None, ...]:
    return keep_counts(cfg.llm.depth, cfg.num_visual_tokens, cfg.lfp)


def schedule_summary(cfg: CogVLAConfig) -> dict:
    """Kept visual tokens per layer (dense layers keep all), the pruning layers, the mean kept fraction."""
    counts, nv = schedule_for(cfg), cfg.num_visual_tokens
    return {"kept_per_layer": [nv if k is None else k for k in counts],
            "pruning_layers": [i for i, k in enumerate(counts) if k is not None],
            "mean_keep_fraction": mean_keep_fraction(counts, nv)}


def mean_keep_fraction(counts, num_visual: int) -> float:
    """Mean over all layers of the kept visual fraction (dense layers count as 1)."""
    return sum(num_visual if k is None else k for k in counts) / (len(counts) * num_visual)


def solve_eta(num_layers: int, num_visual: int, target: float, lfp: LFPConfig) -> float:
    """The eta whose schedule's mean kept fraction is closest to ``target`` (e.g. 1/s2).

    The kept counts are integers, so the mean is a step function of eta; this returns the eta on
    whichever side of the step lands closer. Raises ConfigError if the floor makes it unreachable.
    """
    import dataclasses

    if not 0.0 < target <= 1.0:
        raise ConfigError(f"target keep fraction must be in (0, 1]; got {target!r}")

    def f(eta):
        return mean_keep_fraction(keep_counts(num_layers, num_visual, dataclasses.replace(lfp, eta=eta, use_lfp=True)),
                                  num_visual)

    lo, hi = -2.0, 2.0  # f(lo): every layer at the floor; f(hi) = 1
    if f(lo) > target + 1e-9:
        raise ConfigError(
            f"lfp: a mean keep fraction of {target:.4f} is below what lfp.floor={lfp.floor} allows "
            f"(at least {f(lo):.4f} with {num_visual} visual tokens); lower lfp.floor")
    for _ in range(80):
        mid = 0.5 * (lo + hi)
        if f(mid) >= target:
            hi = mid
        else:
            lo = mid
    return hi if abs(f(hi) - target) <= abs(f(lo) - target) else lo


# ----------------------------------------------------------------------------- router

class LFPRouter(nn.Module):
    width: int
    film_hidden: int
    task_guided: bool
    dtype: object
    param_dtype: object
    film_pool: str = "prompt"

    @nn.compact
    def __call__(self, h, layout, prompt_mask):
        vs = layout.span("visual")
        hv = h[:, vs]
        if self.task_guided:
            ps = layout.span("prompt")
            if self.film_pool == "proprio+prompt" and layout.num_proprio:
                pr = layout.span("proprio")
                pool = jnp.concatenate([h[:, pr], h[:, ps]], axis=1)
                mask = jnp.concatenate([jnp.ones((h.shape[0], pr.stop - pr.start), bool), prompt_mask], axis=1)
            else:
                pool, mask = h[:, ps], prompt_mask
            t = masked_mean(pool, mask).astype(self.dtype)
            gamma = GeluMLP(self.film_hidden, self.width, self.dtype, self.param_dtype, name="film_gamma")(t)
            beta = GeluMLP(self.film_hidden, self.width, self.dtype, self.param_dtype, name="film_beta")(t)
            hv = hv * (1 + gamma[:, None, :]) + beta[:, None, :]
        score = dense(2, "score", self.dtype, self.param_dtype)
        keep = lambda z: jax.nn.softmax(score(z).astype(jnp.float32), axis=-1)[..., 1]
        others = jnp.concatenate([h[:, : vs.start], h[:, vs.stop:]], axis=1)
        s_other = keep(others)
        return hv, keep(hv), s_other


def select(scores, k: int):
    """Sorted indices (B, k) of the k highest-scoring visual tokens."""
    _, idx = jax.lax.top_k(scores, k)
    return jnp.sort(idx, axis=-1)


def _splice(a, mid, start: int, stop: int):
    return jnp.concatenate([a[:, :start], mid, a[:, stop:]], axis=1)


def fastv_scores(q, k, mask, layout, key_valid):
    """FastV's visual scores (B, N_v) from one layer's RoPE'd queries and keys (B, S, H, Dh): the
    softmax attention weights on each visual token, averaged over heads and over the valid query
    tokens after the visual group (proprio, prompt, actions, stop). Only indices are taken from
    them, so no gradient flows through."""
    q, k = jax.lax.stop_gradient(q).astype(jnp.float32), jax.lax.stop_gradient(k).astype(jnp.float32)
    logits = jnp.einsum("bqhd,bkhd->bhqk", q, k) / math.sqrt(q.shape[-1])
    p = jax.nn.softmax(jnp.where(mask[:, None], logits, -jnp.inf), axis=-1)
    vs = layout.span("visual")
    w = key_valid[:, vs.stop:].astype(jnp.float32)                          # (B, S - vs.stop) query weights
    pv = p[:, :, vs.stop:, vs].mean(axis=1)                                 # (B, queries, N_v)
    return jnp.einsum("bq,bqv->bv", w, pv) / jnp.maximum(w.sum(axis=1, keepdims=True), 1.0)


def pruned_layer(layer, x, h, key_valid, prompt_mask, idx=None):
    """Run ``layer`` (a DecoderLayer with ``keep`` set) on its kept tokens only; see module doc.
    ``idx`` (B, keep): FastV's kept visual tokens, chosen at an earlier layer (no router here)."""
    layout, k = layer.layout, layer.keep
    vs = layout.span("visual")
    if idx is None:
        hv, s_vis, s_other = layer.route(h, prompt_mask)
        idx = select(s_vis, k)
        # for the trainer's logs (kept only when "intermediates" is mutable): the router's mean keep
        # score over all visual tokens and over the k it kept
        layer.sow("intermediates", "keep_score", jnp.stack([s_vis.mean(), jnp.take_along_axis(s_vis, idx, axis=1).mean()]))
    take = lambda a: jnp.take_along_axis(a, idx[..., None], axis=1)

    x_vis = x[:, vs]
    x_g = _splice(x, take(x_vis), vs.start, vs.stop)
    if layer.lfp_cfg.selector == "fastv":
        # the kept tokens run on their plain input norm, at full weight: FastV has no FiLM and no scores
        h_g, s_g = _splice(h, take(h[:, vs]), vs.start, vs.stop), None
    else:
        # the kept visual tokens' layer input: FiLM'd (the paper) or the plain input norm (the released code)
        h_g = _splice(h, take(hv if layer.lfp_cfg.film_into_layer else h[:, vs]), vs.start, vs.stop)
        s_g = jnp.concatenate([s_other[:, : vs.start], jnp.take_along_axis(s_vis, idx, axis=1), s_other[:, vs.start:]],
                              axis=1)
    valid_g = _splice(key_valid, jnp.ones(idx.shape, bool), vs.start, vs.stop)
    positions_g = jnp.cumsum(valid_g.astype(jnp.int32), axis=1) - 1
    mask_g = build_mask(layout.with_visual(k).group_ids(), valid_g, layer.attention_mode)

    out_g = layer.block(x_g, h_g, positions_g, mask_g, s_g)
    rows = jnp.arange(x.shape[0])[:, None]
    vis_out = x_vis.at[rows, idx].set(out_g[:, vs.start: vs.start + k])
    return _splice(out_g, vis_out, vs.start, vs.start + k)
