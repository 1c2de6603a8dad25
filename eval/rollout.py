"""The batched closed-loop episode loop: reset, settle, query the policy, run its chunk, repeat.

    out = run_episodes(env, policy, task_ids, init_ids, replan=8, batch_size=500)

One batch of B episodes runs in lockstep. Each query renders the cameras (when the policy needs
frames), asks the policy for a (B, K, 7) chunk, and runs its first ``replan`` actions open loop in
one jitted ``fori_loop`` over the physics (``_chunk_fn``). An episode succeeds at the first step after which its
task's goals hold (``State.solved``), within the suite's max steps; the batch stops as soon as every
episode has succeeded, diverged or run out of steps. The host synchronizes once per query, which
the rendering and the policy need anyway.

Episodes are numbered in the order given; a short last batch is padded with repeats of its first
episode (one compiled batch size) and the padding is dropped from the results.
"""

from __future__ import annotations

import dataclasses
import functools
import time

import jax
import jax.numpy as jnp
import numpy as np

from envs import tasks as tasks_lib
from envs.env import WAIT_ACTION, Env, State, padded_batches
from eval.policy import Policy, PolicyError, PolicyInput


@dataclasses.dataclass
class Episodes:
    """Per-episode outcomes (E,), in the order the episodes were given, plus timings."""

    task_id: np.ndarray
    init_id: np.ndarray
    success: np.ndarray        # bool
    length: np.ndarray         # control steps to success, else the max steps
    diverged: np.ndarray       # bool: the physics blew up before success (counted as failed)
    final_state: np.ndarray    # (E, 8) the robot state when the batch stopped (a determinism fingerprint)
    videos: dict               # task id -> (qpos, mocap_pos, mocap_quat, success, init id) of its first episode
    timing: dict               # seconds: sim, render, policy; queries; policy latency per query


CHUNK_SLOTS = 8   # the compiled chunk length: policies with K <= 8 (all of LIBERO's) share one program


@functools.lru_cache(maxsize=None)
def _chunk_fn(env: Env, K: int):
    """jit: (State, (B, K, 7) actions, n, max steps, outcome carry, (V,) video episode indices) ->
    the State after the first n actions, the carry, and the poses of the video episodes after each
    step ((K, V, ...); rows past n are zeros). n and the max steps are traced and V is a shape, so
    one compilation serves every query, the wait steps, every policy and every batch of a run."""

    def run(state: State, actions, n, max_steps, carry, video):
        buf = jax.tree.map(lambda x: jnp.zeros((K, *x.shape), x.dtype), _poses(state, video))

        def body(i, c):
            s, succ, length, div, buf = c
            s = env._step_impl(s, jax.lax.dynamic_index_in_dim(actions, i, 1, keepdims=False))
            within = s.t <= max_steps
            new = s.solved & ~succ & within
            length = jnp.where(new, s.t, length)
            div = div | (s.diverged & ~succ & within)
            buf = jax.tree.map(lambda b, x: b.at[i].set(x), buf, _poses(s, video))
            return s, succ | new, length, div, buf

        s, succ, length, div, buf = jax.lax.fori_loop(0, n, body, (state, *carry, buf))
        return s, (succ, length, div), buf

    return jax.jit(run, donate_argnums=(0,))


def _poses(state: State, idx):
    d = state.data
    return d.qpos[idx], d.mocap_pos[idx], d.mocap_quat[idx]


def settle(run, state: State, K: int, wait_steps: int, carry, video) -> State:
    """LIBERO's wait steps through the episode loop's compiled chunk; then the step count and
    ``solved`` restart (as ``envs.env.settle``, which runs them in one scan)."""
    wait = jnp.broadcast_to(jnp.asarray(WAIT_ACTION, jnp.float32), (state.t.shape[0], K, 7))
    for lo in range(0, wait_steps, K):
        state, _, _ = run(state, wait, jnp.int32(min(K, wait_steps - lo)), jnp.int32(wait_steps), carry, video)
    return state.replace(t=jnp.zeros_like(state.t), solved=jnp.zeros_like(state.solved))


def run_batch(env: Env, policy: Policy, task_ids: np.ndarray, init_ids: np.ndarray, *, replan: int,
              max_steps: int, wait_steps: int = tasks_lib.NUM_WAIT_STEPS, seed: int = 0, video=(),
              video_slots: int = 0, real: int | None = None, on_done=None, split: str = "eval",
              on_query=None) -> dict:
    """One lockstep batch. ``video``: batch indices whose poses are kept every step (for videos),
    padded to ``video_slots`` (a fixed count keeps one compilation across batches).
    ``on_done(k)`` is called with the number of episodes that finished since the last call, of the
    first ``real`` (the rest pad the batch). ``split``: which initial states ``init_ids`` index
    ("eval", LIBERO's protocol; "train" only for diagnostics such as replaying demonstrations).
    ``on_query(q, state, chunk)``, if given, sees the State before query q and the chunk the
    policy returned (``eval.trace`` logs episodes with it)."""
    B = len(task_ids)
    tm = dict(sim=0.0, render=0.0, policy=0.0, queries=0, latency=[])
    video = [int(v) for v in video]
    slots = max(video_slots, len(video))
    vid = jnp.asarray(video + [0] * (slots - len(video)), jnp.int32)
    carry = (jnp.zeros(B, bool), jnp.full(B, max_steps, jnp.int32), jnp.zeros(B, bool))
    K = max(CHUNK_SLOTS, replan)
    run = _chunk_fn(env, K)
    t0 = time.perf_counter()
    state = env.reset(jax.random.PRNGKey(seed), task_ids, init_ids, split=split)
    state = settle(run, state, K, wait_steps, carry, vid)
    jax.block_until_ready(state.t)
    tm["sim"] += time.perf_counter() - t0
    policy.reset(task_ids=np.asarray(task_ids), init_ids=np.asarray(init_ids), seed=seed)
    instructions = env.instructions(task_ids)
    poses = [jax.tree.map(lambda x: np.asarray(x)[None], _poses(state, vid))] if video else []
    n, T = jnp.int32(replan), jnp.int32(max_steps)
    finished = 0
    for q in range(-(-max_steps // replan)):
        frames = None
        if policy.needs_frames:
            t0 = time.perf_counter()
            frames = jax.block_until_ready(env.render(state))
            tm["render"] += time.perf_counter() - t0
        t0 = time.perf_counter()
        chunk = policy.act(PolicyInput(frames=frames, state=env.proprio(state), instructions=instructions,
                                       task_ids=np.asarray(task_ids), env_state=state,
                                       privileged=env.privileged(state) if policy.needs_privileged else None))
        chunk = jax.block_until_ready(chunk)
        dt = time.perf_counter() - t0
        if on_query is not None:
            on_query(q, state, chunk)
        tm["policy"] += dt
        tm["latency"].append(dt)
        tm["queries"] += 1
        shape = tuple(getattr(chunk, "shape", ()))
        if len(shape) != 3 or shape[0] != B or shape[1] < replan or shape[2] != 7:
            raise PolicyError(f"policy {policy.name!r} returned actions of shape {shape}; expected (B={B}, K>={replan}, 7)")
        t0 = time.perf_counter()
        # through the host: whatever device or sharding the policy returns on, the compiled chunk
        # program sees the same input (B x K x 7 floats, a negligible copy)
        acts = jnp.asarray(np.asarray(chunk[:, :replan], np.float32))
        if replan < K:
            acts = jnp.pad(acts, ((0, 0), (0, K - replan), (0, 0)))
        state, carry, p = run(state, acts, n, T, carry, vid)
        succ, length, div = (np.asarray(x) for x in carry)   # the one sync per query
        tm["sim"] += time.perf_counter() - t0
        if video:
            poses.append(jax.tree.map(lambda x: np.asarray(x)[:replan], p))
        done = succ | div | ((q + 1) * replan >= max_steps)    # every episode has taken (q + 1) * replan steps
        if on_done is not None:
            on_done(int(done[:real].sum()) - finished)
        finished = int(done[:real].sum())
        if done.all():
            break
    rec = {}
    if video:
        q, mp, mq = (np.concatenate([p[k] for p in poses]) for k in range(3))
        rec = {j: (q[: length[j] + 1, n], mp[: length[j] + 1, n], mq[: length[j] + 1, n]) for n, j in enumerate(video)}
    return dict(success=succ, length=length, diverged=div & ~succ, poses=rec, timing=tm,
                final_state=np.asarray(env.proprio(state)))


def run_episodes(env: Env, policy: Policy, task_ids, init_ids, *, replan: int, batch_size: int,
                 max_steps: int | None = None, wait_steps: int = tasks_lib.NUM_WAIT_STEPS, seed: int = 0,
                 videos: bool = True, on_done=None, split: str = "eval") -> Episodes:
    """Every (task, init) episode, ``batch_size`` at a time; a video of the first episode per task."""
    tid, iid = np.asarray(task_ids, np.int32), np.asarray(init_ids, np.int32)
    E = len(tid)
    # slots for one video per task even without videos: the same compiled program either way
    slots = min(len(set(tid.tolist())), min(batch_size, E))
    T = env.max_steps if max_steps is None else int(max_steps)
    succ, length, div = np.zeros(E, bool), np.zeros(E, np.int32), np.zeros(E, bool)
    final = np.zeros((E, 8), np.float32)
    recorded: dict[int, tuple] = {}
    timing = dict(sim=0.0, render=0.0, policy=0.0, queries=0, latency=[])
    for b, (lo, k, t_ids, i_ids) in enumerate(padded_batches(tid, iid, min(batch_size, E))):
        want = {}
        if videos:
            for j in range(k):
                if int(t_ids[j]) not in recorded and int(t_ids[j]) not in want:
                    want[int(t_ids[j])] = j
        out = run_batch(env, policy, t_ids, i_ids, replan=replan, max_steps=T, wait_steps=wait_steps,
                        seed=seed + b, video=tuple(want.values()), video_slots=slots, real=k,
                        on_done=on_done, split=split)
        sl = slice(lo, lo + k)
        succ[sl], length[sl], div[sl] = out["success"][:k], out["length"][:k], out["diverged"][:k]
        final[sl] = out["final_state"][:k]
        for task, j in want.items():
            recorded[task] = out["poses"][j] + (bool(out["success"][j]), int(i_ids[j]))
        for key in ("sim", "render", "policy", "queries"):
            timing[key] += out["timing"][key]
        timing["latency"] += out["timing"]["latency"]
    timing["batch"] = min(batch_size, E)
    return Episodes(task_id=tid, init_id=iid, success=succ, length=length, diverged=div, final_state=final,
                    videos=recorded, timing=timing)
