"""cogvla-jax: CogVLA (EFA-Routing, LFP-Routing, CAtten, parallel decoding) in JAX/Flax."""

from runtime import xla_flags

xla_flags.apply()  # before anything starts a JAX backend (see runtime/xla_flags.py)

from .config import CogVLAConfig, ConfigError, override
from .model import CogVLA, init_params, l1_loss, make_apply, make_loss, param_shapes, seq_layout
from .types import Actions, InputError, Observation, check_observation

__all__ = ["CogVLA", "CogVLAConfig", "ConfigError", "InputError", "Observation", "Actions", "check_observation",
           "init_params", "make_apply", "make_loss", "param_shapes", "seq_layout", "l1_loss", "override"]
