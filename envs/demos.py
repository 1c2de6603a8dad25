"""Expert demonstrations from batched rollouts: record every step, keep the successes, drop the
no-ops, render the kept steps.

    demos = collect_demos(make_env("spatial", resolution=128), task_ids, init_ids)   # training states

Demonstrations start from the training split of initial states (``split="train"``, disjoint from
the 50 evaluation states per task that ``cogvla eval`` scores), unless told otherwise.

One step of a demonstration is (observation before the action, the action), as in LIBERO's
demos: the last kept step is the action after which the goals held. ``Demos`` is flat over the
kept steps of every successful episode (``lengths`` splits it), and holds everything both the
RLDS writer (``train.data.rlds``) and the in-memory source (``train.data.memory``) need.

No-ops are removed as OpenVLA's ``no_noops`` datasets remove them: a step is dropped when the
norm of its six arm dimensions is below 1e-4 and its gripper command equals the last kept step's
(the first step only needs the small arm action). OpenVLA replays the kept actions in LIBERO to
regenerate the frames; here the recorded trajectory is kept as it was simulated, so a dropped
step's frame is simply missing.
"""

from __future__ import annotations

import dataclasses
import functools
import sys
import time

import jax
import jax.numpy as jnp
import numpy as np

from envs import tasks as tasks_lib
from envs.env import PRIVILEGED_DIM, Env, padded_batches, settle
from envs.experts import ARM_STEP_MAX

NOOP_THRESHOLD = 1e-4


@dataclasses.dataclass
class Demos:
    """Kept steps of the successful episodes, flat (N = lengths.sum()), on the host."""

    suite: str
    split: str                # which initial states: "train" (the default) or "eval"
    task_id: np.ndarray       # (E,) int32
    init_id: np.ndarray       # (E,) int32, within the split
    instruction: list[str]    # (E,)
    lengths: np.ndarray       # (E,) kept steps per episode
    state: np.ndarray         # (N, 8) float32: eef position, eef axis-angle, finger joints
    joint_state: np.ndarray   # (N, 7) float32: arm joints
    action: np.ndarray        # (N, 7) float32, as sent to the environment (gripper -1 open, +1 close)
    frames: np.ndarray | None  # (N, 2, H, W, 3) uint8: agentview, wrist; upright (None: not rendered)
    summary: dict             # per task: attempted, succeeded, steps kept and dropped
    privileged: np.ndarray | None = None  # (N, PRIVILEGED_DIM) float32: ``Env.privileged`` before each action
    # (N,) int32, with noise every M > 1 steps only: the kicks (noisy steps) of the episode before each
    # kept step, so that a chunk of K steps from kept step t saw none where kick_count[t + K - 1] ==
    # kick_count[t] (``train.data.transforms.clean_chunk_starts``)
    kick_count: np.ndarray | None = None

    @property
    def num_episodes(self) -> int:
        return int(len(self.lengths))

    def episode_actions(self) -> dict:
        """{(task, init): (L, 7) actions} of every kept episode."""
        ends = np.cumsum(self.lengths)
        return {(int(t), int(i)): self.action[e - n:e]
                for t, i, n, e in zip(self.task_id, self.init_id, self.lengths, ends)}

    def file_path(self, e: int) -> str:
        """episode_metadata/file_path: names the suite, task and initial state (``init07`` for an
        evaluation state, ``train07`` for a training state)."""
        word = "init" if self.split == "eval" else self.split
        return f"cogvla/{self.suite}/task{int(self.task_id[e]):02d}/{word}{int(self.init_id[e]):02d}"


def noop_mask(action: np.ndarray) -> np.ndarray:
    """(L, 7) actions of one episode -> (L,) bool, True where OpenVLA's rule drops the step.

    OpenVLA compares the gripper with the last *kept* action; a dropped step has the same gripper
    as the last kept one, so comparing with the previous step is the same rule."""
    small = np.linalg.norm(action[:, :6], axis=-1) < NOOP_THRESHOLD
    same_grip = np.ones(len(action), bool)
    same_grip[1:] = action[1:, 6] == action[:-1, 6]
    return small & same_grip


def dart_noise(key, noise, batch: int, dtype=jnp.float32):
    """(batch, 6) Gaussian noise for the executed arm actions: std ``noise`` times the experts'
    largest step in each dimension (``experts.ARM_STEP_MAX``), in action units."""
    return noise * jnp.asarray(ARM_STEP_MAX, dtype) * jax.random.normal(key, (batch, 6), dtype)


@functools.lru_cache(maxsize=None)
def _record_fn(env: Env, T: int, wait_steps: int, every: int = 1):
    """jit: (State, key, noise) -> per-step (T, B, ...) arrays of the closed-loop expert, after the
    wait steps. With ``noise`` > 0 the executed arm actions get Gaussian noise whose standard
    deviation is ``noise`` times the experts' largest step in each dimension
    (``experts.ARM_STEP_MAX``: 0.1 is 2.5 mm of translation, 0.5 mrad of tilt and 15 mrad of turn
    a step; the sum clipped to [-1, 1]) while the expert's own actions are recorded (DART: the
    data show how the expert recovers from the states the noise leads to). ``every`` = M > 1: the
    noise only on every M-th step (from a random phase per episode), recorded as ``kicked``, so
    that the chunks that see no kick keep clean labels: an expert's action after a kick corrects
    it, which no state before the kick shows."""
    sc = env.scene

    def run(state, key, noise):
        state = settle(env, state, wait_steps)
        phase = jnp.zeros(state.t.shape, jnp.int32)
        if every > 1:          # (every step's noise keeps the key stream it had before kicks existed)
            key, kp = jax.random.split(key)
            phase = jax.random.randint(kp, state.t.shape, 0, every)     # each episode's first kick

        def body(s, kt):
            k, t = kt
            d = s.data
            obs = dict(qpos=d.qpos, mocap_pos=d.mocap_pos, mocap_quat=d.mocap_quat, state=env.proprio(s),
                       joint_state=d.qpos[:, sc.arm_qpos_adr], privileged=env._privileged_impl(s))
            a, s = env._expert_impl(s)
            kicked = (noise > 0) & ((t - phase) % every == 0)
            eps = dart_noise(k, noise, a.shape[0], a.dtype) * kicked[:, None]
            executed = a.at[:, :6].set(jnp.clip(a[:, :6] + eps, -1.0, 1.0))
            s = env._step_impl(s, executed)          # also latches ``solved`` (goals held, not diverged)
            return s, dict(obs, action=a, solved=s.solved, kicked=kicked)

        return jax.lax.scan(body, state, (jax.random.split(key, T), jnp.arange(T)))

    return jax.jit(run)


def record_expert(env: Env, task_ids, init_ids, num_steps: int | None = None,
                  wait_steps: int = tasks_lib.NUM_WAIT_STEPS, split: str = "train", noise: float = 0.0,
                  seed: int = 0, noise_every: int = 1) -> dict:
    """Roll the expert out on a batch from initial states ``init_ids`` of ``split`` and return host
    arrays, time-major (T, B, ...). ``noise``: see ``_record_fn`` (0: the expert's actions are run)."""
    if not (isinstance(noise, (int, float)) and 0.0 <= noise <= 1.0):
        raise ValueError(f"noise: expected a standard deviation in [0, 1] (action units); got {noise!r}")
    state = env.reset(jax.random.PRNGKey(0), task_ids, init_ids, split=split)
    T = env.max_steps if num_steps is None else num_steps
    if not (isinstance(noise_every, int) and not isinstance(noise_every, bool) and noise_every >= 1):
        raise ValueError(f"noise_every: expected an int >= 1 (noise on every step: 1); got {noise_every!r}")
    _, rec = _record_fn(env, T, wait_steps, noise_every)(state, jax.random.PRNGKey(seed), jnp.float32(noise))
    return jax.tree.map(np.asarray, rec)


class _Progress:
    """A one-line progress bar on stderr (only when it is a terminal, or when forced)."""

    def __init__(self, label: str, total: int, enabled: bool | None = None):
        self.label, self.total, self.n, self.t0 = label, max(total, 1), 0, time.perf_counter()
        self.enabled = sys.stderr.isatty() if enabled is None else enabled

    def update(self, k: int = 1, note: str = "") -> None:
        self.n += k
        if not self.enabled:
            return
        frac = min(self.n / self.total, 1.0)
        bar = "#" * int(30 * frac) + "." * (30 - int(30 * frac))
        end = "\n" if self.n >= self.total else ""
        print(f"\r{self.label} [{bar}] {self.n}/{self.total} {time.perf_counter() - self.t0:6.1f} s {note}",
              end=end, file=sys.stderr, flush=True)


def collect_demos(env: Env, task_ids, init_ids, *, split: str = "train", batch_size: int | None = None,
                  render_batch: int = 64, progress: bool | None = None, render: bool = True,
                  noise: float = 0.0, noise_every: int = 1) -> Demos:
    """Roll the expert out on every (task, init) pair of ``split``'s initial states, keep the
    successes, drop no-ops, render (unless ``render=False``: ``frames`` is None, for uses that
    need only the actions and states). ``noise`` > 0: DART-style noise on the executed arm
    actions (``_record_fn``); the recorded actions stay the expert's, so they do not replay.
    ``noise_every`` = M > 1: on every M-th step only, counted in ``Demos.kick_count``."""
    tid, iid = np.asarray(task_ids, np.int32), np.asarray(init_ids, np.int32)
    n = len(tid)
    bs = n if batch_size is None else min(batch_size, n)
    bar = _Progress(f"{env.cfg.suite}: expert rollouts", n, progress)
    eps = []   # (task, init, rec slice dict) per successful episode
    attempted = np.bincount(tid, minlength=len(env.tasks))
    succeeded = np.zeros(len(env.tasks), np.int64)
    dropped = np.zeros(len(env.tasks), np.int64)
    kicks = noise > 0 and noise_every > 1        # noise on some steps only: count them (Demos.kick_count)
    for b, (_, k, t_ids, i_ids) in enumerate(padded_batches(tid, iid, bs)):
        rec = record_expert(env, t_ids, i_ids, split=split, noise=noise, seed=b, noise_every=noise_every)
        for b in range(k):
            ok = rec["solved"][:, b]
            if not ok.any():
                continue
            L = int(np.argmax(ok)) + 1                # through the step whose action reached the goals
            keep = ~noop_mask(rec["action"][:L, b])
            idx = np.flatnonzero(keep)
            succeeded[t_ids[b]] += 1
            dropped[t_ids[b]] += L - len(idx)
            ep = {key: v[idx, b] for key, v in rec.items() if key not in ("solved", "kicked")}
            if kicks:             # the kicks before each kept step (raw steps, the dropped no-ops' included)
                ep["kick_count"] = np.concatenate([[0], np.cumsum(rec["kicked"][:L, b])])[idx].astype(np.int32)
            eps.append((int(t_ids[b]), int(i_ids[b]), ep))
        bar.update(k)
    lengths = np.asarray([len(e[2]["action"]) for e in eps], np.int64)
    cat = {key: (np.concatenate([e[2][key] for e in eps]) if eps else None)
           for key in ("qpos", "mocap_pos", "mocap_quat", "state", "joint_state", "action", "privileged")
           + (("kick_count",) if kicks else ())}
    N = int(lengths.sum())
    res = env.cfg.resolution
    frames = None
    if render:
        rbar = _Progress(f"{env.cfg.suite}: rendering", N, progress)
        frames = (env.render_poses_batched(cat["qpos"], cat["mocap_pos"], cat["mocap_quat"], render_batch, rbar.update)
                  if N else np.zeros((0, 2, res, res, 3), np.uint8))
    kept = np.bincount(np.asarray([e[0] for e in eps], np.int64), weights=lengths, minlength=len(env.tasks))
    summary = {"suite": env.cfg.suite, "split": split, "physics": env.physics, "render": env.render_backend,
               "resolution": res, "noise": float(noise), "noise_every": int(noise_every),
               "episodes_attempted": int(n), "episodes_kept": len(eps), "steps": N,
               "expert_success": float(len(eps) / max(n, 1)),
               "tasks": [{"index": t, "instruction": env.tasks[t].instruction, "attempted": int(attempted[t]),
                          "succeeded": int(succeeded[t]), "steps": int(kept[t]), "noops_dropped": int(dropped[t])}
                         for t in range(len(env.tasks)) if attempted[t]]}
    f32 = lambda k: (cat[k] if cat[k] is not None else np.zeros((0, 8 if k == "state" else 7))).astype(np.float32)  # noqa: E731
    return Demos(suite=env.cfg.suite, split=split, task_id=np.asarray([e[0] for e in eps], np.int32),
                 init_id=np.asarray([e[1] for e in eps], np.int32),
                 instruction=[env.tasks[e[0]].instruction for e in eps], lengths=lengths,
                 state=f32("state"), joint_state=f32("joint_state"), action=f32("action"), frames=frames,
                 privileged=(cat["privileged"] if N else np.zeros((0, PRIVILEGED_DIM))).astype(np.float32),
                 summary=summary,
                 kick_count=(cat["kick_count"] if N else np.zeros((0,), np.int32)) if kicks else None)


def init_ids_for(episodes_per_task: int, seed: int = 0, split: str = "eval", flag: str = "episodes_per_task") -> np.ndarray:
    """Which initial states of ``split`` a run uses: the first N for seed 0, else N drawn without
    replacement. ``flag``: how the caller names the count, for the error (a command-line flag)."""
    from envs.initstates import num_states

    n = num_states(split)
    if not 1 <= episodes_per_task <= n:
        raise ValueError(f"{flag}: expected 1..{n} ({split} initial states per task), got {episodes_per_task}")
    return pick_states(n, episodes_per_task, seed)


def pick_states(n: int, k: int, seed: int = 0) -> np.ndarray:
    """k of a task's n initial states: the first k for seed 0 (LIBERO's and OpenVLA-OFT's protocol),
    else k drawn without replacement, sorted; (k,) int32."""
    if seed == 0:
        return np.arange(k, dtype=np.int32)
    return np.sort(np.random.default_rng(seed).choice(n, k, replace=False)).astype(np.int32)
