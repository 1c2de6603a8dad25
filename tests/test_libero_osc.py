"""robosuite's OSC_POSE controller in JAX (envs/libero/osc.py): the goal and torque laws against a
plain NumPy reference written here, its config and input checks, compiling once; then, with real
LIBERO (one env, spatial 0, built once for the file), against robosuite's own controller object on
LIBERO's states, and in closed loop through ``env.step``. The LIBERO part takes about 15 s on 2 CPU
cores and is skipped, saying how to install LIBERO, without the optional extra ``libero``.

Measured (float64 under ``jax.enable_x64``, 12 actions): the torques for robosuite's goal agree to
~2e-15 relative; the goal position exactly, the orientation goal to a float32 ulp (~3e-8 here;
robosuite rounds the quaternion to float32), which leaves the whole step's torques within ~1e-7
relative; 20 closed-loop steps keep the end effector within ~1e-9 m of robosuite's path. In float32
the torques agree to ~7e-7 relative.
"""

from __future__ import annotations

import dataclasses
import math
import os

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from envs.libero import osc
from eval import libero as lib

MISSING = lib.missing_libero()
CFG = osc.OscConfig.libero()
N = 7


# ---------------------------------------------------------------------- a NumPy reference

def _skew(v):
    return np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0.0]])


def _rodrigues(w):
    angle = np.linalg.norm(w)
    if angle == 0:
        return np.eye(3)
    K = _skew(w / angle)
    return np.eye(3) + np.sin(angle) * K + (1 - np.cos(angle)) * K @ K


def _ref_goal(action, ee_pos, ee_ori, prev_ori):
    """LIBERO's scaling (0.05 m, 0.5 rad per unit) and the rotation by Rodrigues' formula."""
    d = np.clip(action, -1, 1) * np.array([0.05, 0.05, 0.05, 0.5, 0.5, 0.5])
    ori = _rodrigues(d[3:]) @ ee_ori if np.any(d[3:] != 0) else prev_ori
    return ee_pos + d[:3], ori


def _ref_torques(gp, go, r, kp=150.0, zeta=1.0, kp_null=10.0, uncouple=True):
    """Khatib's OSC written out: pose error as vee(Rd Rc^T - Rc Rd^T) / 2, inertias by solve."""
    kd = 2 * np.sqrt(kp) * zeta
    S = go @ r.ee_ori_mat.T - r.ee_ori_mat @ go.T
    ori_err = 0.5 * np.array([S[2, 1], S[0, 2], S[1, 0]])
    F = kp * (gp - r.ee_pos) - kd * r.ee_pos_vel
    T = kp * ori_err - kd * r.ee_ori_vel
    M = r.mass_matrix
    J = np.vstack([r.J_pos, r.J_ori])
    Minv_JT = np.linalg.solve(M, J.T)
    lam = np.linalg.inv(J @ Minv_JT)
    if uncouple:
        lp = np.linalg.inv(r.J_pos @ np.linalg.solve(M, r.J_pos.T))
        lo = np.linalg.inv(r.J_ori @ np.linalg.solve(M, r.J_ori.T))
        wrench = np.concatenate([lp @ F, lo @ T])
    else:
        wrench = lam @ np.concatenate([F, T])
    null = np.eye(N) - Minv_JT @ lam @ J
    posture = M @ (kp_null * (r.initial_joint_pos - r.joint_pos) - 2 * np.sqrt(kp_null) * r.joint_vel)
    tau = J.T @ wrench + r.bias + null.T @ posture
    return np.clip(tau, r.actuator_low, r.actuator_high)


def _random_robot(rng, limit=np.inf):
    A = rng.normal(size=(N, N))
    return osc.Robot(
        ee_pos=rng.normal(size=3), ee_ori_mat=_rodrigues(rng.normal(size=3)), ee_pos_vel=0.2 * rng.normal(size=3),
        ee_ori_vel=0.5 * rng.normal(size=3), J_pos=rng.normal(size=(3, N)), J_ori=rng.normal(size=(3, N)),
        mass_matrix=A @ A.T / N + 0.1 * np.eye(N), joint_pos=rng.normal(size=N), joint_vel=rng.normal(size=N),
        initial_joint_pos=rng.normal(size=N), bias=rng.normal(size=N),
        actuator_low=np.full(N, -limit), actuator_high=np.full(N, limit))


# ---------------------------------------------------------------------- without LIBERO

def test_libero_config_and_its_checks():
    assert CFG.kp == (150.0,) * 6 and CFG.kd == (2 * math.sqrt(150.0),) * 6 and CFG.substeps == 25
    assert CFG == osc.OscConfig.libero() and hash(CFG) == hash(osc.OscConfig.libero())
    good = dataclasses.asdict(CFG)
    for field, bad, match in [("kp", (1.0, 2.0), r"OscConfig.kp: expected a finite number or 6"),
                              ("kp", -1.0, r"OscConfig.kp: expected gains >= 0"),
                              ("damping_ratio", "1", r"OscConfig.damping_ratio: expected a finite number"),
                              ("input_max", -1.0, r"OscConfig.input_max: expected each entry > input_min"),
                              ("output_min", 1.0, r"OscConfig.output_max: expected each entry >= output_min"),
                              ("uncouple_pos_ori", 1, r"OscConfig.uncouple_pos_ori: expected a bool"),
                              ("model_timestep", 0.1, r"OscConfig.model_timestep: expected at most one policy")]:
        with pytest.raises(ValueError, match=match):
            osc.OscConfig(**{**good, field: bad})
    rs = {"type": "OSC_POSE", "input_max": 1, "input_min": -1, "output_max": [0.05, 0.05, 0.05, 0.5, 0.5, 0.5],
          "output_min": [-0.05, -0.05, -0.05, -0.5, -0.5, -0.5], "kp": 150, "damping_ratio": 1,
          "impedance_mode": "fixed", "kp_limits": [0, 300], "damping_ratio_limits": [0, 10], "position_limits": None,
          "orientation_limits": None, "uncouple_pos_ori": True, "control_delta": True, "interpolation": None,
          "ramp_ratio": 0.2}       # robosuite 1.4's controllers/config/osc_pose.json
    assert osc.OscConfig.from_robosuite(rs) == CFG
    for key, value in [("impedance_mode", "variable"), ("interpolation", "linear"), ("type", "OSC_POSITION"),
                       ("position_limits", [[0, 0, 0], [1, 1, 1]]), ("control_delta", False)]:
        with pytest.raises(NotImplementedError, match=key):
            osc.OscConfig.from_robosuite({**rs, key: value})
    with pytest.raises(ValueError, match=r"unknown keys \['kpp'\]"):
        osc.OscConfig.from_robosuite({**rs, "kpp": 1})


def test_scale_action_maps_the_input_range_onto_the_output_range():
    cfg = dataclasses.replace(CFG, input_min=-2.0, input_max=1.0, output_min=0.0, output_max=0.3)
    out = np.asarray(osc.scale_action(cfg, np.array([-3.0, -2.0, -0.5, 1.0, 5.0, 0.0])))
    np.testing.assert_allclose(out, [0.0, 0.0, 0.15, 0.3, 0.3, 0.2], atol=1e-7)
    np.testing.assert_allclose(np.asarray(osc.scale_action(CFG, np.array([1.0, -0.4, 2, 1.0, -0.4, -2]))),
                               [0.05, -0.02, 0.05, 0.5, -0.2, -0.5], atol=1e-7)


def test_goal_matches_the_reference_and_keeps_the_orientation_goal_without_rotation():
    rng = np.random.default_rng(0)
    with jax.enable_x64(True):
        for _ in range(6):
            a = rng.uniform(-1.5, 1.5, 6)
            ee_pos, ee_ori, prev = rng.normal(size=3), _rodrigues(rng.normal(size=3)), _rodrigues(rng.normal(size=3))
            gp, go = map(np.asarray, osc.goal(CFG, a, ee_pos, ee_ori, prev))
            rp, ro = _ref_goal(a, ee_pos, ee_ori, prev)
            np.testing.assert_allclose(gp, rp, rtol=0, atol=1e-15)
            np.testing.assert_allclose(go, ro, rtol=0, atol=3e-7)      # robosuite's float32 quaternion
        # no rotation asked (-0.0 too): the previous orientation goal, bit for bit; any rotation: a new one
        for rot in ([0.0, 0.0, 0.0], [-0.0, 0.0, -0.0]):
            _, go = osc.goal(CFG, np.array([0.3, -0.2, 0.1, *rot]), ee_pos, ee_ori, prev)
            assert np.array_equal(np.asarray(go), prev)
        _, go = osc.goal(CFG, np.array([0.3, -0.2, 0.1, 0.0, 1e-9, 0.0]), ee_pos, ee_ori, prev)
        np.testing.assert_allclose(np.asarray(go), ee_ori, atol=1e-6)
        assert np.abs(np.asarray(go) - prev).max() > 0.1
    with pytest.raises(ValueError, match=r"goal: action: expected shape \(6,\), got \(7,\)"):
        osc.goal(CFG, np.zeros(7), ee_pos, ee_ori, prev)


@pytest.mark.parametrize("uncouple", [True, False])
def test_torques_match_the_reference_with_the_null_space_and_the_clip(uncouple):
    cfg = dataclasses.replace(CFG, uncouple_pos_ori=uncouple)
    rng = np.random.default_rng(1)
    with jax.enable_x64(True):
        for _ in range(4):
            r = _random_robot(rng)
            gp, go = r.ee_pos + 0.03 * rng.normal(size=3), _rodrigues(0.2 * rng.normal(size=3)) @ r.ee_ori_mat
            free = _ref_torques(gp, go, r, uncouple=uncouple)
            np.testing.assert_allclose(np.asarray(osc.torques(cfg, gp, go, r)), free, rtol=1e-9, atol=1e-9)
            # limits that cut some torques and not others
            lim = np.sort(np.abs(free))[N // 2]
            clipped = r._replace(actuator_low=np.full(N, -lim), actuator_high=np.full(N, lim))
            out = np.asarray(osc.torques(cfg, gp, go, clipped))
            assert (np.abs(out) == lim).sum() >= 3 and (np.abs(out) < lim).sum() >= 3
            np.testing.assert_allclose(out, _ref_torques(gp, go, clipped, uncouple=uncouple), rtol=1e-9, atol=1e-9)
            # the null-space pull is dynamically consistent: no task-space acceleration from it
            pulled = np.asarray(osc.torques(cfg, gp, go, r._replace(initial_joint_pos=r.initial_joint_pos + 1.0)))
            J = np.vstack([r.J_pos, r.J_ori])
            assert np.abs(pulled - free).max() > 1e-3
            np.testing.assert_allclose(J @ np.linalg.solve(r.mass_matrix, pulled - free), 0, atol=1e-9)
        # float32: the same law at float32 precision
        r32 = osc.Robot(*(np.asarray(x, np.float32) for x in r))
        out32 = osc.torques(cfg, gp.astype(np.float32), go.astype(np.float32), r32)
    assert out32.dtype == jnp.float32
    np.testing.assert_allclose(np.asarray(out32), free, rtol=1e-3, atol=1e-3 * np.abs(free).max())


def test_compiles_once_and_maps_over_a_batch():
    rng = np.random.default_rng(2)
    robots = [_random_robot(rng, limit=50.0) for _ in range(3)]
    gp, go = np.zeros(3), np.eye(3)
    osc.torques(CFG, gp, go, robots[0])
    osc.goal(CFG, np.zeros(6), gp, go, go)
    sizes = osc.torques._cache_size(), osc.goal._cache_size()
    for r in robots[1:]:                       # new values, a new but equal config: no new compilation
        cfg = osc.OscConfig.libero()
        osc.torques(cfg, rng.normal(size=3), go, r)
        osc.goal(cfg, rng.uniform(-1, 1, 6), r.ee_pos, r.ee_ori_mat, go)
    assert (osc.torques._cache_size(), osc.goal._cache_size()) == sizes
    batch = osc.Robot(*(np.stack(xs) for xs in zip(*robots)))
    many = jax.vmap(lambda r: osc.torques(CFG, gp, go, r))(batch)
    one = np.stack([np.asarray(osc.torques(CFG, gp, go, r)) for r in robots])
    np.testing.assert_allclose(np.asarray(many), one, rtol=1e-4, atol=1e-3)
    acts = np.array([[0.1, 0, 0, 0, 0, 0], [0, 0, 0, 0.2, 0, 0], [0, 0, 0, 0, 0, 0.0]])
    gps, gos = jax.vmap(lambda a, r: osc.goal(CFG, a, r.ee_pos, r.ee_ori_mat, go))(acts, batch)
    for a, r, p, o in zip(acts, robots, np.asarray(gps), np.asarray(gos)):
        rp, ro = _ref_goal(a, r.ee_pos, r.ee_ori_mat, go)
        np.testing.assert_allclose(p, rp, atol=1e-6)
        np.testing.assert_allclose(o, ro, atol=1e-6)


def test_bad_robots_are_refused_by_name():
    r = _random_robot(np.random.default_rng(3))
    with pytest.raises(ValueError, match=r"Robot.J_pos: expected shape \(3, 7\), got \(7, 3\)"):
        osc.torques(CFG, np.zeros(3), np.eye(3), r._replace(J_pos=r.J_pos.T))
    with pytest.raises(ValueError, match=r"Robot.joint_pos: expected shape \(n,\)"):
        osc.torques(CFG, np.zeros(3), np.eye(3), r._replace(joint_pos=np.zeros((1, 7))))
    with pytest.raises(TypeError, match="robot: expected an envs.libero.osc.Robot"):
        osc.torques(CFG, np.zeros(3), np.eye(3), tuple(r))


def test_robot_from_mujoco_reads_a_small_arm():
    import mujoco

    xml = """<mujoco><option gravity="0 0 -9.81"/><worldbody>
      <body name="a" pos="0 0 0.5"><joint name="j0" axis="0 0 1"/>
        <geom type="capsule" fromto="0 0 0 0.3 0 0" size="0.03"/>
        <body name="b" pos="0.3 0 0"><joint name="j1" axis="0 1 0"/>
          <geom type="capsule" fromto="0 0 0 0.3 0 0" size="0.03"/>
          <site name="tip" pos="0.3 0 0"/></body></body>
      <body name="box" pos="1 1 0.1"><freejoint name="free"/><geom type="box" size="0.05 0.05 0.05"/></body>
    </worldbody></mujoco>"""
    m = mujoco.MjModel.from_xml_string(xml)
    d = mujoco.MjData(m)
    d.qpos[:2], d.qvel[:2] = [0.3, -0.4], [0.5, 1.0]
    d.qvel[2:] = 0.7                            # the box moves too: not part of the arm's velocities
    mujoco.mj_forward(m, d)
    sid = m.site("tip").id
    r = osc.robot_from_mujoco(m, d, [0, 1], sid, [0.0, 0.0], ([-5, -5], [5, 5]))
    jacp, jacr = np.zeros((3, m.nv)), np.zeros((3, m.nv))
    mujoco.mj_jacSite(m, d, jacp, jacr, sid)
    np.testing.assert_array_equal(r.J_pos, jacp[:, :2])
    np.testing.assert_allclose(r.ee_pos_vel, jacp[:, :2] @ [0.5, 1.0], atol=1e-12)
    # world z turning at 0.5, then body a's y axis (turned 0.3 about z) at 1.0
    np.testing.assert_allclose(r.ee_ori_vel, [-math.sin(0.3), math.cos(0.3), 0.5], atol=1e-12)
    np.testing.assert_array_equal(r.ee_pos, d.site_xpos[sid])
    np.testing.assert_array_equal(r.bias, d.qfrc_bias[:2])
    M = np.zeros((m.nv, m.nv))
    mujoco.mj_fullM(m, d, M) if tuple(map(int, mujoco.__version__.split(".")[:2])) >= (3, 4) else \
        mujoco.mj_fullM(m, M, d.qM)
    np.testing.assert_array_equal(r.mass_matrix, M[:2, :2])
    assert r.mass_matrix[0, 0] > 0 and np.allclose(r.mass_matrix, r.mass_matrix.T)
    for kw, match in [(dict(joint_ids=[0, 2]), "joint_ids: expected hinge or slide joints"),
                      (dict(joint_ids=[0, 9]), r"joint_ids: expected ids in \[0, 3\)"),
                      (dict(eef_site_id=4), r"eef_site_id: expected a site id in \[0, 1\)"),
                      (dict(initial_joint_pos=[0.0]), r"initial_joint_pos: expected shape \(2,\)"),
                      (dict(actuator_range=([-5] * 3, [5] * 3)), r"actuator_range low: expected shape \(2,\)")]:
        args = dict(joint_ids=[0, 1], eef_site_id=sid, initial_joint_pos=[0.0, 0.0], actuator_range=([-5, -5], [5, 5]))
        with pytest.raises(ValueError, match=match):
            osc.robot_from_mujoco(m, d, **{**args, **kw})


# ---------------------------------------------------------------------- with LIBERO

@dataclasses.dataclass
class _Libero:
    env: object
    init_state: np.ndarray
    joint_ids: list
    site_id: int
    snapshot: dict

    @property
    def robot(self):
        return self.env.robots[0]

    @property
    def controller(self):
        return self.env.robots[0].controller

    def start(self):
        """LIBERO's init state 0 as an evaluation sees it after ``reset()``: the controller and the
        gripper as the reset left them (robosuite's cached arm state is the reset's, not the state's)."""
        c, g = self.controller, self.robot.gripper
        for k, v in self.snapshot["controller"].items():
            setattr(c, k, v.copy() if isinstance(v, np.ndarray) else v)
        g.current_action = self.snapshot["gripper"].copy()
        self.env.env.timestep, self.env.env.cur_time, self.env.env.done = 0, 0.0, False
        self.env.set_init_state(self.init_state)

    def live_robot(self):
        m, d = self.env.sim.model._model, self.env.sim.data._data
        return osc.robot_from_mujoco(m, d, self.joint_ids, self.site_id, self.controller.initial_joint,
                                     self.robot.torque_limits)

    def cached_robot(self):
        """What robosuite's controller reads while its cache is stale: the cache, with live bias."""
        c = self.controller
        return osc.Robot(c.ee_pos, c.ee_ori_mat, c.ee_pos_vel, c.ee_ori_vel, c.J_pos, c.J_ori, c.mass_matrix,
                         c.joint_pos, c.joint_vel, c.initial_joint, np.array(c.torque_compensation),
                         *self.robot.torque_limits)


@pytest.fixture(scope="module")
def libero():
    if MISSING is not None:
        pytest.skip(f"real LIBERO checks skipped: {MISSING}")
    import logging

    log = logging.getLogger("robosuite_logs")
    log.disabled = True          # robosuite warns at import that it has no private macro file
    with lib.quiet_stdout():
        from libero.libero import benchmark, get_libero_path
        from libero.libero.envs.env_wrapper import ControlEnv

        suite = benchmark.get_benchmark_dict()[lib.LIBERO_SUITES["spatial"]]()
        task = suite.get_task(0)
        bddl = os.path.join(get_libero_path("bddl_files"), task.problem_folder, task.bddl_file)
        states = np.asarray(suite.get_task_init_states(0))
        # the physics and the controller of LIBERO's OffScreenRenderEnv, without its cameras
        env = ControlEnv(bddl_file_name=bddl, use_camera_obs=False, has_offscreen_renderer=False)
    log.disabled = False
    env.seed(0)
    env.reset()
    r = env.robots[0]
    m = env.sim.model._model
    c = r.controller
    snap = dict(controller={k: (v.copy() if isinstance(v, np.ndarray) else v) for k, v in vars(c).items()
                            if isinstance(v, (np.ndarray, bool))},
                gripper=np.array(r.gripper.current_action))
    yield _Libero(env, states[0], [m.joint(j).id for j in r.robot_joints], m.site(c.eef_name).id, snap)
    env.close()


def test_libero_uses_this_config(libero):
    import inspect

    import robosuite
    from robosuite.utils import control_utils

    c, env = libero.controller, libero.env.env
    assert type(c).__name__ == "OperationalSpaceController" and c.name == "OSC_POSE"
    assert osc.OscConfig.from_robosuite(libero.robot.controller_config) == CFG
    assert osc.OscConfig.from_robosuite(robosuite.load_controller_config(default_controller="OSC_POSE")) == CFG
    assert tuple(c.kp) == CFG.kp and tuple(c.kd) == CFG.kd and c.uncoupling == CFG.uncouple_pos_ori
    for name in ("input_min", "input_max", "output_min", "output_max"):
        assert tuple(getattr(c, name)) == getattr(CFG, name), name
    assert c.impedance_mode == "fixed" and c.use_delta and c.use_ori
    assert c.interpolator_pos is None and c.interpolator_ori is None
    assert c.position_limits is None and c.orientation_limits is None
    assert c.control_freq == CFG.control_freq and env.model_timestep == CFG.model_timestep == env.sim.model.opt.timestep
    assert int(env.control_timestep / env.model_timestep) == CFG.substeps
    null_kp = inspect.signature(getattr(control_utils.nullspace_torques, "py_func", control_utils.nullspace_torques))
    assert null_kp.parameters["joint_kp"].default == CFG.nullspace_kp
    low, high = libero.robot.torque_limits
    assert list(high) == [80.0] * 5 + [12.0] * 2 and list(low) == list(-high)


def _robosuite_step(c, action):
    """robosuite's goal and first-substep torques for ``action``, the controller left as it was."""
    keep = {k: (v.copy() if isinstance(v, np.ndarray) else v) for k, v in vars(c).items()
            if isinstance(v, (np.ndarray, bool)) or v is None}
    c.set_goal(action)
    tau = np.array(c.run_controller())
    out = c.goal_pos.copy(), c.goal_ori.copy(), tau
    for k, v in keep.items():
        setattr(c, k, v)
    return out


def test_torques_match_robosuites_controller_on_libero_states(libero):
    """Six actions (one without rotation, one beyond [-1, 1]) on init state 0, where robosuite still
    reads the arm state cached at reset, and again after three random steps, where it reads the sim."""
    c = libero.controller
    rng = np.random.default_rng(0)
    err = dict(goal_pos=0.0, goal_ori=0.0, law=0.0, step=0.0, step32=0.0)
    saturated = 0
    libero.start()
    for phase in ("init state 0", "after 3 steps"):
        if phase == "after 3 steps":
            for _ in range(3):
                libero.env.step(rng.uniform(-1, 1, 7))
        stale = not c.new_update
        assert stale == (phase == "init state 0")
        robot = libero.cached_robot() if stale else libero.live_robot()
        if stale:       # robosuite's first step after set_init_state starts from the reset's arm
            assert np.abs(libero.live_robot().ee_pos - robot.ee_pos).max() > 1e-3
        free = robot._replace(actuator_low=np.full(N, -np.inf), actuator_high=np.full(N, np.inf))
        for k in range(6):
            a = rng.uniform(-1, 1, 6) * (1.5 if k == 1 else 1.0)
            if k == 2:
                a[3:] = 0.0
            prev = c.goal_ori.copy()
            rs_pos, rs_ori, rs_tau = _robosuite_step(c, a)
            scale = np.abs(rs_tau).max()
            with jax.enable_x64(True):
                gp, go = map(np.asarray, osc.goal(CFG, a, robot.ee_pos, robot.ee_ori_mat, prev))
                law = np.asarray(osc.torques(CFG, rs_pos, rs_ori, free))
                step = np.asarray(osc.torques(CFG, gp, go, free))
                clipped = np.asarray(osc.torques(CFG, gp, go, robot))
            gp32, go32 = osc.goal(CFG, a, *(np.float32(x) for x in (robot.ee_pos, robot.ee_ori_mat, prev)))
            step32 = np.asarray(osc.torques(CFG, gp32, go32, free._replace(
                **{f: np.asarray(getattr(free, f), np.float32) for f in osc.Robot._fields})))
            if k == 2:
                assert np.array_equal(go, prev) and np.array_equal(rs_ori, prev)
            err["goal_pos"] = max(err["goal_pos"], np.abs(gp - rs_pos).max())
            err["goal_ori"] = max(err["goal_ori"], np.abs(go - rs_ori).max())
            err["law"] = max(err["law"], np.abs(law - rs_tau).max() / scale)
            err["step"] = max(err["step"], np.abs(step - rs_tau).max() / scale)
            err["step32"] = max(err["step32"], np.abs(step32 - rs_tau).max() / scale)
            low, high = libero.robot.torque_limits
            np.testing.assert_allclose(clipped, np.clip(rs_tau, low, high), rtol=0, atol=1e-6 * scale)
            saturated += int(np.any((rs_tau < low) | (rs_tau > high)))
    print(f"\nOSC parity over 12 actions: {err}, {saturated} saturated")
    assert saturated >= 2          # the clip was exercised
    assert err["goal_pos"] < 1e-12 and err["goal_ori"] < 3e-7
    assert err["law"] < 1e-12 and err["step"] < 1e-6 and err["step32"] < 1e-5


def test_closed_loop_through_env_step_follows_robosuites_path(libero):
    """20 policy steps (500 physics steps) of one random action sequence from init state 0: robosuite's
    controller, then ours in its place (goal and torques from the live sim, or from robosuite's cache
    where robosuite itself reads that, on the first substep after set_init_state)."""
    c, d = libero.controller, libero.env.sim.data._data
    actions = np.random.default_rng(1).uniform(-1, 1, (20, 7))

    def run():
        libero.start()
        path = []
        for a in actions:
            libero.env.step(a)
            path.append(np.array(d.site_xpos[libero.site_id]))
        return np.array(path)

    plain, again = run(), run()
    assert np.array_equal(plain, again)                   # the start is restored completely

    state = {}

    def robot():        # robosuite's update() is skipped while its cache is stale (new_update False)
        return libero.cached_robot() if state["stale"] else libero.live_robot()

    def set_goal(action):
        r = robot()
        with jax.enable_x64(True):
            state["goal"] = osc.goal(CFG, action, r.ee_pos, r.ee_ori_mat, state["goal"][1])

    def run_controller():
        r = robot()
        state["stale"] = False          # run_controller ends with new_update = True
        with jax.enable_x64(True):
            return np.asarray(osc.torques(CFG, *state["goal"], r))

    libero.start()
    state.update(goal=(c.goal_pos.copy(), c.goal_ori.copy()), stale=not c.new_update)
    c.set_goal, c.run_controller = set_goal, run_controller
    try:
        path = []
        for a in actions:
            libero.env.step(a)
            path.append(np.array(d.site_xpos[libero.site_id]))
    finally:
        del c.set_goal, c.run_controller
    ours = np.array(path)
    dev = np.abs(ours - plain).max()
    print(f"\nclosed loop, 20 steps: EE path max deviation {dev:.2e} m, travel {np.ptp(plain, 0).max():.3f} m")
    assert np.ptp(plain, axis=0).max() > 0.05             # the arm went somewhere
    assert dev < 1e-7
