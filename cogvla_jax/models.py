"""The model families behind one interface, for the trainer, the checkpoints and the evaluator.

    models.init_params(cfg, rng); models.param_shapes(cfg); models.make_apply(cfg)(params, obs)
    models.module(cfg)          # the flax Module (CogVLA or StateMLP)
    models.config_from_dict(d)  # a config read back from JSON, of whichever family it names

Two families: CogVLA (``CogVLAConfig``, images and an instruction) and the state policy
(``StateMLPConfig``, privileged simulator state and an instruction; ``cogvla_jax/statemlp.py``).
Both map an observation to a (B, K, D) chunk of normalized actions; what differs is the
observation (``num_images``, ``is_state_policy``) and the bookkeeping (prompt bucket, sequence
length, pruning schedule), which this module answers per family.
"""

from __future__ import annotations

from typing import Any, Mapping

from . import statemlp
from .config import CogVLAConfig, ConfigError, from_dict
from .statemlp import StateMLPConfig

ModelConfig = CogVLAConfig | StateMLPConfig


def is_state_policy(cfg) -> bool:
    return isinstance(cfg, StateMLPConfig)


def _check(cfg) -> None:
    if not isinstance(cfg, (CogVLAConfig, StateMLPConfig)):
        raise ConfigError(f"expected a CogVLAConfig or a StateMLPConfig; got {type(cfg).__name__}")


def module(cfg):
    _check(cfg)
    if is_state_policy(cfg):
        return statemlp.StateMLP(cfg)
    from .model import CogVLA
    return CogVLA(cfg)


def init_params(cfg, rng):
    _check(cfg)
    if is_state_policy(cfg):
        return statemlp.init_params(cfg, rng)
    from .model import init_params as init
    return init(cfg, rng)


def param_shapes(cfg):
    _check(cfg)
    if is_state_policy(cfg):
        return statemlp.param_shapes(cfg)
    from .model import param_shapes as shapes
    return shapes(cfg)


def make_apply(cfg):
    _check(cfg)
    if is_state_policy(cfg):
        return statemlp.make_apply(cfg)
    from .model import make_apply as apply
    return apply(cfg)


def max_prompt_tokens(cfg) -> int:
    return cfg.max_prompt_tokens if is_state_policy(cfg) else cfg.llm.max_prompt_tokens


def num_images(cfg) -> int:
    """Cameras the model reads (0: none, a state policy)."""
    return 0 if is_state_policy(cfg) else cfg.num_images


def sequence_length(cfg) -> int:
    """Tokens per sample for throughput (the LLM's sequence; a state policy's prompt bucket)."""
    if is_state_policy(cfg):
        return cfg.max_prompt_tokens
    from .model import seq_layout
    return seq_layout(cfg).length


def kept_fractions(cfg) -> dict[str, float]:
    """LFP's kept fraction of the visual tokens per pruning layer (none for a state policy)."""
    if is_state_policy(cfg):
        return {}
    from .lfp import schedule_for
    return {f"lfp/kept_fraction/layer_{i}": k / cfg.num_visual_tokens
            for i, k in enumerate(schedule_for(cfg)) if k is not None}


def config_from_dict(d: Any, where: str = "model") -> ModelConfig:
    """A model config from its JSON dict: the state policy's carries ``family``, CogVLA's does not."""
    if isinstance(d, Mapping) and d.get("family") == statemlp.FAMILY:
        return from_dict(StateMLPConfig, d, where)
    return from_dict(CogVLAConfig, d, where)
