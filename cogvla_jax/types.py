"""Typed model inputs and outputs, with the shape checks every entry point runs before jit."""

from __future__ import annotations

import jax
import numpy as np
from flax import struct

from .config import CogVLAConfig


class InputError(ValueError):
    """A model input has the wrong form; the message names the field and the form expected."""


@struct.dataclass
class Observation:
    """One batch of policy inputs.

    images:        uint8 (B, N, H, W, 3), N cameras (third-person first, then wrist, ...).
    prompt_tokens: int32 (B, T), the tokenized prompt, right-aligned in a fixed bucket of T.
    prompt_mask:   bool (B, T), True on real prompt tokens (a suffix of each row).
    proprio:       float32 (B, P), normalized proprio state.
    """

    images: jax.Array
    prompt_tokens: jax.Array
    prompt_mask: jax.Array
    proprio: jax.Array

    @property
    def batch_size(self) -> int:
        return self.images.shape[0]


@struct.dataclass
class Actions:
    """A chunk of normalized actions: float32 (B, K, D)."""

    values: jax.Array


def _fail(name: str, expected: str, got) -> None:
    raise InputError(f"observation field '{name}' must be {expected}; got {got}")


def _is_concrete(x) -> bool:
    return not isinstance(x, jax.core.Tracer)


def check_observation(obs: Observation, cfg: CogVLAConfig) -> None:
    """Raise InputError unless ``obs`` has the shapes and dtypes ``cfg`` expects.

    Runs on concrete arrays before jit; value checks (an empty prompt, a prompt not
    right-aligned) are skipped on tracers.
    """
    if not isinstance(obs, Observation):
        raise InputError(f"expected an Observation; got {type(obs).__name__}")
    im = obs.images
    n, s = cfg.num_images, cfg.image_size
    if getattr(im, "ndim", None) != 5:
        _fail("images", f"a 5-D array (B, N={n}, H={s}, W={s}, 3)", f"shape {getattr(im, 'shape', None)}")
    b = im.shape[0]
    if im.shape[1] != n:
        _fail("images", f"(B, N={n}, {s}, {s}, 3) with N={n} cameras for config '{cfg.name}'", f"{im.shape[1]} images (shape {im.shape})")
    if im.shape[2:] != (s, s, 3):
        _fail("images", f"(B, {n}, {s}, {s}, 3): {s}x{s} RGB for config '{cfg.name}'", f"shape {im.shape}")
    if im.dtype != np.uint8:
        _fail("images", "uint8 RGB in [0, 255]", f"dtype {im.dtype}")
    t = cfg.llm.max_prompt_tokens
    for name, arr, dt in (("prompt_tokens", obs.prompt_tokens, np.int32), ("prompt_mask", obs.prompt_mask, np.bool_)):
        if getattr(arr, "shape", None) != (b, t):
            _fail(name, f"shape (B={b}, T={t}) (llm.max_prompt_tokens)", f"shape {getattr(arr, 'shape', None)}")
        if arr.dtype != dt:
            _fail(name, np.dtype(dt).name, f"dtype {arr.dtype}")
    p = cfg.action.proprio_dim
    if getattr(obs.proprio, "shape", None) != (b, p):
        _fail("proprio", f"float32 (B={b}, {p}) (action.proprio_dim)", f"shape {getattr(obs.proprio, 'shape', None)}")
    if not np.issubdtype(obs.proprio.dtype, np.floating):
        _fail("proprio", "a float array", f"dtype {obs.proprio.dtype}")
    if _is_concrete(obs.prompt_mask):
        m = np.asarray(obs.prompt_mask)
        empty = np.flatnonzero(~m.any(axis=1))
        if len(empty):
            _fail("prompt_mask", "True on at least one token per row (an empty instruction?)", f"an empty row at batch index {int(empty[0])}")
        if (np.diff(m.astype(np.int8), axis=1) < 0).any():
            _fail("prompt_mask", "right-aligned (padding first, then the prompt)", "a row with padding after prompt tokens")
        tok = np.asarray(obs.prompt_tokens)
        if tok.min() < 0 or tok.max() >= cfg.llm.vocab_size:
            _fail("prompt_tokens", f"ids in [0, {cfg.llm.vocab_size})", f"ids in [{tok.min()}, {tok.max()}]")


def check_actions(actions, cfg: CogVLAConfig) -> None:
    a = actions.values if isinstance(actions, Actions) else actions
    k, d = cfg.action.chunk, cfg.action.dim
    if getattr(a, "ndim", None) != 3 or a.shape[1:] != (k, d):
        raise InputError(f"actions must be float32 (B, K={k}, D={d}); got shape {getattr(a, 'shape', None)}")
    if not np.issubdtype(a.dtype, np.floating):
        raise InputError(f"actions must be a float array; got dtype {a.dtype}")
