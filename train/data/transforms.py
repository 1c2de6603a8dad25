"""The transforms OpenVLA / OFT apply to LIBERO data, one implementation for every source.

Trajectory level (``standardize``, ``chunk_starts``), as OpenVLA's ``libero_dataset_transform``
and ``chunk_act_obs`` define them:
  * gripper action -> 1 - clip(a, 0, 1) (1 open, 0 closed); state -> EEF (6) + gripper (2),
    concatenated into the 8-D proprio;
  * action chunks of K steps, the current one and K-1 future ones; as in OpenVLA, a trajectory
    of L steps gives L - K + 1 chunk starts (the last K-1 start indices are dropped, not padded).
Batch level (``make_batch_transform``, jitted): BOUNDS_Q99 normalization of actions (mask: all
but the gripper) and proprio, resizing to the model resolution, training augmentations.
"""

from __future__ import annotations

import dataclasses
import functools

import numpy as np

from train.data import stats as stats_lib


def split_state(state, xp=np):
    """(…, 8) LIBERO state -> (EEF (…, 6): position and axis-angle, gripper (…, 2): finger joints)."""
    return state[..., :6], state[..., 6:8]


def proprio_of(state, xp=np):
    """(…, 8) LIBERO state -> the 8-D proprio: EEF (6) and gripper (2), concatenated."""
    eef, gripper = split_state(state, xp)
    return xp.concatenate([eef, gripper], -1)


def standardize(action, state, xp=np):
    """Raw LIBERO action and state -> (standardized action, proprio), OpenVLA's LIBERO transform."""
    grip = 1 - xp.clip(action[..., 6:7], 0, 1)
    return xp.concatenate([action[..., :6], grip], -1), proprio_of(state, xp)


def statistics(action, state, num_trajectories: int, privileged=None) -> dict:
    """One dataset's OpenVLA-layout statistics entry from its raw (N, 7) actions and (N, 8) states:
    computed on the standardized values, as OpenVLA does. With ``privileged`` (N, P), the entry
    also has a 'privileged' group (as stored: it is simulator state, not LIBERO's convention)."""
    return stats_lib.compute(*standardize(action, state), num_trajectories, privileged=privileged)


def gripper_to_env(g, xp=np):
    """A predicted standardized gripper value (1 open, 0 closed) -> the environment's command
    (-1 open, +1 close), binarized as OpenVLA-OFT's LIBERO evaluation does."""
    return -xp.sign(2 * g - 1)


def chunk_starts(lengths: np.ndarray, K: int) -> np.ndarray:
    """Flat step indices where a K-step action chunk starts (OpenVLA: L - K + 1 per trajectory)."""
    lengths = np.asarray(lengths, np.int64)
    first = np.concatenate([[0], np.cumsum(lengths)[:-1]])
    return np.concatenate([f + np.arange(max(int(L) - K + 1, 0)) for f, L in zip(first, lengths)]
                          + [np.zeros(0, np.int64)]).astype(np.int64)


def clean_chunk_starts(starts: np.ndarray, kick_count: np.ndarray, K: int) -> np.ndarray:
    """The chunk starts whose K steps saw no DART kick: ``kick_count`` (N,) counts an episode's
    kicks before each step, so a kick at steps t .. t+K-2 (whose corrections are the chunk's later
    labels, unpredictable at step t) makes kick_count[t + K - 1] exceed kick_count[t]. A kick at
    step t+K-1 is not counted: it changes only the steps after the chunk."""
    starts = np.asarray(starts, np.int64)
    return starts[kick_count[starts + K - 1] == kick_count[starts]]


@dataclasses.dataclass(frozen=True)
class TransformConfig:
    image_size: int
    augment: bool = False        # random crop (area 0.9, ratio 1) + color jitter
    crop: bool = True            # with augment: the random crop part
    color: bool = True           # with augment: brightness, contrast, saturation, hue
    center_crop: bool = False    # without augment: OFT's inference-time center crop of area 0.9


def stat_table(entries: list[dict], privileged: bool = False) -> dict[str, np.ndarray]:
    """Stack the datasets' statistics: {"a_q01": (S, 7), ..., "p_mask": (S, 8)} for a per-sample gather
    (and "s_q01": (S, P), ... of the privileged state with ``privileged``)."""
    out = {}
    for group, p in (("action", "a"), ("proprio", "p")) + ((("privileged", "s"),) if privileged else ()):
        arrs = [stats_lib.arrays(e, group) for e in entries]
        for k in ("q01", "q99", "min", "max", "mask") + (("mean", "std") if p == "s" else ()):
            out[f"{p}_{k}"] = np.stack([a[k] for a in arrs])
    return out


@functools.lru_cache(maxsize=32)
def make_batch_transform(tc: TransformConfig):
    """jit(key, images u8 (B, N, H, W, 3), state (B, 8), actions (B, K, 7), st: per-sample stats) ->
    (images u8 (B, N, S, S, 3), proprio (B, 8), actions (B, K, 7)), all normalized and resized."""
    import jax
    import jax.numpy as jnp

    from train.data import augment as aug

    def fn(key, images, state, actions, st):
        a, p = _normalized_actions_proprio(state, actions, st)
        B, N = images.shape[:2]
        x = images.reshape(B * N, *images.shape[2:])
        x = aug.resize(x, tc.image_size)
        if tc.augment:
            x = aug.augment(key, x, crop=tc.crop, color=tc.color)
        elif tc.center_crop:
            x = aug.center_crop(x)
        return x.reshape(B, N, *x.shape[1:]), p.astype(jnp.float32), a.astype(jnp.float32)

    return jax.jit(fn)


def _normalized_actions_proprio(state, actions, st):
    """Raw (B, 8) state and (B, K, 7) actions -> BOUNDS_Q99-normalized actions and proprio."""
    import jax.numpy as jnp

    a, p = standardize(actions, state, jnp)
    a = stats_lib.normalize(a, st["a_q01"][:, None], st["a_q99"][:, None], st["a_mask"][:, None],
                            st["a_min"][:, None], st["a_max"][:, None], jnp)
    p = stats_lib.normalize(p, st["p_q01"], st["p_q99"], st["p_mask"], st["p_min"], st["p_max"], jnp)
    return a, p


@functools.lru_cache(maxsize=4)
def make_state_transform(norm: str = "q99"):
    """jit(privileged (B, P), state (B, 8), actions (B, K, 7), st) -> (privileged, proprio, actions),
    normalized (the privileged state by ``norm``, ``stats.normalize_state``; the rest as CogVLA's):
    the batch transform of a state policy."""
    import jax
    import jax.numpy as jnp

    def fn(privileged, state, actions, st):
        a, p = _normalized_actions_proprio(state, actions, st)
        g = {k: st[f"s_{k}"] for k in ("q01", "q99", "mask", "min", "max", "mean", "std")}
        s = stats_lib.normalize_state(privileged, g, norm, jnp)
        return s.astype(jnp.float32), p.astype(jnp.float32), a.astype(jnp.float32)

    return jax.jit(fn)
