"""The policy server's wire format (``cogvla serve``, eval/serve.py): msgpack messages whose numpy
arrays travel as typed buffers, the encoding openpi's clients use (``openpi_client.msgpack_numpy``),
so that their ``WebsocketClientPolicy`` talks to our server unchanged.

An array is the map ``{"__ndarray__": True, "data": <bytes>, "dtype": <numpy dtype str>, "shape":
[...]}``; a numpy scalar ``{"__npgeneric__": True, "data": <item>, "dtype": <str>}``. Object,
void and complex arrays are refused (they would need pickle). Decoding builds arrays on the
received bytes without copying and checks that the buffer holds exactly ``shape`` x ``itemsize``
bytes, so a forged header cannot read past it.

The observation (one per message, openpi's LIBERO keys) and the reply:

    {"observation/image": uint8 (H, W, 3), "observation/wrist_image": uint8 (H, W, 3),
     "observation/state": float (8,), "prompt": str}
    -> {"actions": float32 (K, 7), "server_timing": {"infer_ms": ..., "queue_ms": ..., "batch": ...}}

``validate`` checks an observation against what a served policy takes; every error names the
key and the form expected.
"""

from __future__ import annotations

import dataclasses
import math

import msgpack
import numpy as np

IMAGE_KEYS = ("observation/image", "observation/wrist_image")
STATE_KEY = "observation/state"
PROMPT_KEY = "prompt"
KEYS = (*IMAGE_KEYS, STATE_KEY, PROMPT_KEY)
STATE_DIM = 8
_REFUSED_KINDS = ("V", "O", "c")


class WireError(ValueError):
    """A message that cannot be decoded, or an observation of the wrong form; the message says which."""


def _encode(obj):
    if isinstance(obj, np.ndarray):
        if obj.dtype.kind in _REFUSED_KINDS:
            raise WireError(f"arrays of dtype {obj.dtype} cannot travel (object, void and complex need pickle)")
        return {b"__ndarray__": True, b"data": np.ascontiguousarray(obj).tobytes(), b"dtype": obj.dtype.str,
                b"shape": list(obj.shape)}
    if isinstance(obj, np.generic):
        if obj.dtype.kind in _REFUSED_KINDS:
            raise WireError(f"scalars of dtype {obj.dtype} cannot travel")
        return {b"__npgeneric__": True, b"data": obj.item(), b"dtype": obj.dtype.str}
    raise TypeError(f"cannot encode {type(obj).__name__}")


def _decode(obj):
    if b"__ndarray__" in obj:
        try:
            dtype = np.dtype(obj[b"dtype"])
            shape = tuple(int(s) for s in obj[b"shape"])
            data = obj[b"data"]
        except (KeyError, TypeError, ValueError) as e:
            raise WireError(f"an array's header is malformed ({e}); expected data, dtype and shape") from None
        if dtype.kind in _REFUSED_KINDS or any(s < 0 for s in shape):
            raise WireError(f"an array of dtype {dtype} and shape {shape} is refused")
        if not isinstance(data, bytes) or len(data) != math.prod(shape) * dtype.itemsize:
            raise WireError(f"an array's buffer holds {len(data) if isinstance(data, bytes) else type(data).__name__} "
                            f"bytes, but dtype {dtype} and shape {shape} need {math.prod(shape) * dtype.itemsize}")
        return np.frombuffer(data, dtype=dtype).reshape(shape)
    if b"__npgeneric__" in obj:
        try:
            return np.dtype(obj[b"dtype"]).type(obj[b"data"])
        except (KeyError, TypeError, ValueError) as e:
            raise WireError(f"a scalar's header is malformed ({e})") from None
    return obj


def packb(obj) -> bytes:
    return msgpack.packb(obj, default=_encode)


def unpackb(data: bytes):
    try:
        return msgpack.unpackb(data, object_hook=_decode)
    except WireError:
        raise
    except (msgpack.exceptions.ExtraData, msgpack.exceptions.UnpackException, ValueError, TypeError) as e:
        raise WireError(f"malformed msgpack ({type(e).__name__}: {e})") from None


@dataclasses.dataclass(frozen=True)
class ObservationSpec:
    """What a served policy takes: square or not, any size within the bounds (the policy resizes)."""

    min_image: int = 16
    max_image: int = 1024
    max_prompt_chars: int = 512


def validate(obs, spec: ObservationSpec) -> tuple[np.ndarray, np.ndarray, str]:
    """-> (frames (2, H, W, 3) uint8, state (8,) float32, prompt) or WireError naming the key."""
    if not isinstance(obs, dict):
        raise WireError(f"an observation must be a map with keys {list(KEYS)}; got {type(obs).__name__}")
    obs = {k.decode() if isinstance(k, bytes) else k: v for k, v in obs.items()}
    keys = set(obs)
    missing, extra = [k for k in KEYS if k not in keys], sorted(str(k) for k in keys - set(KEYS))
    if missing or extra:
        raise WireError(f"observation keys: expected exactly {list(KEYS)}; missing {missing}, unknown {extra}")
    frames = []
    for k in IMAGE_KEYS:
        x = obs[k]
        if not isinstance(x, np.ndarray) or x.dtype != np.uint8 or x.ndim != 3 or x.shape[2] != 3:
            got = f"{x.dtype} {x.shape}" if isinstance(x, np.ndarray) else type(x).__name__
            raise WireError(f"{k}: expected a uint8 array (H, W, 3); got {got}")
        if not (spec.min_image <= x.shape[0] <= spec.max_image and spec.min_image <= x.shape[1] <= spec.max_image):
            raise WireError(f"{k}: height and width must be {spec.min_image}..{spec.max_image}; got {x.shape[:2]}")
        frames.append(x)
    if frames[0].shape != frames[1].shape:
        raise WireError(f"{IMAGE_KEYS[0]} and {IMAGE_KEYS[1]} must have one shape; got {frames[0].shape} and {frames[1].shape}")
    s = obs[STATE_KEY]
    if not isinstance(s, np.ndarray) or s.dtype.kind != "f" or s.shape != (STATE_DIM,):
        got = f"{s.dtype} {s.shape}" if isinstance(s, np.ndarray) else type(s).__name__
        raise WireError(f"{STATE_KEY}: expected a float array ({STATE_DIM},) (eef position, axis-angle, 2 finger "
                        f"joints); got {got}")
    if not np.isfinite(s).all():
        raise WireError(f"{STATE_KEY}: holds a non-finite value")
    p = obs[PROMPT_KEY]
    if isinstance(p, bytes):
        try:
            p = p.decode()
        except UnicodeDecodeError:
            raise WireError(f"{PROMPT_KEY}: not UTF-8") from None
    if not isinstance(p, str) or not 1 <= len(p) <= spec.max_prompt_chars:
        got = f"{len(p)} characters" if isinstance(p, str) else type(p).__name__
        raise WireError(f"{PROMPT_KEY}: expected an instruction of 1..{spec.max_prompt_chars} characters; got {got}")
    return np.stack(frames), s.astype(np.float32), p
