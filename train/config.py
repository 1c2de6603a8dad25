"""Typed training configuration, its named presets, and the run config saved with every checkpoint.

A run is ``RunConfig(model=CogVLAConfig, train=TrainConfig)``. Command-line overrides use the
same ``--set key.path=value`` form as ``cogvla info``: paths that start with ``train.`` edit the
training config, every other path edits the model config (``--set lfp.eta=0.3 --set
train.optim.lr=1e-4``).

Defaults follow the issue's recipe for the full config (OpenVLA-OFT / CogVLA fine-tuning): AdamW at
5e-4 with 2000 linear warm-up steps, cosine decay to 1e-8, LoRA r=32, alpha=16. (The paper's
appendix says alpha=64 and batch 64; the issue's 16 is what OFT's released code uses.)
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from cogvla_jax.config import CogVLAConfig, ConfigError, from_dict, override, require, require_finite, to_dict

MODES = ("lora", "full")
PRECISIONS = ("auto", "bf16", "fp32")


def _pos(obj, prefix, *names):
    for n in names:
        v = getattr(obj, n)
        require(isinstance(v, int) and not isinstance(v, bool) and v > 0, prefix + n, "a positive int", v)


def _nonneg(obj, prefix, *names):
    for n in names:
        v = getattr(obj, n)
        require(isinstance(v, (int, float)) and not isinstance(v, bool) and v >= 0, prefix + n, "a number >= 0", v)


@dataclass(frozen=True)
class OptimConfig:
    """optax AdamW behind global-norm clipping, with linear warm-up then cosine decay."""

    lr: float = 5e-4
    warmup_steps: int = 2000
    decay_steps: int | None = None  # where the cosine reaches end_lr; None: the run's total steps
    end_lr: float = 1e-8
    weight_decay: float = 0.01  # torch AdamW's default, as OFT uses it; not on biases, norms, scales
    max_grad_norm: float = 1.0  # 0: no clipping
    b1: float = 0.9
    b2: float = 0.999
    eps: float = 1e-8
    accum_steps: int = 1  # micro-batches per optimizer step (the batch is split, gradients averaged)

    def __post_init__(self):
        p = "train.optim."
        require_finite(self, p)
        require(isinstance(self.lr, (int, float)) and self.lr > 0, p + "lr", "a positive number", self.lr)
        _nonneg(self, p, "end_lr", "weight_decay", "max_grad_norm", "eps")
        require(isinstance(self.warmup_steps, int) and self.warmup_steps >= 0, p + "warmup_steps", "an int >= 0", self.warmup_steps)
        require(self.decay_steps is None or (isinstance(self.decay_steps, int) and self.decay_steps > 0),
                 p + "decay_steps", "None or a positive int", self.decay_steps)
        for n in ("b1", "b2"):
            v = getattr(self, n)
            require(isinstance(v, float) and 0.0 <= v < 1.0, p + n, "a float in [0, 1)", v)
        _pos(self, p, "accum_steps")


@dataclass(frozen=True)
class LoRAConfig:
    rank: int = 32
    alpha: float = 16.0

    def __post_init__(self):
        require_finite(self, "train.lora.")
        _pos(self, "train.lora.", "rank")
        require(isinstance(self.alpha, (int, float)) and self.alpha > 0, "train.lora.alpha", "a positive number", self.alpha)

    @property
    def scale(self) -> float:
        return float(self.alpha) / self.rank


@dataclass(frozen=True)
class MeshConfig:
    """A (data, fsdp) mesh over every visible device; -1 on one axis: all devices left over."""

    data: int = -1
    fsdp: int = 1
    # parameters with at least this many elements are sharded along fsdp (where a dimension divides)
    fsdp_min_size: int = 1 << 20

    def __post_init__(self):
        for n in ("data", "fsdp"):
            v = getattr(self, n)
            require(isinstance(v, int) and not isinstance(v, bool) and (v > 0 or v == -1), f"train.mesh.{n}",
                     "a positive int or -1 (all devices left over)", v)
        require(not (self.data == -1 and self.fsdp == -1), "train.mesh", "at most one axis of -1", (self.data, self.fsdp))
        _pos(self, "train.mesh.", "fsdp_min_size")


@dataclass(frozen=True)
class TrainConfig:
    mode: str = "lora"  # lora: LoRA on the LLM and towers, CogVLA's modules fully trained; full: everything
    steps: int = 60000
    batch_size: int = 64  # global, across devices and micro-batches
    seed: int = 0
    precision: str = "auto"  # auto: bf16 compute on GPU/TPU, fp32 on CPU; trainable params and optimizer always fp32
    init: str | None = None  # a parameter checkpoint (cogvla export / convert) to start from; None: random init
    optim: OptimConfig = field(default_factory=OptimConfig)
    lora: LoRAConfig = field(default_factory=LoRAConfig)
    mesh: MeshConfig = field(default_factory=MeshConfig)
    augment: bool = True  # OpenVLA's image augmentations in the loader
    # the attention kernels the training step runs where the model's attention_impl is "auto": "xla",
    # or "cudnn" (cuDNN's fused kernels, forward and backward; a GPU only). The checkpoint keeps
    # "auto", so that it is evaluated on any backend (train.step.training_attention)
    attention: str = "xla"
    # an exponential moving average of the trainable weights, updated every step (0: none). A run
    # with one checkpoints it beside the weights, and evaluation and export use it by default
    # (--weights raw: the optimizer's own). The decay warms up as min(ema_decay, (1+t)/(10+t)).
    ema_decay: float = 0.0
    log_every: int = 1
    ckpt_every: int = 1000
    keep: int = 3  # checkpoints kept (the newest)
    async_checkpoints: bool = True
    tensorboard: bool = True
    # seconds, from the start of the training call, by which the run is to end with its last
    # checkpoint written (None: no limit). The trainer times its step early in the warm-up and sets
    # the run's last step, where the cosine schedule ends, to what fits, at most train.steps; it
    # shortens it again at each checkpoint if the steps ran slower, and stops where the time is up
    time_budget_s: float | None = None

    def __post_init__(self):
        require(self.mode in MODES, "train.mode", f"one of {MODES}", self.mode)
        require(self.precision in PRECISIONS, "train.precision", f"one of {PRECISIONS}", self.precision)
        require(self.attention in ("xla", "cudnn"), "train.attention", "xla or cudnn", self.attention)
        _pos(self, "train.", "steps", "batch_size", "log_every", "ckpt_every", "keep")
        require(isinstance(self.seed, int) and not isinstance(self.seed, bool), "train.seed", "an int", self.seed)
        require(isinstance(self.ema_decay, (int, float)) and not isinstance(self.ema_decay, bool)
                 and 0.0 <= self.ema_decay < 1.0, "train.ema_decay", "a number in [0, 1) (0: no moving average)",
                 self.ema_decay)
        require(self.init is None or (isinstance(self.init, str) and self.init), "train.init", "None or a path", self.init)
        require_finite(self, "train.")
        require(self.time_budget_s is None or (isinstance(self.time_budget_s, (int, float))
                                                and not isinstance(self.time_budget_s, bool) and self.time_budget_s > 0),
                 "train.time_budget_s", "None or a positive number of seconds", self.time_budget_s)
        require(self.time_budget_s is None or self.optim.decay_steps is None, "train.optim.decay_steps",
                 "None with train.time_budget_s (the budget decides where the schedule ends)", self.optim.decay_steps)
        require(self.batch_size % self.optim.accum_steps == 0, "train.batch_size",
                 f"a multiple of train.optim.accum_steps={self.optim.accum_steps}", self.batch_size)


@dataclass(frozen=True)
class RunConfig:
    model: CogVLAConfig
    train: TrainConfig

    def to_dict(self) -> dict:
        return {"model": to_dict(self.model), "train": to_dict(self.train)}

    @classmethod
    def from_dict(cls, d: dict) -> "RunConfig":
        for k in ("model", "train"):
            if k not in d:
                raise ConfigError(f"run config: missing section '{k}' (expected 'model' and 'train')")
        from cogvla_jax.models import config_from_dict

        return cls(model=config_from_dict(d["model"], "model"), train=from_dict(TrainConfig, d["train"], "train"))


# ----------------------------------------------------------------------------- presets

# Per model base: the training defaults that differ from TrainConfig's (the full-size recipe).
PRESETS: dict[str, dict[str, Any]] = {
    "openvla-7b": {},
    # from scratch on a CPU: every parameter trained, a short warm-up, small batches
    "tiny": {"mode": "full", "batch_size": 8, "steps": 2000, "ckpt_every": 500,
             "optim": {"lr": 1e-3, "warmup_steps": 50, "weight_decay": 0.0}},
    # from scratch on one GPU: the recipe of the shipped checkpoints/small-spatial (docs/eval.md, run 7):
    # a 4,299-step cosine (train.time_budget_s fitted it to a 700 s stage on an H200) run to its end, its
    # step-4000 raw weights chosen on the validation split (81.8% on spatial); keep both the raw weights
    # and the moving average and choose on validation (tools/gpu_learn.sh curve, SELECT=val WEIGHTS="ema raw")
    "small": {"mode": "full", "batch_size": 256, "steps": 4300, "ckpt_every": 1000, "ema_decay": 0.999,
              "optim": {"lr": 5e-4, "warmup_steps": 500, "weight_decay": 0.01}},
    # the state policy (ladder rung 2): an MLP, trained in a few minutes on a CPU; no images to augment
    "state-mlp": {"mode": "full", "batch_size": 256, "steps": 20000, "ckpt_every": 5000, "augment": False,
                  "optim": {"lr": 1e-3, "warmup_steps": 500, "weight_decay": 0.0}},
}


def _base_of(model_name: str) -> str:
    import configs

    if model_name in configs.STATE_POLICIES:
        return model_name
    full = configs.ALIASES.get(model_name, model_name)
    for b in sorted(configs.BASES, key=len, reverse=True):
        if full == b or full.startswith(b + "-"):
            return b
    raise ConfigError(f"unknown config name {model_name!r}; known: {', '.join(configs.names())}")


def default_train(model_name: str) -> TrainConfig:
    preset = PRESETS[_base_of(model_name)]
    return from_dict(TrainConfig, _deep_update(to_dict(TrainConfig()), preset), "train")


def _deep_update(d: dict, u: dict) -> dict:
    out = dict(d)
    for k, v in u.items():
        out[k] = _deep_update(out[k], v) if isinstance(v, dict) and isinstance(out.get(k), dict) else v
    return out


def get(model_name: str, overrides: dict[str, str] | None = None) -> RunConfig:
    """The run config for a named model config: its training preset, then ``overrides``
    (``train.``-prefixed paths to the training config, the rest to the model config)."""
    import configs

    overrides = dict(overrides or {})
    train_over = {k[len("train."):]: v for k, v in overrides.items() if k.startswith("train.")}
    model_over = {k: v for k, v in overrides.items() if not k.startswith("train.")}
    model = configs.get_model(model_name, model_over)
    train = default_train(model_name)
    train = override(train, train_over, prefix="train.")
    return RunConfig(model=model, train=train)
