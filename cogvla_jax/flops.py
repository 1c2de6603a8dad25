"""Analytic forward FLOPs per sample, from the config alone.

Counts the matrix products (2 per multiply-add) that the forward actually runs: the towers only
through their feature block, each LLM layer at its own (pruned) length, attention over the full
masked n x n. Element-wise work (norms, softmax, activations) is left out; on the tiny config it
is a few percent of XLA's count, which a test checks stays within 10%.
"""

from __future__ import annotations

from .config import CogVLAConfig, VisionTowerConfig
from .lfp import schedule_for


def _tower(c: VisionTowerConfig, patches: int, agg: int, film: bool, d_llm: int) -> float:
    n = c.num_prefix_tokens + patches + agg
    w, m = c.width, c.mlp_dim
    embed = 2 * patches * (3 * c.patch_size ** 2) * w
    block = 2 * n * w * 3 * w + 2 * 2 * n * n * w + 2 * n * w * w + 2 * 2 * n * w * m
    if film:
        block += 2 * 2 * d_llm * w
    return embed + c.blocks_used * block


def _llm_layer(n: int, w: int, m: int) -> float:
    return 4 * 2 * n * w * w + 2 * 2 * n * n * w + 3 * 2 * n * w * m


def breakdown(cfg: CogVLAConfig) -> dict[str, float]:
    """Forward FLOPs of one sample, per component."""
    from .model import seq_layout

    w = cfg.llm.width
    imgs = cfg.num_images
    patches = cfg.num_patches
    dense = cfg.dense_baseline
    agg = cfg.efa.num_agg_tokens if (cfg.efa.use_agg_tokens and not dense) else 0
    film = cfg.efa.encoder_film and not dense
    tok = cfg.tokens_per_image
    out: dict[str, float] = {}
    out["vision_dino"] = imgs * _tower(cfg.dino, patches, agg, film, w)
    out["vision_siglip"] = imgs * _tower(cfg.siglip, patches, agg, film, w)
    if dense:
        vd = cfg.dino.width + cfg.siglip.width
        out["projectors"] = imgs * 2 * tok * (vd * 4 * vd + 4 * vd * w + w * w)
    else:
        h = cfg.efa.projector_hidden or w
        out["projectors"] = imgs * 2 * tok * ((cfg.dino.width + cfg.siglip.width) * h + 2 * h * w)
        if cfg.efa.use_gate:
            out["gate"] = 2 * (w * cfg.efa.gate_hidden + cfg.efa.gate_hidden * 2)
    if cfg.action.use_proprio:
        out["proprio_projector"] = 2 * (cfg.action.proprio_dim * w + w * w)

    layout = seq_layout(cfg)
    s, nv = layout.length, layout.num_visual
    llm = router = 0.0
    for k in schedule_for(cfg):
        n = s if k is None else s - nv + k
        llm += _llm_layer(n, w, cfg.llm.mlp_dim)
        if k is not None and cfg.lfp.selector == "router":
            router += 2 * 2 * s * w  # keep score on every token
            if cfg.lfp.task_guided:
                router += 2 * 2 * 2 * w * cfg.lfp.film_hidden
    out["llm"] = llm
    if router:
        out["lfp_routers"] = router
    if cfg.lfp.use_lfp and cfg.lfp.selector == "fastv":
        # FastV's scores: the picking layer's q k^T once more, outside the fused attention
        out["fastv_scores"] = 2 * s * s * w
    a = cfg.action
    hh = a.head_hidden or w
    out["action_head"] = 2 * a.chunk * (a.dim * w * hh + a.head_blocks * hh * hh + hh * a.dim)
    return out


def flops_per_sample(cfg: CogVLAConfig) -> float:
    return float(sum(breakdown(cfg).values()))
