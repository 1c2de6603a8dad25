"""The state policy: an MLP on privileged simulator state, the diagnostic ladder's second rung.

    cfg = StateMLPConfig()                                   # or configs.get("state-mlp")
    params = init_params(cfg, jax.random.PRNGKey(0))
    chunk = make_apply(cfg)(params, StateObservation(...))  # (B, K, 7) normalized actions

It reads what no camera policy may: the proprio, the controller's lead and the arm's velocities,
the whole qpos (every object's pose, padded to one width) and every free body's position from the
eef (``envs.env.Env.privileged``),
BOUNDS_Q99-normalized with the dataset's statistics, plus the proprio as CogVLA gets it, and the instruction
(embedded byte by byte, position by position, so that the tasks of a suite, whose instructions
differ in a word, stay apart). Its output is CogVLA's: a (B, K, D) chunk of normalized actions,
trained with the same L1 loss by the same trainer on the same loader, and unnormalized and run
by the same evaluation loop. A policy that succeeds here and fails with vision points at vision;
one that fails here points at the action path.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import flax.linen as nn
import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from .common import dtype_of
from .config import DTYPES, ActionConfig, _positive_int, require, require_finite
from .tokenizer import ByteTokenizer
from .types import InputError

FAMILY = "state-mlp"
# How the privileged state is normalized (``stats.normalize`` with these bounds, clipped to [-1, 1],
# or a z-score): q99 is CogVLA's proprio normalization, and the one that scored best (docs/eval.md).
STATE_NORMS = ("q99", "bounds", "zscore")
# Which privileged inputs the model reads: all, or without the controller's state (the lead and
# the arm velocities, entries 8..21), which neither LIBERO's proprio nor a frame shows.
STATE_INPUTS = ("all", "no-controller")
CONTROLLER_SLICE = (8, 22)


@dataclass(frozen=True)
class StateMLPConfig:
    name: str = FAMILY
    family: str = FAMILY              # how a checkpoint's JSON says which model this is
    state_dim: int = 262              # envs.env.PRIVILEGED_DIM: proprio 8, lead 7, arm qvel 7, qpos padded to 168,
                                      # free bodies' positions from the eef, padded to 24 x 3
    hidden: int = 512
    depth: int = 3                    # hidden layers
    token_dim: int = 8                # per prompt position
    action: ActionConfig = field(default_factory=lambda: ActionConfig(chunk=8, dim=7, proprio_dim=8))
    vocab_size: int = ByteTokenizer.vocab_size
    max_prompt_tokens: int = 160      # LIBERO's longest instruction is under 160 bytes
    tokenizer: str = "byte"
    state_norm: str = "q99"
    state_inputs: str = "all"
    # training only: the std of Gaussian noise the loader adds to the normalized privileged state and
    # proprio (entries that vary in the data), so that the policy does not hang on a few thousandths
    state_noise: float = 0.0
    dtype: str = "float32"
    param_dtype: str = "float32"

    def __post_init__(self):
        require_finite(self, "")
        require(self.family == FAMILY, "family", repr(FAMILY), self.family)
        require(self.state_norm in STATE_NORMS, "state_norm", f"one of {STATE_NORMS}", self.state_norm)
        require(self.state_inputs in STATE_INPUTS, "state_inputs", f"one of {STATE_INPUTS}", self.state_inputs)
        require(isinstance(self.state_noise, (int, float)) and not isinstance(self.state_noise, bool)
                 and 0.0 <= self.state_noise <= 1.0, "state_noise", "a number in [0, 1]", self.state_noise)
        _positive_int(self, "", "state_dim", "hidden", "depth", "token_dim", "vocab_size", "max_prompt_tokens")
        require(self.tokenizer == "byte", "tokenizer", "'byte' (the state policy embeds bytes)", self.tokenizer)
        require(self.dtype in DTYPES, "dtype", f"one of {DTYPES}", self.dtype)
        require(self.param_dtype in DTYPES, "param_dtype", f"one of {DTYPES}", self.param_dtype)


@struct.dataclass
class StateObservation:
    """One batch of state-policy inputs.

    state:         float32 (B, S), the normalized privileged state.
    prompt_tokens: int32 (B, T), right-aligned in the bucket; prompt_mask: bool (B, T).
    proprio:       float32 (B, P), the normalized proprio (also the first 8 entries of the raw state).
    """

    state: jax.Array
    prompt_tokens: jax.Array
    prompt_mask: jax.Array
    proprio: jax.Array

    @property
    def batch_size(self) -> int:
        return self.state.shape[0]


def check_observation(obs, cfg: StateMLPConfig) -> None:
    if not isinstance(obs, StateObservation):
        raise InputError(f"the state policy takes a StateObservation; got {type(obs).__name__}")
    b = np.shape(obs.state)[0] if np.ndim(obs.state) else None
    for name, arr, shape in (("state", obs.state, (b, cfg.state_dim)),
                             ("prompt_tokens", obs.prompt_tokens, (b, cfg.max_prompt_tokens)),
                             ("prompt_mask", obs.prompt_mask, (b, cfg.max_prompt_tokens)),
                             ("proprio", obs.proprio, (b, cfg.action.proprio_dim))):
        if np.shape(arr) != shape:
            raise InputError(f"observation field '{name}' must have shape {shape} for config '{cfg.name}'; "
                             f"got {np.shape(arr)}")


class StateMLP(nn.Module):
    cfg: StateMLPConfig

    @nn.compact
    def __call__(self, obs: StateObservation):
        cfg = self.cfg
        dt, pdt = dtype_of(cfg.dtype), dtype_of(cfg.param_dtype)
        emb = nn.Embed(cfg.vocab_size, cfg.token_dim, param_dtype=pdt, name="tokens")(obs.prompt_tokens)
        emb = emb * obs.prompt_mask[..., None]
        s = obs.state.astype(dt)
        if cfg.state_inputs == "no-controller":
            lo, hi = CONTROLLER_SLICE
            s = s.at[:, lo:hi].set(0)
        x = jnp.concatenate([s, obs.proprio.astype(dt), emb.reshape(emb.shape[0], -1).astype(dt)], -1)
        for i in range(cfg.depth):
            x = nn.Dense(cfg.hidden, dtype=dt, param_dtype=pdt, name=f"hidden_{i}")(x)
            x = nn.LayerNorm(dtype=dt, param_dtype=pdt, name=f"norm_{i}")(x)
            x = nn.gelu(x)
        k, d = cfg.action.chunk, cfg.action.dim
        out = nn.Dense(k * d, dtype=dt, param_dtype=pdt, name="actions")(x)
        return out.reshape(out.shape[0], k, d)


def dummy_observation(cfg: StateMLPConfig, batch: int = 1) -> StateObservation:
    t = cfg.max_prompt_tokens
    mask = np.zeros((batch, t), bool)
    mask[:, -1] = True
    return StateObservation(state=np.zeros((batch, cfg.state_dim), np.float32),
                            prompt_tokens=np.zeros((batch, t), np.int32), prompt_mask=mask,
                            proprio=np.zeros((batch, cfg.action.proprio_dim), np.float32))


def init_params(cfg: StateMLPConfig, rng):
    return jax.jit(lambda k: StateMLP(cfg).init(k, dummy_observation(cfg))["params"])(rng)


def param_shapes(cfg: StateMLPConfig):
    return jax.eval_shape(lambda: StateMLP(cfg).init(jax.random.PRNGKey(0), dummy_observation(cfg)))["params"]


def make_apply(cfg: StateMLPConfig):
    """-> apply(params, obs) -> (B, K, D) normalized actions; ``obs`` checked before the jitted call."""
    fwd = jax.jit(lambda params, obs: StateMLP(cfg).apply({"params": params}, obs))

    def apply(params, obs: StateObservation):
        check_observation(obs, cfg)
        return fwd(params, obs)

    apply.jitted = fwd
    return apply


def flops_per_sample(cfg: StateMLPConfig) -> float:
    """Forward FLOPs of one sample (2 per multiply-add of the dense layers)."""
    inp = cfg.state_dim + cfg.action.proprio_dim + cfg.max_prompt_tokens * cfg.token_dim
    macs = inp * cfg.hidden + (cfg.depth - 1) * cfg.hidden ** 2 + cfg.hidden * cfg.action.chunk * cfg.action.dim
    return 2.0 * macs
