"""The flat episode store that both sources fill: RLDS on disk (``rlds``) and rollouts in memory.

Steps of all episodes are concatenated (N steps, ``lengths`` splits them); images are a column
per camera that returns uint8 frames for a set of flat step indices: decoded from JPEG bytes (disk)
or taken from an array, numpy or on the accelerator (memory).
"""

from __future__ import annotations

import dataclasses
from typing import Protocol

import numpy as np

from train.data.spec import CAMERAS, DataError


class ImageColumn(Protocol):
    shape: tuple[int, int, int]

    def __len__(self) -> int: ...

    def take(self, idx: np.ndarray): ...


class ArrayImages:
    """(N, H, W, 3) uint8, numpy or jax; ``take`` stays on the array's device."""

    def __init__(self, array):
        if getattr(array, "ndim", None) != 4 or array.shape[-1] != 3 or array.dtype != np.uint8:
            raise DataError(f"images: expected uint8 (N, H, W, 3); got shape {getattr(array, 'shape', None)} "
                            f"dtype {getattr(array, 'dtype', None)}")
        self.array = array
        self.shape = tuple(int(s) for s in array.shape[1:])

    def __len__(self):
        return int(self.array.shape[0])

    def take(self, idx):
        if isinstance(self.array, np.ndarray):
            return self.array[idx]
        import jax.numpy as jnp
        return jnp.take(self.array, jnp.asarray(idx), axis=0)


class JpegImages:
    """Encoded frames (one bytes object per step), decoded on demand with TensorFlow's decoder, the
    one TFDS uses to encode them."""

    def __init__(self, encoded: list, shape: tuple[int, int, int], where: str):
        self.encoded, self.shape, self.where = encoded, tuple(shape), where

    def __len__(self):
        return len(self.encoded)

    def take(self, idx):
        import tensorflow as tf
        out = np.empty((len(idx), *self.shape), np.uint8)
        for j, i in enumerate(np.asarray(idx)):
            try:
                img = tf.io.decode_jpeg(self.encoded[int(i)], channels=3).numpy()
            except tf.errors.InvalidArgumentError as e:
                raise DataError(f"{self.where}: step {int(i)} holds an image that is not a valid JPEG: "
                                f"{e.message.splitlines()[0]}") from None
            if img.shape != self.shape:
                raise DataError(f"{self.where}: step {int(i)} decodes to shape {img.shape}, but the feature "
                                f"spec says {self.shape}")
            out[j] = img
        return out


@dataclasses.dataclass
class Episodes:
    """One dataset's episodes, flat over steps. ``name`` keys its statistics (OpenVLA: the
    dataset directory's name, e.g. ``libero_10_no_noops``)."""

    name: str
    lengths: np.ndarray                 # (E,) int64
    action: np.ndarray                  # (N, 7) float32, as stored (gripper -1 open .. +1 close)
    state: np.ndarray                   # (N, 8) float32
    joint_state: np.ndarray             # (N, 7) float32
    instruction: list[str]              # (E,)
    file_path: list[str]                # (E,)
    images: dict[str, ImageColumn]      # camera key (spec.CAMERAS) -> column of N frames
    where: str = "<memory>"             # the directory it came from, for error messages
    statistics: dict | None = None      # OpenVLA-layout entry; computed on first use
    # (N, P) float32 privileged simulator state (``envs.env.Env.privileged``: proprio, the controller's
    # lead, arm velocities, padded qpos),
    # for state policies; in-memory rollouts only. A store with it may hold no frames (images={}).
    privileged: np.ndarray | None = None
    # (N,) int, DART noise on every M-th step only (``envs.demos.Demos.kick_count``): the kicks of the
    # episode before each step; the loader keeps only the chunks that saw none
    kick_count: np.ndarray | None = None

    def __post_init__(self):
        self.lengths = np.asarray(self.lengths, np.int64)
        N = int(self.lengths.sum())
        E = len(self.lengths)
        for key, arr, d in (("action", self.action, 7), ("observation/state", self.state, 8),
                            ("observation/joint_state", self.joint_state, 7)):
            if arr.shape != (N, d):
                raise DataError(f"dataset {self.name!r} ({self.where}): '{key}' has shape {arr.shape}; "
                                f"expected ({N}, {d}) for {E} episodes of {N} steps")
        if self.privileged is not None:
            self.privileged = np.asarray(self.privileged, np.float32)
            if self.privileged.ndim != 2 or len(self.privileged) != N:
                raise DataError(f"dataset {self.name!r} ({self.where}): 'privileged' has shape {self.privileged.shape}; "
                                f"expected ({N}, P) for {E} episodes of {N} steps")
        if self.kick_count is not None:
            self.kick_count = np.asarray(self.kick_count)
            if self.kick_count.shape != (N,) or not np.issubdtype(self.kick_count.dtype, np.integer):
                raise DataError(f"dataset {self.name!r} ({self.where}): 'kick_count' has shape {self.kick_count.shape} "
                                f"and dtype {self.kick_count.dtype}; expected ({N},) int for {E} episodes of {N} steps")
        for key in CAMERAS if (self.images or self.privileged is None) else ():
            if key not in self.images:
                raise DataError(f"dataset {self.name!r} ({self.where}): missing image key 'observation/{key}'")
            if len(self.images[key]) != N:
                raise DataError(f"dataset {self.name!r} ({self.where}): 'observation/{key}' has "
                                f"{len(self.images[key])} frames for {N} steps")
        if len(self.instruction) != E or len(self.file_path) != E:
            raise DataError(f"dataset {self.name!r} ({self.where}): {len(self.instruction)} instructions and "
                            f"{len(self.file_path)} file paths for {E} episodes")

    @property
    def num_episodes(self) -> int:
        return int(len(self.lengths))

    @property
    def num_steps(self) -> int:
        return int(self.lengths.sum())

    @property
    def starts(self) -> np.ndarray:
        """(E,) flat index of each episode's first step."""
        return np.concatenate([[0], np.cumsum(self.lengths)[:-1]]).astype(np.int64)

    def episode_of_step(self) -> np.ndarray:
        return np.repeat(np.arange(self.num_episodes), self.lengths)

    def get_statistics(self) -> dict:
        """This dataset's OpenVLA-layout statistics entry (computed once, then kept)."""
        if self.statistics is None:
            from train.data.transforms import statistics
            self.statistics = statistics(self.action, self.state, self.num_episodes, self.privileged)
        return self.statistics

    @property
    def has_frames(self) -> bool:
        return bool(self.images)
