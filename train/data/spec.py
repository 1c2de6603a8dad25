"""OpenVLA's LIBERO RLDS feature spec, and the error every data problem raises.

Each step of an episode (``steps/...``):
  observation/image, observation/wrist_image   uint8 (H, W, 3), JPEG-encoded, upright
  observation/state                             float32 (8,): eef pos (3), eef axis-angle (3), fingers (2)
  observation/joint_state                       float32 (7,)
  action                                        float32 (7,): dpos (3), daxis-angle (3), gripper (-1 open, +1 close)
  language_instruction                          text
  reward, discount                              float32 scalars
  is_first, is_last, is_terminal                bool scalars
and ``episode_metadata/file_path`` (text).
"""

from __future__ import annotations

import numpy as np

# key -> (shape, dtype); None in a shape is any size (image height and width)
STEP_SPEC = {
    "observation/image": ((None, None, 3), np.uint8),
    "observation/wrist_image": ((None, None, 3), np.uint8),
    "observation/state": ((8,), np.float32),
    "observation/joint_state": ((7,), np.float32),
    "action": ((7,), np.float32),
    "language_instruction": ((), np.object_),
    "reward": ((), np.float32),
    "discount": ((), np.float32),
    "is_first": ((), np.bool_),
    "is_last": ((), np.bool_),
    "is_terminal": ((), np.bool_),
}
EPISODE_SPEC = {"episode_metadata/file_path": ((), np.object_)}
CAMERAS = ("image", "wrist_image")       # observation keys, in the model's image order
ACTION_DIM, STATE_DIM, JOINT_DIM = 7, 8, 7
VERSION = "1.0.0"


class DataError(ValueError):
    """A dataset, file, key or field has the wrong form; the message names it and what was expected."""


def shape_matches(shape, expected) -> bool:
    shape = tuple(shape)
    return len(shape) == len(expected) and all(e is None or s == e for s, e in zip(shape, expected))


def describe(shape) -> str:
    return "(" + ", ".join("any" if s is None else str(s) for s in shape) + ("," if len(shape) == 1 else "") + ")"
