"""Our parameter paths <-> OpenVLA's HF names, with the layout change each needs.

``source_name(path)`` gives, for one leaf of our parameter tree, the HF name it is read from and the
transform (``linear``: (out, in) -> (in, out); ``conv``: (O, I, kh, kw) -> (kh, kw, I, O);
``agg``: (1, n, W) -> (n, W); ``copy``). ``UNUSED`` lists the source tensors no config reads, each
with its reason. Together they make the mapping report complete: every source tensor is read once
or named as unused, and every target is filled or named as newly initialized.
"""

from __future__ import annotations

import re

import numpy as np

TOWERS = {"dino": "vision_backbone.featurizer", "siglip": "vision_backbone.fused_featurizer"}

# our module name -> HF module name, for the modules outside towers and decoder layers
_MODULES = {
    "projector": "projector",
    "projector_dino": "featurizer_proj",
    "projector_siglip": "fused_featurizer_proj",
    "gate/fc1": "aggregation_router.router.0",
    "gate/fc2": "aggregation_router.router.2",
    "proprio_projector": "proprio_projector",
    "action_head": "action_head.model",
    "llm/embed_tokens": "language_model.model.embed_tokens",
    "llm/norm": "language_model.model.norm",
    "llm/lm_head": "language_model.lm_head",
}
_ROUTER = {"score": "router", "film_gamma/fc1": "scale.0", "film_gamma/fc2": "scale.2",
           "film_beta/fc1": "shift.0", "film_beta/fc2": "shift.2"}


def _module(mod: str) -> str:
    """Our module path (no leaf) -> HF module name."""
    head, _, rest = mod.partition("/")
    if head in TOWERS:
        m = re.match(r"^blocks_(\d+)/(.+)$", rest)
        if m:
            return f"{TOWERS[head]}.blocks.{m[1]}.{m[2].replace('/', '.')}"
        return f"{TOWERS[head]}.{rest.replace('/', '.')}" if rest else TOWERS[head]
    m = re.match(r"^llm/layers_(\d+)/(.+)$", mod)
    if m:
        sub = m[2]
        if sub.startswith("router/"):
            sub = "router." + _ROUTER[sub[len("router/"):]]
        return f"language_model.model.layers.{m[1]}.{sub.replace('/', '.')}"
    m = re.match(r"^action_head/mlp_resnet_blocks_(\d+)/ffn_(\d)$", mod)
    if m:
        return f"action_head.model.mlp_resnet_blocks.{m[1]}.ffn.{m[2]}"
    for ours, theirs in _MODULES.items():
        if mod == ours or mod.startswith(ours + "/"):
            return theirs + mod[len(ours):].replace("/", ".")
    raise KeyError(mod)


def source_name(path: tuple) -> tuple[tuple[str, ...], str]:
    """-> (candidate HF names, first found wins; transform)."""
    mod, leaf = "/".join(path[:-1]), path[-1]
    if leaf in ("pos_embed", "cls_token", "reg_token", "agg_tokens"):   # tower-level parameters
        return (f"{TOWERS[path[0]]}.{leaf}",), ("agg" if leaf == "agg_tokens" else "copy")
    hf = _module(mod)
    if leaf == "kernel":
        return (f"{hf}.weight",), ("conv" if mod.endswith("patch_embed/proj") else "linear")
    if leaf == "bias":
        return (f"{hf}.bias",), "copy"
    if leaf in ("scale", "weight"):        # LayerNorm scale, RMSNorm weight
        return (f"{hf}.weight",), "copy"
    if leaf == "embedding":
        return (f"{hf}.weight",), "copy"
    if leaf == "gamma":                     # LayerScale: OpenVLA renames timm's gamma to scale_factor
        return (f"{hf}.scale_factor", f"{hf}.gamma"), "copy"
    raise KeyError("/".join(path))


def transform(a: np.ndarray, how: str) -> np.ndarray:
    if how == "linear":
        return np.ascontiguousarray(a.T)
    if how == "conv":
        return np.ascontiguousarray(a.transpose(2, 3, 1, 0))
    if how == "agg":
        return a.reshape(a.shape[-2], a.shape[-1])
    return a


def transformed_shape(shape: tuple, how: str) -> tuple:
    if how == "linear":
        return tuple(reversed(shape))
    if how == "conv":
        o, i, kh, kw = shape
        return (kh, kw, i, o)
    if how == "agg":
        return tuple(shape[-2:])
    return tuple(shape)


def lora_target(path: tuple) -> str | None:
    """The HF module whose LoRA pair belongs to this kernel (None for other leaves)."""
    if path[-1] != "kernel" or "/".join(path[:-1]).endswith("patch_embed/proj"):
        return None
    return _module("/".join(path[:-1]))


def unused_reason(key: str, cfg) -> str | None:
    """Why a source tensor is deliberately left out for ``cfg``, or None if it should have been read."""
    m = re.match(r"^vision_backbone\.(featurizer|fused_featurizer)\.(.+)$", key)
    if m:
        tower = cfg.dino if m[1] == "featurizer" else cfg.siglip
        rest = m[2]
        b = re.match(r"^blocks\.(\d+)\.", rest)
        if b and int(b[1]) >= tower.blocks_used:
            return (f"block {b[1]} comes after the feature block (OpenVLA's featurizer reads block "
                    f"{tower.blocks_used - 1}, the second-to-last); it is never computed")
        if rest in ("norm.weight", "norm.bias"):
            return "the tower's final norm: the featurizer reads un-normed block outputs"
        if rest.startswith("attn_pool."):
            return "SigLIP's attention-pooling (MAP) head: the featurizer does not use it"
        if rest.startswith("head.") or rest.startswith("fc_norm."):
            return "a classifier head: the featurizer does not use it"
    if key.startswith("language_model.lm_head."):
        return "the language-model head: the L1 action head replaces it"
    if key.endswith("rotary_emb.inv_freq"):
        return "RoPE frequencies: recomputed from rope_theta"
    if key.startswith("projector.") and not cfg.dense_baseline:
        return ("OpenVLA's fused projector over both towers' patch features: this config has per-tower "
                "projectors after the aggregation tokens (newly initialized)")
    return None
