"""Run directories, orbax checkpoints, inference loading and export.

A training run directory::

    run.json                  the resolved RunConfig, the data sources, the LoRA scale
    dataset_statistics.json   OpenVLA's layout, one entry per dataset (what unnormalizes actions)
    tokenizer.model           with a SentencePiece tokenizer
    frozen/                   the frozen parameters, written once at the start (absent when none)
    checkpoints/<step>/       orbax CheckpointManager (async, keeps N): items
                                params  trainable parameters and LoRA factors (fp32)
                                ema     their moving average (train.ema_decay > 0 only)
                                opt     optimizer state, step, rng
                                loader  the data iterator's state
                                config  the resolved RunConfig
    metrics.jsonl, tb/        per-step logs

A parameter checkpoint (``cogvla export``, and what ``cogvla convert`` writes)::

    checkpoint.json           {"format": "cogvla-params", "model": {...}, "lora": null | {rank, alpha}, ...}
    params/                   every model parameter
    lora/                     LoRA factors, only when kept unmerged
    dataset_statistics.json, tokenizer.model

``load(dir)`` takes either and returns what inference needs. Everything is written atomically:
orbax writes to a temporary directory and renames it; JSON goes through a temporary file; an
export is built beside its destination and renamed into place.
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import logging
import os
import shutil
import sys
import tempfile
import warnings

import numpy as np
import orbax.checkpoint as ocp

from cogvla_jax.config import CogVLAConfig, ConfigError, to_dict
from cogvla_jax.errors import one_line
from cogvla_jax.models import config_from_dict
from train import lora as lora_lib
from train.data import stats as stats_lib
from train.data.spec import DataError
from train.data.stats import write_json_atomic

RUN_FILE = "run.json"
PARAMS_FILE = "checkpoint.json"
PARAMS_FORMAT = "cogvla-params"
STATS_FILE = "dataset_statistics.json"


class CheckpointError(ValueError):
    """A checkpoint directory is missing, incomplete or of another form; the message says which."""


# ----------------------------------------------------------------------------- training runs

def steps_in(run_dir: str) -> list[int]:
    """Finalized checkpoint steps of a run directory (orbax's temporary directories excluded)."""
    d = os.path.join(run_dir, "checkpoints")
    if not os.path.isdir(d):
        return []
    return sorted(int(n) for n in os.listdir(d) if n.isdigit() and os.path.isdir(os.path.join(d, n)))


def manager(run_dir: str, keep: int, async_save: bool = True) -> ocp.CheckpointManager:
    opts = ocp.CheckpointManagerOptions(max_to_keep=keep, enable_async_checkpointing=async_save, create=True)
    return ocp.CheckpointManager(os.path.abspath(os.path.join(run_dir, "checkpoints")), options=opts)


def save_step(mngr: ocp.CheckpointManager, step: int, state, loader_state: dict, run_dict: dict) -> None:
    """Queue the checkpoint of ``step`` (async: returns once the arrays are copied off the device)."""
    loader_json = {k: np.asarray(v).tolist() for k, v in loader_state.items()}
    ema = {} if state.ema is None else {"ema": ocp.args.StandardSave(state.ema)}
    mngr.save(step, args=ocp.args.Composite(
        params=ocp.args.StandardSave(state.trainable),
        opt=ocp.args.StandardSave({"opt_state": state.opt_state, "step": state.step, "rng": state.rng}),
        loader=ocp.args.JsonSave(loader_json),
        config=ocp.args.JsonSave(run_dict), **ema))


def _damaged(path: str, what: str, e: Exception) -> CheckpointError:
    """One line for what orbax, tensorstore or zstd raise on a damaged checkpoint (OUT_OF_RANGE,
    DATA_LOSS, a ZSTD error, a missing file: often 150 lines of traceback)."""
    return CheckpointError(f"{path}: {what} cannot be restored; its files are damaged or incomplete "
                           f"({one_line(e)})")


# the checkpoint directories whose restore is under way or has failed in this process (see
# _unretrieved_restore_task): a restore adds its directory first, since asyncio may collect and report
# a failed read while the restore's exception is still on its way up; a restore that succeeds takes it out
_UNSETTLED_RESTORES: set[str] = set()


def _drop_closed_loop_callbacks() -> None:
    """orbax restores through an asyncio event loop. When an array of a damaged checkpoint fails to
    read, the loop is closed while tensorstore still completes the other reads, and every completion
    callback then reports ``RuntimeError: Event loop is closed`` as an unraisable exception: dozens
    of tracebacks on stderr, before and after the one-line CheckpointError that names the damage.
    This hook drops exactly those (raised in asyncio's ``_check_closed``) and passes on everything
    else. It is (re)installed before each restore, over whatever hook is current."""
    # the same failed restore can also leave orbax's other read tasks with exceptions nobody
    # retrieves; asyncio logs each ("Task exception was never retrieved", with its traceback) when
    # the task is collected, which may be after the one-line error. Drop exactly those records.
    logging.getLogger("asyncio").addFilter(_unretrieved_restore_task)     # once: a filter is added once
    # and a read coroutine of orbax's that the failed restore left unstarted is reported, when it is
    # collected, as a RuntimeWarning (two lines on stderr; seen once in three runs of a damaged frozen/)
    warnings.filterwarnings("ignore", message=r"coroutine '.*_get_array_metadatas' was never awaited",
                            category=RuntimeWarning)
    if getattr(sys.unraisablehook, "_drops_closed_loop_callbacks", False):
        return
    previous = sys.unraisablehook

    def hook(u):
        tb = u.exc_traceback
        while tb is not None and tb.tb_next is not None:
            tb = tb.tb_next
        if (isinstance(u.exc_value, RuntimeError) and str(u.exc_value) == "Event loop is closed" and tb is not None
                and tb.tb_frame.f_code.co_name == "_check_closed"
                and os.path.basename(tb.tb_frame.f_code.co_filename) == "base_events.py"):
            return
        previous(u)

    hook._drops_closed_loop_callbacks = True
    sys.unraisablehook = hook


@contextlib.contextmanager
def _restoring(path: str, what: str):
    """Around one orbax restore of ``path``: the hooks that keep a damaged checkpoint's stray reports
    off stderr, ``path`` registered for them while the restore is under way (and after it fails), and
    every error of the restore turned into one CheckpointError line naming ``what``."""
    _drop_closed_loop_callbacks()
    path = os.path.abspath(path)
    _UNSETTLED_RESTORES.add(path)
    try:
        yield
    except Exception as e:  # noqa: BLE001 - every damaged-file error of orbax's stack, named in one line
        raise _damaged(path, what, e) from None
    _UNSETTLED_RESTORES.discard(path)


_NEVER_RETRIEVED = ("Task exception was never retrieved", "Future exception was never retrieved")


def _unretrieved_restore_task(record: logging.LogRecord) -> bool:
    """False (drop) for asyncio's report of a read that the failed restore left unretrieved: a task of
    orbax's ``async_deserialize``, or a bare future (tensorstore's read of one array, CI stop 47) whose
    exception names a checkpoint directory whose restore is under way or has failed (its one-line error).
    Every other record passes, including unretrieved exceptions that name no failed checkpoint."""
    msg = record.getMessage()
    if not msg.startswith(_NEVER_RETRIEVED):
        return True
    if msg.startswith(_NEVER_RETRIEVED[0]) and "coro=<async_deserialize()" in msg:
        return False
    exc = record.exc_info[1] if record.exc_info else None
    text = msg + ("" if exc is None else " " + str(exc))
    # the directory itself or a file in it, not a sibling that shares its name's start
    return not any(path + end in text for path in _UNSETTLED_RESTORES for end in ("/", '"', "'"))


def restore_step(mngr: ocp.CheckpointManager, step: int, abstract_state, state_cls):
    """-> (TrainState with the abstract state's shardings, loader state dict)."""
    where = os.path.join(str(mngr.directory), str(step))
    ema = {}
    if getattr(abstract_state, "ema", None) is not None:
        if not os.path.isdir(os.path.join(where, "ema")):
            raise CheckpointError(f"{where}: the run has train.ema_decay > 0 but this checkpoint holds no ema/ "
                                  f"(its moving average); an incomplete checkpoint")
        ema = {"ema": ocp.args.StandardRestore(abstract_state.ema)}
    with _restoring(where, f"the checkpoint of step {step}"):
        r = mngr.restore(step, args=ocp.args.Composite(
            params=ocp.args.StandardRestore(abstract_state.trainable),
            opt=ocp.args.StandardRestore({"opt_state": abstract_state.opt_state, "step": abstract_state.step,
                                          "rng": abstract_state.rng}),
            loader=ocp.args.JsonRestore(), **ema))
    o = r["opt"]
    state = state_cls(step=o["step"], trainable=r["params"], opt_state=o["opt_state"], rng=o["rng"],
                      ema=r["ema"] if ema else None)
    loader = {k: np.asarray(v, np.int64) for k, v in r["loader"].items()}
    return state, loader


def save_tree(path: str, tree) -> None:
    """One PyTree as its own orbax checkpoint (temporary directory, then rename), waited for."""
    ckptr = ocp.StandardCheckpointer()
    ckptr.save(os.path.abspath(path), tree)
    ckptr.wait_until_finished()


def restore_tree(path: str, abstract=None):
    """One PyTree saved by ``save_tree``; a missing or damaged one is a one-line CheckpointError,
    for every loader (eval, export, serve, train's --resume and init)."""
    path = os.path.abspath(path)
    if not os.path.isdir(path):
        raise CheckpointError(f"{path} is missing: the checkpoint is incomplete (expected an orbax directory there)")
    ckptr = ocp.StandardCheckpointer()
    with _restoring(path, "the arrays"):
        return ckptr.restore(path, abstract) if abstract is not None else ckptr.restore(path)


def read_json(path: str, what: str) -> dict:
    """A JSON object from ``path``; CheckpointError naming ``what`` if it is missing, not JSON or not an object."""
    try:
        with open(path) as f:
            obj = json.load(f)
    except FileNotFoundError:
        raise CheckpointError(f"{what}: {path} does not exist") from None
    except IsADirectoryError:
        raise CheckpointError(f"{what}: {path} is a directory; expected a JSON file") from None
    except ValueError as e:      # JSONDecodeError, and UnicodeDecodeError for bytes that are not text
        raise CheckpointError(f"{what}: {path} is not valid JSON ({one_line(e)})") from None
    if not isinstance(obj, dict):
        raise CheckpointError(f"{what}: {path} holds a JSON {type(obj).__name__}; expected an object")
    return obj


# ----------------------------------------------------------------------------- loading for inference

@dataclasses.dataclass
class Loaded:
    """What a policy needs from a checkpoint directory."""

    config: CogVLAConfig
    params: dict                 # every model parameter (LoRA merged unless merge_lora=False)
    lora: dict | None            # unmerged LoRA factors (merge_lora=False), else None
    lora_config: object | None   # train.config.LoRAConfig (rank, alpha) of a LoRA checkpoint, merged or not
    statistics: dict             # dataset name -> OpenVLA statistics entry
    tokenizer_path: str | None   # tokenizer.model beside the checkpoint (SentencePiece configs)
    step: int | None
    source: str                  # "run" or "params"
    path: str
    augment_crop: bool = False   # trained with random-crop augmentation: evaluate with the center crop
    data: dict | None = None     # run.json's description of the training data (resolution of in-memory demos)
    weights: str = "raw"         # "ema": the run's moving average of its weights; "raw": the optimizer's own

    @property
    def lora_scale(self) -> float | None:
        return None if self.lora_config is None else self.lora_config.scale

    def variables(self) -> dict:
        return lora_lib.variables(self.params, self.lora, self.lora_scale)


def load_config(path: str, flag: str = "--ckpt") -> CogVLAConfig:
    """The model config of a checkpoint directory, read from its JSON alone (no arrays restored):
    for checks that must fail before anything is loaded or compiled. ``flag``: how the command
    line names the directory, for the errors."""
    path = _checkpoint_dir(path, flag)
    if os.path.exists(os.path.join(path, RUN_FILE)):
        return _run_meta(path)[1].model
    return _params_meta(path)[1]


def _checkpoint_dir(path: str, flag: str = "--ckpt") -> str:
    path = os.path.abspath(path)
    if not os.path.isdir(path):
        raise CheckpointError(f"{flag} {path}: {'a file, not a directory' if os.path.exists(path) else 'no such directory'} (expected a training run directory with "
                              f"{RUN_FILE} or a parameter checkpoint with {PARAMS_FILE})")
    if not (os.path.exists(os.path.join(path, RUN_FILE)) or os.path.exists(os.path.join(path, PARAMS_FILE))):
        raise CheckpointError(f"{flag} {path}: holds neither {RUN_FILE} (a training run) nor {PARAMS_FILE} "
                              f"(a parameter checkpoint); found {sorted(os.listdir(path))[:10]}")
    return path


# which weights of a checkpoint: auto is the moving average where the run kept one (train.ema_decay)
WEIGHTS = ("auto", "ema", "raw")


def load(path: str, step: int | None = None, merge_lora: bool = True, flag: str = "--ckpt",
         weights: str = "auto") -> Loaded:
    """Load a training run directory (its newest checkpoint, or ``step``) or a parameter checkpoint
    (``flag``: how the command line names it, for the errors). ``weights``: ``auto`` (the moving
    average where the checkpoint has one, else the weights), ``ema`` or ``raw``."""
    if weights not in WEIGHTS:
        raise CheckpointError(f"--weights must be one of {WEIGHTS}; got {weights!r}")
    path = _checkpoint_dir(path, flag)
    if os.path.exists(os.path.join(path, RUN_FILE)):
        return _load_run(path, step, merge_lora, weights)
    return _load_params(path, merge_lora, weights)


def _stats(path: str) -> dict:
    p = os.path.join(path, STATS_FILE)
    if not os.path.exists(p):
        raise CheckpointError(f"checkpoint {path}: {STATS_FILE} is missing (actions cannot be unnormalized)")
    try:
        return stats_lib.load(p)
    except DataError as e:     # a damaged statistics file is a damaged checkpoint
        raise CheckpointError(f"checkpoint {path}: {e}") from None


def _tokenizer(path: str, cfg: CogVLAConfig) -> str | None:
    p = os.path.join(path, "tokenizer.model")
    if cfg.tokenizer == "sentencepiece" and not os.path.exists(p):
        raise CheckpointError(f"checkpoint {path}: config '{cfg.name}' uses a SentencePiece tokenizer but "
                              f"tokenizer.model is missing")
    return p if os.path.exists(p) else None


def _run_meta(path: str):
    from train.config import RunConfig

    meta = read_json(os.path.join(path, RUN_FILE), "training run")
    try:
        return meta, RunConfig.from_dict(meta["config"])
    except (ConfigError, KeyError) as e:
        raise CheckpointError(f"training run {path}: {RUN_FILE} holds no valid config ({e})") from None


def _params_meta(path: str):
    meta = read_json(os.path.join(path, PARAMS_FILE), "parameter checkpoint")
    if meta.get("format") != PARAMS_FORMAT:
        raise CheckpointError(f"parameter checkpoint {path}: {PARAMS_FILE} has format {meta.get('format')!r}; "
                              f"expected {PARAMS_FORMAT!r}")
    try:
        return meta, config_from_dict(meta["model"], "model")
    except (ConfigError, KeyError) as e:
        raise CheckpointError(f"parameter checkpoint {path}: no valid model config ({e})") from None


def _load_run(path: str, step: int | None, merge_lora: bool, weights: str = "auto") -> Loaded:
    meta, run = _run_meta(path)
    steps = steps_in(path)
    if not steps:
        raise CheckpointError(f"training run {path}: no finished checkpoint under checkpoints/ yet")
    if step is None:
        step = steps[-1]
    elif step not in steps:
        raise CheckpointError(f"training run {path}: no checkpoint at step {step}; it has {steps}")
    cfg = run.model
    has_ema = os.path.isdir(os.path.join(path, "checkpoints", str(step), "ema"))
    if weights == "ema" and not has_ema:
        raise CheckpointError(f"--weights ema: training run {path} kept no moving average at step {step} "
                              f"(train.ema_decay={run.train.ema_decay}); use --weights raw or auto")
    chosen = "ema" if has_ema and weights != "raw" else "raw"
    trainable = restore_tree(os.path.join(path, "checkpoints", str(step), "params" if chosen == "raw" else "ema"))
    frozen_dir = os.path.join(path, "frozen")
    if not os.path.isdir(frozen_dir) and (meta.get("parameters") or {}).get("frozen"):
        raise CheckpointError(f"training run {path}: frozen/ is missing, but {RUN_FILE} records "
                              f"{meta['parameters']['frozen']:,} frozen parameters (an incomplete run directory)")
    frozen = restore_tree(frozen_dir) if os.path.isdir(frozen_dir) else {}
    params = lora_lib.combine(frozen, trainable["params"])
    lora = trainable.get("lora")
    lora_cfg = run.train.lora if lora is not None else None
    if lora is not None and merge_lora:
        params, lora = lora_lib.merge(params, lora, lora_cfg.scale), None
    return Loaded(config=cfg, params=params, lora=lora, lora_config=lora_cfg, statistics=_stats(path),
                  tokenizer_path=_tokenizer(path, cfg), step=step, source="run", path=path,
                  augment_crop=bool(run.train.augment), data=meta.get("data"), weights=chosen)


def _load_params(path: str, merge_lora: bool, weights: str = "auto") -> Loaded:
    from train.config import LoRAConfig

    meta, cfg = _params_meta(path)
    stored = meta.get("weights", "raw")     # checkpoints from before the moving average hold raw weights
    if weights != "auto" and weights != stored:
        raise CheckpointError(f"--weights {weights}: parameter checkpoint {path} holds one set of weights, the "
                              f"{'moving average' if stored == 'ema' else 'raw weights'} ({stored!r}); export the "
                              f"training run again with --weights {weights}, or pass --weights auto")
    # a checkpoint converted from a pretrained model (cogvla convert --from openvla) may have no
    # statistics: it is a starting point for training, which computes its own
    statistics = {} if meta.get("statistics") is False else _stats(path)
    # parameters stored rounded (cogvla export --dtype bfloat16) compute as the config says
    params = cast_floats(restore_tree(os.path.join(path, "params")), cfg.param_dtype)
    lora, lora_cfg = None, None
    if meta.get("lora"):
        lora = cast_floats(restore_tree(os.path.join(path, "lora")), cfg.param_dtype)
        try:
            lora_cfg = LoRAConfig(rank=int(meta["lora"]["rank"]), alpha=float(meta["lora"]["alpha"]))
        except (ConfigError, KeyError, TypeError, ValueError) as e:
            raise CheckpointError(f"parameter checkpoint {path}: {PARAMS_FILE} 'lora' must be {{rank, alpha}} ({e})") from None
        if merge_lora:
            params, lora = lora_lib.merge(params, lora, lora_cfg.scale), None
    return Loaded(config=cfg, params=params, lora=lora, lora_config=lora_cfg, statistics=statistics,
                  tokenizer_path=_tokenizer(path, cfg), step=meta.get("step"), source="params", path=path,
                  augment_crop=bool(meta.get("augment_crop", False)), data=meta.get("data"), weights=stored)


def check_params(params, cfg: CogVLAConfig, where: str) -> None:
    """Raise CheckpointError unless ``params`` has exactly the tree and shapes of ``cfg``'s model."""
    from flax import traverse_util

    from cogvla_jax.models import param_shapes

    want = {k: tuple(v.shape) for k, v in traverse_util.flatten_dict(param_shapes(cfg)).items()}
    got = {k: tuple(np.shape(v)) for k, v in traverse_util.flatten_dict(params).items()}
    missing = sorted("/".join(k) for k in set(want) - set(got))
    extra = sorted("/".join(k) for k in set(got) - set(want))
    bad = sorted(f"{'/'.join(k)}: {got[k]} vs {want[k]}" for k in set(want) & set(got) if got[k] != want[k])
    if missing or extra or bad:
        raise CheckpointError(f"{where}: the parameters do not fit config '{cfg.name}': "
                              + "; ".join(f"{n} {v[:5]}{' ...' if len(v) > 5 else ''}" for n, v in
                                          (("missing", missing), ("unexpected", extra), ("shape mismatch", bad)) if v))


# ----------------------------------------------------------------------------- export

def write_params_checkpoint(out: str, cfg: CogVLAConfig, params, statistics: dict, *, lora=None,
                            lora_cfg=None, tokenizer_path: str | None = None, step: int | None = None,
                            source: str = "", augment_crop: bool = False, data: dict | None = None,
                            overwrite: bool = False, extra_json: dict[str, dict] | None = None,
                            weights: str = "raw") -> str:
    """Write a parameter checkpoint at ``out``: built in a temporary directory beside it, then renamed.
    Empty ``statistics`` (a pretrained model's import) is recorded as such instead of a file;
    ``extra_json`` ({file name: object}) adds JSON files (the converter's mapping report)."""
    out = os.path.abspath(out)
    if os.path.exists(out) and not overwrite:
        raise CheckpointError(f"--out {out} exists; pass --overwrite to replace it")
    parent = os.path.dirname(out)
    os.makedirs(parent, exist_ok=True)
    tmp = tempfile.mkdtemp(prefix=f".{os.path.basename(out)}.tmp-", dir=parent)
    try:
        save_tree(os.path.join(tmp, "params"), params)
        if lora is not None:
            save_tree(os.path.join(tmp, "lora"), lora)
        if statistics:
            stats_lib.save(os.path.join(tmp, STATS_FILE), statistics)
        if tokenizer_path:
            shutil.copy(tokenizer_path, os.path.join(tmp, "tokenizer.model"))
        for name, obj in (extra_json or {}).items():
            write_json_atomic(os.path.join(tmp, name), obj)
        write_json_atomic(os.path.join(tmp, PARAMS_FILE), {
            "format": PARAMS_FORMAT, "version": 1, "model": to_dict(cfg),
            "lora": None if lora is None else {"rank": lora_cfg.rank, "alpha": lora_cfg.alpha},
            "step": step, "source": source, "augment_crop": augment_crop, "data": data,
            "statistics": bool(statistics), "weights": weights})
        if os.path.exists(out):
            shutil.rmtree(out)
        os.replace(tmp, out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return out


STORE_DTYPES = ("float32", "bfloat16")


def cast_floats(tree, dtype: str):
    """``tree`` with every floating-point leaf cast to ``dtype`` (integer leaves untouched)."""
    import jax
    import jax.numpy as jnp

    dt = jnp.dtype(dtype)
    return jax.tree.map(lambda x: np.asarray(x).astype(dt) if jnp.issubdtype(np.asarray(x).dtype, jnp.floating) else x, tree)


def export(ckpt: str, out: str, merge_lora: bool, step: int | None = None, overwrite: bool = False,
           dtype: str | None = None, weights: str = "auto") -> str:
    """``cogvla export``: a training run's checkpoint as a parameter checkpoint. ``dtype``
    ("bfloat16"): store the parameters rounded to it (half the bytes, for shipping); loading casts
    them back to the config's param_dtype. ``weights``: which weights (``load``); checkpoint.json
    records the choice."""
    if dtype is not None and dtype not in STORE_DTYPES:
        raise CheckpointError(f"--dtype must be one of {STORE_DTYPES}; got {dtype!r}")
    if os.path.exists(out) and not overwrite:     # before loading anything
        raise CheckpointError(f"--out {os.path.abspath(out)} exists; pass --overwrite to replace it")
    ld = load(ckpt, step=step, merge_lora=merge_lora, weights=weights)
    params, lora = ld.params, ld.lora
    if dtype is not None:
        params = cast_floats(params, dtype)
        lora = None if lora is None else cast_floats(lora, dtype)
    return write_params_checkpoint(out, ld.config, params, ld.statistics, lora=lora, lora_cfg=ld.lora_config,
                                   tokenizer_path=ld.tokenizer_path, step=ld.step, source=ld.path,
                                   augment_crop=ld.augment_crop, data=ld.data, overwrite=overwrite,
                                   weights=ld.weights)
