"""End-to-end closed-loop checks on the CPU, in one process, reported as JSON: the suites under
the scripted expert, the physics backends against each other, and ``cogvla eval`` itself.

    python -m eval.selfcheck --out result.json

Physics is the CPU's default, C MuJoCo (``physics="auto"``), except where a check names MJX-JAX.
Everything goes through ``eval.evaluate.evaluate`` (what ``cogvla eval`` runs), two episodes
(two tasks, one initial state each) per suite, and each suite's runs share one compiled chunk
program (same Env, batch and video slots):

* ``suites``: every suite builds and steps; its two tasks are not solved at reset, and the
  scripted expert solves both through the evaluation loop (report and videos written); on spatial
  also through ``envs.env.rollout_expert``, the fully jitted rollout behind ``cogvla experts``;
* ``experts``: the scripted expert on every one of the 40 tasks from EXPERT_STATES initial states
  (``envs.expert_eval.expert_success``, the jitted rollout behind ``cogvla experts``);
* ``equivalence``: the same actions from the same initial states under C MuJoCo and under each
  MJX backend (MJX-Warp on Warp's CPU device, MJX-JAX), 50 control steps
  (``envs.selfcheck.check_equivalence``);
* ``expert_warp``, ``expert_jax``: ``cogvla eval --policy expert`` under MJX-Warp and MJX-JAX,
  short, for the report's format;
* ``divergence``: a NaN in one environment marks only that one diverged, through the loop's
  compiled chunk (``envs.selfcheck.check_divergence``);
* ``render``: both cameras render upright, distinct, non-blank frames (``envs.selfcheck.check_render``);
* ``random``: uniform random actions for spatial's full 220 steps;
* ``determinism``: the random policy twice more with the same seed (and once with another), short;
* ``checkpoint``: tiny trained for two steps by ``train.trainer.train`` into a run directory and
  evaluated from that directory, short;
* ``grid``: ``cogvla grid``'s driver over that run placed as a finished variant: it is evaluated
  and tabled, and a second call skips it;
* ``served``: that checkpoint behind ``cogvla serve``'s server, scored by ``cogvla eval --server``;
* ``shipped``: ``cogvla demo``'s step 4, the committed ``checkpoints/small-spatial`` on its suite's
  first two evaluation initial states per task (held out from its training states), full length.

The test suite runs this in the background (tests/conftest.py) and checks the JSON
(tests/test_sim_rollouts.py, tests/test_eval.py). All 40 tasks x 50 states run on the GPU (README).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time

# Two representative tasks per suite for the CPU sample.
SAMPLE = {"spatial": (0, 3), "object": (0, 6), "goal": (0, 8), "long": (3, 5)}
CKPT_RES = 28                  # the tiny checkpoint's frames; spatial's runs all render at it (one Env)
RES = {"spatial": CKPT_RES, "object": 64, "goal": 64, "long": 64}
EXPERT_STATES = 2             # initial states 0..N-1 of every task for the 40-task expert sample
REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
MODEL = {"image_size": str(CKPT_RES), "train.tensorboard": "false"}


def _eval(root: str, name: str, suite: str = "spatial", **kw) -> dict:
    from eval.evaluate import EvalConfig, evaluate

    cfg = EvalConfig(suites=(suite,), tasks={suite: SAMPLE[suite]}, episodes_per_task=1, resolution=RES[suite],
                     out=os.path.join(root, name), **kw)
    t0 = time.perf_counter()
    res = evaluate(cfg, command=f"eval.selfcheck {name}")
    res["check_wall_s"] = round(time.perf_counter() - t0, 1)
    print(f"eval selfcheck {name}: success {res['success_rate']} in {res['check_wall_s']} s", file=sys.stderr, flush=True)
    return res


def check_suite(root: str, suite: str) -> dict:
    """The expert on the suite's two sample tasks through ``evaluate``, and the state at reset."""
    import jax
    import numpy as np

    from envs.env import make_env

    env = make_env(suite, resolution=RES[suite])
    tids = np.asarray(SAMPLE[suite], np.int32)
    st = env.reset(jax.random.PRNGKey(0), tids, np.zeros(2, np.int32))
    out = {"qpos_shape": list(st.data.qpos.shape), "proprio_shape": list(env.proprio(st).shape),
           "success_at_reset": np.asarray(env.success(st)).tolist()}
    res = _eval(root, f"expert-{suite}", suite, policy="expert", videos=suite == "spatial")
    if suite == "spatial":
        # the fully jitted rollout behind `cogvla experts` and tools/gpu_experts.sh, on the same episodes
        from envs.env import rollout_expert

        t0 = time.perf_counter()
        st = rollout_expert(env, tids, np.zeros(2, np.int32))
        out["jitted_rollout"] = {"solved": np.asarray(st.solved).tolist(), "diverged": np.asarray(st.diverged).tolist(),
                                 "steps": np.asarray(st.t).tolist(), "wall_s": round(time.perf_counter() - t0, 1)}
    out.update(solved=[e["success"] for e in res["per_episode"]], diverged=[e["diverged"] for e in res["per_episode"]],
               steps=[e["length"] for e in res["per_episode"]], wall_s=res["check_wall_s"], report=res)
    return out


def check_experts(states: int = EXPERT_STATES) -> dict:
    """The expert on all 40 tasks from initial states 0..states-1, per suite (physics auto)."""
    from envs.expert_eval import expert_success
    from envs.tasks import SUITES

    out = {}
    for suite in SUITES:
        r = expert_success(suite, states)
        out[suite] = {"physics": r["physics"], "success": r["success"], "wall_s": r["wall_s"],
                      "failed": {t["index"]: [f["init"] for f in t["failed"]] for t in r["tasks"] if t["failed"]},
                      "longest_still": [t["longest_still"] for t in r["tasks"]]}
        print(f"eval selfcheck experts {suite}: {out[suite]}", file=sys.stderr, flush=True)
    return out


def _loop_step(env):
    """One control step through the evaluation loop's compiled chunk program (batch 2, two slots)."""
    import jax.numpy as jnp

    from eval.rollout import CHUNK_SLOTS, _chunk_fn

    run = _chunk_fn(env, CHUNK_SLOTS)
    carry = (jnp.zeros(2, bool), jnp.full(2, env.max_steps, jnp.int32), jnp.zeros(2, bool))

    def step(state, action):
        acts = jnp.zeros((2, CHUNK_SLOTS, 7), jnp.float32).at[:, 0].set(action)
        return run(state, acts, jnp.int32(1), jnp.int32(env.max_steps), carry, jnp.arange(2, dtype=jnp.int32))[0]

    return step


def tiny_run(root: str) -> str:
    """Two full-training steps of tiny (28-pixel frames) on synthetic episodes: a run directory."""
    from train import config as train_config
    from train.selfcheck import synthetic_episodes
    from train.trainer import train

    run = train_config.get("tiny", {**MODEL, "train.steps": "2", "train.batch_size": "2", "train.ckpt_every": "2"})
    out = os.path.join(root, "run-tiny")
    train(run, [(synthetic_episodes("synthetic_libero", 4, 12, CKPT_RES), 1.0)], out, progress=False,
          data_info={"in_memory": {"suite": "synthetic", "resolution": CKPT_RES}}, log=lambda m: None)
    return out


def check_served(root: str, ckpt: str) -> dict:
    """The same checkpoint behind ``cogvla serve``'s server (in a thread here), scored by
    ``cogvla eval --server``: it must give the in-process evaluation's episodes."""
    from eval.serve import checkpoint_server

    srv = checkpoint_server(ckpt, port=0, max_batch=2)
    port = srv.start()
    try:
        return _eval(root, "served", policy="server", server=f"127.0.0.1:{port}", max_steps=24)
    finally:
        srv.stop()


def check_shipped(root: str) -> dict | None:
    """``cogvla demo``'s step 4 (eval/demo.py ``_shipped``) on the committed checkpoint, as
    ``make demo`` runs it; None where the repository has no shipped checkpoint."""
    from eval.demo import DemoConfig, _shipped

    cfg = DemoConfig(out=os.path.join(root, "shipped-demo"), shipped=os.path.join(REPO, DemoConfig.shipped))
    t0 = time.perf_counter()
    res = _shipped(cfg, log=lambda m: print(f"eval selfcheck shipped: {m}", file=sys.stderr, flush=True),
                   progress=False, command="eval.selfcheck shipped")
    if res is not None:
        res.pop("markdown", None)
        res["check_wall_s"] = round(time.perf_counter() - t0, 1)
        print(f"eval selfcheck shipped: {res['successes']}/{res['episodes']} in {res['check_wall_s']} s",
              file=sys.stderr, flush=True)
    return res


def check_converted(root: str, timeout: float = 1200.0) -> dict | None:
    """A checkpoint converted from OFT's PyTorch layout (the parity check, run beside this one by
    tests/conftest.py, which names its JSON in COGVLA_PARITY_JSON) through the same evaluation."""
    path = os.environ.get("COGVLA_PARITY_JSON")
    if not path:
        return None
    t0 = time.perf_counter()
    while not os.path.exists(path):
        if time.perf_counter() - t0 > timeout:
            return {"error": f"the parity check wrote no {path} within {timeout:.0f} s"}
        time.sleep(2)
    with open(path) as f:
        parity = json.load(f)
    if "converted_for_eval" not in parity:
        return {"error": f"the parity check failed: {parity.get('error')}"}
    res = _eval(root, "converted", policy="ckpt", ckpt=parity["converted_for_eval"], max_steps=24)
    res["waited_s"] = round(time.perf_counter() - t0, 1)
    return res


def check_grid(root: str, ckpt: str) -> dict:
    """The grid driver on a finished variant (no training: the trainer is checked above)."""
    import shutil

    from eval.grid import GridConfig, run_grid

    out = os.path.join(root, "grid")
    shutil.copytree(ckpt, os.path.join(out, "base", "seed0", "run"))
    cfg = GridConfig(base="tiny", variants=("base",), steps=2, eval_suites=("spatial",), eval_tasks=SAMPLE["spatial"],
                     eval_episodes_per_task=1, eval_max_steps=16, sets=tuple(MODEL.items()), out=out)
    logs: list[str] = []

    def no_data():
        raise AssertionError("the grid asked for training data although every variant had finished training")

    first = run_grid(cfg, no_data, {"in_memory": {"suite": "spatial"}}, log=logs.append, progress=False)
    again = run_grid(cfg, no_data, {"in_memory": {"suite": "spatial"}}, log=logs.append, progress=False)
    return {"first": first, "again": again, "logs": logs, "files": sorted(os.listdir(out)),
            "eval_files": sorted(os.listdir(os.path.join(out, "base", "seed0", "eval"))),
            "cells": sorted(os.listdir(os.path.join(out, "cells")))}


def main(argv=None) -> int:
    from envs import selfcheck as env_checks
    from envs.env import make_env

    p = argparse.ArgumentParser(prog="python -m eval.selfcheck")
    p.add_argument("--out", required=True)
    p.add_argument("--suites", default="spatial,object,goal,long")
    p.add_argument("--root", default=None, help="the folder its rollouts and runs go in (default: a new temporary one, "
                   "kept for inspection)")
    a = p.parse_args(argv)
    root = a.root or tempfile.mkdtemp(prefix="cogvla-eval-selfcheck-")
    os.makedirs(root, exist_ok=True)
    res: dict = {"root": root, "suites": {}}
    t0 = time.perf_counter()
    for suite in [s for s in a.suites.split(",") if s]:
        res["suites"][suite] = check_suite(root, suite)
    res["experts"] = check_experts()
    # --split train: the same episodes from the training stream's initial states (a memorization check)
    res["expert_train_split"] = _eval(root, "expert-train-split", policy="expert", split="train", videos=False)
    # --split val: from the validation stream's (for choosing checkpoints)
    res["expert_val_split"] = _eval(root, "expert-val-split", policy="expert", split="val", videos=False)
    res["equivalence"] = {}
    for ref in ("warp", "jax"):
        e = res["equivalence"][ref] = env_checks.check_equivalence("spatial", reference=ref)
        print(f"eval selfcheck equivalence mujoco-{ref}: {e['max_eef_dev_m']} m eef, {e['max_object_dev_m']} m "
              f"objects, {e['wall_s']} s", file=sys.stderr, flush=True)
        res[f"expert_{ref}"] = _eval(root, f"expert-{ref}", policy="expert", physics=ref, max_steps=16, videos=False)
    spatial = make_env("spatial", resolution=RES["spatial"])
    res["divergence"] = env_checks.check_divergence("spatial", env=spatial, step=_loop_step(spatial))
    res["render"] = env_checks.check_render("object", env=make_env("object", resolution=RES["object"]))
    res["random"] = _eval(root, "random", policy="random", seed=0, videos=False)
    res["random_again"] = _eval(root, "random_again", policy="random", seed=0, max_steps=40, videos=False)
    res["random_again2"] = _eval(root, "random_again2", policy="random", seed=0, max_steps=40, videos=False)
    res["random_seed1"] = _eval(root, "random_seed1", policy="random", seed=1, max_steps=40, videos=False)
    t1 = time.perf_counter()
    ckpt = tiny_run(root)
    res["train_wall_s"] = round(time.perf_counter() - t1, 1)
    res["checkpoint"] = _eval(root, "checkpoint", policy="ckpt", ckpt=ckpt, max_steps=24)
    res["served"] = check_served(root, ckpt)
    res["grid"] = check_grid(root, ckpt)
    res["shipped"] = check_shipped(root)
    res["converted"] = check_converted(root)
    res["wall_s"] = round(time.perf_counter() - t0, 1)
    from runtime.atomic import write_json

    write_json(a.out, res)
    print(json.dumps({"wall_s": res["wall_s"], **{s: r["solved"] for s, r in res["suites"].items()}}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
