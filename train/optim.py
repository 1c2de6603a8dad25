"""The optimizer: global-norm clipping, then AdamW on a warm-up + cosine schedule.

It only ever sees the trainable parameters (``train/lora.py``): frozen weights have no optimizer
state. Weight decay is masked through optax to kernels, embeddings, LoRA factors and the
aggregation tokens (leaves with two or more dimensions); biases, norm scales and LayerScale are
not decayed.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import optax

from train.config import OptimConfig


def schedule(o: OptimConfig, total_steps: int):
    """Linear warm-up to ``lr`` over ``warmup_steps`` (step i uses lr (i + 1) / warmup_steps, so
    the first step already moves), then cosine decay to ``end_lr`` at ``decay_steps`` (default: the
    run's last step), constant after that."""
    decay = o.decay_steps or total_steps
    warm = min(o.warmup_steps, decay)
    cos = optax.cosine_decay_schedule(o.lr, max(decay - warm, 1), alpha=o.end_lr / o.lr)
    if warm == 0:
        return cos
    return optax.join_schedules([optax.linear_schedule(o.lr / warm, o.lr, max(warm - 1, 1)), cos], [warm])


def decay_mask(params):
    return jax.tree_util.tree_map(lambda x: jnp.ndim(x) >= 2, params)


def make_optimizer(o: OptimConfig, total_steps: int):
    """-> (optax transformation, schedule)."""
    lr = schedule(o, total_steps)
    parts = [optax.clip_by_global_norm(o.max_grad_norm)] if o.max_grad_norm > 0 else []
    parts.append(optax.adamw(lr, b1=o.b1, b2=o.b2, eps=o.eps, weight_decay=o.weight_decay, mask=decay_mask))
    return optax.chain(*parts), lr
