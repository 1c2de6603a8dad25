"""CogVLA assembled: Stage 1 (towers + EFA), Stage 2 (Llama with LFP), Stage 3 (CAtten + heads).

Data flow for one batch (shapes for openvla-7b, N=2 images):

  prompt tokens --embed--> t = mean instruction embedding (B, 4096)
  images (B,2,224,224,3) --DINOv2 / SigLIP with aggregation tokens + Encoder-FiLM(t)--> 64 tokens
      per image per tower --per-tower projector--> gate alpha(t) mixes them --> visual (B,128,4096)
  sequence [BOS, visual, proprio, prompt, K*D zero action embeddings, stop] --Llama with LFP
      routers in the pruning layers, CAtten mask--> hidden (B, S, 4096)
  hidden at the action positions (+ read-out offset) (B, K, D*4096) --L1 head--> actions (B, K, D)

The functional API below (``init_params``, ``make_apply``, ``make_loss``, ``param_shapes``) is
what the trainer, the evaluator and the CLI use; every entry point checks its inputs before jit.
"""

from __future__ import annotations

import dataclasses
import functools

import flax.linen as nn
import jax
import jax.numpy as jnp
import numpy as np

from . import efa
from .catten import SeqLayout
from .common import dtype_of, masked_mean
from .config import CogVLAConfig
from .heads import ActionHead, ProprioProjector
from .lfp import schedule_for
from .llama import DecoderLayer, Llama
from .types import Actions, Observation, check_actions, check_observation
from .vision import ViTBlock, VisionTower


def seq_layout(cfg: CogVLAConfig) -> SeqLayout:
    return SeqLayout(num_visual=cfg.num_visual_tokens, num_proprio=int(cfg.action.use_proprio),
                     num_prompt=cfg.llm.max_prompt_tokens, num_action=cfg.action.num_tokens)


class CogVLA(nn.Module):
    cfg: CogVLAConfig

    def setup(self):
        cfg = self.cfg
        dt, pdt = dtype_of(cfg.dtype), dtype_of(cfg.param_dtype)
        dense_model = cfg.dense_baseline
        agg = cfg.efa.num_agg_tokens if (cfg.efa.use_agg_tokens and not dense_model) else 0
        film = cfg.efa.encoder_film and not dense_model
        tower = functools.partial(VisionTower, num_agg=agg, film=film, dtype=dt, param_dtype=pdt,
                                  impl=cfg.attention_impl, remat=cfg.remat)
        self.dino = tower(cfg.dino)
        self.siglip = tower(cfg.siglip)
        w = cfg.llm.width
        if dense_model:
            self.projector = efa.FusedProjector(cfg.dino.width + cfg.siglip.width, w, dt, pdt)
        else:
            hidden = cfg.efa.projector_hidden or w
            self.projector_dino = efa.Projector(hidden, w, dt, pdt)
            self.projector_siglip = efa.Projector(hidden, w, dt, pdt)
            if cfg.efa.use_gate:
                self.gate = efa.Gate(cfg.efa.gate_hidden, 2, dt, pdt)
        self.llm = Llama(cfg.llm, cfg.lfp, schedule_for(cfg), cfg.attention, seq_layout(cfg), dt, pdt,
                         cfg.attention_impl, cfg.remat)
        if cfg.action.use_proprio:
            self.proprio_projector = ProprioProjector(w, w, dt, pdt)
        self.action_head = ActionHead(cfg.action.head_hidden or w, cfg.action.dim, cfg.action.head_blocks, dt, pdt)

    def _pixels(self, images, tower_cfg):
        x = images.astype(jnp.float32) / 255.0
        x = (x - jnp.asarray(tower_cfg.mean)) / jnp.asarray(tower_cfg.std)
        return x.reshape((-1,) + images.shape[2:])

    def encode_images(self, images, t):
        """Stage 1: images (B, N, H, W, 3) uint8, t (B, W_llm) -> visual tokens (B, N_v, W_llm)."""
        cfg = self.cfg
        b, n = images.shape[:2]
        t_img = jnp.repeat(t, n, axis=0)  # one t per image, images of a sample share it
        dino = self.dino(self._pixels(images, cfg.dino), t_img)
        siglip = self.siglip(self._pixels(images, cfg.siglip), t_img)
        if cfg.dense_baseline:
            tokens = self.projector(jnp.concatenate([dino, siglip], axis=-1))
        else:
            pd, ps = self.projector_dino(dino), self.projector_siglip(siglip)
            if cfg.efa.use_gate:
                alpha = self.gate(t)
                self.sow("intermediates", "gate_alpha", alpha.mean(0))  # (siglip, dino), read by the trainer's logs
            else:
                alpha = jnp.full((b, 2), 0.5, jnp.float32)
            tokens = efa.mix(jnp.repeat(alpha, n, axis=0), ps, pd)
        return tokens.reshape(b, n * tokens.shape[1], tokens.shape[2])

    def condition(self, obs: Observation):
        """-> (prompt embeddings (B, T, W), BOS and stop embeddings (B, 2, W), t (B, W)): t is the
        mean embedding that conditions Encoder-FiLM and the gate (``efa.t_tokens``)."""
        cfg = self.cfg
        b = obs.prompt_tokens.shape[0]
        prompt = self.llm.embed(obs.prompt_tokens)
        special = self.llm.embed(jnp.array([[cfg.llm.bos_id, cfg.llm.eos_id]], jnp.int32))
        special = jnp.broadcast_to(special, (b, 2, special.shape[-1]))
        if cfg.efa.t_tokens == "prompt+special":
            # BOS, the prompt and the stop token: every non-action input embedding (the released code)
            t = masked_mean(jnp.concatenate([special, prompt], axis=1),
                            jnp.concatenate([jnp.ones((b, 2), bool), obs.prompt_mask], axis=1))
        else:
            t = masked_mean(prompt, obs.prompt_mask)
        return prompt, special, t.astype(dtype_of(cfg.dtype))

    def __call__(self, obs: Observation):
        """-> normalized action chunk (B, K, D), float32."""
        cfg = self.cfg
        b = obs.images.shape[0]
        dt = dtype_of(cfg.dtype)
        prompt, special, t = self.condition(obs)
        visual = self.encode_images(obs.images, t).astype(dt)

        parts = [special[:, :1], visual]
        if cfg.action.use_proprio:
            parts.append(self.proprio_projector(obs.proprio).astype(dt))
        parts += [prompt, jnp.zeros((b, cfg.action.num_tokens, cfg.llm.width), dt), special[:, 1:]]
        x = jnp.concatenate(parts, axis=1)

        layout = seq_layout(cfg)
        valid = jnp.ones((b, layout.length), bool)
        valid = valid.at[:, layout.span("prompt")].set(obs.prompt_mask)
        h = self.llm(x, valid, obs.prompt_mask)

        a0 = layout.start("action") + cfg.action.readout_offset
        k, d = cfg.action.chunk, cfg.action.dim
        hid = h[:, a0: a0 + k * d].reshape(b, k, d * cfg.llm.width)
        return self.action_head(hid).astype(jnp.float32)


# ----------------------------------------------------------------------------- functional API

def dummy_observation(cfg: CogVLAConfig, batch: int = 1) -> Observation:
    t = cfg.llm.max_prompt_tokens
    mask = np.zeros((batch, t), bool)
    mask[:, -1] = True
    return Observation(
        images=np.zeros((batch, cfg.num_images, cfg.image_size, cfg.image_size, 3), np.uint8),
        prompt_tokens=np.zeros((batch, t), np.int32), prompt_mask=mask,
        proprio=np.zeros((batch, cfg.action.proprio_dim), np.float32))


def random_observation(cfg: CogVLAConfig, batch: int = 1, seed: int = 0, prompt_tokens: int = 35) -> Observation:
    """Random images and proprio, and ``prompt_tokens`` random ids right-aligned in the prompt bucket
    (35: a typical LIBERO prompt in Llama tokens). For timing and smoke runs with random weights,
    where no tokenizer is at hand; never zeros, which can run faster than real data."""
    rng = np.random.default_rng(seed)
    t = cfg.llm.max_prompt_tokens
    n = min(prompt_tokens, t)
    mask = np.zeros((batch, t), bool)
    mask[:, t - n:] = True
    tokens = np.where(mask, rng.integers(0, cfg.llm.vocab_size, (batch, t)), 0).astype(np.int32)
    return Observation(
        images=rng.integers(0, 256, (batch, cfg.num_images, cfg.image_size, cfg.image_size, 3), dtype=np.uint8),
        prompt_tokens=tokens, prompt_mask=mask,
        proprio=rng.normal(size=(batch, cfg.action.proprio_dim)).astype(np.float32))


def param_shapes(cfg: CogVLAConfig):
    """Parameter ShapeDtypeStructs via jax.eval_shape: nothing is allocated."""
    model = CogVLA(cfg)
    return jax.eval_shape(lambda: model.init(jax.random.PRNGKey(0), dummy_observation(cfg)))["params"]


BLOCKWISE_INIT_MIN_BLOCKS = 16


def init_params(cfg: CogVLAConfig, rng, blockwise: bool | None = None, only=None):
    """Random parameters from the modules' own initializers.

    XLA compiles one random-number kernel per parameter, which at full size (1402 parameters) takes
    minutes. For deep configs (``blockwise``; default: more than 16 blocks and layers in all) the
    repeated units, the ViT blocks and the decoder layers, are initialized by one compiled function
    each, called once per block with its own key, and the rest comes from a shell model with one
    block per tower and one decoder layer. Either way the result has exactly the tree of
    ``param_shapes(cfg)`` (checked).

    ``only`` (a predicate on parameter paths, tuples of names) returns only those leaves, as a flat
    {path: array} dict, initialized block by block so that the rest is never held at once: the
    converter initializes the modules a pretrained checkpoint lacks this way, without a second
    full-size model in memory. The values are the same as in the full initialization.
    """
    if blockwise is None:
        blockwise = only is not None or cfg.llm.depth + cfg.dino.blocks_used + cfg.siglip.blocks_used > BLOCKWISE_INIT_MIN_BLOCKS
    if not blockwise:
        return jax.jit(CogVLA(cfg).init)(rng, dummy_observation(cfg))["params"]
    from flax import traverse_util

    kept: dict = {}

    def take(prefix: tuple, tree):
        """With ``only``: move the wanted leaves of ``tree`` (at ``prefix``) into ``kept``, drop the rest."""
        if only is None:
            return tree
        for path, v in traverse_util.flatten_dict(tree).items():
            if only(prefix + path):
                kept[prefix + path] = v
        return {}
    dt, pdt = dtype_of(cfg.dtype), dtype_of(cfg.param_dtype)
    shell_cfg = dataclasses.replace(
        cfg, dino=dataclasses.replace(cfg.dino, depth=-cfg.dino.feature_block),
        siglip=dataclasses.replace(cfg.siglip, depth=-cfg.siglip.feature_block),
        llm=dataclasses.replace(cfg.llm, depth=1))
    k_shell, k_dino, k_siglip, k_llm = jax.random.split(rng, 4)
    params = dict(_shell_init(shell_cfg)(k_shell, dummy_observation(shell_cfg))["params"])
    if only is not None:   # the shell's own blocks and layer are re-initialized below with their own keys
        shell = {k: ({kk: vv for kk, vv in v.items() if not kk.startswith(("blocks_", "layers_"))} if k in ("dino", "siglip", "llm") else v)
                 for k, v in params.items()}
        take((), shell)

    film = cfg.efa.encoder_film and not cfg.dense_baseline
    for name, tower, key in (("dino", cfg.dino, k_dino), ("siglip", cfg.siglip, k_siglip)):
        init = _block_init(tower, film, cfg.llm.width, dt, pdt, cfg.attention_impl)
        sub = {k: v for k, v in params[name].items() if not k.startswith("blocks_")}
        sub.update({f"blocks_{i}": take((name, f"blocks_{i}"), init(jax.random.fold_in(key, i))) for i in range(tower.blocks_used)})
        params[name] = sub

    layout = seq_layout(cfg)
    llm = {k: v for k, v in params["llm"].items() if not k.startswith("layers_")}
    for i, keep in enumerate(schedule_for(cfg)):
        # a pruning layer's parameters do not depend on its k: one compiled init per kind of layer
        # (a FastV layer's are a dense layer's: it has no router)
        router = keep is not None and cfg.lfp.selector == "router"
        init = _layer_init(cfg.llm, cfg.lfp, 1 if router else None, cfg.attention, layout, dt, pdt, cfg.attention_impl)
        llm[f"layers_{i}"] = take(("llm", f"layers_{i}"), init(jax.random.fold_in(k_llm, i)))
    params["llm"] = llm
    if only is not None:
        return kept

    expected = jax.tree_util.tree_map(lambda a: (a.shape, a.dtype), param_shapes(cfg))
    got = jax.tree_util.tree_map(lambda a: (a.shape, a.dtype), params)
    if got != expected:
        raise AssertionError("init_params built a parameter tree that differs from the model's; "
                             "a module's constructor arguments here have drifted from model.py")
    return params


# The compiled initializers of the repeated units, cached by their (hashable) constructor arguments,
# so that initializing a config again (a test, the converter after a training run) compiles nothing.
@functools.lru_cache(maxsize=16)
def _shell_init(shell_cfg: CogVLAConfig):
    return jax.jit(CogVLA(shell_cfg).init)


@functools.lru_cache(maxsize=32)
def _block_init(tower, film: bool, t_width: int, dt, pdt, impl: str):
    block = ViTBlock(tower, film, dt, pdt, impl)
    x = jnp.zeros((1, 1, tower.width), dt)
    t = jnp.zeros((1, t_width), dt) if film else None
    return jax.jit(lambda k: block.init(k, x, t)["params"])


@functools.lru_cache(maxsize=32)
def _layer_init(llm_cfg, lfp_cfg, keep, attention: str, layout: SeqLayout, dt, pdt, impl: str):
    layer = DecoderLayer(llm_cfg, lfp_cfg, keep, attention, layout, dt, pdt, impl)
    s = layout.length
    args = (jnp.zeros((1, s, llm_cfg.width), dt), jnp.ones((1, s), bool), jnp.arange(s)[None],
            jnp.ones((1, s, s), bool), jnp.ones((1, llm_cfg.max_prompt_tokens), bool))
    return jax.jit(lambda k: layer.init(k, *args)["params"])


def make_apply(cfg: CogVLAConfig):
    """-> apply(params, obs) -> (B, K, D) normalized actions. Checks ``obs`` before the jitted call;
    one compile per batch size (prompts live in a fixed bucket)."""
    model = CogVLA(cfg)
    fwd = jax.jit(lambda params, obs: model.apply({"params": params}, obs))

    def apply(params, obs: Observation):
        check_observation(obs, cfg)
        return fwd(params, obs)

    apply.jitted = fwd
    return apply


def l1_loss(pred, target):
    return jnp.mean(jnp.abs(pred.astype(jnp.float32) - target.astype(jnp.float32)))


def make_loss(cfg: CogVLAConfig):
    """-> loss(params, obs, actions) -> scalar L1 on normalized actions (not jitted: jit or grad it)."""
    model = CogVLA(cfg)

    def loss(params, obs: Observation, actions):
        a = actions.values if isinstance(actions, Actions) else actions
        return l1_loss(model.apply({"params": params}, obs), a)

    def checked(params, obs, actions):
        check_observation(obs, cfg)
        check_actions(actions, cfg)
        return loss(params, obs, actions)

    checked.unchecked = loss
    return checked
