"""Named configs: one registry behind every command (``--config NAME``).

Base configs:
  tiny               a few layers and small widths; a CPU forward takes well under a second
  small              about 10M parameters at 128 px, to learn the suites from scratch on one GPU
  openvla-7b         full size: DINOv2 ViT-L/14-reg4 + SigLIP so400m/14 + Llama-2-7B (alias cogvla-7b; cogvla-7b-VARIANT names its variants too)
  dense-openvla-7b   the OFT-like dense baseline at full size (alias dense-tiny for tiny)

Every base has the ablation and allocation variants, named ``<base>-<variant>``:
  no-stage1 (no aggregation tokens, no Encoder-FiLM, no gate), no-stage2 (no LFP),
  no-agg, no-film, no-gate, no-lfp, untargeted-pruning (LFP without FiLM),
  causal, bidirectional, dense, fastv (FastV's attention-score pruning in place of Stage 1+2), aloha (K=25, D=14, 3 cameras, 14-D proprio),
  1img / 3img, and the sparsity allocations alloc1x8, alloc8x1, alloc2x4, alloc4x2, alloc2x2,
  alloc4x4 (Stage-1 factor s1 x Stage-2 factor s2; the paper's Tables 5 and 9).

State policies (not CogVLA; ``cogvla_jax/statemlp.py``, the diagnostic ladder's second rung):
  state-mlp          an MLP on privileged simulator state and the instruction
"""

from __future__ import annotations

import dataclasses
from typing import Callable

from cogvla_jax.config import (IMAGENET_MEAN, IMAGENET_STD, ActionConfig, CogVLAConfig, ConfigError, EFAConfig,
                               LFPConfig, LLMConfig, VisionTowerConfig, override)
from cogvla_jax.lfp import mean_keep_fraction, schedule_for, solve_eta
from cogvla_jax.statemlp import StateMLPConfig
from cogvla_jax.tokenizer import ByteTokenizer

ALLOCATIONS = ((1, 8), (8, 1), (2, 4), (4, 2), (2, 2), (4, 4))


# ----------------------------------------------------------------------------- bases

def _dino(width, depth, heads, mlp) -> VisionTowerConfig:
    return VisionTowerConfig(name="dino", width=width, depth=depth, num_heads=heads, mlp_dim=mlp, class_token=True,
                             num_reg_tokens=4, layer_scale=True, mean=IMAGENET_MEAN, std=IMAGENET_STD)


def _siglip(width, depth, heads, mlp) -> VisionTowerConfig:
    return VisionTowerConfig(name="siglip", width=width, depth=depth, num_heads=heads, mlp_dim=mlp)


def openvla_7b() -> CogVLAConfig:
    return CogVLAConfig(
        name="openvla-7b",
        dino=_dino(1024, 24, 16, 4096),
        siglip=_siglip(1152, 27, 16, 4304),
        llm=LLMConfig(width=4096, depth=32, num_heads=32, mlp_dim=11008, vocab_size=32000, max_prompt_tokens=64),
        efa=EFAConfig(num_agg_tokens=64, gate_hidden=4096),  # the released gate: Linear(4096, 4096), GELU, Linear(4096, 2)
        lfp=LFPConfig(eta=0.5, film_hidden=2048),
        action=ActionConfig(chunk=8, dim=7, proprio_dim=8),
        image_size=224, tokenizer="sentencepiece", dtype="bfloat16", param_dtype="bfloat16")


def tiny() -> CogVLAConfig:
    return CogVLAConfig(
        name="tiny",
        dino=_dino(48, 3, 3, 96),
        siglip=_siglip(64, 3, 4, 128),
        llm=LLMConfig(width=64, depth=4, num_heads=2, mlp_dim=128, vocab_size=ByteTokenizer.vocab_size, max_prompt_tokens=160),
        efa=EFAConfig(num_agg_tokens=4, gate_hidden=32),
        lfp=LFPConfig(eta=0.5, film_hidden=32),
        action=ActionConfig(chunk=8, dim=7, proprio_dim=8),
        image_size=56, tokenizer="byte")


def small() -> CogVLAConfig:
    """Sized to learn the MJX suites from scratch on one GPU in minutes (docs/model.md, *small*):
    128-pixel frames in 8-pixel patches, 256 patches per image as at 224/14, so that Stage 1's
    factors 1..8 (256..32 aggregation tokens per tower) and Stage 2's keep into an 8-layer decoder
    stay meaningful."""
    return CogVLAConfig(
        name="small",
        dino=dataclasses.replace(_dino(192, 5, 3, 768), patch_size=8),
        siglip=dataclasses.replace(_siglip(192, 5, 3, 768), patch_size=8),
        llm=LLMConfig(width=256, depth=8, num_heads=4, mlp_dim=512, vocab_size=ByteTokenizer.vocab_size,
                      max_prompt_tokens=160),
        efa=EFAConfig(num_agg_tokens=64, gate_hidden=128),
        lfp=LFPConfig(eta=0.5, film_hidden=128),
        action=ActionConfig(chunk=8, dim=7, proprio_dim=8),
        image_size=128, tokenizer="byte")


BASES: dict[str, Callable[[], CogVLAConfig]] = {"openvla-7b": openvla_7b, "tiny": tiny, "small": small}
ALIASES = {"cogvla-7b": "openvla-7b", "dense-openvla-7b": "openvla-7b-dense", "dense-tiny": "tiny-dense"}


# ----------------------------------------------------------------------------- variants

def dense_variant(cfg: CogVLAConfig) -> CogVLAConfig:
    """The OFT-like dense baseline: fused projector over both towers' patch features, all patch
    tokens, no aggregation, no FiLM, no gate, no pruning, bidirectional attention."""
    return dataclasses.replace(
        cfg, dense_baseline=True, attention="bidirectional",
        efa=dataclasses.replace(cfg.efa, use_agg_tokens=False, encoder_film=False, use_gate=False),
        lfp=dataclasses.replace(cfg.lfp, use_lfp=False))


def allocation(cfg: CogVLAConfig, s1: int, s2: int) -> CogVLAConfig:
    """Stage-1 factor s1: num_agg_tokens = patches / s1 per tower (256/s1 at 224 px).
    Stage-2 factor s2: eta solved so that the mean kept fraction over all layers is 1/s2
    (s2 = 1: no pruning). Where 1/s2 is below what the 0.15 floor allows (s2 = 8), the floor drops
    to the paper's clamp of 0.05."""
    if cfg.num_patches % s1:
        raise ConfigError(f"allocation s1={s1} must divide the {cfg.num_patches} patches per image")
    cfg = dataclasses.replace(cfg, efa=dataclasses.replace(cfg.efa, use_agg_tokens=True, num_agg_tokens=cfg.num_patches // s1))
    if s2 == 1:
        return dataclasses.replace(cfg, lfp=dataclasses.replace(cfg.lfp, use_lfp=False))
    lfp = dataclasses.replace(cfg.lfp, use_lfp=True)
    target = 1.0 / s2
    n_v, depth = cfg.num_visual_tokens, cfg.llm.depth
    try:
        eta = solve_eta(depth, n_v, target, lfp)
    except ConfigError:
        lfp = dataclasses.replace(lfp, floor=0.05)
        eta = solve_eta(depth, n_v, target, lfp)
    return dataclasses.replace(cfg, lfp=dataclasses.replace(lfp, eta=eta))


def fastv_variant(cfg: CogVLAConfig, layer: int = 2) -> CogVLAConfig:
    """The paper's Table 9 baseline: FastV in place of Stage 1+2. No aggregation tokens, no
    Encoder-FiLM, no gate and no router: every patch token of both towers enters the decoder, layer
    ``layer`` - 1 runs densely and picks the visual tokens that the tokens after them attend to
    most, and every later layer keeps those. How many: the base's mean number of visual tokens per
    layer (Stage 1's aggregation times Stage 2's mean kept fraction), so that both send the
    decoder's later layers the same visual budget; FastV's first layers see all the patches."""
    budget = cfg.num_visual_tokens * mean_keep_fraction(schedule_for(cfg), cfg.num_visual_tokens)
    out = _efa(use_agg_tokens=False, encoder_film=False, use_gate=False)(cfg)
    keep = budget / out.num_visual_tokens
    if not 0.0 < keep <= 1.0 or layer >= cfg.llm.depth:
        raise ConfigError(f"fastv: keeping {budget:.1f} of {out.num_visual_tokens} visual tokens from layer {layer} "
                          f"of {cfg.llm.depth} is not a budget")
    return dataclasses.replace(out, lfp=dataclasses.replace(out.lfp, use_lfp=True, selector="fastv", fastv_layer=layer,
                                                            fastv_keep=keep))


def _efa(**kw):
    return lambda c: dataclasses.replace(c, efa=dataclasses.replace(c.efa, **kw))


def _lfp(**kw):
    return lambda c: dataclasses.replace(c, lfp=dataclasses.replace(c.lfp, **kw))


def _aloha(c: CogVLAConfig) -> CogVLAConfig:
    return dataclasses.replace(c, num_images=3, action=dataclasses.replace(c.action, chunk=25, dim=14, proprio_dim=14))


VARIANTS: dict[str, Callable[[CogVLAConfig], CogVLAConfig]] = {
    "no-stage1": lambda c: _efa(use_agg_tokens=False, encoder_film=False, use_gate=False)(c),
    "no-stage2": _lfp(use_lfp=False),
    "no-agg": _efa(use_agg_tokens=False),
    "no-film": _efa(encoder_film=False),
    "no-gate": _efa(use_gate=False),
    "no-lfp": _lfp(use_lfp=False),
    "untargeted-pruning": _lfp(task_guided=False),
    "causal": lambda c: dataclasses.replace(c, attention="causal"),
    "bidirectional": lambda c: dataclasses.replace(c, attention="bidirectional"),
    "dense": dense_variant,
    "fastv": fastv_variant,
    "aloha": _aloha,
    "1img": lambda c: dataclasses.replace(c, num_images=1),
    "3img": lambda c: dataclasses.replace(c, num_images=3),
    **{f"alloc{s1}x{s2}": (lambda s1, s2: lambda c: allocation(c, s1, s2))(s1, s2) for s1, s2 in ALLOCATIONS},
}


STATE_POLICIES: dict[str, Callable[[], StateMLPConfig]] = {"state-mlp": StateMLPConfig}


def get_model(name: str, overrides: dict | None = None):
    """A CogVLA config (``get``) or a state policy's (``STATE_POLICIES``): what the trainer takes."""
    if name in STATE_POLICIES:
        cfg = STATE_POLICIES[name]()
        return override(cfg, overrides) if overrides else cfg
    return get(name, overrides)


def names() -> list[str]:
    """The CogVLA configs (``STATE_POLICIES`` are listed apart)."""
    out = list(BASES) + [f"{b}-{v}" for b in BASES for v in VARIANTS] + list(ALIASES)
    return sorted(out)


def get(name: str, overrides: dict | None = None) -> CogVLAConfig:
    """The named config, with optional ``{"lfp.eta": "0.3"}`` overrides applied last."""
    if name in STATE_POLICIES:
        raise ConfigError(f"'{name}' is a state policy, not a CogVLA config: `cogvla train --config {name}` and "
                          f"`cogvla ladder state` take it")
    full = ALIASES.get(name, name)
    for short, base in ALIASES.items():  # cogvla-7b-no-stage1 is openvla-7b-no-stage1
        if base in BASES and full.startswith(short + "-"):
            full = base + full[len(short):]
    if full in BASES:
        cfg = BASES[full]()
    else:
        base = next((b for b in BASES if full.startswith(b + "-") and full[len(b) + 1:] in VARIANTS), None)
        if base is None:
            raise ConfigError(f"unknown config name {name!r}; known: {', '.join(names() + list(STATE_POLICIES))}")
        cfg = VARIANTS[full[len(base) + 1:]](BASES[base]())
    cfg = dataclasses.replace(cfg, name=name)
    return override(cfg, overrides) if overrides else cfg

