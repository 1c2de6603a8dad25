"""Shared fixtures. JAX compilation dominates the suite's time, so compiled functions and
initialized parameters are built once per session and shared."""

from __future__ import annotations

import functools
import json
import os
import shutil

# Without a GPU, compile with LLVM's cheapest settings: XLA:CPU compilation is most of this suite's
# time and the tiny models run in milliseconds either way. Both sides of every comparison compile
# under the same flags.
if shutil.which("nvidia-smi") is None and "xla_backend_optimization_level" not in os.environ.get("XLA_FLAGS", ""):
    os.environ["XLA_FLAGS"] = (os.environ.get("XLA_FLAGS", "") + " --xla_backend_optimization_level=0").strip()

# TensorFlow's C++ log level is read once per process, at its first log line. `cogvla` raises it to 2
# before it imports TensorFlow (train.data.rlds._tf), so a damaged shard's error is one line; in
# this one test process an earlier test may import TensorFlow first, so set it here, before JAX's
# import sets it to 1 (setdefault), to give every test the level the command line runs with.
os.environ.setdefault("TF_CPP_MIN_LOG_LEVEL", "2")
# Headless OpenGL for every renderer the tests start (mujoco.Renderer, robosuite's, envs/libero/render.py's
# reference): `import mujoco` fixes its GL backend, and PyOpenGL its platform, at their first import, so
# this is set before anything imports them (without it, GLFW: no DISPLAY here or on CI).
os.environ.setdefault("MUJOCO_GL", "egl")
if os.environ["MUJOCO_GL"] in ("egl", "osmesa"):
    os.environ.setdefault("PYOPENGL_PLATFORM", os.environ["MUJOCO_GL"])

import jax
import numpy as np
import pytest

import configs
from cogvla_jax.model import init_params, make_apply, param_shapes
from cogvla_jax.tokenizer import ByteTokenizer, tokenize_instructions
from cogvla_jax.types import Observation

INSTRUCTIONS = ["put the black bowl on the plate", "open the top drawer and put the bowl inside",
                "turn on the stove", "pick up the alphabet soup and place it in the basket"]


def _has_gpu() -> bool:
    try:
        return any(d.platform == "gpu" for d in jax.devices())
    except RuntimeError:
        return False


_ORIG_XLA_FLAGS = os.environ.get("XLA_FLAGS", "").replace("--xla_backend_optimization_level=0", "").strip()
# Background checks: {name: (test files that read it, module run as `python -m MODULE ... --out JSON`, args)};
# a trailing option in args (e.g. "--keep") is given the check's own work folder, which goes with the rest
# of the check's temporary folder when the session ends (repeated runs on one machine filled its disk).
# They run in subprocesses alongside the model tests, with XLA's default optimisation (at level 0 MJX
# steps ~60x slower), and only when a selected test reads them. "eval" holds every closed-loop MJX
# check (the suites under the expert, divergence, rendering) as well as cogvla eval's own.
BACKGROUND = {
    # the converter against torch/timm/transformers/peft (a Python 3.11 reference venv); started first,
    # since the eval check evaluates one of its converted checkpoints (COGVLA_PARITY_JSON)
    "parity": (("test_convert.py",), "train.convert.parity", ["--keep"]),
    "eval": (("test_sim_rollouts.py", "test_eval.py", "test_shipped.py"), "eval.selfcheck", ["--root"]),
    "data": (("test_data.py",), "train.data.selfcheck", []),
    "train": (("test_train.py",), "train.selfcheck", []),
}
# extra XLA flags per background check: the trainer's check shards over 8 virtual CPU devices
BACKGROUND_XLA_FLAGS = {"train": "--xla_force_host_platform_device_count=8"}
JOBS: dict = {}


def pytest_collection_finish(session):
    """Start the background checks (eval/selfcheck.py, train/data/selfcheck.py, train/selfcheck.py) once collection is done."""
    import subprocess
    import sys
    import tempfile

    if os.environ.get("COGVLA_SKIP_SIM_ROLLOUTS") or JOBS:
        return
    selected = {item.path.name for item in session.items}
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    for name, (test_files, module, args) in BACKGROUND.items():
        if not selected & set(test_files):
            continue
        tmp = tempfile.mkdtemp(prefix=f"cogvla-{name}-selfcheck-")
        out = os.path.join(tmp, "selfcheck.json")
        if args and args[-1].startswith("--"):
            args = [*args, os.path.join(tmp, "work")]
        flags = (_ORIG_XLA_FLAGS + " " + BACKGROUND_XLA_FLAGS.get(name, "")).strip()
        env = dict(os.environ, XLA_FLAGS=flags, JAX_PLATFORMS=os.environ.get("JAX_PLATFORMS", "cpu"))
        if name == "eval" and "parity" in JOBS:   # the eval check evaluates the parity check's converted checkpoint
            env["COGVLA_PARITY_JSON"] = JOBS["parity"]["out"]
        log = open(out + ".log", "w")
        proc = subprocess.Popen([sys.executable, "-m", module, *args, "--out", out], stdout=subprocess.DEVNULL,
                                stderr=log, env=env, cwd=root)
        JOBS[name] = {"proc": proc, "out": out, "tmp": tmp, "log": log}


def pytest_sessionfinish(session, exitstatus):
    """Stop any background check still running (a test selection that never read it) and remove each
    check's temporary folder, unless COGVLA_KEEP_SELFCHECK is set (to read its logs and rollouts)."""
    keep = bool(os.environ.get("COGVLA_KEEP_SELFCHECK"))
    for job in JOBS.values():
        if job["proc"].poll() is None:
            job["proc"].terminate()
            try:
                job["proc"].wait(timeout=30)
            except Exception:  # noqa: BLE001 - a check that ignores SIGTERM is killed
                job["proc"].kill()
                job["proc"].wait()
        job["log"].close()
        if keep:
            print(f"\nbackground check kept: {job['tmp']}")
        else:
            shutil.rmtree(job["tmp"], ignore_errors=True)


def background_result(name: str, timeout: float = 3600):
    """The JSON a background check wrote (None if it was not started); fails with its log if it crashed."""
    job = JOBS.get(name)
    if job is None:
        return None
    rc = job["proc"].wait(timeout=timeout)
    log = open(job["out"] + ".log").read()[-4000:]
    if not os.path.exists(job["out"]):
        raise AssertionError(f"background check {name!r} wrote no result (rc={rc}); its log ends with:\n{log}")
    with open(job["out"]) as f:
        r = json.load(f)
    if rc != 0 and "error" not in r:
        raise AssertionError(f"background check {name!r} failed (rc={rc}); its log ends with:\n{log}")
    return r


def _required_result(name: str):
    r = background_result(name)
    if r is None:
        pytest.skip(f"COGVLA_SKIP_SIM_ROLLOUTS is set: the background check {name!r} was not started")
    return r


@pytest.fixture(scope="session")
def parity_report():
    """train/convert/parity.py's JSON (tests/test_convert.py)."""
    return _required_result("parity")


@pytest.fixture(scope="session")
def eval_report():
    """eval/selfcheck.py's JSON: every closed-loop check (tests/test_sim_rollouts.py, tests/test_eval.py)."""
    return _required_result("eval")


def pytest_unconfigure(config):
    """A run that stops early (-x, Ctrl-C, a filter) must not leave a background check running."""
    for job in JOBS.values():
        proc = job["proc"]
        if proc.poll() is None:
            proc.kill()
            proc.wait()


def pytest_collection_modifyitems(config, items):
    # Tests that wait for a background check run last, so the model tests compile meanwhile
    # instead of waiting behind them.
    items.sort(key=lambda item: "background" in item.keywords)
    if _has_gpu():
        return
    skip = pytest.mark.skip(reason="GPU-only test: no NVIDIA GPU visible to JAX on this machine")
    for item in items:
        if "gpu" in item.keywords:
            item.add_marker(skip)


def pytest_terminal_summary(terminalreporter):
    import sys

    fuzz = sys.modules.get("test_cli_errors")        # collected: say how many bad inputs it tried (issue 26)
    if fuzz is not None:
        terminalreporter.write_sep("-", f"tests/test_cli_errors.py: {len(fuzz.CASES)} bad-input cases of the cogvla CLI")
    gpu_skips = [r for r in terminalreporter.stats.get("skipped", []) if "GPU-only" in str(r.longrepr)]
    if gpu_skips:
        terminalreporter.write_sep("!", f"{len(gpu_skips)} GPU-only tests SKIPPED: no GPU here; run `make test` on a GPU machine",
                                   yellow=True, bold=True)


def _restrict(params, shapes):
    """``params`` cut down to the tree of ``shapes`` if every leaf is there with its shape, else None."""
    if isinstance(shapes, dict):
        if not isinstance(params, dict) or not set(shapes) <= set(params):
            return None
        out = {k: _restrict(params[k], v) for k, v in shapes.items()}
        return None if any(v is None for v in out.values()) else out
    return params if getattr(params, "shape", None) == shapes.shape else None


@functools.cache
def _params(name: str):
    cfg = configs.get(name)
    if name != "tiny":
        # Initializing compiles one random op per parameter, which costs XLA:CPU ~20 s per config.
        # Ablations that only remove modules reuse the tiny parameters, cut down to their tree.
        reused = _restrict(_params("tiny"), param_shapes(cfg))
        if reused is not None:
            return reused
    return init_params(cfg, jax.random.PRNGKey(0))


@functools.cache
def model_bundle(name: str):
    """(config, params, apply) for a named config; built once per session."""
    return configs.get(name), _params(name), make_apply(configs.get(name))


def make_obs(cfg, batch: int = 2, seed: int = 0, instructions=None) -> Observation:
    rng = np.random.default_rng(seed)
    instructions = instructions or [INSTRUCTIONS[(seed + i) % len(INSTRUCTIONS)] for i in range(batch)]
    tokens, mask = tokenize_instructions(ByteTokenizer(), instructions, cfg.llm.max_prompt_tokens)
    return Observation(
        images=rng.integers(0, 256, (batch, cfg.num_images, cfg.image_size, cfg.image_size, 3), dtype=np.uint8),
        prompt_tokens=tokens, prompt_mask=mask,
        proprio=rng.normal(size=(batch, cfg.action.proprio_dim)).astype(np.float32))


@pytest.fixture(scope="session")
def tiny():
    return model_bundle("tiny")


def state_store(episodes=8, length=24, seed=0):
    """Synthetic episodes whose actions are a function of the privileged state and the instruction."""
    from envs.env import PRIVILEGED_DIM
    from train.data import memory
    from train.selfcheck import synthetic_arrays

    a = synthetic_arrays(episodes, length, 8, seed)
    r = np.random.default_rng(seed)
    priv = np.zeros((len(a["action"]), PRIVILEGED_DIM), np.float32)
    priv[:, :8] = a["state"]
    priv[:, 8:40] = r.normal(size=(len(priv), 32))
    priv[:, 8:14] += a["action"][:, :6]                 # the action is readable from the state
    return memory.from_arrays("synthetic_state", a["lengths"], a["action"], a["state"], a["joint_state"],
                              a["instruction"], [f"synthetic/ep{e:03d}" for e in range(episodes)],
                              a["frames"][:, 0], a["frames"][:, 1], privileged=priv)
