"""LoRA from scratch, and the split of the parameters into trainable and frozen parts.

Where it goes (``mode="lora"``): every dense kernel of the LLM's layers (q, k, v, o, gate, up, down)
and of the towers' blocks (qkv, proj, fc1, fc2) gets factors ``a`` (in, r) and ``b`` (r, out),
``a`` drawn like PEFT's (uniform in +-1/sqrt(in)) and ``b`` zero, so training starts at the base
model. The model's ``Dense`` adds ``(x @ a) @ b`` when a ``lora`` collection is passed
(``cogvla_jax/common.py``); the trainer passes ``b`` times alpha / r (``scaled``), so the frozen
kernels never get a weight gradient.

What stays fully trainable: the projectors, the gate, the LFP routers (LLM-FiLM and keep score), the
Encoder-FiLM layers, the aggregation tokens, the proprio projector and the action head. Everything
else (embeddings, norms, the patch embedding, position embeddings, prefix tokens, LayerScale, and
the base kernels under LoRA) is frozen.

Trees here are nested dicts of arrays; paths are tuples of keys.
"""

from __future__ import annotations

import re

import jax
import jax.numpy as jnp
from flax import traverse_util

_TOWER_TARGET = re.compile(r"^(dino|siglip)/blocks_\d+/(attn/(qkv|proj)|mlp/(fc1|fc2))/kernel$")
_LLM_TARGET = re.compile(r"^llm/layers_\d+/(self_attn/(q|k|v|o)_proj|mlp/(gate|up|down)_proj)/kernel$")
_TRAINABLE = re.compile(r"^(projector[^/]*|gate|proprio_projector|action_head)/|^llm/layers_\d+/router/"
                        r"|^(dino|siglip)/blocks_\d+/film/|^(dino|siglip)/agg_tokens$")


def _key(path: tuple) -> str:
    return "/".join(str(p) for p in path)


def is_target(path: tuple) -> bool:
    """A kernel that gets LoRA factors."""
    k = _key(path)
    return bool(_TOWER_TARGET.match(k) or _LLM_TARGET.match(k))


def is_trainable_module(path: tuple) -> bool:
    """A parameter of one of CogVLA's own modules, trained in full even under LoRA."""
    return bool(_TRAINABLE.search(_key(path)))


def partition(params: dict, mode: str) -> tuple[dict, dict]:
    """-> (trainable, frozen): two nested dicts that together hold every leaf of ``params`` once."""
    if mode == "full":
        return params, {}
    if mode != "lora":
        raise ValueError(f"train.mode must be 'lora' or 'full'; got {mode!r}")
    flat = traverse_util.flatten_dict(params)
    train = {p: v for p, v in flat.items() if is_trainable_module(p)}
    frozen = {p: v for p, v in flat.items() if p not in train}
    return traverse_util.unflatten_dict(train), traverse_util.unflatten_dict(frozen)


def combine(*trees: dict) -> dict:
    """The union of disjoint nested dicts (the inverse of ``partition``)."""
    flat: dict = {}
    for t in trees:
        for p, v in traverse_util.flatten_dict(t).items():
            if p in flat:
                raise ValueError(f"parameter {_key(p)} is in more than one part")
            flat[p] = v
    return traverse_util.unflatten_dict(flat)


def targets(params: dict) -> list[tuple]:
    return [p for p in traverse_util.flatten_dict(params) if is_target(p)]


def init(params: dict, rank: int, rng) -> dict:
    """LoRA factors for every target kernel of ``params`` (fp32): ``{module path: {"a", "b"}}``."""
    flat = traverse_util.flatten_dict(params)
    paths = targets(params)
    if not paths:
        raise ValueError("LoRA: the parameters have no target kernels (LLM layers or tower blocks)")
    out = {}
    for i, p in enumerate(paths):
        fan_in, fan_out = flat[p].shape
        if rank > min(fan_in, fan_out):
            raise ValueError(f"train.lora.rank={rank} exceeds the smaller side of {_key(p)} {flat[p].shape}")
        bound = 1.0 / fan_in ** 0.5
        a = jax.random.uniform(jax.random.fold_in(rng, i), (fan_in, rank), jnp.float32, -bound, bound)
        out[p[:-1] + ("a",)] = a
        out[p[:-1] + ("b",)] = jnp.zeros((rank, fan_out), jnp.float32)
    return traverse_util.unflatten_dict(out)


def scaled(lora: dict, scale: float) -> dict:
    """The factors the model applies: ``b`` multiplied by alpha / r."""
    flat = traverse_util.flatten_dict(lora)
    return traverse_util.unflatten_dict({p: (v * scale if p[-1] == "b" else v) for p, v in flat.items()})


def variables(params: dict, lora: dict | None, scale: float | None) -> dict:
    """The model's variables: ``{"params": params}``, plus the scaled factors when there are any."""
    v = {"params": params}
    if lora is not None:
        v["lora"] = scaled(lora, scale)
    return v


def merge(params: dict, lora: dict, scale: float) -> dict:
    """Plain parameters: every target kernel replaced by ``kernel + a @ (scale * b)`` (computed in
    fp32, stored in the kernel's dtype)."""
    flat = dict(traverse_util.flatten_dict(params))
    lf = traverse_util.flatten_dict(lora)
    for p in {q[:-1] for q in lf}:
        kp = p + ("kernel",)
        if kp not in flat:
            raise ValueError(f"LoRA factors at {_key(p)} have no kernel in the parameters")
        w = flat[kp]
        delta = jnp.asarray(lf[p + ("a",)], jnp.float32) @ (jnp.asarray(lf[p + ("b",)], jnp.float32) * scale)
        if delta.shape != w.shape:
            raise ValueError(f"LoRA factors at {_key(p)} give {delta.shape}; the kernel is {w.shape}")
        flat[kp] = (jnp.asarray(w, jnp.float32) + delta).astype(w.dtype)
    return traverse_util.unflatten_dict(flat)


def count(tree: dict) -> int:
    return int(sum(x.size for x in jax.tree_util.tree_leaves(tree)))
