"""The train state and the jitted, sharded train step.

    state = TrainState(step, trainable={"params": ..., "lora": ...}, opt_state, rng, ema)
    state, metrics = step_fn(state, frozen, batch)      # donates ``state``

``trainable`` holds the fp32 parameters the optimizer updates (and LoRA factors); ``frozen`` holds
the rest, in the compute dtype, passed in but never differentiated or updated. The step computes
the L1 loss on normalized actions, averages gradients over ``accum_steps`` micro-batches (a
``lax.scan``), clips, applies AdamW, moves the weights' moving average (``train.ema_decay``, when
set) and returns the metrics as device arrays (no host sync).
"""

from __future__ import annotations

import dataclasses
from typing import Any

import jax
import jax.numpy as jnp
import optax
from flax import struct, traverse_util

from cogvla_jax import models
from cogvla_jax.config import CogVLAConfig
from train import lora as lora_lib
from train import mesh as mesh_lib
from train.config import TrainConfig
from train.optim import make_optimizer


@struct.dataclass
class TrainState:
    step: jax.Array          # int32 (): optimizer steps taken
    trainable: dict          # {"params": nested, "lora": nested (LoRA mode)}, fp32
    opt_state: Any
    rng: jax.Array           # advanced every step (for stochastic layers; the model has none today)
    ema: Any = None          # the moving average of ``trainable`` (same tree, fp32); None: train.ema_decay=0
    # int32 (): the step the learning-rate schedule ends at, where the trainer decides it while the
    # run goes (train.time_budget_s); None: train.steps, fixed when the step is compiled
    horizon: Any = None


def ema_rate(decay: float, step):
    """The moving average's decay at optimizer step ``step`` (0-based): ``decay``, warmed up as
    (1+t)/(10+t) so that the first steps' random weights fade out of the average quickly."""
    t = jnp.asarray(step, jnp.float32)
    return jnp.minimum(jnp.float32(decay), (1.0 + t) / (10.0 + t))


def ema_update(ema, trainable, rate):
    """ema * rate + trainable * (1 - rate), leaf by leaf, in fp32."""
    return jax.tree_util.tree_map(lambda e, p: e * rate + p.astype(e.dtype) * (1.0 - rate), ema, trainable)


def variables(trainable: dict, frozen: dict, lora_scale: float) -> dict:
    """The model's variables from the trainer's split: every parameter, and the scaled LoRA factors."""
    return lora_lib.variables(lora_lib.combine(frozen, trainable["params"]), trainable.get("lora"), lora_scale)


def _intermediate_metrics(inter: dict) -> dict:
    """Gate weights and per-layer router keep scores, from the model's sown intermediates."""
    out = {}
    for path, v in traverse_util.flatten_dict(inter).items():
        v = v[0] if isinstance(v, tuple) else v
        if path[-1] == "gate_alpha":
            out["gate/siglip"], out["gate/dino"] = v[0], v[1]
        elif path[-1] == "keep_score":
            layer = next(p for p in path if str(p).startswith("layers_")).split("_")[1]
            out[f"lfp/keep_score_all/layer_{layer}"] = v[0]
            out[f"lfp/keep_score_kept/layer_{layer}"] = v[1]
    return out


def make_loss(cfg, lora_scale: float):
    """The L1 loss on normalized actions of any model family (``cogvla_jax.models``)."""
    model = models.module(cfg)

    def loss_fn(trainable, frozen, obs, actions):
        pred, state = model.apply(variables(trainable, frozen, lora_scale), obs, mutable=["intermediates"])
        err = jnp.abs(pred.astype(jnp.float32) - actions.astype(jnp.float32))   # (B, K, D)
        return err.mean(), (err.mean(axis=(0, 1)), _intermediate_metrics(state.get("intermediates", {})))

    return loss_fn


def _split(x, n):
    """(B, ...) -> (n, B/n, ...), micro-batch i = rows i, i+n, ...: every device's shard of the
    batch contributes equally to every micro-batch."""
    return jnp.swapaxes(x.reshape((x.shape[0] // n, n) + x.shape[1:]), 0, 1)


def training_attention(cfg: CogVLAConfig, impl: str = "xla") -> CogVLAConfig:
    """The config the training step runs: ``attention_impl=auto`` trains with ``impl``
    (``train.attention``), XLA's attention unless told otherwise. cuDNN's attention is what
    ``auto`` picks for inference on a GPU; its training kernels (odd lengths padded,
    ``common.attention``) are taken with ``train.attention=cudnn`` (or a model config that says
    ``attention_impl=cudnn``). The checkpoint keeps ``auto``."""
    if models.is_state_policy(cfg):
        return cfg
    return dataclasses.replace(cfg, attention_impl=impl) if cfg.attention_impl == "auto" else cfg


def make_train_step(cfg, tcfg: TrainConfig):
    """The un-jitted step ``(state, frozen, batch) -> (state, metrics)``. The optimizer is built
    inside it, for the schedule's end: ``state.horizon`` where the state has one (a traced value,
    so that the trainer may set it without compiling again), else ``train.steps``."""
    loss_fn = make_loss(training_attention(cfg, tcfg.attention), tcfg.lora.scale)
    grad_fn = jax.value_and_grad(loss_fn, has_aux=True)
    n_acc = tcfg.optim.accum_steps

    def step(state: TrainState, frozen: dict, batch):
        obs, acts = batch.observation, batch.actions.values
        if n_acc == 1:
            (loss, (per_dim, inter)), grads = grad_fn(state.trainable, frozen, obs, acts)
        else:
            micro = jax.tree_util.tree_map(lambda x: _split(x, n_acc), (obs, acts))

            def body(carry, mb):
                (l, (pd, it)), g = grad_fn(state.trainable, frozen, *mb)
                return jax.tree_util.tree_map(jnp.add, carry, g), (l, pd, it)

            zeros = jax.tree_util.tree_map(jnp.zeros_like, state.trainable)
            grads, (ls, pds, its) = jax.lax.scan(body, zeros, micro)
            grads = jax.tree_util.tree_map(lambda g: g / n_acc, grads)
            loss, per_dim = ls.mean(), pds.mean(0)
            inter = jax.tree_util.tree_map(lambda x: x.mean(0), its)
        optimizer, lr_schedule = make_optimizer(tcfg.optim, tcfg.steps if state.horizon is None else state.horizon)
        updates, opt_state = optimizer.update(grads, state.opt_state, state.trainable)
        trainable = optax.apply_updates(state.trainable, updates)
        metrics = {"loss": loss, "l1_per_dim": per_dim, "grad_norm": optax.tree.norm(grads),
                   "lr": lr_schedule(state.step), **inter}
        rng, _ = jax.random.split(state.rng)
        ema = state.ema
        if tcfg.ema_decay > 0:
            ema = ema_update(ema, trainable, ema_rate(tcfg.ema_decay, state.step))
        return TrainState(step=state.step + 1, trainable=trainable, opt_state=opt_state, rng=rng, ema=ema,
                          horizon=state.horizon), metrics

    return step


def state_shardings(state_shapes: TrainState, optimizer, mesh, min_size: int) -> TrainState:
    """Shardings for a TrainState: parameters (and their optimizer moments) by ``mesh.param_shardings``,
    scalars and counters replicated."""
    p_sh = mesh_lib.param_shardings(state_shapes.trainable, mesh, min_size)
    rep = mesh_lib.replicated(mesh)
    opt_sh = optax.tree_map_params(optimizer, lambda _, s: s, state_shapes.opt_state, p_sh,
                                   transform_non_params=lambda _: rep)
    return TrainState(step=rep, trainable=p_sh, opt_state=opt_sh, rng=rep,
                      ema=None if state_shapes.ema is None else p_sh,
                      horizon=None if state_shapes.horizon is None else rep)


def jit_train_step(step, state_sh: TrainState, frozen_sh, mesh):
    """The step jitted with explicit in/out shardings and the state donated."""
    rep = mesh_lib.replicated(mesh)
    return jax.jit(step, in_shardings=(state_sh, frozen_sh, mesh_lib.batch_sharding(mesh)),
                   out_shardings=(state_sh, rep), donate_argnums=(0,))


def precision_dtypes(tcfg: TrainConfig, platform: str) -> tuple[str, str]:
    """(compute dtype, frozen-parameter dtype) for ``train.precision`` on this platform."""
    p = tcfg.precision
    if p == "auto":
        p = "fp32" if platform == "cpu" else "bf16"
    return ("bfloat16", "bfloat16") if p == "bf16" else ("float32", "float32")


def apply_precision(cfg: CogVLAConfig, tcfg: TrainConfig, platform: str) -> CogVLAConfig:
    compute, _ = precision_dtypes(tcfg, platform)
    return dataclasses.replace(cfg, dtype=compute)
