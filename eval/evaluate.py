"""``cogvla eval``: closed-loop success rates of a policy on the MJX suites, with the report.

    res = evaluate(EvalConfig(policy="ckpt", ckpt="runs/tiny", suites=("spatial",), out="runs/eval"))

Protocol (LIBERO's, as OpenVLA-OFT evaluates): for each task, ``episodes_per_task`` seeded initial
states (``envs.demos.init_ids_for``: the first N for seed 0); 10 wait steps with the gripper open;
then the policy is queried on the rendered frames and the robot state, and the first ``replan``
actions of its chunk run open loop; an episode ends at success or at the suite's max steps
(spatial 220, object 280, goal 300, long 520). Every check on the arguments and the checkpoint's
config runs before anything is built or compiled (``preflight``).
"""

from __future__ import annotations

import dataclasses
import os
import shlex
import time

import numpy as np

from envs import tasks as tasks_lib
from envs.env import PHYSICS

POLICIES = ("ckpt", "expert", "random", "server")
ACTION_DIM, STATE_DIM, NUM_CAMERAS = 7, 8, 2


class EvalError(ValueError):
    """A bad evaluation argument or a checkpoint that cannot serve the suites; the message says which."""


@dataclasses.dataclass(frozen=True)
class EvalConfig:
    policy: str = "ckpt"                    # ckpt | expert | random | server
    ckpt: str | None = None                 # a training run or a parameter checkpoint (policy=ckpt)
    server: str | None = None               # a policy server's address, host:port or ws://... (policy=server)
    step: int | None = None                 # a training run's checkpoint step (default: the newest)
    weights: str = "auto"                   # auto | ema | raw: a run's moving average of its weights, or not
    dataset: str | None = None              # which of the checkpoint's statistics unnormalize actions
    suites: tuple[str, ...] = ("spatial", "object", "goal", "long")
    tasks: tuple[int, ...] | dict | None = None   # task indices (every suite), or {suite: indices}; None: all
    episodes_per_task: int = tasks_lib.NUM_INIT_STATES
    seed: int = 0
    # which initial states: "eval" (held out from every demonstration: the protocol) or "train" (the
    # demonstrations' own: a memorization check against the held-out rate, never a policy's score)
    split: str = "eval"
    nenv: int | None = None                 # episodes per lockstep batch; None: auto
    replan: int | None = None               # actions run per query; None: the policy's chunk
    max_steps: int | None = None            # None: the suite's (LIBERO's); shorter only for smoke runs
    resolution: int | None = None           # render size; None: the training data's (see resolution_for)
    physics: str = "auto"
    videos: bool = True
    random_chunk: int = 8
    out: str = "runs/eval"
    overwrite: bool = False


def _check(ok: bool, field: str, expected: str, got) -> None:
    if not ok:
        raise EvalError(f"{field}: expected {expected}, got {got!r}")


def preflight(cfg: EvalConfig):
    """Every argument check, and the checkpoint's config against the suites, before any build or
    compile. Returns the checkpoint's model config (None for built-in policies)."""
    _check(cfg.policy in POLICIES, "--policy", f"one of {list(POLICIES)}", cfg.policy)
    _check(cfg.weights in ("auto", "ema", "raw"), "--weights", "auto, ema or raw", cfg.weights)
    _check(cfg.split in tasks_lib.SPLITS, "--split", " or ".join(tasks_lib.SPLITS), cfg.split)
    _check(cfg.weights == "auto" or cfg.policy == "ckpt", "--weights", "auto unless the policy is a checkpoint",
           cfg.weights)
    _check(bool(cfg.suites), "--suites", "a comma-separated list of suites", cfg.suites)
    for s in cfg.suites:
        _check(s in tasks_lib.SUITES, "--suites", f"names from {list(tasks_lib.SUITES)}", s)
    _check(len(set(cfg.suites)) == len(cfg.suites), "--suites", "each suite once", cfg.suites)
    for s in cfg.suites:
        t = tasks_for(cfg, s)
        _check(len(t) > 0 and all(isinstance(i, (int, np.integer)) and 0 <= i < 10 for i in t), "--tasks",
               "task indices in 0..9 (every suite has 10)", cfg.tasks)
    from envs.initstates import num_states

    n_states = num_states(cfg.split)
    _check(1 <= cfg.episodes_per_task <= n_states, "--episodes-per-task",
           f"1..{n_states} ({cfg.split} initial states per task)", cfg.episodes_per_task)
    _check(cfg.nenv is None or cfg.nenv >= 1, "--nenv", "a positive int or 'auto'", cfg.nenv)
    _check(cfg.max_steps is None or cfg.max_steps >= 1, "--max-steps", "a positive int", cfg.max_steps)
    _check(cfg.resolution is None or cfg.resolution >= 8, "--resolution", "an int >= 8", cfg.resolution)
    _check(cfg.physics in PHYSICS, "--physics", ", ".join(PHYSICS), cfg.physics)
    if os.path.exists(os.path.join(cfg.out, "results.json")) and not cfg.overwrite:
        raise EvalError(f"--out {cfg.out}: holds results.json from an earlier evaluation; pass --overwrite "
                        f"to replace it, or choose another --out")
    model = None
    chunk = {"expert": 1, "random": cfg.random_chunk}.get(cfg.policy)
    if cfg.policy == "server":
        from eval.policy import PolicyError
        from eval.remote import RemotePolicy

        _check(bool(cfg.server), "--server", "a policy server's host:port (cogvla serve)", cfg.server)
        try:
            probe = RemotePolicy(cfg.server, timeout=30)
        except PolicyError as e:
            raise EvalError(str(e)) from None
        chunk = probe.chunk
        probe.close()
    if cfg.policy == "ckpt":
        from train.checkpoint import CheckpointError, load_config

        _check(cfg.ckpt is not None, "--ckpt", "a checkpoint directory (or --policy expert|random)", cfg.ckpt)
        try:
            model = load_config(cfg.ckpt)
        except CheckpointError as e:
            raise EvalError(str(e)) from None
        a = model.action
        if a.dim != ACTION_DIM or a.proprio_dim != STATE_DIM:
            raise EvalError(f"--ckpt {cfg.ckpt}: config '{model.name}' predicts {a.dim}-D actions from "
                            f"{a.proprio_dim}-D proprio; the LIBERO suites need action.dim={ACTION_DIM} "
                            f"(dpos, drot, gripper) and action.proprio_dim={STATE_DIM}")
        from cogvla_jax.models import num_images
        if num_images(model) > NUM_CAMERAS:
            raise EvalError(f"--ckpt {cfg.ckpt}: config '{model.name}' takes {num_images(model)} images; the "
                            f"suites render {NUM_CAMERAS} cameras (agentview, wrist)")
        chunk = a.chunk
    shortest = min(cfg.max_steps or tasks_lib.MAX_STEPS[s] for s in cfg.suites)
    if chunk > shortest:
        raise EvalError(f"the policy's action chunk is {chunk} steps, longer than the shortest episode "
                        f"({shortest} steps)")
    if cfg.replan is not None:
        _check(1 <= cfg.replan <= chunk, "--replan", f"1..{chunk} (the policy's chunk size)", cfg.replan)
    return model


# The evaluation's flags as commands that also train name them (cogvla demo, cogvla grid)
EVAL_FLAGS = {"--suites": "--eval-suites", "--tasks": "--eval-tasks", "--episodes-per-task": "--eval-episodes-per-task",
              "--max-steps": "--eval-max-steps"}


def preflight_as(cfg: EvalConfig, flags: dict[str, str] = EVAL_FLAGS):
    """``preflight``, for a command that takes the evaluation's arguments under other flags: its
    errors name those flags (``--eval-episodes-per-task: expected 1..50 ...``)."""
    try:
        return preflight(cfg)
    except EvalError as e:
        msg = str(e)
        for ours, theirs in flags.items():
            msg = msg.replace(f"{ours}:", f"{theirs}:")
        raise EvalError(msg) from None


def tasks_for(cfg: EvalConfig, suite: str) -> list[int]:
    if cfg.tasks is None:
        return list(range(10))
    if isinstance(cfg.tasks, dict):
        if suite not in cfg.tasks:
            raise EvalError(f"tasks: no entry for suite {suite!r} (have {sorted(cfg.tasks)})")
        return [int(t) for t in cfg.tasks[suite]]
    return [int(t) for t in cfg.tasks]


def resolution_for(cfg: EvalConfig, loaded, preferred: int | None = None) -> int:
    """Render size: --resolution; else the in-memory training data's; else 256 for 224-pixel models
    (LIBERO renders 256 and OpenVLA resizes to 224), the model's size below that; without a model,
    ``preferred`` (a policy server's) or 128."""
    if cfg.resolution:
        return cfg.resolution
    if loaded is None:
        return preferred or 128
    data = loaded.data or {}
    if isinstance(data.get("in_memory"), dict) and data["in_memory"].get("resolution"):
        return int(data["in_memory"]["resolution"])
    from cogvla_jax.models import is_state_policy
    if is_state_policy(loaded.config):
        return 128     # a state policy sees no frames: the size of the videos only
    return 256 if loaded.config.image_size >= 224 else loaded.config.image_size


def auto_nenv(episodes: int) -> int:
    """Every episode of a suite in one batch on a GPU (up to 512); 64 at a time on a CPU."""
    from envs.env import has_nvidia_gpu

    return min(episodes, 512 if has_nvidia_gpu() else 64)


def checkpoint_policies(loaded, cfg: EvalConfig) -> dict:
    """{suite: CheckpointPolicy}. One model trained on several suites holds each one's statistics
    (cogvla_<suite>, as ``cogvla train --in-memory spatial,goal`` names them): without --dataset,
    each suite is unnormalized with its own, as OpenVLA's LIBERO evaluation picks unnorm_key."""
    from eval import policy as policy_lib

    names = sorted(loaded.statistics)
    if cfg.dataset is not None or len(names) <= 1:
        pol = policy_lib.CheckpointPolicy(loaded, cfg.dataset)
        return {s: pol for s in cfg.suites}
    out = {}
    for s in cfg.suites:
        name = f"cogvla_{s}"
        if name not in loaded.statistics:
            raise EvalError(f"--dataset: the checkpoint has statistics for {names} and none named {name!r} for "
                            f"suite {s!r}; name the dataset whose normalization to use")
        out[s] = policy_lib.CheckpointPolicy(loaded, name)
    return out


def evaluate(cfg: EvalConfig, *, progress: bool = False, command: str | None = None, policy=None,
             log=None) -> dict:
    """Run the evaluation and write the report under ``cfg.out``. ``policy``: a ``Policy`` or a
    factory ``env -> Policy`` to evaluate instead of ``cfg.policy`` (library use)."""
    import jax

    from envs.demos import init_ids_for
    from envs.env import episode_grid, make_env
    from eval import policy as policy_lib
    from eval.report import latency_stats, suite_results, write_gif, write_report
    from eval.rollout import run_episodes
    from train.metrics import Progress

    log = log or (lambda m: None)
    preflight(cfg)
    t_all = time.perf_counter()
    loaded = None
    if policy is None and cfg.policy == "ckpt":
        from train.checkpoint import load

        loaded = load(cfg.ckpt, step=cfg.step, weights=cfg.weights)
        ckpt_policies = checkpoint_policies(loaded, cfg)
    remote = None
    if policy is None and cfg.policy == "server":
        from eval.remote import RemotePolicy

        remote = RemotePolicy(cfg.server)
    res_px = resolution_for(cfg, loaded, remote and remote.metadata.get("observation", {}).get("preferred_image_size"))
    init_ids = init_ids_for(cfg.episodes_per_task, cfg.seed, split=cfg.split, flag="--episodes-per-task")
    if cfg.split == "train":
        log("cogvla eval: --split train scores the initial states that demonstrations start from (the first N "
            "of each task's training stream): a memorization check to set beside the held-out rate, not a score")
    elif cfg.split == "val":
        log("cogvla eval: --split val scores the validation states (no demonstration starts from them): for "
            "choosing among checkpoints, not a score; the one chosen is scored on the evaluation states")
    setup = time.perf_counter() - t_all
    total = sum(len(tasks_for(cfg, s)) for s in cfg.suites) * len(init_ids)
    bar = Progress(total, 0, progress, desc="episodes", unit="ep")
    suites, episodes, videos = {}, [], []
    wall = dict(sim=0.0, render=0.0, policy=0.0, videos=0.0)
    latency, batch, physics, described = [], 0, None, None
    try:
        for suite in cfg.suites:
            t0 = time.perf_counter()
            env = make_env(suite, physics=cfg.physics, resolution=res_px)
            physics = env.physics
            if policy is not None:
                pol = policy(env) if not isinstance(policy, policy_lib.Policy) else policy
            elif cfg.policy == "ckpt":
                pol = ckpt_policies[suite]
            elif cfg.policy == "server":
                pol = remote
            elif cfg.policy == "expert":
                pol = policy_lib.ExpertPolicy(env)
            else:
                pol = policy_lib.RandomPolicy(cfg.random_chunk, cfg.seed)
            described = pol.describe()
            tid, iid = episode_grid(tasks_for(cfg, suite), init_ids)
            nenv = cfg.nenv or auto_nenv(len(tid))
            setup += time.perf_counter() - t0
            bar.update(0, suite=suite)
            log(f"cogvla eval: {suite}: {len(tid)} episodes, {nenv} at a time, {env.physics} physics, "
                f"{res_px}px, policy {pol.name}")
            ep = run_episodes(env, pol, tid, iid, replan=cfg.replan or pol.chunk, batch_size=nenv,
                              max_steps=cfg.max_steps, seed=cfg.seed, videos=cfg.videos, on_done=bar.update,
                              split=cfg.split)
            for k in ("sim", "render", "policy"):
                wall[k] += ep.timing[k]
            latency += ep.timing["latency"]
            batch = max(batch, ep.timing["batch"])
            suites[suite] = suite_results(suite, env.tasks, ep)
            episodes += [{"suite": suite, "task": int(t), "init": int(i), "success": bool(s), "length": int(n),
                          "diverged": bool(d), "final_state": [float(x) for x in f]}
                         for t, i, s, n, d, f in zip(ep.task_id, ep.init_id, ep.success, ep.length, ep.diverged,
                                                     ep.final_state)]
            if cfg.videos:
                t0 = time.perf_counter()
                for task, rec in sorted(ep.videos.items()):
                    path = os.path.join(cfg.out, "videos", f"{suite}_task{task:02d}.gif")
                    frames = _video_frames(env, *rec[:3], batch=ep.timing["batch"])
                    outcome = "success" if rec[3] else "failure"
                    write_gif(path, _upscale(frames), f"{suite}/{task} init {rec[4]} ({outcome}): "
                              f"{env.tasks[task].instruction}")
                    videos.append(os.path.relpath(path, cfg.out))
                wall["videos"] += time.perf_counter() - t0
    finally:
        bar.close()
        if remote is not None:
            remote.close()
    wall.update(setup=setup, total=time.perf_counter() - t_all)
    res = {
        "command": command or "eval.evaluate.evaluate(...)",
        "policy": described, "device": str(jax.devices()[0].device_kind), "platform": jax.devices()[0].platform,
        "physics": physics, "render": env.render_backend, "resolution": res_px, "episodes": len(episodes),
        "protocol": {"seed": cfg.seed, "split": cfg.split, "episodes_per_task": cfg.episodes_per_task,
                     "init_ids": init_ids.tolist(),
                     "tasks": {s: tasks_for(cfg, s) for s in cfg.suites}, "wait_steps": tasks_lib.NUM_WAIT_STEPS,
                     "replan": cfg.replan or described["chunk"],
                     "max_steps": {s: cfg.max_steps or tasks_lib.MAX_STEPS[s] for s in cfg.suites},
                     "libero_max_steps": cfg.max_steps is None},
        **_overall(episodes), "suites": suites,
        "policy_latency": latency_stats(latency, batch),
        "wall_s": {k: round(v, 2) for k, v in wall.items()},
        "videos": videos, "per_episode": episodes,
    }
    res["files"] = write_report(res, cfg.out)
    return res


def _overall(episodes: list[dict]) -> dict:
    from eval.report import rate

    r = rate(np.asarray([e["success"] for e in episodes], bool))
    return {"success_rate": r["success_rate"], "ci95": r["ci95"], "successes": r["successes"],
            "diverged": int(sum(e["diverged"] for e in episodes))}


def _video_frames(env, qpos, mocap_pos, mocap_quat, batch: int) -> np.ndarray:
    """Frames (T, 2, H, W, 3) of an episode's recorded poses, rendered ``batch`` at a time (the
    episode batch's renderer, already compiled for a policy that looks); at most 250 frames (a
    longer episode is subsampled)."""
    stride = -(-len(qpos) // 250)
    return env.render_poses_batched(qpos[::stride], mocap_pos[::stride], mocap_quat[::stride], batch)


def _upscale(frames: np.ndarray, min_size: int = 128) -> np.ndarray:
    f = -(-min_size // frames.shape[2])
    return frames.repeat(f, 2).repeat(f, 3) if f > 1 else frames


def command_line(argv) -> str:
    return "cogvla " + " ".join(shlex.quote(a) for a in argv)
