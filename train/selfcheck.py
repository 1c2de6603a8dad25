"""End-to-end checks of the trainer that need their own processes, reported as one JSON.

    XLA_FLAGS=--xla_force_host_platform_device_count=8 python -m train.selfcheck --out result.json

* ``sharded``: one LoRA train step (with two micro-batches) from the same state and batch on one
  device and on (data, fsdp) meshes 8x1, 4x2 and 1x8; losses and updated parameters are compared.
* ``overfit``: tiny trained from scratch on 8 samples for a few hundred steps; the L1 must fall.
* ``resume``: ``cogvla train`` in a subprocess, SIGKILLed once a checkpoint is final and it has
  logged two more steps, then ``--resume``d; the resumed losses of those steps are compared with
  the ones the killed run computed uninterrupted.

The data are synthetic episodes (random frames, smooth random action sequences), written as an
RLDS dataset for the command-line runs: these check the trainer, not what it learns. The test suite
runs this in the background (tests/conftest.py) and checks the JSON (tests/test_train.py).
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import tempfile
import time

import numpy as np

SMALL = {"llm.max_prompt_tokens": "80", "image_size": "28", "train.tensorboard": "false"}
INSTRUCTIONS = ("turn on the stove", "open the top drawer", "put the bowl on the plate", "close the microwave")


def synthetic_arrays(episodes: int, length: int, res: int, seed: int = 0) -> dict:
    """Random frames and proprio; actions are smooth random curves in [-1, 1] with a binary gripper."""
    r = np.random.default_rng(seed)
    n = episodes * length
    t = np.linspace(0, 1, length)
    act = np.concatenate([np.sin(2 * np.pi * (r.uniform(0.3, 1.5, (1, 6)) * t[:, None] + r.uniform(0, 1, (1, 6))))
                          for _ in range(episodes)], 0) * 0.8
    grip = np.concatenate([np.where(t < r.uniform(0.3, 0.7), -1.0, 1.0) for _ in range(episodes)])[:, None]
    return {"lengths": np.full(episodes, length, np.int64), "action": np.concatenate([act, grip], 1).astype(np.float32),
            "state": r.normal(size=(n, 8)).astype(np.float32), "joint_state": r.normal(size=(n, 7)).astype(np.float32),
            "instruction": [INSTRUCTIONS[e % len(INSTRUCTIONS)] for e in range(episodes)],
            "frames": r.integers(0, 256, (n, 2, res, res, 3), dtype=np.uint8)}


def synthetic_episodes(name: str, episodes: int, length: int, res: int, seed: int = 0):
    from train.data import memory

    a = synthetic_arrays(episodes, length, res, seed)
    return memory.from_arrays(name, a["lengths"], a["action"], a["state"], a["joint_state"], a["instruction"],
                              [f"synthetic/ep{e:03d}" for e in range(episodes)], a["frames"][:, 0], a["frames"][:, 1])


def write_synthetic_rlds(out_dir: str, episodes: int, length: int, res: int, seed: int = 0) -> str:
    from envs.demos import Demos
    from train.data import rlds

    a = synthetic_arrays(episodes, length, res, seed)
    demos = Demos(suite="spatial", split="train", task_id=np.arange(episodes, dtype=np.int32) % 10,
                  init_id=np.arange(episodes, dtype=np.int32), instruction=a["instruction"], lengths=a["lengths"],
                  state=a["state"], joint_state=a["joint_state"], action=a["action"], frames=a["frames"],
                  summary={"synthetic": True, "episodes": episodes})
    return rlds.write_demos(demos, out_dir, name="synthetic")


# ----------------------------------------------------------------------------- sharded

def sharded(n_devices: int = 8) -> dict:
    import jax

    from cogvla_jax.config import ConfigError
    from cogvla_jax.model import init_params
    from cogvla_jax.tokenizer import ByteTokenizer
    from train import config as tc
    from train import mesh as mesh_lib
    from train.data.loader import Loader, LoaderConfig
    from train.optim import make_optimizer
    from train.step import jit_train_step, make_train_step
    from train.trainer import Shapes, split_params

    devs = jax.devices()
    if len(devs) < n_devices:
        return {"error": f"needs {n_devices} devices (XLA_FLAGS=--xla_force_host_platform_device_count={n_devices}); "
                         f"found {len(devs)}"}
    run = tc.get("tiny", {**SMALL, "train.mode": "lora", "train.lora.rank": "4", "train.batch_size": "16",
                          "train.optim.accum_steps": "2", "train.mesh.fsdp_min_size": "256", "train.optim.warmup_steps": "1",
                          "llm.depth": "2", "dino.depth": "2", "siglip.depth": "2"})
    cfg, tcfg = run.model, run.train
    params = init_params(cfg, jax.random.PRNGKey(0))
    trainable, frozen = split_params(params, tcfg)
    # LoRA "b" starts at zero; start from nonzero factors so that the step exercises them
    trainable["lora"] = jax.tree_util.tree_map(lambda x: x + 0.01, trainable["lora"])
    # host copies: placing on a one-device mesh may alias the arrays, and the step donates them
    trainable, frozen = jax.device_get((trainable, frozen))
    optimizer, _ = make_optimizer(tcfg.optim, tcfg.steps)
    loader = Loader(synthetic_episodes("synthetic", 4, 12, 28), LoaderConfig.for_model(cfg, tcfg.batch_size, augment=False),
                    ByteTokenizer())
    batch = jax.device_get(next(loader))
    step = make_train_step(cfg, tcfg)

    def run_on(mesh):
        sh = Shapes.of(trainable, frozen, optimizer, mesh, tcfg, "float32")
        state, fr = sh.place(trainable, frozen, optimizer, tcfg.seed)
        fn = jit_train_step(step, sh.state_sh, sh.frozen_sh, mesh)
        new, m = fn(state, fr, mesh_lib.put_batch(batch, mesh))
        n_sharded = sum(1 for s in jax.tree_util.tree_leaves(sh.state_sh.trainable) + jax.tree_util.tree_leaves(sh.frozen_sh)
                        if any(p is not None for p in s.spec))
        return float(m["loss"]), jax.device_get(new.trainable), n_sharded

    ref_loss, ref_p, _ = run_on(mesh_lib.make_mesh(1, 1, devs[:1]))
    out = {"reference_loss": ref_loss, "meshes": {}}
    flat_ref = jax.tree_util.tree_leaves(ref_p)
    for d, f in ((8, 1), (4, 2), (1, 8)):
        loss, p, n_sh = run_on(mesh_lib.make_mesh(d, f, devs[:n_devices]))
        leaves = jax.tree_util.tree_leaves(p)
        max_abs = max(float(np.max(np.abs(a - b))) for a, b in zip(leaves, flat_ref))
        scale = max(float(np.max(np.abs(b))) for b in flat_ref)
        moved = max(float(np.max(np.abs(a - b))) for a, b in zip(flat_ref, jax.tree_util.tree_leaves(trainable)))
        out["meshes"][f"{d}x{f}"] = {"loss": loss, "max_abs_param_diff": max_abs, "param_scale": scale,
                                     "update_size": moved, "sharded_leaves": n_sh}
    try:
        mesh_lib.check_batch(12, mesh_lib.make_mesh(-1, 1, devs[:n_devices]))
        out["batch_error"] = None
    except ConfigError as e:
        out["batch_error"] = str(e)
    return out


# ----------------------------------------------------------------------------- overfit

def overfit(steps: int = 200) -> dict:
    import jax

    from train import config as tc
    from train.trainer import train

    run = tc.get("tiny", {**SMALL, "train.steps": str(steps), "train.batch_size": "8", "train.augment": "false",
                          "train.ckpt_every": str(steps), "train.optim.lr": "1e-3", "train.optim.warmup_steps": "20",
                          "train.optim.decay_steps": "100000"})
    src = synthetic_episodes("synthetic", 2, 11, 28)      # 2 episodes x 4 chunk starts = 8 samples
    with tempfile.TemporaryDirectory(prefix="cogvla-overfit-") as d:
        s = train(run, src, os.path.join(d, "run"), progress=False, devices=jax.devices()[:1], log=lambda m: None)
        losses = [json.loads(line)["loss"] for line in open(os.path.join(d, "run", "metrics.jsonl"))]
    return {"steps": steps, "first": losses[0], "last": losses[-1], "min": min(losses),
            "tail_mean": float(np.mean(losses[-20:])), "curve": losses[::10],
            "compile_s": s["compile_s"], "wall_s": s["wall_s"]}


# ----------------------------------------------------------------------------- resume

def _losses(metrics_path: str) -> dict[int, float]:
    out = {}
    if not os.path.exists(metrics_path):
        return out
    with open(metrics_path) as f:
        for line in f:
            try:
                r = json.loads(line)
            except json.JSONDecodeError:
                break                   # a line being written
            out[r["step"]] = r["loss"]
    return out


def resume(workdir: str, ckpt_every: int = 4, total: int = 10) -> dict:
    """SIGKILL a run once its first checkpoint is final and it has logged two steps past it; resume;
    the resumed losses must equal the killed run's own losses for those steps (it ran them
    uninterrupted), and the run must finish."""
    from train.checkpoint import steps_in

    data = write_synthetic_rlds(os.path.join(workdir, "data"), episodes=3, length=16, res=32)
    env = {k: v for k, v in os.environ.items() if k != "XLA_FLAGS"}       # one device for these runs
    env.setdefault("JAX_COMPILATION_CACHE_DIR", os.path.join(workdir, "xla-cache"))
    env["JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS"] = "0"
    env["JAX_PLATFORMS"] = "cpu"
    common = [sys.executable, "-m", "cli", "train", "--config", "tiny", "--data", data, "--quiet",
              "--batch-size", "4", "--set", f"train.ckpt_every={ckpt_every}", "--set", "train.optim.decay_steps=100",
              "--set", "train.optim.warmup_steps=2", "--set", "train.mode=lora", "--set", "train.lora.rank=4",
              *sum((["--set", f"{k}={v}"] for k, v in SMALL.items()), [])]
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

    def signal_when(run_dir: str, extra: list, ready, sig) -> tuple[bool, int]:
        """Start a run told to go for 100 steps; send ``sig`` once ``ready()`` holds (or it ended,
        or 900 s passed) -> (alive when signalled, exit code)."""
        victim = subprocess.Popen(common + ["--steps", "100", "--out", run_dir, *extra], cwd=root, env=env,
                                  stdout=subprocess.DEVNULL, stderr=open(run_dir + ".log", "w"))
        deadline = time.time() + 900
        while time.time() < deadline and victim.poll() is None and not ready():
            time.sleep(0.05)
        alive = victim.poll() is None
        victim.send_signal(sig)
        return alive, victim.wait(timeout=300)

    def resume_to(run_dir: str, extra: list):
        return subprocess.run(common + ["--steps", str(total), "--out", run_dir, "--resume", *extra], cwd=root, env=env,
                              capture_output=True, text=True)

    run_dir = os.path.join(workdir, "killed")
    metrics = os.path.join(run_dir, "metrics.jsonl")
    out: dict = {}
    t0 = time.perf_counter()
    out["victim_alive_at_kill"], _ = signal_when(
        run_dir, [], lambda: ckpt_every in steps_in(run_dir) and os.path.exists(metrics)
        and max(_losses(metrics), default=0) >= ckpt_every + 2, signal.SIGKILL)
    out["killed_checkpoints"] = steps_in(run_dir)
    out["killed_losses"] = {str(k): v for k, v in sorted(_losses(metrics).items())}
    r = resume_to(run_dir, [])
    out["resume_rc"], out["resume_stderr"] = r.returncode, r.stderr[-3000:]
    if r.returncode == 0:
        out["resumed_losses"] = {str(k): v for k, v in sorted(_losses(metrics).items())}
        out["resumed_checkpoints"] = steps_in(run_dir)
    # a run stopped by SIGINT (as `timeout -s INT` does) checkpoints the step it reached, not only
    # multiples of ckpt_every, exits 130, and resumes onto the same losses
    stopped_dir = os.path.join(workdir, "stopped")
    stopped_metrics = os.path.join(stopped_dir, "metrics.jsonl")
    no_ckpt = ["--set", "train.ckpt_every=1000"]
    out["stopped_alive_at_signal"], out["stopped_rc"] = signal_when(
        stopped_dir, no_ckpt, lambda: os.path.exists(stopped_metrics) and max(_losses(stopped_metrics), default=0) >= 3,
        signal.SIGINT)
    out["stopped_checkpoints"] = steps_in(stopped_dir)
    out["stopped_last_logged"] = max(_losses(stopped_metrics), default=0)
    r = resume_to(stopped_dir, no_ckpt)
    out["stopped_resume_rc"], out["stopped_resume_stderr"] = r.returncode, r.stderr[-3000:]
    if r.returncode == 0:
        out["stopped_resumed_losses"] = {str(k): v for k, v in sorted(_losses(stopped_metrics).items())}
    out["wall_s"] = round(time.perf_counter() - t0, 1)
    return out


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m train.selfcheck")
    p.add_argument("--out", required=True)
    p.add_argument("--only", default="sharded,overfit,resume")
    a = p.parse_args(argv)
    result: dict = {}
    with tempfile.TemporaryDirectory(prefix="cogvla-train-selfcheck-") as d:
        for name in a.only.split(","):
            t0 = time.perf_counter()
            try:
                result[name] = {"sharded": sharded, "overfit": overfit, "resume": lambda: resume(d)}[name]()
            except Exception as e:  # noqa: BLE001 - reported to the test, which fails with the message
                import traceback
                result[name] = {"error": f"{type(e).__name__}: {e}", "traceback": traceback.format_exc()}
            result[name]["check_wall_s"] = round(time.perf_counter() - t0, 1)
    from train.data.stats import write_json_atomic
    write_json_atomic(a.out, result)
    return 0 if not any("error" in v for v in result.values()) else 1


if __name__ == "__main__":
    sys.exit(main())
