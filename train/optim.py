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


def schedule(o: OptimConfig, total_steps):
    """Linear warm-up to ``lr`` over ``warmup_steps`` (step i uses lr (i + 1) / warmup_steps, so
    the first step already moves), then cosine decay to ``end_lr`` at ``decay_steps`` (default: the
    run's last step), constant after that.

    ``total_steps`` may be a traced int32 scalar (a time-budgeted run decides its last step after
    the step is compiled, ``train.time_budget_s``): the function is optax's join of a linear and a
    cosine schedule, op for op, in jnp."""
    decay = o.decay_steps or total_steps
    warm = jnp.minimum(o.warmup_steps, decay)
    span = jnp.maximum(decay - warm, 1).astype(jnp.float32)
    alpha = o.end_lr / o.lr

    def fn(count):
        count = jnp.asarray(count)
        if o.warmup_steps == 0:
            up = jnp.float32(o.lr)
        else:
            # optax.linear_schedule(lr / warm, lr, max(warm - 1, 1)): a polynomial schedule of power 1
            w = warm.astype(jnp.float32)
            steps = jnp.maximum(w - 1.0, 1.0)
            frac = 1.0 - jnp.clip(count.astype(jnp.float32), 0.0, steps) / steps
            up = (o.lr / w - o.lr) * frac + o.lr
        # optax.cosine_decay_schedule(lr, span, alpha) at count - warm
        c = jnp.minimum((count - warm).astype(jnp.float32), span)
        cos = o.lr * ((1.0 - alpha) * (0.5 * (1.0 + jnp.cos(jnp.pi * c / span))) + alpha)
        return jnp.where(count < warm, up, cos) if o.warmup_steps else cos

    return fn


def decay_mask(params):
    return jax.tree_util.tree_map(lambda x: jnp.ndim(x) >= 2, params)


def make_optimizer(o: OptimConfig, total_steps):
    """-> (optax transformation, schedule); ``total_steps`` an int or a traced int32 scalar. The
    optimizer state's tree does not depend on it."""
    lr = schedule(o, total_steps)
    parts = [optax.clip_by_global_norm(o.max_grad_norm)] if o.max_grad_norm > 0 else []
    parts.append(optax.adamw(lr, b1=o.b1, b2=o.b2, eps=o.eps, weight_decay=o.weight_decay, mask=decay_mask))
    return optax.chain(*parts), lr
