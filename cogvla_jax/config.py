"""Typed, frozen model configuration.

Every knob of the three stages is a field here, so an ablation is a config, not a code change.
Named configs (``tiny``, ``openvla-7b``, the ablation and allocation variants) live in the
top-level ``configs`` package; this module only defines the types, their validation, and
``override`` for ``key.path=value`` edits from the command line.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any, Mapping

ATTENTION_MODES = ("catten", "causal", "bidirectional")
DTYPES = ("float32", "bfloat16", "float16")
ATTENTION_IMPLS = ("auto", "xla", "cudnn")
TOKENIZERS = ("byte", "sentencepiece")
T_TOKENS = ("prompt", "prompt+special")
FILM_POOLS = ("prompt", "proprio+prompt")
LFP_SELECTORS = ("router", "fastv")
IMAGENET_MEAN = (0.485, 0.456, 0.406)
IMAGENET_STD = (0.229, 0.224, 0.225)
SIGLIP_MEAN = (0.5, 0.5, 0.5)
SIGLIP_STD = (0.5, 0.5, 0.5)


class ConfigError(ValueError):
    """A config field holds a value of the wrong form; the message names the field."""


def require(cond: bool, field_name: str, expected: str, got: Any) -> None:
    """ConfigError naming the field unless ``cond`` (public: train/config.py checks its fields with it too)."""
    if not cond:
        raise ConfigError(f"config field '{field_name}' must be {expected}; got {got!r}")


def require_finite(obj: Any, prefix: str) -> None:
    """No NaN or inf in any float field, a tuple's included: a config read back from JSON (run.json,
    checkpoint.json) comes through ``from_dict``, not through ``_coerce``'s check of ``--set``."""
    for f in dataclasses.fields(obj):
        v = getattr(obj, f.name)
        if any(isinstance(x, float) and not math.isfinite(x) for x in (v if isinstance(v, tuple) else (v,))):
            raise ConfigError(f"config field '{prefix}{f.name}' must be finite (no NaN or inf); got {v!r}")


def _positive_float(obj: Any, prefix: str, *names: str) -> None:
    for n in names:
        v = getattr(obj, n)
        require(isinstance(v, (int, float)) and not isinstance(v, bool) and v > 0, f"{prefix}{n}", "a positive number", v)


def _positive_int(obj: Any, prefix: str, *names: str) -> None:
    for n in names:
        v = getattr(obj, n)
        require(isinstance(v, int) and not isinstance(v, bool) and v > 0, f"{prefix}{n}", "a positive int", v)


@dataclass(frozen=True)
class VisionTowerConfig:
    """One ViT tower, timm-shaped (DINOv2-reg4 or SigLIP style)."""

    name: str
    width: int
    depth: int
    num_heads: int
    mlp_dim: int
    patch_size: int = 14
    class_token: bool = False
    num_reg_tokens: int = 0
    layer_scale: bool = False
    mean: tuple[float, float, float] = SIGLIP_MEAN
    std: tuple[float, float, float] = SIGLIP_STD
    # Features are the output of block ``depth + feature_block`` (-2: the second-to-last block).
    # Blocks after it are never built or computed.
    feature_block: int = -2
    ln_eps: float = 1e-6

    def __post_init__(self):
        p = f"{self.name}."
        require_finite(self, p)
        _positive_int(self, p, "width", "depth", "num_heads", "mlp_dim", "patch_size")
        _positive_float(self, p, "ln_eps")
        require(self.width % self.num_heads == 0, p + "num_heads", f"a divisor of width={self.width}", self.num_heads)
        require(isinstance(self.num_reg_tokens, int) and self.num_reg_tokens >= 0, p + "num_reg_tokens", "an int >= 0", self.num_reg_tokens)
        require(-self.depth <= self.feature_block < 0, p + "feature_block", f"a negative block index in [-{self.depth}, -1]", self.feature_block)
        require(len(self.mean) == 3 and len(self.std) == 3, p + "mean/std", "3-tuples", (self.mean, self.std))
        require(all(s > 0 for s in self.std), p + "std", "positive numbers", self.std)

    @property
    def num_prefix_tokens(self) -> int:
        return int(self.class_token) + self.num_reg_tokens

    @property
    def blocks_used(self) -> int:
        """Blocks that are built and run: through the feature block, no further."""
        return self.depth + self.feature_block + 1


@dataclass(frozen=True)
class LLMConfig:
    """Llama-2 decoder shape."""

    width: int
    depth: int
    num_heads: int
    mlp_dim: int
    vocab_size: int
    rope_theta: float = 10000.0
    rms_eps: float = 1e-5
    bos_id: int = 1  # Llama's and the byte tokenizer's BOS
    eos_id: int = 2  # the stop token's embedding is EOS's
    # Prompt tokens are padded (on the left) to this fixed bucket, so one compile serves every instruction.
    max_prompt_tokens: int = 64

    def __post_init__(self):
        require_finite(self, "llm.")
        _positive_int(self, "llm.", "width", "depth", "num_heads", "mlp_dim", "vocab_size", "max_prompt_tokens")
        _positive_float(self, "llm.", "rope_theta", "rms_eps")
        for n in ("bos_id", "eos_id"):
            v = getattr(self, n)
            require(isinstance(v, int) and 0 <= v < self.vocab_size, f"llm.{n}", f"a token id in [0, {self.vocab_size})", v)
        require(self.width % self.num_heads == 0, "llm.num_heads", f"a divisor of llm.width={self.width}", self.num_heads)
        require((self.width // self.num_heads) % 2 == 0, "llm.num_heads", "such that the head dim is even (RoPE)", self.num_heads)

    @property
    def head_dim(self) -> int:
        return self.width // self.num_heads


@dataclass(frozen=True)
class EFAConfig:
    """Stage 1: Encoder-FiLM aggregation routing."""

    use_agg_tokens: bool = True  # Step 1; off: patch tokens go straight through
    num_agg_tokens: int = 64  # per tower, shared across the images of a sample
    encoder_film: bool = True  # FiLM-wrap every tower block (part of Step 1)
    use_gate: bool = True  # Step 2; off: equal weights for the two towers
    gate_hidden: int = 1024
    projector_hidden: int | None = None  # per-tower projector hidden width; None: the LLM width
    # What t (Encoder-FiLM's and the gate's condition) averages: the instruction's prompt tokens
    # ("prompt"), or those plus the BOS and stop embeddings ("prompt+special"), as the released
    # CogVLA code does (every non-action input embedding); imported CogVLA checkpoints use the latter.
    t_tokens: str = "prompt"

    def __post_init__(self):
        require_finite(self, "efa.")
        _positive_int(self, "efa.", "num_agg_tokens", "gate_hidden")
        require(self.t_tokens in T_TOKENS, "efa.t_tokens", f"one of {T_TOKENS}", self.t_tokens)
        require(self.projector_hidden is None or (isinstance(self.projector_hidden, int) and self.projector_hidden > 0),
                 "efa.projector_hidden", "None or a positive int", self.projector_hidden)


@dataclass(frozen=True)
class LFPConfig:
    """Stage 2: LLM-FiLM pruning routing, with the shifted-cosine keep schedule."""

    use_lfp: bool = True
    task_guided: bool = True  # off: the router sees no FiLM ("Pruning" vs "TG-Pruning")
    eta: float = 0.5  # r_l = 0.5 cos(pi l / (L-1)) + eta
    prune_threshold: float = 0.85  # a layer prunes only if r_l <= this
    floor: float = 0.15  # r_l is clamped from below to this
    film_hidden: int = 2048
    # What LLM-FiLM's condition averages over the layer's input-normed states: the prompt tokens
    # ("prompt"), or the proprio token and the prompt ("proprio+prompt", the released code's span).
    film_pool: str = "prompt"
    # True: the FiLM'd visual states are what the layer's attention reads for the kept tokens (the
    # paper's f_FP = Prune((1+g)Z+b) -> Self-Att). False: the FiLM only shapes the keep scores and the
    # layer reads the unmodulated states (the released code; imported CogVLA checkpoints).
    film_into_layer: bool = True
    # Who picks the kept visual tokens. "router": LFP's learned router, FiLM-conditioned on the
    # prompt, in every pruning layer of the schedule above. "fastv": FastV's rule (Chen et al. 2024),
    # the paper's Table 9 baseline (configs' "fastv" variant, with Stage 1 off too): no router and
    # no FiLM. Layer fastv_layer - 1 runs densely, and the visual tokens that its later queries
    # attend to most (softmax weights averaged over heads and over the valid tokens after the
    # visual group) are kept, fastv_keep of them, by every layer from fastv_layer on.
    selector: str = "router"
    fastv_layer: int = 2
    fastv_keep: float = 0.5

    def __post_init__(self):
        require_finite(self, "lfp.")
        _positive_int(self, "lfp.", "film_hidden")
        require(self.film_pool in FILM_POOLS, "lfp.film_pool", f"one of {FILM_POOLS}", self.film_pool)
        require(self.selector in LFP_SELECTORS, "lfp.selector", f"one of {LFP_SELECTORS}", self.selector)
        _positive_int(self, "lfp.", "fastv_layer")
        require(0.0 < self.fastv_keep <= 1.0, "lfp.fastv_keep", "a kept fraction in (0, 1]", self.fastv_keep)
        require(0.0 < self.floor <= self.prune_threshold <= 1.0, "lfp.floor/lfp.prune_threshold",
                 "0 < floor <= prune_threshold <= 1", (self.floor, self.prune_threshold))


@dataclass(frozen=True)
class ActionConfig:
    """Stage 3 read-out: parallel decoding of a K x D chunk through an L1 regression head."""

    chunk: int = 8  # K
    dim: int = 7  # D
    head_hidden: int | None = None  # None: the LLM width
    head_blocks: int = 2
    # Hidden state read at action position + offset. The released PyTorch code reads one position
    # earlier (-1); imported checkpoints need that. Configs trained from scratch use 0.
    readout_offset: int = 0
    use_proprio: bool = True
    proprio_dim: int = 8

    def __post_init__(self):
        require_finite(self, "action.")
        _positive_int(self, "action.", "chunk", "dim", "head_blocks", "proprio_dim")
        require(self.readout_offset in (0, -1), "action.readout_offset", "0 or -1", self.readout_offset)
        require(self.head_hidden is None or (isinstance(self.head_hidden, int) and self.head_hidden > 0),
                 "action.head_hidden", "None or a positive int", self.head_hidden)

    @property
    def num_tokens(self) -> int:
        return self.chunk * self.dim


@dataclass(frozen=True)
class CogVLAConfig:
    name: str
    dino: VisionTowerConfig
    siglip: VisionTowerConfig
    llm: LLMConfig
    efa: EFAConfig = field(default_factory=EFAConfig)
    lfp: LFPConfig = field(default_factory=LFPConfig)
    action: ActionConfig = field(default_factory=ActionConfig)
    num_images: int = 2  # third-person and wrist by default
    image_size: int = 224
    attention: str = "catten"  # catten | causal | bidirectional
    # The OFT-like dense model: both towers' patch features concatenated through one fused
    # projector, every patch token, no aggregation, no pruning, bidirectional attention.
    dense_baseline: bool = False
    tokenizer: str = "byte"  # byte | sentencepiece (loaded from a checkpoint directory)
    dtype: str = "float32"  # compute dtype
    param_dtype: str = "float32"
    remat: bool = False  # rematerialise each transformer layer (LLM and towers)
    # auto: cuDNN's fused attention on a GPU for bf16/fp16 inputs it supports, else XLA's; xla | cudnn force one
    attention_impl: str = "auto"

    def __post_init__(self):
        require_finite(self, "")
        _positive_int(self, "", "num_images", "image_size")
        require(self.attention in ATTENTION_MODES, "attention", f"one of {ATTENTION_MODES}", self.attention)
        require(self.dtype in DTYPES, "dtype", f"one of {DTYPES}", self.dtype)
        require(self.param_dtype in DTYPES, "param_dtype", f"one of {DTYPES}", self.param_dtype)
        require(self.attention_impl in ATTENTION_IMPLS, "attention_impl", f"one of {ATTENTION_IMPLS}", self.attention_impl)
        require(self.tokenizer in TOKENIZERS, "tokenizer", f"one of {TOKENIZERS}", self.tokenizer)
        for tower in (self.dino, self.siglip):
            require(self.image_size % tower.patch_size == 0, "image_size",
                     f"a multiple of {tower.name}.patch_size={tower.patch_size}", self.image_size)
        require(self.dino.patch_size == self.siglip.patch_size, "siglip.patch_size",
                 f"equal to dino.patch_size={self.dino.patch_size} (patch features are fused per patch)", self.siglip.patch_size)
        if self.lfp.use_lfp:
            # r_l = 0.5 cos(pi l / (L-1)) + eta is smallest at the last layer, eta - 0.5; above
            # prune_threshold + 0.5 no layer prunes, and the routers would be built for nothing
            # (solve_eta searches a wider range on LFPConfig alone, so the check lives here)
            require(self.lfp.eta <= self.lfp.prune_threshold + 0.5, "lfp.eta",
                     f"<= lfp.prune_threshold + 0.5 = {self.lfp.prune_threshold + 0.5:g} with lfp.use_lfp=true "
                     "(larger makes no layer prune; set lfp.use_lfp=false for no pruning)", self.lfp.eta)
        if self.dense_baseline:
            clashes = [n for n, bad in (("efa.use_agg_tokens", self.efa.use_agg_tokens), ("efa.encoder_film", self.efa.encoder_film),
                                        ("efa.use_gate", self.efa.use_gate), ("lfp.use_lfp", self.lfp.use_lfp),
                                        ("attention!='bidirectional'", self.attention != "bidirectional")) if bad]
            require(not clashes, "dense_baseline", "used with the dense settings (see configs.dense_variant); these clash: "
                     + ", ".join(clashes), True)

    # ---- derived shapes (static Python ints) ----
    @property
    def num_patches(self) -> int:
        return (self.image_size // self.dino.patch_size) ** 2

    @property
    def tokens_per_image(self) -> int:
        if self.efa.use_agg_tokens and not self.dense_baseline:
            return self.efa.num_agg_tokens
        return self.num_patches

    @property
    def num_visual_tokens(self) -> int:
        """N_v: visual tokens entering the LLM."""
        return self.num_images * self.tokens_per_image


# ------------------------------------------------------------------ overrides

def _coerce(value: Any, current: Any, path: str) -> Any:
    if not isinstance(value, str):
        return value
    s = value.strip()
    if isinstance(current, bool):
        if s.lower() in ("1", "true", "yes", "on"):
            return True
        if s.lower() in ("0", "false", "no", "off"):
            return False
        raise ConfigError(f"override '{path}' must be a bool (true/false); got {value!r}")
    if isinstance(current, int) or (current is None and s.lstrip("-").isdigit()):
        try:
            return int(s)
        except ValueError:
            raise ConfigError(f"override '{path}' must be an int; got {value!r}") from None
    if isinstance(current, float):
        try:
            v = float(s)
        except ValueError:
            raise ConfigError(f"override '{path}' must be a float; got {value!r}") from None
        if not math.isfinite(v):
            raise ConfigError(f"override '{path}' must be a finite float; got {value!r}")
        return v
    if isinstance(current, tuple):
        try:
            t = tuple(float(x) for x in s.strip("()").split(","))
        except ValueError:
            raise ConfigError(f"override '{path}' must be a comma-separated tuple of numbers; got {value!r}") from None
        if not all(math.isfinite(x) for x in t):
            raise ConfigError(f"override '{path}' must hold finite numbers; got {value!r}")
        return t
    if current is None and s.lower() == "none":
        return None
    return s


def override(cfg: Any, updates: Mapping[str, Any], prefix: str = "") -> Any:
    """Return a copy of ``cfg`` with ``{"lfp.eta": 0.3, "num_images": "3"}``-style edits applied.

    String values are coerced to the type of the field they replace; unknown paths raise
    ``ConfigError`` naming the path and the fields that exist. The edits are applied together:
    every section is rebuilt once with all of its edits, so its checks see the final values
    (``dino.width=64`` with ``dino.num_heads=4`` passes whatever the order). ``prefix`` is put
    before every path in messages (``train.`` for a run's training section).
    """
    tree: dict = {}
    for path, value in updates.items():
        parts = path.split(".")
        node = tree
        for part in parts[:-1]:
            node = node.setdefault(part, {})
            if isinstance(node, _Edit):
                raise ConfigError(f"overrides '{node.path}' and '{prefix}{path}' both set it")
        if parts[-1] in node:
            raise ConfigError(f"overrides '{prefix}{path}' and '{_path_of(node[parts[-1]])}' both set it")
        node[parts[-1]] = _Edit(prefix + path, value)
    return _apply(cfg, tree, 0) if tree else cfg


@dataclasses.dataclass(frozen=True)
class _Edit:
    path: str
    value: Any


def _apply(obj: Any, tree: dict, depth: int) -> Any:
    names = [f.name for f in dataclasses.fields(obj)]
    kw = {}
    for head, sub in tree.items():
        path = _path_of(sub)
        if head not in names:
            raise ConfigError(f"unknown config field '{path}': '{head}' is not one of {names}")
        current = getattr(obj, head)
        if isinstance(sub, _Edit):
            if dataclasses.is_dataclass(current):
                raise ConfigError(f"config field '{path}' is a section; set one of its fields, e.g. "
                                  f"'{path}.{dataclasses.fields(current)[0].name}=...'")
            kw[head] = _coerce(sub.value, current, path)
        elif not dataclasses.is_dataclass(current):
            raise ConfigError(f"config field '{'.'.join(path.split('.')[:depth + 1])}' has no sub-fields")
        else:
            kw[head] = _apply(current, sub, depth + 1)
    return dataclasses.replace(obj, **kw)


def _path_of(node) -> str:
    """An edit's path, or the first path under a section of edits (for messages)."""
    return node.path if isinstance(node, _Edit) else _path_of(next(iter(node.values())))


def to_dict(cfg: Any) -> dict:
    return dataclasses.asdict(cfg)


def from_dict(cls: type, d: Any, where: str = "config") -> Any:
    """The inverse of ``to_dict`` (e.g. a config read back from a checkpoint's JSON): nested
    sections become their dataclasses, lists become tuples, and the dataclasses validate as usual.
    An unknown or missing field raises ConfigError naming it."""
    import typing

    if not isinstance(d, Mapping):
        raise ConfigError(f"{where}: expected a mapping of fields; got {type(d).__name__}")
    fields = {f.name: f for f in dataclasses.fields(cls)}
    unknown = sorted(set(d) - set(fields))
    if unknown:
        raise ConfigError(f"{where}: unknown field(s) {unknown}; '{cls.__name__}' has {sorted(fields)}")
    hints = typing.get_type_hints(cls)
    kw = {}
    for name, v in d.items():
        t = hints[name]
        if dataclasses.is_dataclass(t):
            kw[name] = from_dict(t, v, f"{where}.{name}")
        else:
            kw[name] = tuple(v) if isinstance(v, list) else v
    try:
        return cls(**kw)
    except TypeError as e:
        raise ConfigError(f"{where}: {e}") from None
