"""The batched environment: pure functions over a ``flax.struct`` State.

    env = make_env("spatial")                       # one suite, all its 10 tasks mixable
    state = env.reset(rng, task_ids, init_ids)      # (B,) int arrays
    state = env.step(state, actions)                # (B, 7) float32, 20 Hz control
    frames = env.render(state)                      # (B, 2, H, W, 3) uint8, agentview + wrist
    env.success(state)                              # (B,) bool, this step's goals
    actions, state = env.expert_action(state)       # scripted expert (its memory is in State)

Physics (``physics=``): MJX-Warp (``"warp"``) on NVIDIA GPUs, MuJoCo's C engine on the host
(``"mujoco"``, ``envs.physics_c``) when JAX runs on the CPU, MJX-JAX (``"jax"``) on other
accelerators; ``"auto"`` picks in that order and any of the three can be named. The State, the
controller, the predicates and the expert are the same on all three. Images are rendered upright
(row 0 is the top of the view), unlike LIBERO's raw frames, which OpenVLA flips. Inputs are
checked before jit; bad ones raise EnvInputError.
"""

from __future__ import annotations

import dataclasses
import functools

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct
from mujoco import mjx

from envs import controller, experts, initstates, physics_c, predicates
from envs import tasks as tasks_lib
from envs.scene import CAMERAS, GRIPPER_OPEN, HOME_QPOS, Scene, build_scene

CONTROL_HZ = 20
MAX_QVEL = 1e3
WAIT_ACTION = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0, -1.0)   # LIBERO's settle action: still, gripper open
PHYSICS = ("auto", "jax", "warp", "mujoco")
# The privileged state (``Env.privileged``) pads qpos to one width for every suite (long's nq, 161,
# is the largest), so that one state policy can serve any suite or a mix of them.
PRIVILEGED_QPOS = 168
# ... and appends every free body's position relative to the eef (objects and anchored fixtures:
# long has 21), padded to PRIVILEGED_FREE slots of 3: where an object is from the hand is what a
# grasp needs, and an MLP fed only world positions has to learn that difference to millimetres.
PRIVILEGED_FREE = 24
PRIVILEGED_DIM = 8 + 7 + 7 + PRIVILEGED_QPOS + 3 * PRIVILEGED_FREE


class EnvInputError(ValueError):
    """A bad argument to the environment; the message names the field and the expected form."""


@dataclasses.dataclass(frozen=True)
class EnvConfig:
    suite: str
    resolution: int = 128          # square images, per camera
    physics: str = "auto"          # auto | jax | warp | mujoco
    render: str = "auto"           # auto | warp | mujoco (C renderer over the batch, EGL)
    substeps: int = 10             # physics steps per control step (timestep 0.005 s)
    robot_xml: str | None = None   # replace our Panda with another file using the same names
    robot_static_collisions: bool = True
    contacts_per_env: int = 96     # MJX-Warp contact buffer, per environment
    constraints_per_env: int = 600

    def __post_init__(self):
        if self.suite not in tasks_lib.SUITES:
            raise EnvInputError(f"suite: unknown suite {self.suite!r}; expected one of {list(tasks_lib.SUITES)}")
        if not isinstance(self.resolution, int) or self.resolution <= 0:
            raise EnvInputError(f"resolution: expected a positive int (e.g. 128, 224, 256), got {self.resolution!r}")
        if self.physics not in PHYSICS:
            raise EnvInputError(f"physics: expected one of {list(PHYSICS)}, got {self.physics!r}")
        if self.render not in ("auto", "warp", "mujoco"):
            raise EnvInputError(f"render: expected 'auto', 'warp' or 'mujoco', got {self.render!r}")
        if not isinstance(self.substeps, int) or self.substeps <= 0:
            raise EnvInputError(f"substeps: expected a positive int, got {self.substeps!r}")


def has_nvidia_gpu() -> bool:
    try:
        return any(d.platform == "gpu" and "nvidia" in d.device_kind.lower() or d.platform == "cuda"
                   for d in jax.devices())
    except RuntimeError:
        return False


def warp_installed() -> bool:
    import mujoco.mjx.warp as mjxw
    return bool(mjxw.WARP_INSTALLED)


def resolve_physics(choice: str) -> str:
    """``auto``: MJX-Warp on an NVIDIA GPU (with warp-lang), C MuJoCo when JAX's default backend
    is the CPU, MJX-JAX otherwise (TPUs, or a GPU without warp-lang)."""
    if choice != "auto":
        if choice == "warp" and not warp_installed():
            raise EnvInputError("physics: 'warp' needs warp-lang (pip install 'mujoco-mjx[warp]')")
        return choice
    if has_nvidia_gpu() and warp_installed():
        return "warp"
    return "mujoco" if jax.default_backend() == "cpu" else "jax"


def resolve_render(choice: str) -> str:
    if choice != "auto":
        return choice
    return "warp" if warp_installed() else "mujoco"


@struct.dataclass
class State:
    data: mjx.Data
    task_id: jax.Array        # (B,) task index within the suite
    init_id: jax.Array        # (B,) initial-state index
    t: jax.Array              # (B,) control steps taken
    q_cmd: jax.Array          # (B, 7) joint command the controller integrates
    solved: jax.Array         # (B,) goals held at some step so far
    diverged: jax.Array       # (B,) physics went NaN / blew up; the episode counts as failed
    expert: experts.ExpertState


class Env:
    """One suite's environment. Build with ``make_env``; all methods are batched."""

    def __init__(self, cfg: EnvConfig):
        self.cfg = cfg
        self.tasks = tasks_lib.suite_tasks(cfg.suite)
        pairs = predicates.sensor_pairs_for(cfg.suite)
        self.scene: Scene = build_scene(cfg.suite, tasks_lib.suite_instances(cfg.suite), pairs,
                                        robot_xml=cfg.robot_xml,
                                        robot_static_collisions=cfg.robot_static_collisions)
        self.model = self.scene.model
        self.physics = resolve_physics(cfg.physics)
        self.render_backend = resolve_render(cfg.render)
        # MJX's model for the jitted physics; C MuJoCo steps the host's MjModel (envs.physics_c)
        self.host = physics_c.Host(self.model, cfg.substeps) if self.physics == "mujoco" else None
        self.mx = None if self.host else mjx.put_model(self.model, impl=self.physics)
        self.goals = predicates.compile_goals(self.scene)
        self.programs = experts.compile_programs(self.scene)
        self.max_steps = tasks_lib.MAX_STEPS[cfg.suite]
        m, sc = self.model, self.scene
        self._lo = jnp.asarray(m.jnt_range[sc.arm_jnt_ids, 0], jnp.float32)
        self._hi = jnp.asarray(m.jnt_range[sc.arm_jnt_ids, 1], jnp.float32)
        self._home = jnp.asarray(HOME_QPOS, jnp.float32)
        self._reset = jax.jit(self._reset_impl)
        self._step = jax.jit(self._step_impl)
        self._expert = jax.jit(self._expert_impl)
        self._success = jax.jit(self._success_impl)
        self._goal_status = jax.jit(self._goal_status_impl)
        self._privileged = jax.jit(self._privileged_impl)
        self._renderers: dict[int, object] = {}
        self._split_states: dict[str, initstates.InitStates] = {}   # generated on first use (states)

    # ----- initial states -----
    @property
    def init_states(self) -> initstates.InitStates:
        """The evaluation split: the 50 fixed states per task that policies are scored on."""
        return self.states("eval")

    def states(self, split: str) -> initstates.InitStates:
        """A split's initial states (envs/initstates.py: "eval", "train" where demonstrations start,
        "val" for choosing among checkpoints), generated once per env."""
        if split not in tasks_lib.SPLITS:
            raise EnvInputError(f"split: expected one of {list(tasks_lib.SPLITS)}, got {split!r}")
        if split not in self._split_states:
            self._split_states[split] = initstates.generate(self.scene, split=split)
        return self._split_states[split]

    @functools.lru_cache(maxsize=8)
    def _blank_data(self, batch: int):
        kw = {}
        if self.physics == "warp":
            kw = dict(naconmax=batch * self.cfg.contacts_per_env, njmax=self.cfg.constraints_per_env)
        impl = "jax" if self.physics == "mujoco" else self.physics   # the State keeps MJX-JAX's layout
        return jax.jit(jax.vmap(lambda _: mjx.make_data(self.model, impl=impl, **kw)))(jnp.arange(batch))

    # ----- checks before jit -----
    def _check_ids(self, task_ids, init_ids, split: str = "eval"):
        task_ids = np.asarray(task_ids)
        if task_ids.ndim != 1 or task_ids.size == 0 or not np.issubdtype(task_ids.dtype, np.integer):
            raise EnvInputError(f"task_ids: expected a non-empty 1-D int array, got shape {task_ids.shape} "
                                f"dtype {task_ids.dtype}")
        if task_ids.min() < 0 or task_ids.max() >= len(self.tasks):
            raise EnvInputError(f"task_ids: suite {self.cfg.suite!r} has tasks 0..{len(self.tasks) - 1}, "
                                f"got values in [{task_ids.min()}, {task_ids.max()}]")
        init_ids = np.asarray(init_ids)
        if init_ids.shape != task_ids.shape or not np.issubdtype(init_ids.dtype, np.integer):
            raise EnvInputError(f"init_ids: expected an int array of shape {task_ids.shape}, got shape "
                                f"{init_ids.shape} dtype {init_ids.dtype}")
        n = initstates.num_states(split)
        if init_ids.min() < 0 or init_ids.max() >= n:
            raise EnvInputError(f"init_ids: each task has {split} initial states 0..{n - 1}, got values in "
                                f"[{init_ids.min()}, {init_ids.max()}]")
        return jnp.asarray(task_ids, jnp.int32), jnp.asarray(init_ids, jnp.int32)

    def check_action(self, state: State, action) -> jax.Array:
        B = state.task_id.shape[0]
        shape, dtype = getattr(action, "shape", None), getattr(action, "dtype", None)
        if shape != (B, 7) or dtype is None or not jnp.issubdtype(dtype, jnp.floating):
            raise EnvInputError(f"action: expected a float array of shape ({B}, 7) "
                                f"[dpos(3), daxis-angle(3), gripper], got shape {shape} dtype {dtype}")
        return jnp.asarray(action, jnp.float32)

    # ----- API -----
    def reset(self, rng, task_ids, init_ids=None, split: str = "eval") -> State:
        """Episodes for the given tasks from initial states ``init_ids`` of ``split`` ("eval", the
        default: the states policies are scored on; "train": where demonstrations start; "val": for
        choosing checkpoints);
        ``init_ids=None`` draws them from ``rng``."""
        s = self.states(split)                     # checks the split
        if init_ids is None:
            init_ids = np.asarray(jax.random.randint(rng, (len(np.asarray(task_ids)),), 0, s.qpos.shape[1]))
        task_ids, init_ids = self._check_ids(task_ids, init_ids, split)
        t, i = np.asarray(task_ids), np.asarray(init_ids)
        poses = (jnp.asarray(s.qpos[t, i], jnp.float32), jnp.asarray(s.mocap_pos[t, i], jnp.float32),
                 jnp.asarray(s.mocap_quat[t, i], jnp.float32))
        return self._reset(self._blank_data(int(task_ids.shape[0])), task_ids, init_ids, *poses)

    def step(self, state: State, action) -> State:
        return self._step(state, self.check_action(state, action))

    def success(self, state: State) -> jax.Array:
        return self._success(state)

    def expert_action(self, state: State) -> tuple[jax.Array, State]:
        """The scripted expert's (B, 7) action and the State carrying its advanced memory."""
        return self._expert(state)

    def proprio(self, state: State) -> jax.Array:
        """(B, 8): eef position, eef axis-angle, the two finger joints (LIBERO's state)."""
        return _proprio(self.scene, state.data)

    def privileged(self, state: State) -> jax.Array:
        """(B, PRIVILEGED_DIM) float32, what a state policy reads: the proprio (8); the controller's
        lead, q_cmd - q (7: the joint command integrates the actions, so it is state that neither
        LIBERO's proprio nor a frame shows), and the arm's joint velocities (7); the whole qpos
        (robot joints, every object's pose, drawers and doors), zero-padded to PRIVILEGED_QPOS; and
        every free body's position minus the eef's (3 each), zero-padded to PRIVILEGED_FREE bodies."""
        return self._privileged(state)

    def _privileged_impl(self, state: State):
        d, sc = state.data, self.scene
        return privileged_features(_proprio(sc, d), state.q_cmd - d.qpos[:, sc.arm_qpos_adr],
                                   d.qvel[:, sc.arm_dof_adr], d.qpos, sc.free_qpos_adr)

    def done(self, state: State) -> jax.Array:
        return state.solved | state.diverged | (state.t >= self.max_steps)

    def render(self, state: State) -> jax.Array:
        """(B, 2, H, W, 3) uint8 frames from CAMERAS, upright."""
        return self._renderer(int(state.task_id.shape[0]))(state.data)

    def render_poses(self, qpos, mocap_pos, mocap_quat) -> jax.Array:
        """(B, 2, H, W, 3) uint8 frames of recorded poses: (B, nq) qpos and (B, nmocap, 3|4) mocap."""
        B = int(np.shape(qpos)[0])
        if np.shape(qpos) != (B, self.model.nq):
            raise EnvInputError(f"qpos: expected shape (B, {self.model.nq}), got {np.shape(qpos)}")
        d = self._posed(self._blank_data(B), jnp.asarray(qpos, jnp.float32), jnp.asarray(mocap_pos, jnp.float32),
                        jnp.asarray(mocap_quat, jnp.float32))
        return self._renderer(B)(d)

    def render_poses_batched(self, qpos, mocap_pos, mocap_quat, batch: int, on_batch=None) -> np.ndarray:
        """Host (T, 2, H, W, 3) uint8 frames of T recorded poses, rendered ``batch`` at a time: one
        compiled size, the last batch padded with its last pose. ``on_batch(k)`` after each batch."""
        T, res = len(qpos), self.cfg.resolution
        frames = np.zeros((T, len(CAMERAS), res, res, 3), np.uint8)
        for lo in range(0, T, batch):
            hi = min(lo + batch, T)
            pad = batch - (hi - lo)
            args = [np.concatenate([x[lo:hi], np.repeat(x[hi - 1:hi], pad, 0)]) for x in (qpos, mocap_pos, mocap_quat)]
            frames[lo:hi] = np.asarray(self.render_poses(*args))[: hi - lo]
            if on_batch is not None:
                on_batch(hi - lo)
        return frames

    def _renderer(self, batch: int):
        """The renderer for batches of ``batch`` (built once per batch size)."""
        from envs import render as render_lib
        if batch not in self._renderers:
            self._renderers[batch] = render_lib.make_renderer(self, batch)
        return self._renderers[batch]

    @functools.partial(jax.jit, static_argnums=0)
    def _posed(self, blank, qpos, mocap_pos, mocap_quat):
        d = blank.replace(qpos=qpos, qvel=jnp.zeros_like(blank.qvel), mocap_pos=mocap_pos, mocap_quat=mocap_quat)
        return self._forward(d)

    # ----- the physics backend: the only place that differs between jax, warp and mujoco -----
    def _forward(self, d):
        """Batched forward dynamics: every derived field of each environment's state."""
        if self.host is not None:
            return self.host.forward(d)
        return jax.vmap(mjx.forward, in_axes=(None, 0))(self.mx, d)

    def _substeps(self, d):
        """One control step's ``substeps`` physics steps of a batched Data (ctrl already set)."""
        if self.host is not None:
            return self.host.step(d)
        step = jax.vmap(mjx.step, in_axes=(None, 0))
        d, _ = jax.lax.scan(lambda dd, _: (step(self.mx, dd), None), d, None, length=self.cfg.substeps)
        return d

    def instructions(self, task_ids) -> list[str]:
        return [self.tasks[int(i)].instruction for i in np.asarray(task_ids)]

    # ----- jitted bodies -----
    def _reset_impl(self, blank, task_ids, init_ids, qpos, mocap_pos, mocap_quat):
        B = task_ids.shape[0]
        ctrl = jnp.zeros((B, self.model.nu), jnp.float32)
        ctrl = ctrl.at[:, self.scene.arm_act].set(self._home).at[:, self.scene.finger_act].set(GRIPPER_OPEN)
        data = blank.replace(qpos=qpos, qvel=jnp.zeros_like(blank.qvel), ctrl=ctrl, mocap_pos=mocap_pos,
                             mocap_quat=mocap_quat)
        data = self._forward(data)
        z = jnp.zeros((B,), bool)
        return State(data=data, task_id=task_ids, init_id=init_ids, t=jnp.zeros((B,), jnp.int32),
                     q_cmd=qpos[:, self.scene.arm_qpos_adr], solved=z, diverged=z,
                     expert=experts.ExpertState.zeros(B))

    def _step_impl(self, state: State, action):
        sc, d = self.scene, state.data
        q = d.qpos[:, sc.arm_qpos_adr]
        jid = sc.arm_jnt_ids
        q_cmd = jax.vmap(controller.arm_command, in_axes=(0, 0, 0, None, 0, 0, 0, None, None))(
            action, q, state.q_cmd, self._home, d.xanchor[:, jid], d.xaxis[:, jid], d.site_xpos[:, sc.eef_site],
            self._lo, self._hi)
        fingers = controller.finger_command(action[:, 6])
        ctrl = d.ctrl.at[:, sc.arm_act].set(q_cmd).at[:, sc.finger_act].set(fingers[:, None])
        d = d.replace(ctrl=ctrl)
        d_new = self._substeps(d)
        bad = ~(jnp.isfinite(d_new.qpos).all(-1) & jnp.isfinite(d_new.qvel).all(-1)
                & (jnp.abs(d_new.qvel) < MAX_QVEL).all(-1))
        diverged = state.diverged | bad
        keep = diverged[:, None]
        d_new = d_new.replace(qpos=jnp.where(keep, d.qpos, d_new.qpos),
                              qvel=jnp.where(keep, jnp.zeros_like(d.qvel), d_new.qvel))
        state = state.replace(data=d_new, q_cmd=jnp.where(keep, state.q_cmd, q_cmd), t=state.t + 1,
                              diverged=diverged)
        ok = self._success_impl(state)
        return state.replace(solved=state.solved | (ok & ~diverged))

    def goal_status(self, state: State) -> jax.Array:
        """(B, G) bool: each goal of each episode's task, at this step (padding goals read True)."""
        return self._goal_status(state)

    def _goal_status_impl(self, state: State):
        d = state.data
        return jax.vmap(functools.partial(predicates.goal_status, self.goals))(
            state.task_id, d.xpos, d.xmat, d.qpos, d.sensordata)

    def _success_impl(self, state: State):
        return self._goal_status_impl(state).all(-1) & ~state.diverged

    def _expert_impl(self, state: State):
        d, sc = state.data, self.scene
        jid = sc.arm_jnt_ids
        tcp = d.site_xpos[:, sc.eef_site]
        J = jax.vmap(controller.jacobian)(d.xanchor[:, jid], d.xaxis[:, jid], tcp)
        lead = state.q_cmd - d.qpos[:, sc.arm_qpos_adr]
        # where the arm is headed: the servos are still closing the gap to q_cmd
        tcp_cmd = tcp + jnp.einsum("bij,bj->bi", J[:, :3], lead)
        w_cmd = jnp.einsum("bij,bj->bi", J[:, 3:], lead)
        view = dict(tcp=tcp, tcp_cmd=tcp_cmd, w_cmd=w_cmd, R=d.site_xmat[:, sc.eef_site].reshape(-1, 3, 3),
                    xpos=d.xpos, xmat=d.xmat.reshape(d.xmat.shape[0], -1, 3, 3), site_xpos=d.site_xpos,
                    site_xmat=d.site_xmat.reshape(d.site_xmat.shape[0], -1, 3, 3), qpos=d.qpos)
        es = state.expert
        act, prim, phase, timer, anchor = jax.vmap(functools.partial(experts.expert_step, self.programs))(
            state.task_id, es.prim, es.phase, es.timer, es.anchor, view)
        return act.astype(jnp.float32), state.replace(expert=experts.ExpertState(prim, phase, timer, anchor))


def _quat_to_axis_angle(q):
    """Unit quaternions (w, x, y, z) -> axis-angle, the angle 2 acos(w) in [0, 2 pi] (robosuite's
    ``quat2axisangle``): continuous through pi where the quaternion is."""
    w = jnp.clip(q[..., 0], -1.0, 1.0)
    v = q[..., 1:]
    s = jnp.sqrt(jnp.maximum(1.0 - w * w, 0.0))
    angle = 2.0 * jnp.arccos(w)
    return jnp.where(s[..., None] > 1e-6, v / jnp.maximum(s, 1e-6)[..., None] * angle[..., None], 0.0 * v)


def _quat_mul(a, b):
    """Hamilton products of quaternions (w, x, y, z), broadcast."""
    aw, ax, ay, az = (a[..., i] for i in range(4))
    bw, bx, by, bz = (b[..., i] for i in range(4))
    return jnp.stack([aw * bw - ax * bx - ay * by - az * bz, aw * bx + ax * bw + ay * bz - az * by,
                      aw * by - ax * bz + ay * bw + az * bx, aw * bz + ax * by - ay * bx + az * bw], -1)


def eef_axis_angle(body_xquat, site_quat) -> jax.Array:
    """The eef's axis-angle (..., 3) from its body's world quaternion (MuJoCo's ``xquat``, composed
    joint by joint along the arm, so continuous in the joint angles) and the site's quaternion in
    that body. This is LIBERO's state (robosuite reads the hand body's ``xquat``). A quaternion taken
    from the rotation matrix with w >= 0 instead flips the axis-angle between (+pi, 0, .) and
    (-pi, 0, .) at every small tilt of the home pose, where the hand points down and w = 0."""
    return _quat_to_axis_angle(_quat_mul(body_xquat, jnp.asarray(site_quat, body_xquat.dtype)))


def _proprio(scene: Scene, d) -> jax.Array:
    pos = d.site_xpos[:, scene.eef_site]
    m = scene.model
    aa = eef_axis_angle(d.xquat[:, m.site_bodyid[scene.eef_site]], m.site_quat[scene.eef_site])
    return jnp.concatenate([pos, aa, d.qpos[:, scene.finger_qpos_adr]], -1).astype(jnp.float32)


def privileged_features(proprio, lead, arm_qvel, qpos, free_qpos_adr):
    """(..., 8) proprio, (..., 7) lead, (..., 7) arm joint velocities, (..., nq) qpos, and the qpos
    addresses of the free joints (nfree,) -> (..., PRIVILEGED_DIM) float32: the four, qpos
    zero-padded, then each free body's position minus the eef's (proprio[:3]), zero-padded."""
    nq, nfree = qpos.shape[-1], len(free_qpos_adr)
    if nq > PRIVILEGED_QPOS:
        raise EnvInputError(f"qpos has {nq} entries; the privileged state holds at most PRIVILEGED_QPOS={PRIVILEGED_QPOS}")
    if nfree > PRIVILEGED_FREE:
        raise EnvInputError(f"the scene has {nfree} free joints; the privileged state holds at most "
                            f"PRIVILEGED_FREE={PRIVILEGED_FREE}")
    pad = jnp.zeros(qpos.shape[:-1] + (PRIVILEGED_QPOS - nq,), qpos.dtype)
    adr = np.asarray(free_qpos_adr, np.int32)[:, None] + np.arange(3)
    rel = (qpos[..., adr] - proprio[..., None, :3].astype(qpos.dtype)).reshape(qpos.shape[:-1] + (3 * nfree,))
    rel_pad = jnp.zeros(qpos.shape[:-1] + (3 * (PRIVILEGED_FREE - nfree),), qpos.dtype)
    return jnp.concatenate([proprio, lead, arm_qvel, qpos, pad, rel, rel_pad], -1).astype(jnp.float32)


def make_env(suite: str, **kw) -> Env:
    """The (cached) environment of one suite; keyword arguments are EnvConfig fields. The cache is
    keyed on the whole config, so a field left at its default and the same value named are one Env."""
    return _make_env(EnvConfig(suite=suite, **kw))


@functools.lru_cache(maxsize=None)
def _make_env(cfg: EnvConfig) -> Env:
    return Env(cfg)


# An expert step is "still" when every arm action is below this (action units, 1 = 5 cm or
# 0.5 rad a step) and the gripper command is unchanged. A still run longer than a gripper wait
# (8 steps) means the expert waits on something that is not in a policy's observation (the
# servos' lag behind the command); learned policies stall there (docs/eval.md, the vision rung).
STILL_ACTION = 0.05


def rollout_expert(env: Env, task_ids, init_ids, num_steps: int | None = None, wait_steps: int = tasks_lib.NUM_WAIT_STEPS):
    """Run the expert closed-loop for a batch; returns the final State (``solved`` per episode)."""
    return rollout_expert_stats(env, task_ids, init_ids, num_steps, wait_steps)[0]


def rollout_expert_stats(env: Env, task_ids, init_ids, num_steps: int | None = None,
                         wait_steps: int = tasks_lib.NUM_WAIT_STEPS):
    """``rollout_expert``'s rollout -> (final State, the longest run of still expert steps per
    episode before it succeeded (B,) int32; see STILL_ACTION)."""
    state = env.reset(jax.random.PRNGKey(0), task_ids, init_ids)
    T = env.max_steps if num_steps is None else num_steps
    return _rollout_fn(env, T, wait_steps)(state)


def settle(env: Env, state: State, wait_steps: int) -> State:
    """LIBERO's wait before an episode: ``wait_steps`` still steps with the gripper open, after which
    the step count and ``solved`` restart (traceable; used inside jitted rollouts)."""
    wait = jnp.broadcast_to(jnp.asarray(WAIT_ACTION, jnp.float32), (state.t.shape[0], 7))
    state, _ = jax.lax.scan(lambda s, _: (env._step_impl(s, wait), None), state, None, length=wait_steps)
    return state.replace(t=jnp.zeros_like(state.t), solved=jnp.zeros_like(state.solved))


def episode_grid(task_list, init_ids) -> tuple[np.ndarray, np.ndarray]:
    """Every task with every initial state: (task ids, init ids), task-major, int32."""
    init_ids = np.asarray(init_ids, np.int32)
    return np.repeat(np.asarray(task_list, np.int32), len(init_ids)), np.tile(init_ids, len(task_list))


def padded_batches(task_ids, init_ids, batch_size: int):
    """Yield (start, k real episodes, task ids, init ids) per batch of ``batch_size``. A short last
    batch is padded with repeats of its first episode, so one compiled batch size serves them all."""
    for lo in range(0, len(task_ids), batch_size):
        t, i = task_ids[lo:lo + batch_size], init_ids[lo:lo + batch_size]
        k = len(t)
        if k < batch_size:
            t, i = np.concatenate([t, t[:1].repeat(batch_size - k)]), np.concatenate([i, i[:1].repeat(batch_size - k)])
        yield lo, k, t, i


@functools.lru_cache(maxsize=None)
def _rollout_fn(env: Env, T: int, wait_steps: int):
    """jit(state) -> (final state, longest still run per episode before it succeeded (B,))."""
    def run(state):
        state = settle(env, state, wait_steps)
        zeros = jnp.zeros(state.t.shape[0], jnp.int32)

        def body(c, _):
            s, prev_grip, cur, best = c
            a, s = env._expert_impl(s)
            still = (jnp.abs(a[:, :6]).max(-1) < STILL_ACTION) & (a[:, 6] == prev_grip) & ~s.solved
            cur = jnp.where(still, cur + 1, 0)
            return (env._step_impl(s, a), a[:, 6], cur, jnp.maximum(best, cur)), None

        (state, _, _, best), _ = jax.lax.scan(body, (state, jnp.full(zeros.shape, jnp.nan), zeros, zeros), None, length=T)
        return state, best

    return jax.jit(run)


__all__ = ["CAMERAS", "CONTROL_HZ", "Env", "EnvConfig", "EnvInputError", "State", "make_env", "rollout_expert",
           "rollout_expert_stats"]
