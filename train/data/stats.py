"""Dataset statistics in OpenVLA's ``dataset_statistics.json`` layout, and BOUNDS_Q99 normalization.

    {"libero_spatial_no_noops": {
        "action":  {"mean": [7], "std": [7], "max": [7], "min": [7], "q01": [7], "q99": [7], "mask": [7 bools]},
        "proprio": {"mean": [8], "std": [8], "max": [8], "min": [8], "q01": [8], "q99": [8]},
        "num_transitions": int, "num_trajectories": int}}

A file from an OpenVLA or OFT checkpoint loads as it is. Statistics are computed on the
*standardized* actions and proprio (gripper already mapped to 1 - clip(a, 0, 1)), as OpenVLA does.

    normalize:    x' = clip(2 (x - q01) / (q99 - q01 + 1e-8) - 1, -1, 1) where mask, else x;  0 where min == max
    unnormalize:  x  = (x' + 1) / 2 (q99 - q01 + 1e-8) + q01 where mask, else x'        (OpenVLA-OFT's inverse)

Both take ``xp`` (numpy or jax.numpy), so the host reference and the jitted pipeline share them.
"""

from __future__ import annotations

import json
from typing import Mapping

import numpy as np

from cogvla_jax.errors import one_line
from runtime.atomic import write_json
from train.data.spec import ACTION_DIM, STATE_DIM, DataError

STAT_KEYS = ("mean", "std", "max", "min", "q01", "q99")
FILENAME = "dataset_statistics.json"
# OpenVLA's LIBERO datasets normalize every action dimension but the gripper.
LIBERO_ACTION_MASK = (True,) * 6 + (False,)


def compute(actions: np.ndarray, proprio: np.ndarray, num_trajectories: int,
            action_mask=LIBERO_ACTION_MASK, privileged: np.ndarray | None = None) -> dict:
    """One dataset's entry from its standardized (N, D) actions and (N, P) proprio (and, for state
    policies, an (N, S) 'privileged' group)."""
    if len(actions) == 0:
        raise DataError("statistics: the dataset has no transitions (an empty dataset)")

    def block(x):
        x = np.asarray(x, np.float32)
        return {"mean": x.mean(0).tolist(), "std": x.std(0).tolist(), "max": x.max(0).tolist(),
                "min": x.min(0).tolist(), "q01": np.quantile(x, 0.01, axis=0).tolist(),
                "q99": np.quantile(x, 0.99, axis=0).tolist()}

    a = block(actions)
    a["mask"] = [bool(m) for m in action_mask]
    out = {"action": a, "proprio": block(proprio), "num_transitions": int(len(actions)),
           "num_trajectories": int(num_trajectories)}
    if privileged is not None:
        out["privileged"] = block(privileged)
    return out


def write_json_atomic(path: str, obj) -> None:
    """Write JSON to a temporary file beside ``path``, then rename it into place."""
    write_json(path, obj)


def save(path: str, stats: Mapping[str, dict]) -> None:
    for name, entry in stats.items():
        validate_entry(entry, name, path)
    write_json_atomic(path, dict(stats))


def load(path: str, action_dim: int = ACTION_DIM, proprio_dim: int = STATE_DIM) -> dict:
    """Read and check a statistics file: {dataset name: entry}."""
    try:
        with open(path) as f:
            obj = json.load(f)
    except FileNotFoundError:
        raise DataError(f"statistics file not found: {path}") from None
    except IsADirectoryError:
        raise DataError(f"statistics file {path} is a directory; expected a JSON file") from None
    except ValueError as e:      # JSONDecodeError, and UnicodeDecodeError for bytes that are not text
        raise DataError(f"statistics file {path} is not valid JSON: {one_line(e)}") from None
    if not isinstance(obj, dict) or not obj:
        raise DataError(f"statistics file {path}: expected an object {{dataset name: statistics}}, got "
                        f"{type(obj).__name__ if not isinstance(obj, dict) else 'an empty object'}")
    for name, entry in obj.items():
        validate_entry(entry, name, path, action_dim, proprio_dim)
    return obj


def validate_entry(entry, name: str, path: str = "<statistics>", action_dim: int | None = ACTION_DIM,
                   proprio_dim: int | None = STATE_DIM) -> None:
    where = f"statistics file {path}, dataset {name!r}"
    if not isinstance(entry, dict):
        raise DataError(f"{where}: expected an object with 'action', 'proprio', 'num_transitions', "
                        f"'num_trajectories'; got {type(entry).__name__}")
    missing = [k for k in ("action", "proprio", "num_transitions", "num_trajectories") if k not in entry]
    if missing:
        raise DataError(f"{where}: missing key(s) {missing}; OpenVLA's layout has action, proprio, "
                        f"num_transitions and num_trajectories")
    groups = (("action", action_dim), ("proprio", proprio_dim)) + ((("privileged", None),) if "privileged" in entry else ())
    for group, dim in groups:
        g = entry[group]
        if not isinstance(g, dict):
            raise DataError(f"{where}: '{group}' must be an object with keys {list(STAT_KEYS)}")
        miss = [k for k in STAT_KEYS if k not in g]
        if miss:
            raise DataError(f"{where}: '{group}' is missing key(s) {miss} (expected {list(STAT_KEYS)})")
        lens = {k: (len(g[k]) if isinstance(g[k], (list, tuple)) else None) for k in STAT_KEYS + (("mask",) if "mask" in g else ())}
        want = dim if dim is not None else lens["q01"]
        bad = {k: n for k, n in lens.items() if n != want}
        if bad:
            raise DataError(f"{where}: '{group}' entries must be lists of {want} numbers; got lengths {bad}")
        nonfinite = [k for k in STAT_KEYS if not all(isinstance(v, (int, float)) and not isinstance(v, bool)
                                                     and np.isfinite(v) for v in g[k])]
        if nonfinite:
            raise DataError(f"{where}: '{group}' entries {nonfinite} must hold finite numbers")


def arrays(entry: dict, group: str) -> dict[str, np.ndarray]:
    """q01, q99, min, max (float32) and mask (bool) of one group, for ``normalize``."""
    g = entry[group]
    out = {k: np.asarray(g[k], np.float32) for k in ("q01", "q99", "min", "max", "mean", "std")}
    out["mask"] = np.asarray(g.get("mask", [True] * len(g["q01"])), bool)
    return out


def normalize(x, q01, q99, mask, lo, hi, xp=np):
    """BOUNDS_Q99: OpenVLA's formula, in float32; dimensions with min == max become 0."""
    y = xp.clip(2 * (x - q01) / (q99 - q01 + np.float32(1e-8)) - 1, -1, 1)
    y = xp.where(mask, y, x)
    return xp.where(lo == hi, xp.zeros_like(y), y)


def normalize_state(x, g: dict, how: str, xp=np):
    """A state policy's privileged state, by ``how`` (``statemlp.STATE_NORMS``), with ``g`` a
    group's arrays (``arrays``): q99 as ``normalize``; bounds: min..max to -1..1, clipped; zscore:
    (x - mean) / std, unclipped, 0 where std ~ 0."""
    if how == "q99":
        return normalize(x, g["q01"], g["q99"], g["mask"], g["min"], g["max"], xp)
    if how == "bounds":
        return normalize(x, g["min"], g["max"], g["mask"], g["min"], g["max"], xp)
    if how == "zscore":
        ok = g["std"] > np.float32(1e-6)
        return xp.where(ok, (x - g["mean"]) / xp.where(ok, g["std"], np.float32(1.0)), xp.zeros_like(x))
    raise ValueError(f"state normalization: expected q99, bounds or zscore; got {how!r}")


def unnormalize(y, q01, q99, mask, xp=np):
    """OpenVLA-OFT's inverse of ``normalize`` (the gripper and other unmasked dims pass through)."""
    return xp.where(mask, 0.5 * (y + 1) * (q99 - q01 + np.float32(1e-8)) + q01, y)


def check_matches(entry: dict, name: str, num_transitions: int, num_trajectories: int, path: str) -> None:
    """A cached entry must describe the data it sits beside."""
    got = (entry["num_transitions"], entry["num_trajectories"])
    if got != (num_transitions, num_trajectories):
        raise DataError(f"statistics file {path}, dataset {name!r}: counts {got} (transitions, trajectories) "
                        f"do not match the data ({num_transitions}, {num_trajectories})")
