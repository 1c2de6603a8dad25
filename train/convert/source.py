"""A PyTorch checkpoint directory read into one table of tensors under OpenVLA's HF names.

Files (``../shared/notes/openvla-format.md`` and ``docs/weights.md``):
  model*.safetensors (+ model.safetensors.index.json)   the HF OpenVLA model, read with safetensors' numpy
                                                        reader (bf16 kept), one tensor at a time
  lora_adapter/adapter_{config.json,model.safetensors}  a PEFT LoRA adapter
  action_head--*checkpoint.pt, proprio_projector--*     OFT / CogVLA component state dicts (DDP ``module.``
  vision_backbone--*, non_lora_trainables--*            prefixes stripped), read by ``torchfile`` (no torch)
  config.json, dataset_statistics.json, tokenizer.model

Normalized names. Component files and adapters name some tensors differently from the HF model;
everything is brought to one namespace: ``action_head.model.fc1.weight``, ``proprio_projector.fc1.weight``;
the wrapped vision backbone's ``vision_backbone.featurizer.blocks.N.block.X`` -> ``…blocks.N.X``, its
FiLM ``blocks.N.scale`` -> ``blocks.N.film.scale``, ``vision_aggr_featurizer`` ->
``vision_backbone.featurizer.agg_tokens``; a LoRA-wrapped linear's ``base_layer.weight`` -> ``weight``
with its ``lora_A.default`` / ``lora_B.default`` pair kept as LoRA.
"""

from __future__ import annotations

import dataclasses
import glob
import os
import re
from typing import Callable

import numpy as np

from train.checkpoint import read_json

from . import torchfile


class SourceError(ValueError):
    """A source directory that does not hold what its kind needs; the message names the file."""


@dataclasses.dataclass
class Tensor:
    key: str                      # normalized name
    origin: str                   # "file:original key"
    shape: tuple
    dtype: str
    load: Callable[[], np.ndarray]


@dataclasses.dataclass
class LoraPair:
    module: str                   # normalized module name (the linear's name without .weight)
    a: np.ndarray                 # (r, in), PEFT's lora_A
    b: np.ndarray                 # (out, r), PEFT's lora_B
    origin: str


@dataclasses.dataclass
class Adapter:
    rank: int
    alpha: float
    scale: float                  # alpha / r (alpha / sqrt(r) with rsLoRA)
    pairs: dict[str, LoraPair]
    where: str
    plain: dict = dataclasses.field(default_factory=dict)   # non-LoRA tensors PEFT saved beside the pairs


COMPONENTS = ("action_head", "proprio_projector", "vision_backbone", "non_lora_trainables")
UNSUPPORTED_COMPONENTS = {"noisy_action_projector": "OFT's diffusion action head is not implemented here (only the L1 head)"}


def _rel(path: str, root: str) -> str:
    return os.path.relpath(path, root)


# ----------------------------------------------------------------------------- safetensors

def safetensors_files(d: str) -> list[str]:
    """The model's safetensors files: the index's shards, or the model*.safetensors present."""
    index = os.path.join(d, "model.safetensors.index.json")
    if os.path.exists(index):
        wm = read_json(index, "safetensors index").get("weight_map")
        if not isinstance(wm, dict) or not wm:
            raise SourceError(f"{index}: 'weight_map' must be a non-empty object {{tensor name: file}}")
        files = sorted({os.path.join(d, f) for f in wm.values()})
        missing = [f for f in files if not os.path.exists(f)]
        if missing:
            raise SourceError(f"{index} lists shard(s) that are not there: {[os.path.basename(m) for m in missing]}")
        return files
    return sorted(glob.glob(os.path.join(d, "model*.safetensors")))


def read_safetensors(path: str, root: str) -> dict[str, Tensor]:
    from safetensors import SafetensorError, safe_open

    out = {}
    try:
        with safe_open(path, framework="np") as f:
            for k in f.keys():
                sl = f.get_slice(k)
                out[k] = Tensor(k, f"{_rel(path, root)}:{k}", tuple(sl.get_shape()), sl.get_dtype(),
                                (lambda p=path, k=k: _get(p, k)))
    # SafetensorError derives from Exception only (a damaged header: "header too large"), not OSError
    except (SafetensorError, OSError, ValueError) as e:
        raise SourceError(f"{path}: not a readable safetensors file ({e})") from None
    return out


def _get(path: str, key: str) -> np.ndarray:
    from safetensors import SafetensorError, safe_open

    try:
        with safe_open(path, framework="np") as f:
            return f.get_tensor(key)
    except (SafetensorError, OSError, ValueError) as e:   # a header that reads, a body cut short
        raise SourceError(f"{path}: tensor {key!r} is not readable ({e})") from None


def _array_tensor(key: str, origin: str, a: np.ndarray) -> Tensor:
    return Tensor(key, origin, tuple(a.shape), str(a.dtype), lambda a=a: a)


# ----------------------------------------------------------------------------- names

_BLOCK = re.compile(r"^(vision_backbone\.(?:featurizer|fused_featurizer)\.blocks\.\d+)\.block\.(.+)$")
_FILM = re.compile(r"^(vision_backbone\.(?:featurizer|fused_featurizer)\.blocks\.\d+)\.(scale|shift)\.(weight|bias)$")


def normalize(key: str) -> str:
    """One source name in the HF namespace (see the module docstring)."""
    for p in ("module.", "base_model.model."):
        while key.startswith(p):
            key = key[len(p):]
    key = key.replace("vision_backbone.vision_backbone.", "vision_backbone.")
    if key == "vision_aggr_featurizer":
        return "vision_backbone.featurizer.agg_tokens"
    if key == "vision_aggr_fused_featurizer":
        return "vision_backbone.fused_featurizer.agg_tokens"
    m = _FILM.match(key)
    if m:
        return f"{m[1]}.film.{m[2]}.{m[3]}"
    m = _BLOCK.match(key)
    if m:
        key = f"{m[1]}.{m[2]}"
    return key.replace(".base_layer.", ".")


_LORA_KEY = re.compile(r"^(.+)\.lora_([AB])(?:\.default)?\.weight$")


def split_lora(tensors: dict[str, np.ndarray], origin: str) -> tuple[dict[str, np.ndarray], dict[str, LoraPair]]:
    """{original key: array} -> (plain tensors under normalized names, LoRA pairs by normalized module)."""
    plain, halves = {}, {}
    for k, v in tensors.items():
        m = _LORA_KEY.match(k)
        if m:
            halves.setdefault(normalize(m[1]), {})[m[2]] = (v, k)
        elif ".lora_" in k or ".lora_magnitude_vector" in k:
            raise SourceError(f"{origin}: {k} is a LoRA variant this converter does not read (DoRA magnitudes or "
                              f"embedding LoRA); only lora_A / lora_B pairs of linear layers are supported")
        else:
            nk = normalize(k)
            if nk in plain:
                raise SourceError(f"{origin}: {k} and another key both normalize to {nk}")
            plain[nk] = (v, k)
    pairs = {}
    for mod, h in halves.items():
        if set(h) != {"A", "B"}:
            raise SourceError(f"{origin}: LoRA module {mod} has only lora_{''.join(h)}; expected lora_A and lora_B")
        (a, ka), (b, _) = h["A"], h["B"]
        if a.ndim != 2 or b.ndim != 2 or a.shape[0] != b.shape[1]:
            raise SourceError(f"{origin}: LoRA module {mod}: lora_A {a.shape} and lora_B {b.shape} do not form "
                              f"(r, in) and (out, r)")
        pairs[mod] = LoraPair(mod, a, b, f"{origin}:{ka}")
    return {k: v for k, (v, _) in plain.items()}, pairs


# ----------------------------------------------------------------------------- adapter

def read_adapter(d: str) -> Adapter | None:
    """lora_adapter/ (PEFT) under ``d``, or None if there is none; origins are named relative to ``d``."""
    root = d
    ad = os.path.join(d, "lora_adapter")
    cfg_path, w_path = os.path.join(ad, "adapter_config.json"), os.path.join(ad, "adapter_model.safetensors")
    if not os.path.isdir(ad):
        return None
    if not os.path.exists(cfg_path):
        raise SourceError(f"{ad}: adapter_config.json is missing (PEFT writes it beside the adapter weights)")
    c = read_json(cfg_path, "PEFT adapter config")
    for key, ok, want in (("use_dora", lambda v: not v, "false (DoRA is not supported)"),
                          ("fan_in_fan_out", lambda v: not v, "false"),
                          ("bias", lambda v: v in (None, "none"), "'none' (LoRA biases are not supported)"),
                          ("rank_pattern", lambda v: not v, "empty (one rank for every module)"),
                          ("alpha_pattern", lambda v: not v, "empty (one alpha for every module)")):
        if key in c and not ok(c[key]):
            raise SourceError(f"{cfg_path}: '{key}' is {c[key]!r}; the converter needs {want}")
    try:
        r, alpha = int(c["r"]), float(c["lora_alpha"])
    except (KeyError, TypeError, ValueError):
        raise SourceError(f"{cfg_path}: needs 'r' (int) and 'lora_alpha' (number)") from None
    if r <= 0:
        raise SourceError(f"{cfg_path}: 'r' must be positive; got {r}")
    scale = alpha / (r ** 0.5) if c.get("use_rslora") else alpha / r
    pairs: dict[str, LoraPair] = {}
    plain: dict = {}
    if os.path.exists(w_path):
        raw = {k: t.load() for k, t in read_safetensors(w_path, root).items()}
        plain, pairs = split_lora(raw, _rel(w_path, root))
        plain = {k: _array_tensor(k, f"{_rel(w_path, root)}:{k}", v) for k, v in plain.items()}
        for p in pairs.values():
            if p.a.shape[0] != r:
                raise SourceError(f"{w_path}: {p.module} has rank {p.a.shape[0]}; adapter_config.json says r={r}")
    return Adapter(rank=r, alpha=alpha, scale=scale, pairs=pairs, where=_rel(ad, root), plain=plain)


# ----------------------------------------------------------------------------- components

def component_files(d: str, step: int | None) -> dict[str, str]:
    """{component: path} of the ``<name>--<step>_checkpoint.pt`` / ``--latest_checkpoint.pt`` files in ``d``."""
    out = {}
    for name, why in UNSUPPORTED_COMPONENTS.items():
        if glob.glob(os.path.join(d, f"{name}--*checkpoint.pt")):
            raise SourceError(f"{d}: has {name}--*checkpoint.pt: {why}")
    for name in COMPONENTS:
        found = sorted(glob.glob(os.path.join(d, f"{name}--*checkpoint.pt")))
        if step is not None:
            found = [f for f in found if os.path.basename(f) == f"{name}--{step}_checkpoint.pt"]
        if len(found) > 1:
            raise SourceError(f"{d}: {len(found)} {name} files ({[os.path.basename(f) for f in found]}); pass --step N "
                              f"to pick {name}--N_checkpoint.pt")
        if found:
            out[name] = found[0]
    return out


def read_component(name: str, path: str, root: str) -> tuple[dict[str, Tensor], dict[str, LoraPair]]:
    raw = torchfile.load(path)
    rel = _rel(path, root)
    if name in ("action_head", "proprio_projector"):
        raw = {f"{name}.{k[len('module.'):] if k.startswith('module.') else k}": v for k, v in raw.items()}
    plain, pairs = split_lora(raw, rel)
    if name in ("action_head", "proprio_projector") and pairs:
        raise SourceError(f"{rel}: the {name} file holds LoRA factors; it is trained in full in OFT and CogVLA")
    return {k: _array_tensor(k, f"{rel}:{k}", v) for k, v in plain.items()}, pairs
