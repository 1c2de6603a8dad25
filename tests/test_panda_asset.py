"""Fast checks of the hand-written Franka Panda MJCF (envs/assets/panda.xml).

Plain C MuJoCo + numpy only (no JAX stepping); the whole file runs in a few seconds.
"""

from pathlib import Path
import xml.etree.ElementTree as ET

import mujoco
import numpy as np
import pytest

PANDA_XML = Path(__file__).resolve().parents[1] / "envs" / "assets" / "panda.xml"

HOME = np.array([0.0, -0.161, 0.0, -2.4446, 0.0, 2.2268, np.pi / 4])

ARM_LIMITS = [
    (-2.8973, 2.8973),
    (-1.7628, 1.7628),
    (-2.8973, 2.8973),
    (-3.0718, -0.0698),
    (-2.8973, 2.8973),
    (-0.0175, 3.7525),
    (-2.8973, 2.8973),
]
ARM_KP = [4500, 4500, 3500, 3500, 2000, 2000, 2000]
ARM_KV = [450, 450, 350, 350, 200, 200, 200]
ARM_FMAX = [87, 87, 87, 87, 12, 12, 12]

# Franka modified (Craig) DH parameters.
DH_A = [0.0, 0.0, 0.0, 0.0825, -0.0825, 0.0, 0.088]
DH_D = [0.333, 0.0, 0.316, 0.0, 0.384, 0.0, 0.0]
DH_ALPHA = [0.0, -np.pi / 2, np.pi / 2, np.pi / 2, -np.pi / 2, np.pi / 2, np.pi / 2]
FLANGE_D = 0.107

ROBOT_GEOM_NAMES = {
    "panda_hand_col",
    "panda_leftfinger_col",
    "panda_leftpad",
    "panda_rightfinger_col",
    "panda_rightpad",
}


# ----------------------------------------------------------------------------- helpers
def _text() -> str:
    return PANDA_XML.read_text()


def _model() -> mujoco.MjModel:
    return mujoco.MjModel.from_xml_path(str(PANDA_XML))


def _scene_xml(extra_world: str = "") -> str:
    """Wrap the panda file in a tiny scene: option, floor (and optional extra bodies)."""
    txt = _text()
    txt = txt.replace(
        '<compiler angle="radian" autolimits="true"/>',
        '<compiler angle="radian" autolimits="true"/>\n'
        '  <option timestep="0.005" iterations="5" ls_iterations="8" gravity="0 0 -9.81"/>',
        1,
    )
    floor = (
        '<geom name="floor" type="plane" size="2 2 0.05" pos="0 0 0" '
        'contype="1" conaffinity="4" group="3"/>'
    )
    txt = txt.replace("<worldbody>", "<worldbody>\n    " + floor + "\n    " + extra_world, 1)
    return txt


def _tcp_offset() -> float:
    root = ET.fromstring(_text())
    site = root.find(".//body[@name='panda_hand']/site[@name='eef']")
    pos = [float(v) for v in site.get("pos").split()]
    assert pos[0] == 0.0 and pos[1] == 0.0
    return pos[2]


def _rotx(a):
    c, s = np.cos(a), np.sin(a)
    T = np.eye(4)
    T[1:3, 1:3] = [[c, -s], [s, c]]
    return T


def _rotz(a):
    c, s = np.cos(a), np.sin(a)
    T = np.eye(4)
    T[0:2, 0:2] = [[c, -s], [s, c]]
    return T


def _trans(x=0.0, y=0.0, z=0.0):
    T = np.eye(4)
    T[:3, 3] = [x, y, z]
    return T


def dh_fk(q, tcp):
    """Independent modified-DH forward kinematics: base -> eef (4x4)."""
    T = np.eye(4)
    for i in range(7):
        T = T @ _rotx(DH_ALPHA[i]) @ _trans(x=DH_A[i]) @ _rotz(q[i]) @ _trans(z=DH_D[i])
    T = T @ _trans(z=FLANGE_D) @ _rotz(-np.pi / 4) @ _trans(z=tcp)
    return T


def _arm_qadr(m):
    return np.array([m.jnt_qposadr[m.joint(f"panda_joint{i}").id] for i in range(1, 8)])


def _finger_qadr(m):
    return np.array(
        [m.jnt_qposadr[m.joint(f"panda_finger_joint{i}").id] for i in (1, 2)]
    )


# ----------------------------------------------------------------------------- tests
def test_loads_and_structure():
    m = _model()
    assert m.nq == 9 and m.nv == 9 and m.nu == 9
    # exactly one top-level body, at the origin
    assert [m.body(i).name for i in range(m.nbody) if m.body_parentid[i] == 0 and i != 0] == [
        "panda_link0"
    ]
    np.testing.assert_array_equal(m.body("panda_link0").pos, 0.0)
    for name in [f"panda_link{i}" for i in range(8)] + [
        "panda_hand",
        "panda_leftfinger",
        "panda_rightfinger",
    ]:
        assert m.body(name).id >= 0
    # arm joints and limits
    for i, (lo, hi) in enumerate(ARM_LIMITS, start=1):
        j = m.joint(f"panda_joint{i}")
        assert j.type[0] == mujoco.mjtJoint.mjJNT_HINGE
        assert j.limited[0]
        np.testing.assert_allclose(j.range, [lo, hi], atol=1e-9)
    for i in (1, 2):
        j = m.joint(f"panda_finger_joint{i}")
        assert j.type[0] == mujoco.mjtJoint.mjJNT_SLIDE
        np.testing.assert_allclose(j.range, [0.0, 0.04], atol=1e-9)
    # no defaults / option / keyframe / meshes / lights in the raw file
    root = ET.fromstring(_text())
    assert root.tag == "mujoco" and root.get("model") == "panda"
    for tag in ("default", "option", "keyframe", "asset", "light"):
        assert root.find(f".//{tag}") is None, tag
    assert len(root.find("worldbody")) == 1
    assert m.nkey == 0 and m.nmesh == 0 and m.ntex == 0
    assert m.site("eef").id >= 0 and m.cam("wrist").id >= 0


def test_actuators():
    m = _model()
    for i in range(7):
        a = m.actuator(f"actuator{i + 1}")
        assert m.actuator_trnid[a.id, 0] == m.joint(f"panda_joint{i + 1}").id
        assert a.gaintype[0] == mujoco.mjtGain.mjGAIN_FIXED
        assert a.biastype[0] == mujoco.mjtBias.mjBIAS_AFFINE
        np.testing.assert_allclose(a.gainprm[0], ARM_KP[i])
        np.testing.assert_allclose(a.biasprm[:3], [0, -ARM_KP[i], -ARM_KV[i]])
        np.testing.assert_allclose(a.ctrlrange, ARM_LIMITS[i], atol=1e-9)
        np.testing.assert_allclose(a.forcerange, [-ARM_FMAX[i], ARM_FMAX[i]])
    for i in (1, 2):
        a = m.actuator(f"finger{i}")
        assert m.actuator_trnid[a.id, 0] == m.joint(f"panda_finger_joint{i}").id
        np.testing.assert_allclose(a.ctrlrange, [-0.005, 0.04])
        np.testing.assert_allclose(a.forcerange, [-70, 70])
        kp = a.gainprm[0]
        np.testing.assert_allclose(a.biasprm[:2], [0, -kp])


def test_masses_and_collision_setup():
    m = _model()
    for i in range(1, m.nbody):
        assert m.body_mass[i] > 0, m.body(i).name
    assert 3.0 < m.body("panda_link1").mass[0] < 6.0
    assert 0.5 < m.body("panda_hand").mass[0] < 1.0
    assert 0.005 < m.body("panda_leftfinger").mass[0] < 0.05
    assert 15.0 < m.body_subtreemass[m.body("panda_link0").id] < 25.0
    colliding = set()
    for g in range(m.ngeom):
        if m.geom_contype[g] or m.geom_conaffinity[g]:
            colliding.add(m.geom(g).name)
            assert m.geom_type[g] == mujoco.mjtGeom.mjGEOM_BOX
            assert m.geom_group[g] == 3
            assert (m.geom_contype[g], m.geom_conaffinity[g]) == (4, 2)
            assert m.geom_condim[g] == 4
            np.testing.assert_allclose(m.geom_friction[g], [1.5, 0.01, 0.001])
        else:
            assert m.geom_group[g] == 1
    assert colliding == ROBOT_GEOM_NAMES
    # every geom in the file has mass="0": inertia only from <inertial>
    root = ET.fromstring(_text())
    for g in root.iter("geom"):
        assert g.get("mass") == "0", g.get("name")
    for b in root.iter("body"):
        assert b.find("inertial") is not None, b.get("name")


def test_fk_matches_modified_dh():
    m = _model()
    d = mujoco.MjData(m)
    tcp = _tcp_offset()
    assert abs(tcp - 0.1034) < 1e-9
    rng = np.random.default_rng(0)
    lo = np.array([r[0] for r in ARM_LIMITS])
    hi = np.array([r[1] for r in ARM_LIMITS])
    qadr = _arm_qadr(m)
    sid = m.site("eef").id
    for k in range(21):
        q = HOME if k == 0 else rng.uniform(lo, hi)
        d.qpos[:] = 0.0
        d.qpos[qadr] = q
        d.qpos[_finger_qadr(m)] = rng.uniform(0, 0.04, size=2)
        mujoco.mj_kinematics(m, d)
        T = dh_fk(q, tcp)
        np.testing.assert_allclose(d.site_xpos[sid], T[:3, 3], atol=1e-6)
        np.testing.assert_allclose(d.site_xmat[sid].reshape(3, 3), T[:3, :3], atol=1e-6)
        # site frame == hand frame orientation
        np.testing.assert_allclose(
            d.site_xmat[sid], d.xmat[m.body("panda_hand").id], atol=1e-9
        )


def test_home_pose_points_down():
    m = _model()
    d = mujoco.MjData(m)
    d.qpos[_arm_qadr(m)] = HOME
    mujoco.mj_kinematics(m, d)
    R = d.site_xmat[m.site("eef").id].reshape(3, 3)
    assert R[:, 2] @ np.array([0, 0, -1.0]) > 0.99
    assert abs(R[2, 1]) < 0.05  # finger opening axis horizontal
    p = d.site_xpos[m.site("eef").id]
    assert 0.4 < p[0] < 0.65 and abs(p[1]) < 1e-6 and 0.1 < p[2] < 0.6


def test_pads_gap_equals_finger_sum():
    """Pad inner faces lie on the joint zero plane: gap = q1 + q2; TCP midway."""
    m = _model()
    d = mujoco.MjData(m)
    d.qpos[_arm_qadr(m)] = HOME
    hand = m.body("panda_hand").id
    lp, rp = m.geom("panda_leftpad").id, m.geom("panda_rightpad").id
    for q1, q2 in [(0.0, 0.0), (0.04, 0.04), (0.01, 0.03)]:
        d.qpos[_finger_qadr(m)] = [q1, q2]
        mujoco.mj_kinematics(m, d)
        Rh = d.xmat[hand].reshape(3, 3)
        ph = d.xpos[hand]
        l_local = Rh.T @ (d.geom_xpos[lp] - ph)
        r_local = Rh.T @ (d.geom_xpos[rp] - ph)
        l_inner = l_local[1] - m.geom_size[lp][1]
        r_inner = r_local[1] + m.geom_size[rp][1]
        np.testing.assert_allclose(l_inner - r_inner, q1 + q2, atol=1e-9)
        tcp = Rh.T @ (d.site_xpos[m.site("eef").id] - ph)
        np.testing.assert_allclose(tcp[2], 0.5 * (l_local[2] + r_local[2]), atol=1e-9)
        # fingertips end at most 0.015 past the TCP along the approach axis
        for g in ("panda_leftfinger_col", "panda_rightfinger_col", "panda_leftpad"):
            gid = m.geom(g).id
            tip = (Rh.T @ (d.geom_xpos[gid] - ph))[2] + m.geom_size[gid][2]
            assert tip <= tcp[2] + 0.015 + 1e-9


def test_wrist_camera_sees_fingers_at_bottom():
    m = _model()
    d = mujoco.MjData(m)
    d.qpos[_arm_qadr(m)] = HOME
    d.qpos[_finger_qadr(m)] = 0.04
    mujoco.mj_kinematics(m, d)
    mujoco.mj_camlight(m, d)
    cam = m.cam("wrist")
    assert cam.mode[0] == mujoco.mjtCamLight.mjCAMLIGHT_FIXED
    assert m.cam_bodyid[cam.id] == m.body("panda_hand").id
    np.testing.assert_allclose(m.cam_fovy[cam.id], 75.0)
    Rc = d.cam_xmat[cam.id].reshape(3, 3)
    pc = d.cam_xpos[cam.id]
    # the camera looks (mostly) along the approach axis, i.e. down at home
    assert (-Rc[:, 2]) @ np.array([0, 0, -1.0]) > 0.9
    half = np.tan(np.deg2rad(75.0) / 2)
    for g in ("panda_leftpad", "panda_rightpad"):
        rel = Rc.T @ (d.geom_xpos[m.geom(g).id] - pc)
        assert rel[2] < 0  # in front of the camera
        u, v = rel[0] / -rel[2], rel[1] / -rel[2]  # normalised image coords
        assert abs(v) < half and abs(u) < half * 4 / 3  # visible (4:3 frame)
        assert v < -0.25 * half  # lower part of the image


def _settle_home(m, d):
    d.qpos[_arm_qadr(m)] = HOME
    d.qpos[_finger_qadr(m)] = 0.04
    d.ctrl[:7] = HOME
    d.ctrl[7:9] = 0.04
    mujoco.mj_forward(m, d)


def test_stability_and_fingers_close():
    m = mujoco.MjModel.from_xml_string(_scene_xml())
    assert m.opt.timestep == 0.005
    d = mujoco.MjData(m)
    _settle_home(m, d)
    qa, qf = _arm_qadr(m), _finger_qadr(m)
    for _ in range(400):
        mujoco.mj_step(m, d)
        assert np.all(np.abs(d.qpos[qa] - HOME) < 0.02)
    assert np.all(np.isfinite(d.qpos)) and np.all(np.isfinite(d.qvel))
    np.testing.assert_allclose(d.qpos[qf], 0.04, atol=0.002)
    d.ctrl[7:9] = -0.005
    for _ in range(100):
        mujoco.mj_step(m, d)
    assert np.all(np.isfinite(d.qpos))
    assert np.all(d.qpos[qf] < 0.002), d.qpos[qf]
    assert np.all(np.abs(d.qpos[qa] - HOME) < 0.02)


def _lift_targets(m, dz=0.1):
    """Joint 2/4/6 targets that raise the eef by dz while keeping it pointing down."""
    d = mujoco.MjData(m)
    qa = _arm_qadr(m)
    sid = m.site("eef").id

    def feat(q):
        d.qpos[qa] = q
        mujoco.mj_kinematics(m, d)
        R = d.site_xmat[sid].reshape(3, 3)
        return np.array([d.site_xpos[sid][0], d.site_xpos[sid][2], R[0, 2]])

    goal = feat(HOME) + np.array([0.0, dz, 0.0])
    q = HOME.copy()
    idx = [1, 3, 5]
    for _ in range(20):
        f = feat(q)
        J = np.zeros((3, 3))
        for c, j in enumerate(idx):
            dq = np.zeros(7)
            dq[j] = 1e-6
            J[:, c] = (feat(q + dq) - f) / 1e-6
        q[idx] += np.linalg.solve(J, goal - f)
    assert np.linalg.norm(feat(q) - goal) < 1e-6
    return q


def test_grasp_and_lift_box():
    m0 = _model()
    d0 = mujoco.MjData(m0)
    d0.qpos[_arm_qadr(m0)] = HOME
    mujoco.mj_kinematics(m0, d0)
    eef = d0.site_xpos[m0.site("eef").id].copy()
    half = 0.025
    ped_top = eef[2] - half
    extra = (
        f'<geom name="pedestal" type="box" pos="{eef[0]} {eef[1]} {ped_top / 2}" '
        f'size="0.02 0.02 {ped_top / 2}" contype="1" conaffinity="4" group="3"/>\n'
        f'    <body name="box" pos="{eef[0]} {eef[1]} {eef[2]}">'
        f'<freejoint name="box_free"/>'
        f'<geom name="box_geom" type="box" size="{half} {half} {half}" mass="0.1" '
        f'friction="1.5 0.01 0.001" contype="2" conaffinity="3" group="3" condim="4"/>'
        f"</body>"
    )
    m = mujoco.MjModel.from_xml_string(_scene_xml(extra))
    d = mujoco.MjData(m)
    qa, qf = _arm_qadr(m), _finger_qadr(m)
    d.qpos[qa] = HOME
    d.qpos[qf] = 0.04
    d.ctrl[:7] = HOME
    d.ctrl[7:9] = 0.04
    mujoco.mj_forward(m, d)
    box = m.body("box").id
    sid = m.site("eef").id
    # let the box settle on the pedestal, then close the gripper
    for _ in range(50):
        mujoco.mj_step(m, d)
    d.ctrl[7:9] = -0.005
    for _ in range(100):
        mujoco.mj_step(m, d)
    # fingers stopped on the box faces: gap ~ box width
    gap = d.qpos[qf].sum()
    assert 2 * half - 0.006 < gap < 2 * half + 0.002, gap
    offset0 = d.xpos[box][2] - d.site_xpos[sid][2]
    z0 = d.xpos[box][2]
    lift = _lift_targets(m, 0.1)
    for k in range(200):
        d.ctrl[:7] = HOME + (lift - HOME) * (k + 1) / 200
        mujoco.mj_step(m, d)
    for _ in range(100):
        mujoco.mj_step(m, d)
    assert np.all(np.isfinite(d.qpos))
    assert d.xpos[box][2] - z0 > 0.08
    offset1 = d.xpos[box][2] - d.site_xpos[sid][2]
    assert abs(offset1 - offset0) < 0.01


def test_mjx_put_model():
    mjx = pytest.importorskip("mujoco.mjx")
    m = _model()
    mx = mjx.put_model(m, impl="jax")
    assert mx.nq == 9
