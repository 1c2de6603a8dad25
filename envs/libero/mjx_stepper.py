"""LIBERO's ``env.step`` on an exported scene in MJX-Warp, batched and jitted (issue 24).

The same policy step as ``scene.CStepper`` (robosuite's ``env.step``: for each of the 25 substeps a
forward pass, the OSC goal on the first substep, OSC torques and the gripper's ctrl on every one,
then a physics step), with the physics in MJX's Warp backend (float32) and the controller in JAX, so
that a batch of B episodes of one task advances in one compiled call. MJX's JAX backend is not an
option for these scenes: it rejects the pedestal's cylinder-mesh collision pair.

What robosuite's controller reads from the sim comes from MJX's data after ``mjx.forward``:
``robot_from_mjx`` is ``osc.robot_from_mujoco`` (``mj_jacSite``, ``mj_fullM``) in JAX, the site's
Jacobian from ``cdof`` and the subtree centre of mass along the arm's chain, the mass matrix from
MuJoCo's compressed lower triangle (``M``, ``M_rownnz``/``M_colind``).

Warp sizes its contact and constraint buffers when the data is made: ``contacts_per_env`` and
``constraints_per_env`` per episode. A step that overflows them would drop contacts silently, so
``step`` returns Warp's overflow flag and ``MjxStepper.check`` raises on it.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from envs.libero import osc
from envs.libero.scene import SceneError, TaskScene, CStepper, gripper_ctrl, gripper_format_action


@functools.cache
def _buffer_overflows() -> int:
    """Warp's overflow bits that mean lost contacts or constraints (its per-world bitmask is sticky:
    set by any step since the data was made). Its solver and line-search iteration limits are not
    among them: MuJoCo reaches those too and goes on."""
    from mujoco.mjx.third_party.mujoco_warp._src.types import OverflowType as O

    return int(O.ALL & ~(O.ITERATIONS | O.LS_ITERATIONS))


@struct.dataclass
class Seen:
    """What robosuite's observables sample in a policy step: the sim in the update after the
    ``scene.observed_substep``'th ``mj_step`` (23 of 25 in LIBERO), not after the last one. Then the
    kinematics (sites, bodies, what the cameras render) are those of that substep's start and qpos is
    one integration further. After a reset: the init state's (``set_init_state``'s forced update)."""

    eef_pos: jax.Array         # (B, 3) the grip site (robot0_eef_pos)
    hand_quat: jax.Array       # (B, 4) the hand body's (w, x, y, z) (robot0_eef_quat, reordered)
    qpos: jax.Array            # (B, nq) qpos at the sample (robot0_gripper_qpos reads it)
    kin_qpos: jax.Array        # (B, nq) the qpos the sampled kinematics and frames are of


@struct.dataclass
class Control:
    """robosuite's controller and gripper memory, batched: what ``scene.ControlState`` is for one env."""

    goal_ori: jax.Array        # (B, 3, 3) the OSC orientation goal
    gripper: jax.Array         # (B, 2) the gripper's current_action
    stale: jax.Array           # (B,) bool: the next step's first substep reads the reset's cached arm


def _arm_chain(m, site_id: int) -> np.ndarray:
    """(nv,) bool: the dofs whose motion moves the site's body (its ancestors' dofs)."""
    body = int(m.site_bodyid[site_id])
    chain = set()
    while body > 0:
        chain.add(body)
        body = int(m.body_parentid[body])
    return np.array([int(m.dof_bodyid[i]) in chain for i in range(m.nv)], bool)


class ArmReader:
    """``osc.robot_from_mujoco`` for MJX data: the arm as robosuite's controller reads it, from one
    episode's ``mjx.Data`` after ``mjx.forward`` (under ``jax.vmap`` for a batch), in the data's dtype.
    Built from the host ``mujoco.MjModel`` with the same arguments."""

    def __init__(self, m, joint_ids, eef_site_id: int, initial_joint_pos, actuator_range):
        # the same checks and readouts as the C reader, on a throwaway MjData
        import mujoco

        probe = osc.robot_from_mujoco(m, mujoco.MjData(m), joint_ids, eef_site_id, initial_joint_pos,
                                      actuator_range)
        joints = np.asarray(joint_ids)
        self.site = int(eef_site_id)
        self.qadr, self.dof = np.asarray(m.jnt_qposadr[joints]), np.asarray(m.jnt_dofadr[joints])
        self.chain = _arm_chain(m, self.site)
        self.root = int(m.body_rootid[m.site_bodyid[self.site]])
        self.rows, self.cols = np.repeat(np.arange(m.nv), m.M_rownnz), np.asarray(m.M_colind)
        self.nv = int(m.nv)
        self.initial, self.low, self.high = (np.asarray(x, np.float32) for x in
                                             (probe.initial_joint_pos, probe.actuator_low, probe.actuator_high))

    def __call__(self, d) -> osc.Robot:
        dt = d.qvel.dtype
        mm = functools.partial(jnp.matmul, precision=jax.lax.Precision.HIGHEST)
        point = d.site_xpos[self.site]
        cdof = d.cdof                                                   # (nv, 6): rotation, translation
        chain = jnp.asarray(self.chain, dt)[:, None]
        jacp = (cdof[:, 3:] + jnp.cross(cdof[:, :3], point - d.subtree_com[self.root])) * chain   # (nv, 3)
        jacr = cdof[:, :3] * chain
        # MuJoCo's compressed lower triangle (mj_fullM)
        lower = jnp.zeros((self.nv, self.nv), dt).at[self.rows, self.cols].set(d._impl.M)
        full = lower + jnp.tril(lower, -1).T
        dof = self.dof
        return osc.Robot(ee_pos=point, ee_ori_mat=d.site_xmat[self.site].reshape(3, 3),
                         ee_pos_vel=mm(jacp.T, d.qvel), ee_ori_vel=mm(jacr.T, d.qvel),
                         J_pos=jacp[dof].T, J_ori=jacr[dof].T, mass_matrix=full[np.ix_(dof, dof)],
                         joint_pos=d.qpos[self.qadr], joint_vel=d.qvel[dof],
                         initial_joint_pos=jnp.asarray(self.initial, dt), bias=d.qfrc_bias[dof],
                         actuator_low=jnp.asarray(self.low, dt), actuator_high=jnp.asarray(self.high, dt))


class MjxStepper:
    """A task's policy steps for a batch of episodes in MJX-Warp.

    ``reset(init_ids)`` gives (data, control, seen) at LIBERO's init states; ``step(data, control,
    actions)`` advances every episode one policy step of a (B, 7) action (6 OSC_POSE deltas in [-1, 1],
    the gripper's sign) and returns (data, control, overflow, seen). Both are jitted once per batch size."""

    def __init__(self, scene: TaskScene, *, contacts_per_env: int = 512, constraints_per_env: int = 2048,
                 model=None):
        from mujoco import mjx

        for name, v in (("contacts_per_env", contacts_per_env), ("constraints_per_env", constraints_per_env)):
            if not isinstance(v, (int, np.integer)) or isinstance(v, bool) or v < 1:
                raise ValueError(f"{name}: expected a positive int, got {v!r}")
        self.scene = scene
        self.model = scene.model() if model is None else model
        # the reset's cached arm (CStepper's: the arm at reset_qpos, the rest at qpos0, at rest), the
        # same for every init state of the task, so it is read once in C MuJoCo
        cached = CStepper(scene, self.model).reset(0).stale
        self._cached = osc.Robot(*(np.asarray(x, np.float32) for x in cached))
        m, a, g = self.model, scene.arm, scene.gripper
        self.cfg = scene.osc_config
        self.contacts_per_env, self.constraints_per_env = int(contacts_per_env), int(constraints_per_env)
        self.mx = mjx.put_model(m, impl="warp")
        self.robot = ArmReader(m, a.joint_ids, a.eef_site_id, a.initial_joint, (a.torque_low, a.torque_high))
        self._arm_act, self._grip_act = np.array(a.actuator_ids), np.array(g.actuator_ids)
        self._grip_range = (np.array(g.ctrl_low, np.float32), np.array(g.ctrl_high, np.float32))
        self._states = np.asarray(scene.init_states, np.float32)
        self._site, self._hand = a.eef_site_id, a.hand_body_id
        self._reset = jax.jit(self._reset_impl)
        self._step = jax.jit(self._step_impl)

    # ----- reset -----
    @functools.lru_cache(maxsize=8)
    def _blank(self, batch: int):
        from mujoco import mjx

        kw = dict(naconmax=batch * self.contacts_per_env, njmax=self.constraints_per_env)
        return jax.jit(jax.vmap(lambda _: mjx.make_data(self.model, impl="warp", **kw)))(jnp.arange(batch))

    def _check_ids(self, init_ids) -> np.ndarray:
        ids = np.asarray(init_ids)
        n = self.scene.num_init_states
        if ids.ndim != 1 or ids.size == 0 or not np.issubdtype(ids.dtype, np.integer):
            raise ValueError(f"init_ids: expected a non-empty 1-D int array, got shape {ids.shape} dtype {ids.dtype}")
        if ids.min() < 0 or ids.max() >= n:
            raise ValueError(f"init_ids: {self.scene.suite} task {self.scene.task} has init states 0..{n - 1}, "
                             f"got values in [{ids.min()}, {ids.max()}]")
        return ids

    def _seen(self, d, kin_qpos) -> Seen:
        return Seen(eef_pos=d.site_xpos[:, self._site], hand_quat=d.xquat[:, self._hand], qpos=d.qpos,
                    kin_qpos=kin_qpos)

    def reset(self, init_ids):
        """(data, control, seen) of B episodes at LIBERO's init states ``init_ids`` (B,), robosuite's
        ``env.reset()`` then ``set_init_state``: the controller's reset cache is read by the first step."""
        ids = self._check_ids(init_ids)
        return self._reset(self._blank(int(ids.size)), jnp.asarray(self._states[ids]))

    def _reset_impl(self, blank, states):
        from mujoco import mjx

        nq = self.model.nq
        B = states.shape[0]
        d = blank.replace(time=states[:, 0], qpos=states[:, 1:1 + nq], qvel=states[:, 1 + nq:])
        d = jax.vmap(mjx.forward, (None, 0))(self.mx, d)
        ori = jnp.broadcast_to(jnp.asarray(self._cached.ee_ori_mat), (B, 3, 3))
        control = Control(goal_ori=ori, gripper=jnp.zeros((B, 2), jnp.float32), stale=jnp.ones((B,), bool))
        return d, control, self._seen(d, d.qpos)

    # ----- step -----
    def step(self, data, control: Control, actions):
        """One policy step of (B, 7) actions for every episode: (data, control, overflow (B,) bool, seen)."""
        B = int(control.stale.shape[0])
        shape, dtype = getattr(actions, "shape", None), getattr(actions, "dtype", None)
        if shape != (B, 7) or dtype is None or not jnp.issubdtype(dtype, jnp.floating):
            raise ValueError(f"actions: expected a float array of shape ({B}, 7) (dx dy dz dax day daz gripper), "
                             f"got shape {shape} dtype {dtype}")
        return self._step(data, control, jnp.asarray(actions, jnp.float32))

    def check(self, overflow) -> None:
        """Raise if a step overflowed Warp's contact or constraint buffers."""
        bad = np.flatnonzero(np.asarray(overflow))
        if bad.size:
            raise SceneError(f"MJX-Warp overflowed its contact or constraint buffers in episodes {bad.tolist()}: "
                             f"raise contacts_per_env ({self.contacts_per_env}) or constraints_per_env "
                             f"({self.constraints_per_env})")

    def _step_impl(self, data, control: Control, actions):
        from mujoco import mjx

        cfg, mx = self.cfg, self.mx
        cached = osc.Robot(*(jnp.asarray(x) for x in self._cached))
        speed = self.scene.gripper.speed
        forward = jax.vmap(mjx.forward, (None, 0))
        physics = jax.vmap(mjx.step, (None, 0))

        def one(d, goal_pos, goal_ori, grip, stale, action, first):
            r = self.robot(d)
            old = jax.tree.map(lambda c, live: jnp.where(first & stale, c, live), cached._replace(bias=r.bias), r)
            gp, go = osc.goal(cfg, action[:6], old.ee_pos, old.ee_ori_mat, goal_ori)
            goal_pos, goal_ori = jnp.where(first, gp, goal_pos), jnp.where(first, go, goal_ori)
            tau = osc.torques(cfg, goal_pos, goal_ori, old)
            grip = gripper_format_action(grip, action[6], speed)
            ctrl = d.ctrl.at[self._arm_act].set(tau).at[self._grip_act].set(gripper_ctrl(grip, *self._grip_range))
            return ctrl, goal_pos, goal_ori, grip

        def substep(carry, k):
            d, goal_pos, goal_ori, grip, seen = carry
            d = forward(mx, d)                                   # robosuite: sim.forward()
            ctrl, goal_pos, goal_ori, grip = jax.vmap(one, (0, 0, 0, 0, 0, 0, None))(
                d, goal_pos, goal_ori, grip, control.stale, actions, k == 0)
            start = d.qpos
            d = physics(mx, d.replace(ctrl=ctrl))
            seen = jax.tree.map(lambda new, old: jnp.where(k == self.scene.observed_substep, new, old),
                                self._seen(d, start), seen)  # robosuite's observables sample here
            return (d, goal_pos, goal_ori, grip, seen), None

        B = actions.shape[0]
        init = (data, jnp.zeros((B, 3), jnp.float32), control.goal_ori, control.gripper, self._seen(data, data.qpos))
        (d, _, goal_ori, grip, seen), _ = jax.lax.scan(substep, init, jnp.arange(cfg.substeps))
        overflow = (d._impl.overflow.reshape(B) & _buffer_overflows()) != 0
        return d, Control(goal_ori=goal_ori, gripper=grip, stale=jnp.zeros((B,), bool)), overflow, seen
