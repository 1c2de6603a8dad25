"""robosuite 1.4's OSC_POSE arm controller, the one LIBERO's envs use, as pure JAX functions.

One policy step of robosuite's ``env.step`` is ``goal`` once, from the 6-D arm action and the state at
the first physics substep, then ``torques`` on each of the ``cfg.substeps`` substeps (25 in LIBERO: a
20 Hz policy over 2 ms physics steps), each from that substep's state. The orientation goal carries
over between steps: robosuite keeps the previous one when the rotation part of the action is exactly
zero, so ``goal`` takes it as an input.

After ``env.reset()`` and ``set_init_state()`` robosuite's controller still holds what it read at the
reset (its goal, and the arm state it caches until ``run_controller`` has run once): the first policy
step's goal is relative to the reset's end-effector pose, and that step's first substep runs on the
cached arm state with the live ``qfrc_bias``. In LIBERO's init states the arm sits about 1.5 cm from
the reset's pose, so an MJX env that is to match must keep that state from its reset.

Ported from robosuite's controllers/osc.py, controllers/base_controller.py and
utils/control_utils.py, for the settings LIBERO uses (robosuite's controllers/config/osc_pose.json,
which LIBERO's ControlEnv loads): fixed impedance, delta control of position and orientation, no
interpolator, no position or orientation limits. ``OscConfig.from_robosuite`` raises
NotImplementedError for the other modes (variable impedance, interpolators, limits, absolute or
position-only control).

Numerics follow robosuite: ``inv`` of the mass matrix, ``pinv`` with rcond 1e-15 for the
operational-space inertias, the rotation of the axis-angle delta built partly in float32 (robosuite's
numba-compiled ``quat2mat`` casts the quaternion to float32), and matrix products at full precision
(no TF32 on GPUs). Everything else runs in the inputs' dtype. On LIBERO's states (tests/test_libero_osc.py),
float64 under ``jax.enable_x64`` gives robosuite's torques for a given goal to ~1e-15 relative and a
whole step's to ~1e-7 (the float32 rotation above); float32 gives them to ~1e-6.

``goal`` and ``torques`` are jitted with the config static (it is a frozen, hashable dataclass), so
new values of the same shapes reuse the compiled code; both work under ``jax.vmap``.
``robot_from_mujoco`` reads a ``Robot`` from C MuJoCo the way robosuite's ``Controller.update`` does.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from typing import Any, Mapping, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax.typing import ArrayLike

PINV_RCOND = 1e-15          # numpy's and numba's pinv default, which robosuite relies on
QUAT_EPS = np.finfo(float).eps * 4.0     # robosuite's transform_utils.EPS

_mm = functools.partial(jnp.matmul, precision=jax.lax.Precision.HIGHEST)


# ---------------------------------------------------------------------- config

def _float_dtype(*xs):
    """The float dtype JAX computes ``xs`` in (float64 only under x64)."""
    return jax.dtypes.canonicalize_dtype(jnp.result_type(*xs, float))


def _six(name: str, value) -> tuple[float, ...]:
    try:
        arr = None if isinstance(value, str) else np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        arr = None
    if arr is None or arr.ndim > 1 or (arr.ndim == 1 and arr.shape != (6,)) or not np.all(np.isfinite(arr)):
        raise ValueError(f"OscConfig.{name}: expected a finite number or 6 finite numbers "
                         f"(x, y, z, ax, ay, az), got {value!r}")
    return tuple(float(v) for v in np.broadcast_to(arr, (6,)))


def _number(name: str, value, *, positive: bool = False) -> float:
    ok = isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(value, bool)
    if not ok or not math.isfinite(value) or value < 0 or (positive and value == 0):
        raise ValueError(f"OscConfig.{name}: expected a finite number {'> 0' if positive else '>= 0'}, "
                         f"got {value!r}")
    return float(value)


@dataclasses.dataclass(frozen=True)
class OscConfig:
    """robosuite's OSC_POSE parameters that matter for LIBERO. Six-vectors are (x, y, z, ax, ay, az);
    a single number is broadcast to all six, as robosuite's ``nums2array`` does."""

    kp: tuple[float, ...]            # stiffness on the pose error
    damping_ratio: float             # kd = 2 sqrt(kp) damping_ratio
    input_min: tuple[float, ...]     # actions are clipped to [input_min, input_max] ...
    input_max: tuple[float, ...]
    output_min: tuple[float, ...]    # ... and mapped linearly onto [output_min, output_max] (m, rad)
    output_max: tuple[float, ...]
    nullspace_kp: float              # robosuite's nullspace_torques(joint_kp=10) default
    uncouple_pos_ori: bool           # separate position / orientation inertias, else the full one
    control_freq: float              # policy steps per second
    model_timestep: float            # physics step (s), robosuite's macros.SIMULATION_TIMESTEP

    def __post_init__(self):
        for name in ("kp", "input_min", "input_max", "output_min", "output_max"):
            object.__setattr__(self, name, _six(name, getattr(self, name)))
        if min(self.kp) < 0:
            raise ValueError(f"OscConfig.kp: expected gains >= 0, got {self.kp}")
        object.__setattr__(self, "damping_ratio", _number("damping_ratio", self.damping_ratio))
        object.__setattr__(self, "nullspace_kp", _number("nullspace_kp", self.nullspace_kp))
        object.__setattr__(self, "control_freq", _number("control_freq", self.control_freq, positive=True))
        object.__setattr__(self, "model_timestep", _number("model_timestep", self.model_timestep, positive=True))
        if not isinstance(self.uncouple_pos_ori, (bool, np.bool_)):
            raise ValueError(f"OscConfig.uncouple_pos_ori: expected a bool, got {self.uncouple_pos_ori!r}")
        object.__setattr__(self, "uncouple_pos_ori", bool(self.uncouple_pos_ori))
        if any(hi <= lo for lo, hi in zip(self.input_min, self.input_max)):
            raise ValueError(f"OscConfig.input_max: expected each entry > input_min, got input_min="
                             f"{self.input_min}, input_max={self.input_max}")
        if any(hi < lo for lo, hi in zip(self.output_min, self.output_max)):
            raise ValueError(f"OscConfig.output_max: expected each entry >= output_min, got output_min="
                             f"{self.output_min}, output_max={self.output_max}")
        if self.substeps < 1:
            raise ValueError(f"OscConfig.model_timestep: expected at most one policy step "
                             f"(1 / control_freq = {1 / self.control_freq} s), got {self.model_timestep}")

    @property
    def kd(self) -> tuple[float, ...]:
        return tuple(float(v) for v in 2 * np.sqrt(np.array(self.kp)) * self.damping_ratio)

    @property
    def substeps(self) -> int:
        """Physics steps per policy step, as robosuite's ``env.step`` counts them."""
        return int((1.0 / self.control_freq) / self.model_timestep)

    @classmethod
    def libero(cls) -> "OscConfig":
        """LIBERO's controller: robosuite's osc_pose.json (ControlEnv's default ``OSC_POSE``), the
        20 Hz ``control_freq`` of LIBERO's envs and robosuite's 2 ms physics step."""
        return cls(kp=150.0, damping_ratio=1.0, input_min=-1.0, input_max=1.0,
                   output_min=(-0.05, -0.05, -0.05, -0.5, -0.5, -0.5), output_max=(0.05, 0.05, 0.05, 0.5, 0.5, 0.5),
                   nullspace_kp=10.0, uncouple_pos_ori=True, control_freq=20.0, model_timestep=0.002)

    @classmethod
    def from_robosuite(cls, config: Mapping[str, Any], *, model_timestep: float = 0.002) -> "OscConfig":
        """From a robosuite controller config dict (``load_controller_config``'s, or a robot's
        ``controller_config``), with robosuite's defaults for missing keys. Modes this port lacks
        raise NotImplementedError."""
        c = dict(config)
        unported = {"type": ("OSC_POSE", "only OSC_POSE is ported"),
                    "impedance_mode": ("fixed", "only the 'fixed' impedance mode is ported"),
                    "interpolation": (None, "interpolators are not ported"),
                    "position_limits": (None, "position limits are not ported"),
                    "orientation_limits": (None, "orientation limits are not ported"),
                    "control_delta": (True, "only delta (relative) control is ported"),
                    "control_ori": (True, "only pose (position and orientation) control is ported")}
        for key, (want, why) in unported.items():
            if c.get(key, want) != want:
                raise NotImplementedError(f"robosuite controller config {key}={c[key]!r}: {why}")
        ignored = {"kp_limits", "damping_ratio_limits", "ramp_ratio",     # unused by fixed impedance, no interpolator
                   "robot_name", "sim", "eef_name", "eef_rot_offset", "joint_indexes", "actuator_range", "ndim"}
        unknown = sorted(set(c) - set(unported) - ignored - {"input_max", "input_min", "output_max", "output_min",
                                                             "kp", "damping_ratio", "uncouple_pos_ori", "policy_freq"})
        if unknown:
            raise ValueError(f"robosuite controller config: unknown keys {unknown}")
        return cls(kp=c.get("kp", 150), damping_ratio=c.get("damping_ratio", 1),
                   input_min=c.get("input_min", -1), input_max=c.get("input_max", 1),
                   output_min=c.get("output_min", (-0.05, -0.05, -0.05, -0.5, -0.5, -0.5)),
                   output_max=c.get("output_max", (0.05, 0.05, 0.05, 0.5, 0.5, 0.5)),
                   nullspace_kp=10.0, uncouple_pos_ori=c.get("uncouple_pos_ori", True),
                   control_freq=c.get("policy_freq", 20), model_timestep=model_timestep)


# ---------------------------------------------------------------------- robot state

class Robot(NamedTuple):
    """What robosuite's controller reads from the sim, for an arm of n joints (world frame)."""

    ee_pos: ArrayLike             # (3,) end-effector site position
    ee_ori_mat: ArrayLike         # (3, 3) its rotation
    ee_pos_vel: ArrayLike         # (3,) its linear velocity (full site Jacobian @ qvel)
    ee_ori_vel: ArrayLike         # (3,) its angular velocity
    J_pos: ArrayLike              # (3, n) position Jacobian of the site, arm columns
    J_ori: ArrayLike              # (3, n) rotation Jacobian
    mass_matrix: ArrayLike        # (n, n) arm block of the joint-space inertia
    joint_pos: ArrayLike          # (n,)
    joint_vel: ArrayLike          # (n,)
    initial_joint_pos: ArrayLike  # (n,) null-space posture target (robosuite's ``initial_joint``)
    bias: ArrayLike               # (n,) qfrc_bias at the arm dofs (robosuite's ``torque_compensation``)
    actuator_low: ArrayLike       # (n,) torque limits
    actuator_high: ArrayLike      # (n,)


def _robot_shapes(n: int) -> dict[str, tuple[int, ...]]:
    v, m3 = (3,), (3, n)
    return dict(ee_pos=v, ee_ori_mat=(3, 3), ee_pos_vel=v, ee_ori_vel=v, J_pos=m3, J_ori=m3,
                mass_matrix=(n, n), joint_pos=(n,), joint_vel=(n,), initial_joint_pos=(n,), bias=(n,),
                actuator_low=(n,), actuator_high=(n,))


def _check_shape(where: str, x, shape) -> None:
    if tuple(np.shape(x)) != tuple(shape):
        raise ValueError(f"{where}: expected shape {tuple(shape)}, got {tuple(np.shape(x))}")


def _as_robot(robot: Robot) -> Robot:
    """Shapes checked (at trace time) and all fields cast to one float dtype."""
    if not isinstance(robot, Robot):
        raise TypeError(f"robot: expected an envs.libero.osc.Robot, got {type(robot).__name__}")
    n_shape = np.shape(robot.joint_pos)
    if len(n_shape) != 1 or n_shape[0] < 1:
        raise ValueError(f"Robot.joint_pos: expected shape (n,) for an arm of n joints, got {n_shape}")
    for name, shape in _robot_shapes(n_shape[0]).items():
        _check_shape(f"Robot.{name}", getattr(robot, name), shape)
    dt = _float_dtype(*robot)
    return Robot(*(jnp.asarray(x, dt) for x in robot))


# ---------------------------------------------------------------------- the control law

def scale_action(cfg: OscConfig, action):
    """robosuite's Controller.scale_action: clip to the input range, map onto the output range."""
    action = jnp.asarray(action)
    dt = _float_dtype(action)
    lo_in, hi_in = np.array(cfg.input_min), np.array(cfg.input_max)
    lo_out, hi_out = np.array(cfg.output_min), np.array(cfg.output_max)
    scale = np.abs(hi_out - lo_out) / np.abs(hi_in - lo_in)
    mid_out, mid_in = (hi_out + lo_out) / 2.0, (hi_in + lo_in) / 2.0
    a = jnp.clip(action.astype(dt), lo_in.astype(dt), hi_in.astype(dt))
    return (a - mid_in.astype(dt)) * scale.astype(dt) + mid_out.astype(dt)


def axisangle_to_mat(vec):
    """robosuite's ``quat2mat(axisangle2quat(vec))`` at the precision of robosuite's numba-compiled
    quat2mat: the quaternion rounded to float32, its products in float32, the diagonal's sums and the
    normalisation in the input dtype.

    robosuite's float32 ``np.dot(q, q)`` sums in an order that depends on the array's alignment in
    memory, so no port matches it bit for bit: expect a float32 ulp (about 1e-7) in the matrix.
    """
    dt, f32 = vec.dtype, jnp.float32
    angle = jnp.linalg.norm(vec)
    zero = angle == 0.0
    half = angle / 2.0
    xyz = jnp.where(zero, 0.0, vec / jnp.where(zero, 1.0, angle) * jnp.sin(half))
    q = jnp.concatenate([jnp.where(zero, 1.0, jnp.cos(half))[None], xyz]).astype(f32)   # (w, x, y, z)
    n = jnp.dot(q, q)
    q = (q.astype(dt) * jnp.sqrt(2.0 / n.astype(dt))).astype(f32)
    q2 = jnp.outer(q, q)
    p = q2.astype(dt)
    rot = jnp.array([
        [1.0 - p[2, 2] - p[3, 3], q2[1, 2] - q2[3, 0], q2[1, 3] + q2[2, 0]],
        [q2[1, 2] + q2[3, 0], 1.0 - p[1, 1] - p[3, 3], q2[2, 3] - q2[1, 0]],
        [q2[1, 3] - q2[2, 0], q2[2, 3] + q2[1, 0], 1.0 - p[1, 1] - p[2, 2]]], dtype=dt)
    return jnp.where(n < QUAT_EPS, jnp.eye(3, dtype=dt), rot)


def orientation_error(desired, current):
    """robosuite's control_utils.orientation_error: half the sum of the column cross products."""
    c, d = current, desired
    return 0.5 * (jnp.cross(c[:, 0], d[:, 0]) + jnp.cross(c[:, 1], d[:, 1]) + jnp.cross(c[:, 2], d[:, 2]))


@functools.partial(jax.jit, static_argnums=0)
def goal(cfg: OscConfig, action, ee_pos, ee_ori_mat, goal_ori):
    """The goal robosuite's ``set_goal`` sets from a 6-D arm action, in the state of the policy
    step's first substep. ``goal_ori`` is the previous goal, kept when no rotation is asked for.

    Returns (goal_pos (3,), goal_ori (3, 3)).
    """
    for where, x, shape in (("action", action, (6,)), ("ee_pos", ee_pos, (3,)),
                            ("ee_ori_mat", ee_ori_mat, (3, 3)), ("goal_ori", goal_ori, (3, 3))):
        _check_shape(f"goal: {where}", x, shape)
    dt = _float_dtype(ee_pos, ee_ori_mat, goal_ori)
    ee_pos, ee_ori_mat, goal_ori = (jnp.asarray(x, dt) for x in (ee_pos, ee_ori_mat, goal_ori))
    delta = scale_action(cfg, jnp.asarray(action, dt))
    turned = _mm(axisangle_to_mat(delta[3:]), ee_ori_mat)
    # robosuite: math.isclose(d, 0.0) with its default tolerances is d == 0.0
    return ee_pos + delta[:3], jnp.where(jnp.any(delta[3:] != 0.0), turned, goal_ori)


@functools.partial(jax.jit, static_argnums=0)
def torques(cfg: OscConfig, goal_pos, goal_ori, robot: Robot):
    """robosuite's OSC ``run_controller`` and the arm's clip to its actuator range: (n,) joint torques."""
    r = _as_robot(robot)
    _check_shape("torques: goal_pos", goal_pos, (3,))
    _check_shape("torques: goal_ori", goal_ori, (3, 3))
    dt = r.ee_pos.dtype
    goal_pos, goal_ori = jnp.asarray(goal_pos, dt), jnp.asarray(goal_ori, dt)
    kp, kd = jnp.asarray(cfg.kp, dt), jnp.asarray(cfg.kd, dt)

    force = (goal_pos - r.ee_pos) * kp[:3] + (-r.ee_pos_vel) * kd[:3]
    moment = orientation_error(goal_ori, r.ee_ori_mat) * kp[3:] + (-r.ee_ori_vel) * kd[3:]

    J = jnp.concatenate([r.J_pos, r.J_ori])
    m_inv = jnp.linalg.inv(r.mass_matrix)

    def inertia(jac):        # task-space inertia (J M^-1 J^T)^+
        return jnp.linalg.pinv(_mm(_mm(jac, m_inv), jac.T), rtol=PINV_RCOND)

    lam_full = inertia(J)
    if cfg.uncouple_pos_ori:
        wrench = jnp.concatenate([_mm(inertia(r.J_pos), force), _mm(inertia(r.J_ori), moment)])
    else:
        wrench = _mm(lam_full, jnp.concatenate([force, moment]))
    tau = _mm(J.T, wrench) + r.bias

    # null-space pull towards the initial posture, critically damped
    j_bar = _mm(_mm(m_inv, J.T), lam_full)
    null = jnp.eye(J.shape[1], dtype=dt) - _mm(j_bar, J)
    kp_null, kv_null = cfg.nullspace_kp, math.sqrt(cfg.nullspace_kp) * 2
    posture = _mm(r.mass_matrix, kp_null * (r.initial_joint_pos - r.joint_pos) - kv_null * r.joint_vel)
    tau = tau + _mm(null.T, posture)
    return jnp.clip(tau, r.actuator_low, r.actuator_high)


# ---------------------------------------------------------------------- reading C MuJoCo

def robot_from_mujoco(m, d, joint_ids, eef_site_id: int, initial_joint_pos, actuator_range, *,
                      forward: bool = True) -> Robot:
    """A float64 ``Robot`` from a mujoco.MjModel / MjData, read as robosuite's Controller.update()
    reads its sim: after ``mj_forward`` (``forward=False`` skips it, for a ``d`` already current).

    joint_ids: the arm's n hinge or slide joints; eef_site_id: the end-effector site (LIBERO's
    ``gripper0_grip_site``); actuator_range: (low, high), each (n,) (robosuite's ``torque_limits``).
    """
    import mujoco

    joints = np.asarray(joint_ids)
    if joints.ndim != 1 or joints.size == 0 or not np.issubdtype(joints.dtype, np.integer):
        raise ValueError(f"joint_ids: expected a non-empty 1-D sequence of joint ids, got {joint_ids!r}")
    if joints.min() < 0 or joints.max() >= m.njnt:
        raise ValueError(f"joint_ids: expected ids in [0, {m.njnt}), got {joints.tolist()}")
    one_dof = (int(mujoco.mjtJoint.mjJNT_HINGE), int(mujoco.mjtJoint.mjJNT_SLIDE))
    if any(int(m.jnt_type[j]) not in one_dof for j in joints):
        raise ValueError(f"joint_ids: expected hinge or slide joints, got types {m.jnt_type[joints].tolist()}")
    if not isinstance(eef_site_id, (int, np.integer)) or not 0 <= eef_site_id < m.nsite:
        raise ValueError(f"eef_site_id: expected a site id in [0, {m.nsite}), got {eef_site_id!r}")
    sid = int(eef_site_id)
    n = joints.size
    init = np.asarray(initial_joint_pos, np.float64)
    _check_shape("initial_joint_pos", init, (n,))
    if len(actuator_range) != 2:
        raise ValueError(f"actuator_range: expected (low, high), each of shape ({n},), got {actuator_range!r}")
    low, high = (np.asarray(x, np.float64) for x in actuator_range)
    _check_shape("actuator_range low", low, (n,))
    _check_shape("actuator_range high", high, (n,))

    if forward:
        mujoco.mj_forward(m, d)
    qpos_idx, dof_idx = m.jnt_qposadr[joints], m.jnt_dofadr[joints]
    jacp, jacr = np.zeros((3, m.nv)), np.zeros((3, m.nv))
    mujoco.mj_jacSite(m, d, jacp, jacr, sid)
    full = np.zeros((m.nv, m.nv))
    mujoco.mj_fullM(m, d, full)          # mujoco 3.17's signature (the project pins it)
    return Robot(ee_pos=np.array(d.site_xpos[sid]), ee_ori_mat=np.array(d.site_xmat[sid]).reshape(3, 3),
                 ee_pos_vel=jacp @ d.qvel, ee_ori_vel=jacr @ d.qvel,
                 J_pos=jacp[:, dof_idx], J_ori=jacr[:, dof_idx], mass_matrix=full[np.ix_(dof_idx, dof_idx)],
                 joint_pos=np.array(d.qpos[qpos_idx]), joint_vel=np.array(d.qvel[dof_idx]),
                 initial_joint_pos=init, bias=np.array(d.qfrc_bias[dof_idx]), actuator_low=low, actuator_high=high)
