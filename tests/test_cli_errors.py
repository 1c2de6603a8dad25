"""A table-driven fuzz test of the ``cogvla`` command line (issue 26): every subcommand with missing,
malformed and out-of-range arguments, and every file the CLI reads, damaged (truncated, emptied,
random bytes, the wrong JSON, a missing member).

Every case asserts (``check_case``):
  * exit code 2;
  * no ``Traceback`` in stderr, and no exception escaping ``cli.main``;
  * stderr's error is one line (``error_line``, the one rule for what counts);
  * nothing the user had changed: every existing path named on the command line (and every
    output directory that existed) hashes the same after the call, and a fresh ``--out`` is not
    created by a failed call.

The cases run in-process (``cli.main(argv)``): a subprocess would pay JAX's import each time. A bad
input must be refused before anything heavy runs; ``heavy_work_refused`` turns the expensive entry
points (building an environment, initializing or compiling a model, rolling out, binding a server,
writing a checkpoint, a benchmark) into a failure naming what the bad input reached. The damaged
files are made once per session (``files``) from one tiny LoRA run of one step.
"""

from __future__ import annotations

import hashlib
import json
import os
import re
import shutil
import traceback

import numpy as np
import pytest

import cli

# ----------------------------------------------------------------------------- the one-line rule

# argparse's usage block: a first line "usage: ..." and the indented lines that continue it
_USAGE_CONTINUATION = re.compile(r"^\s+\S")
# the CLI's form of an error: "cogvla <command>[ <subcommand>]: <message>" (argparse's own:
# "cogvla <command>: error: <message>")
_ERROR_FORM = re.compile(r"^cogvla(?: [a-z][\w-]*){0,2}(?: --sim libero)?: \S")


def error_line(stderr: str) -> str:
    """The one error line of a failed command's stderr; AssertionError unless there is exactly one.

    The rule: no "Traceback" anywhere. Blank lines do not count. A usage block that argparse prints
    first (the line starting "usage:" and the indented lines continuing it) does not count.
    Every other line counts, and there must be exactly one, of the form "cogvla[ <cmd>...]: <text>"."""
    assert "Traceback" not in stderr, f"a traceback on stderr:\n{stderr}"
    lines = [ln for ln in stderr.splitlines() if ln.strip()]
    if lines and lines[0].startswith("usage:"):
        lines = lines[1:]
        while lines and _USAGE_CONTINUATION.match(lines[0]):
            lines = lines[1:]
    assert len(lines) == 1, f"expected one error line, got {len(lines)}:\n{stderr}"
    assert _ERROR_FORM.match(lines[0]), f"the error line is not of the form 'cogvla <cmd>: ...': {lines[0]!r}"
    return lines[0]


@pytest.mark.parametrize("stderr, ok", [
    ("cogvla train: --steps: expected a positive int\n", True),
    ("usage: cogvla train [-h] --config CONFIG\n              [--data DATA]\ncogvla train: error: argument --steps: x\n", True),
    ("cogvla eval: one\ncogvla eval: two\n", False),                      # two lines
    ("Traceback (most recent call last):\n  File ...\nValueError: x\n", False),
    ("cogvla eval: x\nTraceback (most recent call last):\n", False),
    ("usage: cogvla eval [-h]\n", False),                                 # a usage block and no error line
    ("ValueError: bad\n", False),                                         # not the CLI's form
    ("", False),
])
def test_error_line_rule(stderr, ok):
    if ok:
        assert error_line(stderr).startswith("cogvla ")
    else:
        with pytest.raises(AssertionError):
            error_line(stderr)


# ----------------------------------------------------------------------------- heavy work is refused

class HeavyWork(BaseException):
    """Raised where a bad input reached real work (BaseException: no handler of the CLI's catches it)."""


def _refuse(what):
    def f(*a, **k):
        raise HeavyWork(what)
    return f


@pytest.fixture
def heavy_work_refused(monkeypatch, files):       # after the session's files are made (they train and export)
    import subprocess

    import bench.model
    import bench.sim
    import cogvla_jax.info
    import cogvla_jax.models
    import envs.demos
    import envs.env
    import eval.libero
    import eval.rollout
    import eval.serve
    import train.checkpoint
    import train.trainer

    refuse = [(envs.env.Env, "__init__", "built an environment"),
              (envs.demos, "collect_demos", "rolled out the experts"),
              (cogvla_jax.models, "init_params", "initialized a model"),
              (train.trainer, "jit_train_step", "compiled a train step"),
              (eval.rollout, "run_episodes", "ran episodes"),
              (eval.serve.PolicyServer, "warmup", "compiled the server's policy"),
              (eval.serve.PolicyServer, "serve_forever", "started serving"),
              (bench.sim, "run_all", "ran the sim benchmark"),
              (bench.model, "run", "ran the model benchmark"),
              (bench.model, "count_flops", "compiled for a FLOP count"),
              (bench.model, "train_plan", "compiled a train plan"),
              (bench.sim, "emit", "wrote a benchmark result"),
              (bench.model, "emit", "wrote a benchmark result"),
              (cogvla_jax.info, "run_forward", "ran a forward"),
              (cogvla_jax.info, "xla_flops", "compiled for XLA's FLOP count"),
              (train.checkpoint, "write_params_checkpoint", "wrote a parameter checkpoint"),
              (eval.libero.LiberoPool, "__init__", "started LIBERO workers")]
    for obj, name, what in refuse:
        monkeypatch.setattr(obj, name, _refuse(what))
    popen = subprocess.Popen

    def guarded_popen(args, *a, **k):
        if "eval.multi" in [str(x) for x in (args if isinstance(args, (list, tuple)) else [args])]:
            raise HeavyWork("started evaluation shards")
        return popen(args, *a, **k)

    monkeypatch.setattr(subprocess, "Popen", guarded_popen)


# ----------------------------------------------------------------------------- the files, once a session

LORA_SETS = {"train.mode": "lora", "train.lora.rank": "2", "train.steps": "1", "train.batch_size": "2",
             "train.ckpt_every": "1", "train.keep": "1", "train.optim.warmup_steps": "1", "train.augment": "false",
             "train.async_checkpoints": "false"}
LORA_ARGS = sum((["--set", f"{k}={v}"] for k, v in LORA_SETS.items()), [])


def _truncate(p):
    with open(p, "r+b") as f:
        f.truncate(os.path.getsize(p) // 2)


def _empty(p):
    open(p, "wb").close()


def _garble(p):
    n = max(os.path.getsize(p), 64)
    with open(p, "wb") as f:
        f.write(np.random.default_rng(n).integers(0, 256, n, dtype=np.uint8).tobytes())


def _remove(p):
    shutil.rmtree(p) if os.path.isdir(p) else os.remove(p)


def _text(t):
    return lambda p: open(p, "w").write(t)


def _json_edit(fn):
    def edit(p):
        with open(p) as f:
            obj = json.load(f)
        fn(obj)
        with open(p, "w") as f:
            json.dump(obj, f)     # allow_nan: NaN is written as the JSON extension NaN, as json.dump does
    return edit


def _arrays(d):
    """The array files of an orbax tree (OCDBT data files, under a d/ directory)."""
    out = sorted(os.path.join(r, f) for r, _, fs in os.walk(d) for f in fs
                 if os.path.basename(r) == "d" and os.path.getsize(os.path.join(r, f)) > 64)
    assert out, f"no array files under {d}"
    return out


def _each_array(fn):
    return lambda d: [fn(a) for a in _arrays(d)]


def _set_nested(path, value):
    def f(obj):
        *head, last = path
        for k in head:
            obj = obj[k]
        obj[last] = value
    return f


def _del_key(*path):
    def f(obj):
        *head, last = path
        for k in head:
            obj = obj[k]
        del obj[last]
    return f


def _header_too_large(p):
    data = open(p, "rb").read()
    open(p, "wb").write((1 << 40).to_bytes(8, "little") + data[8:])


def _metrics_lines(lines):
    return _text("".join(json.dumps(x) + "\n" for x in lines))


# name -> (base, path inside it ("" for the base itself), damage)
DAMAGES = {
    # a training run directory (cogvla train): eval, export, serve, train --resume, plot-train
    "run-json-truncated": ("run", "run.json", _truncate),
    "run-json-empty": ("run", "run.json", _empty),
    "run-json-random": ("run", "run.json", _garble),
    "run-json-list": ("run", "run.json", _text("[1, 2]")),
    "run-json-no-config": ("run", "run.json", _json_edit(_del_key("config"))),
    "run-json-nan-field": ("run", "run.json", _json_edit(_set_nested(("config", "model", "llm", "rope_theta"), float("nan")))),
    "run-json-bad-width": ("run", "run.json", _json_edit(_set_nested(("config", "model", "llm", "width"), -64))),
    "run-no-checkpoints": ("run", "checkpoints", _remove),
    "run-step-arrays-truncated": ("run", "checkpoints/1/params", _each_array(_truncate)),
    "run-step-arrays-deleted": ("run", "checkpoints/1/params", _each_array(_remove)),
    "run-step-arrays-random": ("run", "checkpoints/1/params", _each_array(_garble)),
    "run-step-manifest-truncated": ("run", "checkpoints/1/params/manifest.ocdbt", _truncate),
    "run-step-no-params": ("run", "checkpoints/1/params", _remove),
    "run-step-opt-arrays-truncated": ("run", "checkpoints/1/opt", _each_array(_truncate)),
    "run-step-loader-random": ("run", "checkpoints/1/loader/metadata", _garble),
    "run-frozen-missing": ("run", "frozen", _remove),
    "run-frozen-manifest-truncated": ("run", "frozen/manifest.ocdbt", _truncate),
    "run-frozen-arrays-random": ("run", "frozen", _each_array(_garble)),
    "run-stats-truncated": ("run", "dataset_statistics.json", _truncate),
    "run-stats-missing": ("run", "dataset_statistics.json", _remove),
    "run-stats-random": ("run", "dataset_statistics.json", _garble),
    "run-stats-no-action": ("run", "dataset_statistics.json",
                            _json_edit(lambda o: [e.pop("action") for e in o.values()])),
    "run-metrics-empty": ("run", "metrics.jsonl", _empty),
    "run-metrics-random": ("run", "metrics.jsonl", _garble),
    "run-metrics-not-objects": ("run", "metrics.jsonl", _metrics_lines([[1, 2], [3, 4]])),
    "run-metrics-no-loss": ("run", "metrics.jsonl", _metrics_lines([{"step": 1, "lr": 0.1}])),
    "run-metrics-loss-text": ("run", "metrics.jsonl", _metrics_lines([{"step": 1, "loss": "low"}])),
    "run-metrics-first-line-cut": ("run", "metrics.jsonl", _text('{"step": 1, "lo')),
    "run-json-truncated-for-plot": ("run", "run.json", _truncate),
    # a parameter checkpoint (cogvla export): eval, serve, train.init
    "params-json-truncated": ("params", "checkpoint.json", _truncate),
    "params-json-empty": ("params", "checkpoint.json", _empty),
    "params-json-random": ("params", "checkpoint.json", _garble),
    "params-json-list": ("params", "checkpoint.json", _text("[]")),
    "params-json-other-format": ("params", "checkpoint.json", _json_edit(_set_nested(("format",), "npz"))),
    "params-json-no-model": ("params", "checkpoint.json", _json_edit(_del_key("model"))),
    "params-json-bad-model": ("params", "checkpoint.json", _json_edit(_set_nested(("model", "llm", "num_heads"), 3))),
    "params-json-inf-field": ("params", "checkpoint.json", _json_edit(_set_nested(("model", "lfp", "floor"), float("inf")))),
    "params-arrays-truncated": ("params", "params", _each_array(_truncate)),
    "params-arrays-random": ("params", "params", _each_array(_garble)),
    "params-arrays-deleted": ("params", "params", _each_array(_remove)),
    "params-manifest-truncated": ("params", "params/manifest.ocdbt", _truncate),
    "params-manifest-random": ("params", "params/manifest.ocdbt", _garble),
    "params-missing": ("params", "params", _remove),
    "params-stats-missing": ("params", "dataset_statistics.json", _remove),
    # an RLDS dataset (cogvla demos' format): data inspect, train --data
    "data-info-truncated": ("data", "1.0.0/dataset_info.json", _truncate),
    "data-info-empty": ("data", "1.0.0/dataset_info.json", _empty),
    "data-info-random": ("data", "1.0.0/dataset_info.json", _garble),
    "data-info-list": ("data", "1.0.0/dataset_info.json", _text("[]")),
    "data-info-no-splits": ("data", "1.0.0/dataset_info.json", _json_edit(_del_key("splits"))),
    "data-features-truncated": ("data", "1.0.0/features.json", _truncate),
    "data-features-empty": ("data", "1.0.0/features.json", _empty),
    "data-features-random": ("data", "1.0.0/features.json", _garble),
    "data-features-missing": ("data", "1.0.0/features.json", _remove),
    "data-shard-truncated": ("data", "1.0.0", lambda d: [_truncate(os.path.join(d, f)) for f in os.listdir(d) if ".tfrecord" in f]),
    "data-shard-random": ("data", "1.0.0", lambda d: [_garble(os.path.join(d, f)) for f in os.listdir(d) if ".tfrecord" in f]),
    "data-shard-missing": ("data", "1.0.0", lambda d: [_remove(os.path.join(d, f)) for f in os.listdir(d) if ".tfrecord" in f]),
    "data-stats-truncated": ("data", "1.0.0/dataset_statistics.json", _truncate),
    "data-stats-random": ("data", "1.0.0/dataset_statistics.json", _garble),
    # a converter source (model.safetensors, config.json): convert
    "src-st-truncated": ("src", "model.safetensors", _truncate),
    "src-st-empty": ("src", "model.safetensors", _empty),
    "src-st-random": ("src", "model.safetensors", _garble),
    "src-st-header-too-large": ("src", "model.safetensors", _header_too_large),
    "src-config-truncated": ("src", "config.json", _truncate),
    "src-config-empty": ("src", "config.json", _empty),
    "src-config-random": ("src", "config.json", _garble),
    "src-config-list": ("src", "config.json", _text("[]")),
}


@pytest.fixture(scope="session")
def files(tmp_path_factory) -> dict[str, str]:
    """name -> path: the good run, parameter checkpoint, dataset and converter source, each damage
    of DAMAGES applied to a copy, and a few plain things (a file, an empty directory)."""
    from safetensors.numpy import save_file

    from train import checkpoint as ck
    from train import config as tc
    from train import trainer
    from train.data import rlds
    from train.selfcheck import synthetic_episodes, write_synthetic_rlds

    root = tmp_path_factory.mktemp("cli-errors")
    good = root / "good"
    good.mkdir()
    paths = {"root": str(root)}
    paths["run"] = str(good / "run")
    trainer.train(tc.get("tiny", LORA_SETS), synthetic_episodes("synthetic", 2, 10, 56), paths["run"], progress=False,
                  log=lambda m: None)
    paths["params"] = ck.export(paths["run"], str(good / "params"), merge_lora=True)
    paths["data"] = os.path.dirname(write_synthetic_rlds(str(good / "synthetic"), 2, 10, 24))
    rlds.open_dataset(paths["data"])          # writes the statistics cache beside the data, once, here
    src = good / "src"
    src.mkdir()
    save_file({"language_model.lm_head.weight": np.zeros((16, 8), np.float32)}, str(src / "model.safetensors"))
    (src / "config.json").write_text(json.dumps({"text_config": {"num_attention_heads": 32}}))
    paths["src"] = str(src)
    for name, (base, rel, damage) in DAMAGES.items():
        d = str(root / name)
        shutil.copytree(paths[base], d)
        target = os.path.join(d, rel) if rel else d
        assert os.path.exists(target), (name, target)
        damage(target)
        paths[name] = d
    (root / "a-file.txt").write_text("not a directory\n")
    paths["a-file"] = str(root / "a-file.txt")
    (root / "empty-dir").mkdir()
    paths["empty-dir"] = str(root / "empty-dir")
    return paths


# ----------------------------------------------------------------------------- the cases

def C(id_, argv, needle, marks=()):
    """One case: ``argv`` with {name} for a path of ``files`` or of the case's own directory
    ({new}: a path that does not exist; {outdir}: an existing directory holding a file; {file}: an
    existing file); ``needle``: what the one error line must contain (the field or file it names)."""
    return pytest.param(argv, needle, id=id_, marks=marks)


RUN = LORA_ARGS            # train --resume must name the run's own config to reach its checkpoint

CASES = [
    # ---- the top level
    C("top-no-command", [], "the following arguments are required"),
    C("top-unknown-command", ["fly"], "invalid choice: 'fly'"),
    # ---- info
    C("info-no-config", ["info"], "--config"),
    C("info-unknown-config", ["info", "--config", "tiny-nope"], "unknown config name 'tiny-nope'"),
    C("info-unknown-flag", ["info", "--config", "tiny", "--fast"], "unrecognized arguments: --fast"),
    C("info-set-no-equals", ["info", "--config", "tiny", "--set", "lfp.eta"], "--set expects key.path=value"),
    C("info-set-empty-key", ["info", "--config", "tiny", "--set", "=0.3"], "unknown config field"),
    C("info-set-unknown-key", ["info", "--config", "tiny", "--set", "lfp.etaa=0.3"], "unknown config field 'lfp.etaa'"),
    C("info-set-section", ["info", "--config", "tiny", "--set", "lfp=0.3"], "'lfp' is a section"),
    C("info-set-below-a-leaf", ["info", "--config", "tiny", "--set", "remat.on=1"], "has no sub-fields"),
    C("info-set-eta-nan", ["info", "--config", "tiny", "--set", "lfp.eta=nan"], "finite"),
    C("info-set-eta-inf", ["info", "--config", "tiny", "--set", "lfp.eta=inf"], "lfp.eta"),
    C("info-set-eta-too-large", ["info", "--config", "tiny", "--set", "lfp.eta=2"], "lfp.eta"),
    C("info-set-eta-not-a-number", ["info", "--config", "tiny", "--set", "lfp.eta=half"], "lfp.eta"),
    C("info-set-mean-nan", ["info", "--config", "tiny", "--set", "dino.mean=nan,0.5,0.5"], "dino.mean"),
    C("info-set-mean-two-values", ["info", "--config", "tiny", "--set", "dino.mean=0.5,0.5"], "mean"),
    C("info-set-negative-width", ["info", "--config", "tiny", "--set", "llm.width=-64"], "llm.width"),
    C("info-set-zero-depth", ["info", "--config", "tiny", "--set", "llm.depth=0"], "llm.depth"),
    C("info-set-width-float", ["info", "--config", "tiny", "--set", "llm.width=64.5"], "llm.width"),
    C("info-set-heads-not-a-divisor", ["info", "--config", "tiny", "--set", "llm.num_heads=3"], "llm.num_heads"),
    C("info-set-odd-head-dim", ["info", "--config", "tiny", "--set", "llm.num_heads=64"], "llm.num_heads"),
    C("info-set-image-size-not-multiple", ["info", "--config", "tiny", "--set", "image_size=50"], "image_size"),
    C("info-set-zero-images", ["info", "--config", "tiny", "--set", "num_images=0"], "num_images"),
    C("info-set-bad-bool", ["info", "--config", "tiny", "--set", "remat=maybe"], "remat"),
    C("info-set-bad-dtype", ["info", "--config", "tiny", "--set", "dtype=float64"], "dtype"),
    C("info-set-floor-above-threshold", ["info", "--config", "tiny", "--set", "lfp.floor=0.9"], "lfp.floor"),
    C("info-set-negative-agg-tokens", ["info", "--config", "tiny", "--set", "efa.num_agg_tokens=-4"], "efa.num_agg_tokens"),
    C("info-set-chunk-zero", ["info", "--config", "tiny", "--set", "action.chunk=0"], "action.chunk"),
    # ---- configs, tasks
    C("configs-extra-argument", ["configs", "tiny"], "unrecognized arguments: tiny"),
    C("tasks-unknown-suite", ["tasks", "--suite", "kitchen"], "--suite expects one of"),
    C("tasks-empty-suite", ["tasks", "--suite", ""], "--suite expects one of"),
    # ---- experts
    C("experts-no-suite", ["experts"], "--suite"),
    C("experts-unknown-suite", ["experts", "--suite", "kitchen"], "--suite expects one of"),
    C("experts-zero-episodes", ["experts", "--suite", "spatial", "--episodes-per-task", "0"], "--episodes-per-task"),
    C("experts-too-many-episodes", ["experts", "--suite", "spatial", "--episodes-per-task", "51"], "--episodes-per-task"),
    C("experts-episodes-not-int", ["experts", "--suite", "spatial", "--episodes-per-task", "many"], "--episodes-per-task"),
    C("experts-zero-batch", ["experts", "--suite", "spatial", "--batch-size", "0"], "--batch-size"),
    C("experts-negative-batch", ["experts", "--suite", "spatial", "--batch-size", "-8"], "--batch-size"),
    C("experts-task-out-of-range", ["experts", "--suite", "spatial", "--tasks", "0,10"], "--tasks expects indices in 0..9"),
    C("experts-tasks-not-ints", ["experts", "--suite", "spatial", "--tasks", "0,x"], "--tasks expects"),
    C("experts-tasks-with-all", ["experts", "--suite", "all", "--tasks", "1"], "--tasks needs one --suite"),
    C("experts-unknown-physics", ["experts", "--suite", "spatial", "--physics", "gpu"], "--physics"),
    C("experts-out-is-a-directory", ["experts", "--suite", "spatial", "--out", "{outdir}"], "--out"),
    C("experts-libero-physics", ["experts", "--sim", "libero", "--suite", "spatial", "--physics", "jax"], "--physics: MJX-only"),
    C("experts-libero-batch", ["experts", "--sim", "libero", "--suite", "spatial", "--batch-size", "8"], "--batch-size: MJX-only"),
    C("experts-libero-zero-workers", ["experts", "--sim", "libero", "--suite", "spatial", "--workers", "0"], "--workers"),
    C("experts-libero-too-many-episodes", ["experts", "--sim", "libero", "--suite", "spatial", "--episodes-per-task", "51"],
      "--episodes-per-task: expected an int in 1..50"),
    C("experts-libero-tasks-with-all", ["experts", "--sim", "libero", "--suite", "all", "--tasks", "1"], "--tasks needs one --suite"),
    C("experts-libero-unknown-sim", ["experts", "--sim", "robosuite", "--suite", "spatial"], "--sim"),
    # ---- ladder
    C("ladder-unknown-rung", ["ladder", "vision", "--suite", "spatial"], "the rungs are 'replay' and 'state'"),
    C("ladder-unknown-suite", ["ladder", "replay", "--suite", "kitchen"], "--suite expects one of"),
    C("ladder-replay-zero-episodes", ["ladder", "replay", "--suite", "spatial", "--episodes-per-task", "0"], "--episodes-per-task"),
    C("ladder-state-with-seed", ["ladder", "state", "--suite", "spatial", "--seed", "3", "--run-dir", "{new}"], "no --seed"),
    C("ladder-state-zero-steps", ["ladder", "state", "--suite", "spatial", "--steps", "0", "--run-dir", "{new}"], "train.steps"),
    C("ladder-state-unknown-set", ["ladder", "state", "--suite", "spatial", "--set", "hiden=64", "--run-dir", "{new}"], "hiden"),
    C("ladder-state-zero-eval-episodes", ["ladder", "state", "--suite", "spatial", "--eval-episodes-per-task", "0",
                                          "--run-dir", "{new}"], "--eval-episodes-per-task"),
    C("ladder-out-is-a-directory", ["ladder", "replay", "--suite", "spatial", "--out", "{outdir}"], "--out"),
    # ---- bench
    C("bench-unknown-benchmark", ["bench", "disk"], "expected 'sim' or 'model'"),
    C("bench-sim-zero-nenv", ["bench", "sim", "--nenv", "0,64"], "--nenv expects positive ints"),
    C("bench-sim-unknown-physics", ["bench", "sim", "--physics", "gpu"], "--physics expects"),
    C("bench-sim-unknown-suite", ["bench", "sim", "--suite", "kitchen", "--out", "{new}"], "--suite"),
    C("bench-sim-libero-mjx-jax", ["bench", "sim", "--suite", "libero-spatial", "--physics", "jax", "--out", "{new}"],
      "MJX-LIBERO runs on warp only"),
    C("bench-sim-bundle-without-libero-suite", ["bench", "sim", "--suite", "spatial", "--scene-bundle", "{file}",
                                                "--out", "{new}"], "--scene-bundle: only with --suite libero-spatial"),
    C("bench-sim-missing-bundle", ["bench", "sim", "--suite", "libero-spatial", "--scene-bundle", "{new}", "--out", "{new}"],
      "--scene-bundle: expected a bundle file"),
    C("bench-sim-zero-steps", ["bench", "sim", "--steps", "0", "--out", "{new}"], "--steps"),
    C("bench-sim-buffer-states-without-libero", ["bench", "sim", "--buffer-states", "3", "--out", "{new}"],
      "--buffer-states: expected an int >= 0, with --suite libero-"),
    C("bench-sim-bad-buffers", ["bench", "sim", "--suite", "libero-spatial", "--buffers", "320", "--out", "{new}"],
      "--buffers: expected two positive ints"),
    C("bench-sim-buffers-without-libero", ["bench", "sim", "--buffers", "320,1024", "--out", "{new}"],
      "--buffers: only with --suite"),
    C("bench-sim-zero-resolution", ["bench", "sim", "--resolution", "0", "--out", "{new}"], "--resolution"),
    C("bench-sim-zero-render-every", ["bench", "sim", "--render-every", "0", "--out", "{new}"], "--render-every"),
    C("bench-model-unknown-variant", ["bench", "model", "--variants", "tiny-nope", "--out", "{new}"], "tiny-nope"),
    C("bench-model-zero-iters", ["bench", "model", "--iters", "0", "--out", "{new}"], "--iters"),
    C("bench-model-bad-batches", ["bench", "model", "--batches", "1,x", "--out", "{new}"], "--batches"),
    C("bench-model-set-no-equals", ["bench", "model", "--set", "remat", "--out", "{new}"], "KEY=VALUE"),
    C("bench-model-unknown-set", ["bench", "model", "--variants", "tiny", "--set", "lfp.etaa=1", "--out", "{new}"], "lfp.etaa"),
    C("bench-model-negative-budget", ["bench", "model", "--budget-s", "-1", "--out", "{new}"], "--budget-s"),
    C("bench-model-nan-budget", ["bench", "model", "--budget-s", "nan", "--out", "{new}"], "--budget-s"),
    C("bench-model-fill-flops-missing", ["bench", "model", "--fill-flops", "{new}"], "--fill-flops"),
    C("bench-model-fill-flops-truncated", ["bench", "model", "--fill-flops", "{run-json-truncated}/run.json"], "run.json"),
    # ---- render
    C("render-no-suite", ["render"], "--suite"),
    C("render-unknown-suite", ["render", "--suite", "kitchen", "--out", "{new}"], "unknown suite 'kitchen'"),
    C("render-task-out-of-range", ["render", "--suite", "spatial", "--task", "10", "--out", "{new}"], "--task"),
    C("render-negative-task", ["render", "--suite", "spatial", "--task", "-1", "--out", "{new}"], "--task"),
    C("render-init-out-of-range", ["render", "--suite", "spatial", "--init", "100000", "--out", "{new}"], "--init"),
    C("render-zero-resolution", ["render", "--suite", "spatial", "--resolution", "0", "--out", "{new}"], "resolution"),
    C("render-resolution-not-int", ["render", "--suite", "spatial", "--resolution", "big"], "--resolution"),
    C("render-out-is-a-directory", ["render", "--suite", "spatial", "--out", "{outdir}"], "--out"),
    C("render-out-under-a-file", ["render", "--suite", "spatial", "--out", "{file}/frames.png"], "--out"),
    # ---- demos
    C("demos-no-out", ["demos", "--suite", "spatial"], "--out"),
    C("demos-unknown-suite", ["demos", "--suite", "kitchen", "--out", "{new}"], "--suite expects one of"),
    C("demos-zero-episodes", ["demos", "--suite", "spatial", "--episodes-per-task", "0", "--out", "{new}"], "--episodes-per-task"),
    C("demos-zero-resolution", ["demos", "--suite", "spatial", "--resolution", "0", "--out", "{new}"], "resolution"),
    C("demos-zero-batch", ["demos", "--suite", "spatial", "--batch-size", "0", "--out", "{new}"], "--batch-size"),
    C("demos-bad-name", ["demos", "--suite", "spatial", "--name", "My-Data", "--out", "{new}"], "My-Data"),
    C("demos-out-exists", ["demos", "--suite", "spatial", "--out", "{outdir}"], "--overwrite"),
    C("demos-out-is-a-file", ["demos", "--suite", "spatial", "--out", "{file}"], "--overwrite"),
    C("demos-bad-split", ["demos", "--suite", "spatial", "--split", "test", "--out", "{new}"], "--split"),
    C("demos-libero-eval-split", ["demos", "--sim", "libero", "--suite", "spatial", "--split", "eval", "--out", "{new}"],
      "--split eval: LIBERO's 50 init states"),
    C("demos-libero-seed", ["demos", "--sim", "libero", "--suite", "spatial", "--seed", "3", "--out", "{new}"], "--seed: MJX-only"),
    C("demos-libero-zero-workers", ["demos", "--sim", "libero", "--suite", "spatial", "--workers", "0", "--out", "{new}"], "--workers"),
    C("demos-libero-out-exists", ["demos", "--sim", "libero", "--suite", "spatial", "--out", "{outdir}"], "--overwrite"),
    # ---- data inspect
    C("data-unknown-subcommand", ["data", "list", "{data}"], "the subcommand is 'inspect'"),
    C("data-no-path", ["data", "inspect"], "path"),
    C("data-missing-dir", ["data", "inspect", "{new}"], "not found"),
    C("data-a-file", ["data", "inspect", "{a-file}"], "a-file.txt is a file"),
    C("data-empty-dir", ["data", "inspect", "{empty-dir}"], "no dataset_info.json"),
    C("data-unknown-name-in-data-dir", ["data", "inspect", "nope", "--data-dir", "{root}/good"], "'nope' not found"),
    C("data-info-truncated", ["data", "inspect", "{data-info-truncated}"], "dataset_info.json"),
    C("data-info-empty", ["data", "inspect", "{data-info-empty}"], "dataset_info.json"),
    C("data-info-random", ["data", "inspect", "{data-info-random}"], "dataset_info.json"),
    C("data-info-list", ["data", "inspect", "{data-info-list}"], "dataset_info.json"),
    C("data-info-no-splits", ["data", "inspect", "{data-info-no-splits}"], "split"),
    C("data-features-truncated", ["data", "inspect", "{data-features-truncated}"], "features.json"),
    C("data-features-empty", ["data", "inspect", "{data-features-empty}"], "features.json"),
    C("data-features-random", ["data", "inspect", "{data-features-random}"], "features.json"),
    C("data-features-missing", ["data", "inspect", "{data-features-missing}"], "features.json"),
    C("data-shard-truncated", ["data", "inspect", "{data-shard-truncated}"], "shard"),
    C("data-shard-random", ["data", "inspect", "{data-shard-random}"], "shard"),
    C("data-shard-missing", ["data", "inspect", "{data-shard-missing}"], "missing"),
    C("data-stats-truncated", ["data", "inspect", "{data-stats-truncated}"], "dataset_statistics.json"),
    C("data-stats-random", ["data", "inspect", "{data-stats-random}"], "dataset_statistics.json"),
    # ---- train
    C("train-no-config", ["train", "--in-memory", "spatial"], "--config"),
    C("train-unknown-config", ["train", "--config", "tiny-nope", "--in-memory", "spatial", "--out", "{new}"], "tiny-nope"),
    C("train-no-data", ["train", "--config", "tiny", "--out", "{new}"], "exactly one of --data"),
    C("train-data-and-in-memory", ["train", "--config", "tiny", "--data", "{data}", "--in-memory", "spatial", "--out", "{new}"],
      "exactly one of --data"),
    C("train-zero-steps", ["train", "--config", "tiny", "--in-memory", "spatial", "--steps", "0", "--out", "{new}"], "train.steps"),
    C("train-negative-batch", ["train", "--config", "tiny", "--in-memory", "spatial", "--batch-size", "-4", "--out", "{new}"],
      "train.batch_size"),
    C("train-steps-not-int", ["train", "--config", "tiny", "--in-memory", "spatial", "--steps", "1e3"], "--steps"),
    C("train-set-lr-nan", ["train", "--config", "tiny", "--in-memory", "spatial", "--set", "train.optim.lr=nan", "--out", "{new}"],
      "train.optim.lr"),
    C("train-set-lr-negative", ["train", "--config", "tiny", "--in-memory", "spatial", "--set", "train.optim.lr=-1e-4",
                                "--out", "{new}"], "train.optim.lr"),
    C("train-set-unknown-mode", ["train", "--config", "tiny", "--in-memory", "spatial", "--set", "train.mode=half",
                                 "--out", "{new}"], "train.mode"),
    C("train-batch-not-divisible", ["train", "--config", "tiny", "--in-memory", "spatial", "--batch-size", "6", "--set",
                                    "train.optim.accum_steps=4", "--out", "{new}"], "train.batch_size"),
    C("train-state-mlp-zero-hidden", ["train", "--config", "state-mlp", "--in-memory", "spatial", "--set", "hidden=0",
                                      "--out", "{new}"], "hidden"),
    C("train-unknown-in-memory-suite", ["train", "--config", "tiny", "--in-memory", "kitchen", "--out", "{new}"], "--in-memory"),
    C("train-in-memory-twice", ["train", "--config", "tiny", "--in-memory", "spatial,spatial", "--out", "{new}"], "--in-memory"),
    C("train-in-memory-zero-episodes", ["train", "--config", "tiny", "--in-memory", "spatial", "--episodes-per-task", "0",
                                        "--out", "{new}"], "--episodes-per-task"),
    C("train-in-memory-zero-resolution", ["train", "--config", "tiny", "--in-memory", "spatial", "--resolution", "0",
                                          "--out", "{new}"], "resolution"),
    C("train-in-memory-bad-tasks", ["train", "--config", "tiny", "--in-memory", "spatial", "--tasks", "11", "--out", "{new}"],
      "--tasks"),
    C("train-negative-demo-noise", ["train", "--config", "tiny", "--in-memory", "spatial", "--demo-noise", "-0.1",
                                    "--out", "{new}"], "--demo-noise"),
    C("train-zero-demo-noise-every", ["train", "--config", "tiny", "--in-memory", "spatial", "--demo-noise", "0.2",
                                      "--demo-noise-every", "0", "--out", "{new}"], "--demo-noise-every"),
    C("ladder-zero-demo-noise-every", ["ladder", "state", "--suite", "spatial", "--demo-noise-every", "0",
                                       "--run-dir", "{new}"], "--demo-noise-every"),
    C("train-nan-demo-noise", ["train", "--config", "tiny", "--in-memory", "spatial", "--demo-noise", "nan",
                               "--out", "{new}"], "--demo-noise"),
    C("train-data-missing", ["train", "--config", "tiny", "--data", "{new}", "--out", "{outdir}"], "not found"),
    C("train-data-bad-weight", ["train", "--config", "tiny", "--data", "{data}:heavy", "--out", "{new}"], "weight"),
    C("train-data-negative-weight", ["train", "--config", "tiny", "--data", "{data}:-1", "--out", "{new}"], "weight"),
    C("train-data-nan-weight", ["train", "--config", "tiny", "--data", "{data}:nan", "--out", "{new}"], "weight"),
    C("train-data-info-truncated", ["train", "--config", "tiny", "--data", "{data-info-truncated}", "--out", "{new}"],
      "dataset_info.json"),
    C("train-data-features-missing", ["train", "--config", "tiny", "--data", "{data-features-missing}", "--out", "{new}"],
      "features.json"),
    C("train-data-shard-random", ["train", "--config", "tiny", "--data", "{data-shard-random}", "--out", "{new}"], "shard"),
    C("train-out-is-a-file", ["train", "--config", "tiny", "--data", "{data}", "--out", "{file}"], "--out"),
    C("train-out-holds-a-run", ["train", "--config", "tiny", "--data", "{data}", "--out", "{run}", *RUN],
      "already holds a training run"),
    C("train-resume-nothing", ["train", "--config", "tiny", "--data", "{data}", "--resume", "--out", "{new}", *RUN],
      "holds no training run"),
    C("train-resume-other-config", ["train", "--config", "tiny", "--data", "{data}", "--resume", "--out", "{run}", *RUN,
                                    "--set", "train.optim.lr=0.5"], "the config differs"),
    C("train-resume-run-json-truncated", ["train", "--config", "tiny", "--data", "{data}", "--resume",
                                          "--out", "{run-json-truncated}", *RUN], "run.json"),
    C("train-resume-run-json-random", ["train", "--config", "tiny", "--data", "{data}", "--resume",
                                       "--out", "{run-json-random}", *RUN], "run.json"),
    C("train-resume-run-json-no-config", ["train", "--config", "tiny", "--data", "{data}", "--resume",
                                          "--out", "{run-json-no-config}", *RUN], "run.json"),
    C("train-resume-arrays-truncated", ["train", "--config", "tiny", "--data", "{data}", "--resume",
                                        "--out", "{run-step-arrays-truncated}", *RUN], "step 1"),
    C("train-resume-opt-arrays-truncated", ["train", "--config", "tiny", "--data", "{data}", "--resume",
                                            "--out", "{run-step-opt-arrays-truncated}", *RUN], "step 1"),
    C("train-resume-manifest-truncated", ["train", "--config", "tiny", "--data", "{data}", "--resume",
                                          "--out", "{run-step-manifest-truncated}", *RUN], "step 1"),
    C("train-resume-loader-state-random", ["train", "--config", "tiny", "--data", "{data}", "--resume",
                                           "--out", "{run-step-loader-random}", *RUN], "step 1"),
    C("train-resume-frozen-missing", ["train", "--config", "tiny", "--data", "{data}", "--resume",
                                      "--out", "{run-frozen-missing}", *RUN], "frozen"),
    C("train-resume-frozen-manifest-truncated", ["train", "--config", "tiny", "--data", "{data}", "--resume",
                                                 "--out", "{run-frozen-manifest-truncated}", *RUN], "frozen"),
    C("train-init-missing", ["train", "--config", "tiny", "--in-memory", "spatial", "--set", "train.init={new}",
                             "--out", "{outdir}/run"], "train.init"),
    C("train-init-params-truncated", ["train", "--config", "tiny", "--data", "{data}", "--set",
                                      "train.init={params-arrays-truncated}", "--out", "{new}"], "params-arrays-truncated"),
    C("train-init-checkpoint-json-random", ["train", "--config", "tiny", "--in-memory", "spatial", "--set",
                                            "train.init={params-json-random}", "--out", "{new}"], "checkpoint.json"),
    # ---- export
    C("export-no-out", ["export", "--ckpt", "{run}"], "--out"),
    C("export-ckpt-missing", ["export", "--ckpt", "{new}", "--out", "{outdir}/x"], "no such directory"),
    C("export-ckpt-a-file", ["export", "--ckpt", "{a-file}", "--out", "{new}"], "a file, not a directory"),
    C("export-ckpt-empty-dir", ["export", "--ckpt", "{empty-dir}", "--out", "{new}"], "holds neither run.json"),
    C("export-out-exists", ["export", "--ckpt", "{run}", "--out", "{outdir}"], "--overwrite"),
    C("export-step-missing", ["export", "--ckpt", "{run}", "--step", "7", "--out", "{new}"], "no checkpoint at step 7"),
    C("export-bad-dtype", ["export", "--ckpt", "{run}", "--dtype", "int8", "--out", "{new}"], "--dtype"),
    C("export-run-json-truncated", ["export", "--ckpt", "{run-json-truncated}", "--out", "{new}"], "run.json"),
    C("export-run-json-empty", ["export", "--ckpt", "{run-json-empty}", "--out", "{new}"], "run.json"),
    C("export-run-json-list", ["export", "--ckpt", "{run-json-list}", "--out", "{new}"], "run.json"),
    C("export-run-json-bad-width", ["export", "--ckpt", "{run-json-bad-width}", "--out", "{new}"], "llm.width"),
    C("export-no-checkpoints", ["export", "--ckpt", "{run-no-checkpoints}", "--out", "{new}"], "no finished checkpoint"),
    C("export-arrays-deleted", ["export", "--ckpt", "{run-step-arrays-deleted}", "--out", "{new}"], "damaged or incomplete"),
    C("export-no-params", ["export", "--ckpt", "{run-step-no-params}", "--out", "{new}"], "params"),
    C("export-frozen-missing", ["export", "--ckpt", "{run-frozen-missing}", "--out", "{new}"], "frozen"),
    C("export-frozen-arrays-random", ["export", "--ckpt", "{run-frozen-arrays-random}", "--out", "{new}"], "frozen"),
    C("export-stats-truncated", ["export", "--ckpt", "{run-stats-truncated}", "--out", "{new}"], "dataset_statistics.json"),
    C("export-stats-no-action", ["export", "--ckpt", "{run-stats-no-action}", "--out", "{new}"], "action"),
    # ---- convert (damaged files only: the converter's size checks are tested in tests/test_convert.py)
    C("convert-no-from", ["convert", "--src", "{src}", "--out", "{new}"], "--from"),
    C("convert-unknown-from", ["convert", "--from", "llava", "--src", "{src}", "--out", "{new}"], "--from"),
    C("convert-src-missing", ["convert", "--from", "openvla", "--src", "{new}", "--out", "{outdir}/x"], "no such directory"),
    C("convert-src-a-file", ["convert", "--from", "openvla", "--src", "{a-file}", "--out", "{new}"], "a file, not a directory"),
    C("convert-src-no-weights", ["convert", "--from", "openvla", "--src", "{empty-dir}", "--out", "{new}"], "model*.safetensors"),
    C("convert-out-exists", ["convert", "--from", "openvla", "--src", "{src}", "--out", "{outdir}"], "--overwrite"),
    C("convert-safetensors-truncated", ["convert", "--from", "openvla", "--src", "{src-st-truncated}", "--out", "{new}"],
      "model.safetensors"),
    C("convert-safetensors-empty", ["convert", "--from", "openvla", "--src", "{src-st-empty}", "--out", "{new}"],
      "model.safetensors"),
    C("convert-safetensors-random", ["convert", "--from", "openvla", "--src", "{src-st-random}", "--out", "{new}"],
      "model.safetensors"),
    C("convert-safetensors-header-too-large", ["convert", "--from", "openvla", "--src", "{src-st-header-too-large}",
                                               "--out", "{new}"], "model.safetensors"),
    C("convert-config-truncated", ["convert", "--from", "openvla", "--src", "{src-config-truncated}", "--out", "{new}"],
      "config.json"),
    C("convert-config-empty", ["convert", "--from", "openvla", "--src", "{src-config-empty}", "--out", "{new}"], "config.json"),
    C("convert-config-random", ["convert", "--from", "openvla", "--src", "{src-config-random}", "--out", "{new}"],
      "config.json"),
    C("convert-config-list", ["convert", "--from", "openvla", "--src", "{src-config-list}", "--out", "{new}"], "config.json"),
    C("convert-set-no-equals", ["convert", "--from", "openvla", "--src", "{src}", "--set", "llm.depth", "--out", "{new}"],
      "--set expects"),
    # ---- plot-train
    C("plot-train-no-run-dir", ["plot-train"], "run_dir"),
    C("plot-train-missing-dir", ["plot-train", "{new}"], "no metrics.jsonl"),
    C("plot-train-a-file", ["plot-train", "{a-file}"], "a-file.txt"),
    C("plot-train-empty-dir", ["plot-train", "{empty-dir}"], "no metrics.jsonl"),
    C("plot-train-metrics-empty", ["plot-train", "{run-metrics-empty}", "--out", "{new}"], "metrics.jsonl"),
    C("plot-train-metrics-random", ["plot-train", "{run-metrics-random}", "--out", "{new}"], "metrics.jsonl"),
    C("plot-train-metrics-not-objects", ["plot-train", "{run-metrics-not-objects}", "--out", "{new}"], "metrics.jsonl"),
    C("plot-train-metrics-no-loss", ["plot-train", "{run-metrics-no-loss}", "--out", "{new}"], "loss"),
    C("plot-train-metrics-loss-text", ["plot-train", "{run-metrics-loss-text}", "--out", "{new}"], "loss"),
    C("plot-train-metrics-first-line-cut", ["plot-train", "{run-metrics-first-line-cut}", "--out", "{new}"], "metrics.jsonl"),
    C("plot-train-run-json-truncated", ["plot-train", "{run-json-truncated-for-plot}", "--out", "{new}"], "run.json"),
    C("plot-train-out-is-a-directory", ["plot-train", "{run}", "--out", "{outdir}"], "--out"),
    # ---- eval --sim libero (eval/libero.py's own parser and checks; no LIBERO worker starts)
    C("eval-libero-only-flag-on-mjx", ["eval", "--policy", "random", "--workers", "2", "--out", "{new}"], "only with --sim libero"),
    C("eval-scene-cache-on-mjx", ["eval", "--policy", "random", "--scene-cache", "{new}", "--out", "{new}"],
      "--scene-cache: only with --sim libero-mjx"),
    C("eval-libero-mjx-zero-episodes", ["eval", "--sim", "libero-mjx", "--policy", "random", "--episodes-per-task", "0",
                                        "--out", "{new}"], "--episodes-per-task"),
    C("eval-libero-mjx-only-flag", ["eval", "--sim", "libero", "--policy", "random", "--physics", "mujoco", "--out", "{new}"],
      "unrecognized arguments: --physics"),
    C("eval-libero-zero-episodes", ["eval", "--sim", "libero", "--policy", "random", "--episodes-per-task", "0",
                                    "--out", "{new}"], "--episodes-per-task"),
    C("eval-libero-unknown-sim", ["eval", "--sim", "robosuite", "--policy", "random", "--out", "{new}"], "--sim"),
    C("eval-libero-ckpt-missing", ["eval", "--sim", "libero", "--ckpt", "{new}", "--tasks", "0", "--out", "{new}"],
      "no such directory"),
    C("eval-libero-out-holds-results", ["eval", "--sim", "libero", "--policy", "random", "--out", "{outdir}"],
      "holds results.json"),
    # ---- trace
    C("trace-no-ckpt", ["trace", "--suite", "spatial", "--task", "0"], "--ckpt"),
    C("trace-unknown-suite", ["trace", "--ckpt", "{params}", "--suite", "kitchen", "--task", "0"], "--suite"),
    C("trace-task-out-of-range", ["trace", "--ckpt", "{params}", "--suite", "spatial", "--task", "10"], "--task"),
    C("trace-init-out-of-range", ["trace", "--ckpt", "{params}", "--suite", "spatial", "--task", "0", "--init", "50"], "--init"),
    C("trace-task-not-int", ["trace", "--ckpt", "{params}", "--suite", "spatial", "--task", "first"], "--task"),
    C("trace-ckpt-missing", ["trace", "--ckpt", "{new}", "--suite", "spatial", "--task", "0"], "no such directory"),
    C("trace-ckpt-damaged", ["trace", "--ckpt", "{params-json-truncated}", "--suite", "spatial", "--task", "0"], "checkpoint.json"),
    C("trace-out-is-a-directory", ["trace", "--ckpt", "{params}", "--suite", "spatial", "--task", "0", "--out", "{outdir}"], "--out"),
    # ---- eval
    C("eval-no-policy", ["eval", "--out", "{new}"], "--ckpt"),
    C("eval-ckpt-and-server", ["eval", "--ckpt", "{run}", "--server", "localhost:1", "--out", "{new}"], "not both"),
    C("eval-ckpt-and-policy", ["eval", "--ckpt", "{run}", "--policy", "expert", "--out", "{new}"], "not both"),
    C("eval-unknown-policy", ["eval", "--policy", "oracle", "--out", "{new}"], "--policy"),
    C("eval-unknown-suite", ["eval", "--policy", "expert", "--suites", "spatial,kitchen", "--out", "{new}"], "--suites"),
    C("eval-empty-suites", ["eval", "--policy", "expert", "--suites", ",", "--out", "{new}"], "--suites"),
    C("eval-suite-twice", ["eval", "--policy", "expert", "--suites", "goal,goal", "--out", "{new}"], "--suites"),
    C("eval-zero-episodes", ["eval", "--policy", "expert", "--episodes-per-task", "0", "--out", "{new}"], "--episodes-per-task"),
    C("eval-zero-nenv", ["eval", "--policy", "expert", "--nenv", "0", "--out", "{new}"], "--nenv"),
    C("eval-nenv-not-int", ["eval", "--policy", "random", "--nenv", "many", "--out", "{new}"], "--nenv"),
    C("eval-zero-max-steps", ["eval", "--policy", "random", "--max-steps", "0", "--out", "{new}"], "--max-steps"),
    C("eval-tiny-resolution", ["eval", "--policy", "random", "--resolution", "4", "--out", "{new}"], "--resolution"),
    C("eval-zero-replan", ["eval", "--policy", "random", "--replan", "0", "--out", "{new}"], "--replan"),
    C("eval-zero-devices", ["eval", "--policy", "expert", "--devices", "0", "--out", "{new}"], "--devices"),
    C("eval-bad-server-address", ["eval", "--server", "localhost", "--out", "{new}"], "--server"),
    C("eval-out-holds-results", ["eval", "--policy", "expert", "--out", "{outdir}"], "results.json"),
    C("eval-ckpt-missing", ["eval", "--ckpt", "{empty-dir}/nope", "--out", "{new}"], "no such directory"),
    C("eval-ckpt-empty-dir", ["eval", "--ckpt", "{empty-dir}", "--out", "{new}"], "holds neither run.json"),
    C("eval-step-missing", ["eval", "--ckpt", "{run}", "--step", "5", "--out", "{new}"], "no checkpoint at step 5"),
    C("eval-unknown-dataset", ["eval", "--ckpt", "{run}", "--dataset", "nope", "--out", "{new}"], "nope"),
    C("eval-run-json-truncated", ["eval", "--ckpt", "{run-json-truncated}", "--out", "{new}"], "run.json"),
    C("eval-run-json-random", ["eval", "--ckpt", "{run-json-random}", "--out", "{new}"], "run.json"),
    C("eval-run-json-nan-field", ["eval", "--ckpt", "{run-json-nan-field}", "--out", "{new}"], "llm.rope_theta"),
    C("eval-no-checkpoints", ["eval", "--ckpt", "{run-no-checkpoints}", "--out", "{new}"], "no finished checkpoint"),
    C("eval-arrays-truncated", ["eval", "--ckpt", "{run-step-arrays-truncated}", "--out", "{new}"], "damaged or incomplete"),
    C("eval-arrays-random", ["eval", "--ckpt", "{run-step-arrays-random}", "--out", "{new}"], "damaged or incomplete"),
    C("eval-manifest-truncated", ["eval", "--ckpt", "{run-step-manifest-truncated}", "--out", "{new}"], "damaged or incomplete"),
    C("eval-no-params", ["eval", "--ckpt", "{run-step-no-params}", "--out", "{new}"], "params"),
    C("eval-frozen-manifest-truncated", ["eval", "--ckpt", "{run-frozen-manifest-truncated}", "--out", "{new}"], "frozen"),
    C("eval-stats-truncated", ["eval", "--ckpt", "{run-stats-truncated}", "--out", "{new}"], "dataset_statistics.json"),
    C("eval-stats-missing", ["eval", "--ckpt", "{run-stats-missing}", "--out", "{new}"], "dataset_statistics.json"),
    C("eval-stats-random", ["eval", "--ckpt", "{run-stats-random}", "--out", "{new}"], "dataset_statistics.json"),
    C("eval-params-json-truncated", ["eval", "--ckpt", "{params-json-truncated}", "--out", "{new}"], "checkpoint.json"),
    C("eval-params-json-empty", ["eval", "--ckpt", "{params-json-empty}", "--out", "{new}"], "checkpoint.json"),
    C("eval-params-json-random", ["eval", "--ckpt", "{params-json-random}", "--out", "{new}"], "checkpoint.json"),
    C("eval-params-json-list", ["eval", "--ckpt", "{params-json-list}", "--out", "{new}"], "checkpoint.json"),
    C("eval-params-json-other-format", ["eval", "--ckpt", "{params-json-other-format}", "--out", "{new}"], "format"),
    C("eval-params-json-no-model", ["eval", "--ckpt", "{params-json-no-model}", "--out", "{new}"], "model"),
    C("eval-params-json-bad-model", ["eval", "--ckpt", "{params-json-bad-model}", "--out", "{new}"], "llm.num_heads"),
    C("eval-params-json-inf-field", ["eval", "--ckpt", "{params-json-inf-field}", "--out", "{new}"], "lfp.floor"),
    C("eval-params-arrays-truncated", ["eval", "--ckpt", "{params-arrays-truncated}", "--out", "{new}"], "damaged or incomplete"),
    C("eval-params-arrays-random", ["eval", "--ckpt", "{params-arrays-random}", "--out", "{new}"], "damaged or incomplete"),
    C("eval-params-arrays-deleted", ["eval", "--ckpt", "{params-arrays-deleted}", "--out", "{new}"], "damaged or incomplete"),
    C("eval-params-manifest-truncated", ["eval", "--ckpt", "{params-manifest-truncated}", "--out", "{new}"],
      "damaged or incomplete"),
    C("eval-params-manifest-random", ["eval", "--ckpt", "{params-manifest-random}", "--out", "{new}"], "damaged or incomplete"),
    C("eval-params-missing", ["eval", "--ckpt", "{params-missing}", "--out", "{new}"], "params"),
    C("eval-params-stats-missing", ["eval", "--ckpt", "{params-stats-missing}", "--out", "{new}"], "dataset_statistics.json"),
    # ---- serve
    C("serve-no-ckpt", ["serve"], "--ckpt"),
    C("serve-ckpt-missing", ["serve", "--ckpt", "{new}"], "no such directory"),
    C("serve-bad-port", ["serve", "--ckpt", "{params}", "--port", "70000"], "--port"),
    C("serve-zero-max-batch", ["serve", "--ckpt", "{params}", "--max-batch", "0"], "--max-batch"),
    C("serve-tiny-message-limit", ["serve", "--ckpt", "{params}", "--max-message-bytes", "10"], "--max-message-bytes"),
    C("serve-run-json-empty", ["serve", "--ckpt", "{run-json-empty}"], "run.json"),
    C("serve-arrays-truncated", ["serve", "--ckpt", "{run-step-arrays-truncated}"], "damaged or incomplete"),
    C("serve-params-manifest-truncated", ["serve", "--ckpt", "{params-manifest-truncated}"], "damaged or incomplete"),
    C("serve-stats-random", ["serve", "--ckpt", "{run-stats-random}"], "dataset_statistics.json"),
    # ---- demo
    C("demo-unknown-preset", ["demo", "--preset", "tpu"], "--preset"),
    C("demo-unknown-suite", ["demo", "--suite", "kitchen", "--out", "{new}"], "--suite"),
    C("demo-bad-tasks", ["demo", "--tasks", "0,99", "--out", "{new}"], "--tasks"),
    C("demo-unknown-config", ["demo", "--config", "tiny-nope", "--out", "{new}"], "tiny-nope"),
    C("demo-zero-steps", ["demo", "--steps", "0", "--out", "{new}"], "train.steps"),
    C("demo-zero-demo-episodes", ["demo", "--demo-episodes-per-task", "0", "--out", "{new}"], "demo-episodes-per-task"),
    C("demo-zero-resolution", ["demo", "--resolution", "0", "--out", "{new}"], "--resolution"),
    C("demo-zero-eval-episodes", ["demo", "--eval-episodes-per-task", "0", "--out", "{new}"], "--eval-episodes-per-task"),
    C("demo-shipped-missing", ["demo", "--shipped", "{new}", "--out", "{outdir}"], "--shipped"),
    C("demo-shipped-run-json-truncated", ["demo", "--shipped", "{run-json-truncated}", "--out", "{new}"], "run.json"),
    C("demo-zero-shipped-episodes", ["demo", "--shipped-episodes-per-task", "0", "--shipped", "{run}", "--out", "{new}"],
      "--shipped-episodes-per-task"),
    # ---- grid
    C("grid-no-data", ["grid", "--out", "{new}"], "exactly one of --data"),
    C("grid-unknown-variant", ["grid", "--in-memory", "spatial", "--variants", "base,3x3x3", "--out", "{new}"], "3x3x3"),
    C("grid-variant-twice", ["grid", "--in-memory", "spatial", "--variants", "base,base", "--out", "{new}"], "--variants"),
    C("grid-unknown-base", ["grid", "--base", "huge", "--in-memory", "spatial", "--out", "{new}"], "huge"),
    C("grid-zero-steps", ["grid", "--in-memory", "spatial", "--steps", "0", "--out", "{new}"], "train.steps"),
    C("grid-unknown-eval-suite", ["grid", "--in-memory", "spatial", "--variants", "base", "--steps", "1", "--eval-suites",
                                  "kitchen", "--out", "{new}"], "--eval-suites"),
    C("grid-zero-eval-episodes", ["grid", "--in-memory", "spatial", "--variants", "base", "--steps", "1",
                                  "--eval-episodes-per-task", "0", "--out", "{new}"], "--eval-episodes-per-task"),
    C("grid-in-memory-zero-episodes", ["grid", "--in-memory", "spatial", "--variants", "base", "--steps", "1",
                                       "--episodes-per-task", "0", "--out", "{new}"], "--episodes-per-task"),
    C("grid-data-shard-truncated", ["grid", "--data", "{data-shard-truncated}", "--variants", "base", "--steps", "1",
                                    "--out", "{new}"], "shard"),
]


def test_case_count(capsys):
    """Issue 26 asks for at least 80 cases (the count is printed in the terminal summary, conftest),
    with every subcommand and every damaged file of DAMAGES in some case."""
    print(f"tests/test_cli_errors.py: {len(CASES)} cases")
    assert len(CASES) >= 80
    ids = [c.id for c in CASES]
    assert len(set(ids)) == len(ids), "case ids must be unique"
    with pytest.raises(SystemExit):
        cli.main(["--help"])
    commands = set(re.search(r"\{([\w,-]+)\}", capsys.readouterr().out).group(1).split(","))
    covered = {c.values[0][0] for c in CASES if c.values[0]}
    assert commands <= covered, f"subcommands without a case: {sorted(commands - covered)}"
    used = {m for c in CASES for a in c.values[0] for m in _PLACEHOLDER.findall(a)}
    assert set(DAMAGES) <= used, f"damaged files no case reads: {sorted(set(DAMAGES) - used)}"


# ----------------------------------------------------------------------------- running a case

_PLACEHOLDER = re.compile(r"\{([\w.-]+)\}")


def _snapshot(path: str) -> dict:
    """{relative path: sha1 (files) or 'dir'} of a file or a directory tree."""
    if os.path.isfile(path):
        return {"": hashlib.sha1(open(path, "rb").read()).hexdigest()}
    out = {}
    for r, ds, fs in os.walk(path):
        for d in ds:
            out[os.path.relpath(os.path.join(r, d), path)] = "dir"
        for f in fs:
            p = os.path.join(r, f)
            out[os.path.relpath(p, path)] = hashlib.sha1(open(p, "rb").read()).hexdigest()
    return out


def _paths_in(argv: list[str]) -> set[str]:
    """Every existing path a token names: the token, what follows '=', and its ',' / ':' parts."""
    out = set()
    for tok in argv:
        for cand in {tok, tok.split("=", 1)[-1]} | set(tok.split(",")) | set(tok.split(":")):
            if cand and os.path.isabs(cand) and os.path.exists(cand):
                out.add(os.path.normpath(cand))
    return out


def run_cli(argv: list[str], capfd) -> tuple[int, str]:
    """``cli.main(argv)`` in-process -> (exit code, stderr); an exception escaping it fails the test."""
    try:
        rc = cli.main(argv)
    except SystemExit as e:
        rc = e.code if isinstance(e.code, int) else (0 if e.code is None else 1)
    except HeavyWork as e:
        err = capfd.readouterr().err
        pytest.fail(f"the bad input was accepted: the command {e} (stderr so far: {err[-2000:]!r})")
    except Exception as e:  # noqa: BLE001 - what reaches here is a traceback for the user
        capfd.readouterr()
        pytest.fail(f"uncaught {type(e).__name__} (a traceback for the user): {e}\n{traceback.format_exc()[-3000:]}")
    return rc, capfd.readouterr().err


class Case:
    """One case's own directory ({new}, {outdir}, {file}), its command line resolved, and what it
    must leave as it found it."""

    def __init__(self, argv: list[str], files: dict, tmp_path):
        self.dir = tmp_path / "case"
        self.dir.mkdir()
        (self.dir / "outdir").mkdir()
        (self.dir / "outdir" / "keep.txt").write_text("the user's file\n")
        (self.dir / "outdir" / "results.json").write_text("{}\n")
        (self.dir / "file").write_text("the user's file\n")
        self.names = {**files, "new": str(self.dir / "new"), "outdir": str(self.dir / "outdir"),
                      "file": str(self.dir / "file")}
        self.argv = [_PLACEHOLDER.sub(lambda m: self.names[m.group(1)], a) for a in argv]
        self.before = {p: _snapshot(p) for p in _paths_in(self.argv) | {self.names["outdir"], self.names["file"]}}

    def check(self, rc: int, err: str, needle: str) -> None:
        """rc 2, one error line naming ``needle``, and nothing the user had changed or added."""
        assert rc == 2, f"exit code {rc}, expected 2; stderr:\n{err}"
        line = error_line(err)
        assert needle in line, f"the error does not name {needle!r}: {line}"
        for p, snap in self.before.items():
            assert os.path.exists(p), f"{p} was deleted"
            assert _snapshot(p) == snap, f"{p} was changed"
        assert not os.path.exists(self.names["new"]), f"a failed command created {self.names['new']}"
        assert sorted(os.listdir(self.dir)) == ["file", "outdir"], \
            f"a failed command wrote into the working directory: {os.listdir(self.dir)}"


# orbax's aborted restores once left dozens of "Event loop is closed" tracebacks on stderr, reported
# through sys.unraisablehook (train/checkpoint.py _drop_closed_loop_callbacks): any such report fails
@pytest.mark.filterwarnings("error::pytest.PytestUnraisableExceptionWarning")
@pytest.mark.parametrize("argv, needle", CASES)
def test_bad_input_is_one_clear_error(argv, needle, files, tmp_path, monkeypatch, capfd, heavy_work_refused):
    case = Case(argv, files, tmp_path)
    monkeypatch.chdir(case.dir)               # a default relative --out lands here, never in the repository
    capfd.readouterr()
    rc, err = run_cli(case.argv, capfd)
    case.check(rc, err, needle)


# The same cases as a user runs them: a fresh process, so stderr also holds what native code prints
# at import and at exit (TensorFlow's C++ log, late asyncio callbacks). A few, since each pays the imports.
END_TO_END = ("data-shard-truncated", "eval-params-arrays-random", "train-resume-frozen-manifest-truncated",
              "export-stats-truncated")


@pytest.mark.parametrize("argv, needle", [c for c in CASES if c.id in END_TO_END])
def test_bad_input_in_a_fresh_process(argv, needle, files, tmp_path):
    import subprocess
    import sys

    case = Case(argv, files, tmp_path)
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    env = {**os.environ, "PYTHONPATH": root, "JAX_PLATFORMS": os.environ.get("JAX_PLATFORMS", "cpu")}
    p = subprocess.run([sys.executable, "-m", "cli", *case.argv], cwd=case.dir, env=env,
                       capture_output=True, text=True, timeout=600)
    case.check(p.returncode, p.stderr, needle)
