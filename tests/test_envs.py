"""Fast checks of the suites that need no JAX compilation: the task table, predicates on
constructed states (C MuJoCo data through the same jnp predicate code), initial states, layouts
and input errors."""

from __future__ import annotations

import json

import mujoco
import numpy as np
import pytest

from envs import initstates, predicates, tasks
from envs import scene as scene_lib
from envs.env import Env, EnvConfig, EnvInputError
from envs.scene import TABLE_Z, build_scene

EXPECTED = {
    "spatial": [
        "pick up the black bowl between the plate and the ramekin and place it on the plate",
        "pick up the black bowl next to the ramekin and place it on the plate",
        "pick up the black bowl from table center and place it on the plate",
        "pick up the black bowl on the cookie box and place it on the plate",
        "pick up the black bowl in the top drawer of the wooden cabinet and place it on the plate",
        "pick up the black bowl on the ramekin and place it on the plate",
        "pick up the black bowl next to the cookie box and place it on the plate",
        "pick up the black bowl on the stove and place it on the plate",
        "pick up the black bowl next to the plate and place it on the plate",
        "pick up the black bowl on the wooden cabinet and place it on the plate",
    ],
    "object": [f"pick up the {x} and place it in the basket" for x in (
        "alphabet soup", "cream cheese", "salad dressing", "bbq sauce", "ketchup", "tomato sauce", "butter", "milk",
        "chocolate pudding", "orange juice")],
    "goal": [
        "open the middle drawer of the cabinet", "put the bowl on the stove", "put the wine bottle on top of the cabinet",
        "open the top drawer and put the bowl inside", "put the bowl on top of the cabinet",
        "push the plate to the front of the stove", "put the cream cheese in the bowl", "turn on the stove",
        "put the bowl on the plate", "put the wine bottle on the rack",
    ],
    "long": [
        "put both the alphabet soup and the tomato sauce in the basket",
        "put both the cream cheese box and the butter in the basket",
        "turn on the stove and put the moka pot on it",
        "put the black bowl in the bottom drawer of the cabinet and close it",
        "put the white mug on the left plate and put the yellow and white mug on the right plate",
        "pick up the book and place it in the back compartment of the caddy",
        "put the white mug on the plate and put the chocolate pudding to the right of the plate",
        "put both the alphabet soup and the cream cheese box in the basket",
        "put both moka pots on the stove",
        "put the yellow and white mug in the microwave and close it",
    ],
}


def test_instructions_are_libero_verbatim():
    for suite, want in EXPECTED.items():
        assert [t.instruction for t in tasks.suite_tasks(suite)] == want


def test_tasks_json_cli(capsys):
    from cli import main
    assert main(["tasks", "--json"]) == 0
    rows = json.loads(capsys.readouterr().out)
    assert len(rows) == 40 and {r["suite"] for r in rows} == set(tasks.SUITES)
    assert all(set(r) == {"suite", "index", "instruction", "goal", "max_steps"} for r in rows)
    assert {r["max_steps"] for r in rows if r["suite"] == "long"} == {520}
    assert rows[0]["goal"] == "(On akita_black_bowl_1 plate_1)"
    assert [r["goal"] for r in rows if r["suite"] == "goal"][3] == \
        "(Open wooden_cabinet_1_top_region) (In akita_black_bowl_1 wooden_cabinet_1_top_region)"


def test_tasks_and_render_cli_reject_a_bad_suite_or_task(capsys, tmp_path):
    from cli import main
    assert main(["tasks", "--suite", "nope"]) == 2
    assert "--suite expects one of" in capsys.readouterr().err
    png = tmp_path / "f.png"
    assert main(["render", "--suite", "kitchen", "--out", str(png)]) == 2
    assert main(["render", "--suite", "spatial", "--task", "10", "--out", str(png)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 2 and all(line.startswith("cogvla render: ") for line in err) and not png.exists()


def test_experts_cli_rejects_bad_tasks(capsys):
    from cli import main
    assert main(["experts", "--suite", "spatial", "--tasks", "0,x"]) == 2
    assert "--tasks expects comma-separated task indices" in capsys.readouterr().err
    assert main(["experts", "--suite", "all", "--tasks", "1"]) == 2
    assert main(["experts", "--suite", "goal", "--tasks", "10"]) == 2
    assert "indices in 0..9" in capsys.readouterr().err


def test_unknown_suite_and_task():
    with pytest.raises(tasks.TaskError, match="unknown suite"):
        tasks.suite_tasks("libero_90")
    with pytest.raises(tasks.TaskError, match="tasks 0..9"):
        tasks.get_task("goal", 10)
    with pytest.raises(EnvInputError, match="suite"):
        EnvConfig(suite="kitchen")
    with pytest.raises(EnvInputError, match="resolution"):
        EnvConfig(suite="goal", resolution=0)


def test_layouts_do_not_overlap():
    bad = {t.name: initstates.layout_overlaps(t) for t in tasks.all_tasks()}
    assert not {k: v for k, v in bad.items() if v}


@pytest.fixture(scope="module")
def goal_scene():
    return build_scene("goal", tasks.suite_instances("goal"), predicates.sensor_pairs_for("goal"))


def test_initial_states_deterministic_settled_and_distinct(goal_scene):
    a = initstates.generate(goal_scene, num=3)
    b = initstates.generate(goal_scene, num=3)
    assert a.digest() == b.digest()
    assert not np.allclose(a.qpos[:, 0], a.qpos[:, 1]), "init states 0 and 1 are identical"
    m, d = goal_scene.model, mujoco.MjData(goal_scene.model)
    for t, task in enumerate(tasks.suite_tasks("goal")):
        d.qpos[:], d.mocap_pos[:], d.mocap_quat[:] = a.qpos[t, 0], a.mocap_pos[t, 0], a.mocap_quat[t, 0]
        mujoco.mj_forward(m, d)
        for name in task.layout:
            b_ = goal_scene.body(name)
            assert d.xpos[b_][2] > TABLE_Z - 0.01, f"{task.name}: {name} fell off the table"
            assert d.xmat[b_].reshape(3, 3)[2, 2] > 0.95, f"{task.name}: {name} tipped over"


def test_training_validation_and_evaluation_initial_states_are_disjoint():
    """Every task, every pair of splits: no state of one is a state of the other. Compared on the
    placements (the objects' free-joint poses and the fixtures' mocap poses before settling;
    settling is a deterministic function of them): every placement of one split differs from every
    placement of another by more than 1 mm somewhere."""
    import itertools

    assert tasks.SPLITS == ("eval", "train", "val")
    for suite in tasks.SUITES:
        sc = build_scene(suite, tasks.suite_instances(suite), predicates.sensor_pairs_for(suite))
        got = {s: initstates.generate(sc, settle=0, split=s) for s in tasks.SPLITS}
        assert [got[s].qpos.shape[1] for s in tasks.SPLITS] == [tasks.NUM_INIT_STATES, tasks.NUM_TRAIN_STATES,
                                                                tasks.NUM_VAL_STATES]
        for x, y in itertools.combinations(tasks.SPLITS, 2):
            for t in range(len(tasks.suite_tasks(suite))):
                a = np.concatenate([got[x].qpos[t], got[x].mocap_pos[t].reshape(len(got[x].qpos[t]), -1)], 1)
                b = np.concatenate([got[y].qpos[t], got[y].mocap_pos[t].reshape(len(got[y].qpos[t]), -1)], 1)
                gap = np.abs(a[:, None] - b[None]).max(-1)            # (x, y) largest coordinate difference
                assert gap.min() > 1e-3, f"{suite} task {t}: a {x} state is a {y} state ({gap.min():.2e})"
    with pytest.raises(ValueError, match="split: expected one of"):
        initstates.generate(sc, num=1, split="test")


def _status(scene, task_id, d):
    g = predicates.compile_goals(scene)
    return np.asarray(predicates.goal_status(g, task_id, d.xpos, d.xmat.reshape(-1, 3, 3), d.qpos, d.sensordata))


def _place(scene, task_index, moves=(), joints=()):
    """Task ``task_index``'s init state 0 with some free bodies moved: moves = [(name, xyz)]."""
    m = scene.model
    st = initstates.generate(scene, num=1, settle=0)
    d = mujoco.MjData(m)
    d.qpos[:], d.mocap_pos[:], d.mocap_quat[:] = st.qpos[task_index, 0], st.mocap_pos[task_index, 0], st.mocap_quat[task_index, 0]
    for name, xyz in moves:
        adr = m.jnt_qposadr[m.body_jntadr[scene.body(name)]]
        d.qpos[adr:adr + 3] = xyz
        d.qpos[adr + 3:adr + 7] = (1, 0, 0, 0)
    for jname, val in joints:
        d.qpos[scene.joint_qpos_adr(jname)] = val
    mujoco.mj_forward(m, d)
    return d


def test_predicates_on_constructed_states(goal_scene):
    sc = goal_scene
    m = sc.model
    d = mujoco.MjData(m)
    # On(bowl, plate), goal task 8: bowl resting on the plate passes; beside it or hovering fails
    d = _place(sc, 8)
    plate = d.xpos[sc.body("plate_1")].copy()
    top = plate[2] + 0.004  # just into the plate base's top face, so MuJoCo reports the contact
    for xyz, want in [((plate[0], plate[1], top), True), ((plate[0] + 0.05, plate[1], top), False),
                      ((plate[0], plate[1], top + 0.02), False)]:
        d = _place(sc, 8, [("akita_black_bowl_1", xyz)])
        assert _status(sc, 8, d)[0] == want, f"On(bowl, plate) at {xyz}"
    # Open / Close drawer (task 0) and Turnon (task 7)
    for q, want in [(-0.15, True), (-0.10, False)]:
        d = _place(sc, 0, joints=[("wooden_cabinet_1/middle_drawer", q)])
        assert _status(sc, 0, d)[0] == want, f"Open(middle drawer) at qpos {q}"
    for q, want in [(0.6, True), (0.3, False)]:
        d = _place(sc, 7, joints=[("flat_stove_1/knob", q)])
        assert _status(sc, 7, d)[0] == want, f"Turnon at knob qpos {q}"
    # In(bowl, top drawer region) (task 3, second goal): inside the open drawer passes, above fails
    d = _place(sc, 3, joints=[("wooden_cabinet_1/top_drawer", -0.16)])
    rb = sc.body("wooden_cabinet_1/top_drawer")
    r = predicates.region_ref(tasks.get_task("goal", 3), "wooden_cabinet_1/top_region")
    floor = d.xpos[rb] + d.xmat[rb].reshape(3, 3) @ (np.asarray(r.pos) - [0, 0, r.half[2]])
    for dz, want in [(-0.0005, True), (0.2, False)]:
        d = _place(sc, 3, [("akita_black_bowl_1", floor + [0, 0, dz])], joints=[("wooden_cabinet_1/top_drawer", -0.16)])
        st = _status(sc, 3, d)
        assert st[1] == want, f"In(bowl, top drawer) {dz} above the floor"
        assert st[0], "the top drawer was set open"
    # On(region) of a fixture: the wine bottle standing on the rack top (task 9) passes; on the table fails
    rack = sc.body("wine_rack_1")
    rtop = d.xpos[rack] + [0, 0, 0.1195]
    d = _place(sc, 9, [("wine_bottle_1", rtop)])
    assert _status(sc, 9, d)[0]
    d = _place(sc, 9)
    assert not _status(sc, 9, d)[0]


def test_bad_actions_and_ids_raise_before_jit():
    env = Env(EnvConfig(suite="goal", physics="jax"))
    with pytest.raises(EnvInputError, match="task_ids"):
        env.reset(None, np.array([0, 12]), np.array([0, 0]))
    with pytest.raises(EnvInputError, match="init_ids"):
        env.reset(None, np.array([0, 1]), np.array([0, 50]))
    with pytest.raises(EnvInputError, match="init_ids"):
        env.reset(None, np.array([0, 1]), np.array([0]))
    with pytest.raises(EnvInputError, match=r"init_ids: each task has train initial states 0\.\.99"):
        env.reset(None, np.array([0, 1]), np.array([0, 100]), split="train")
    with pytest.raises(EnvInputError, match=r"init_ids: each task has val initial states 0\.\.49"):
        env.reset(None, np.array([0, 1]), np.array([0, 50]), split="val")
    with pytest.raises(EnvInputError, match=r"split: expected one of \['eval', 'train', 'val'\], got 'test'"):
        env.reset(None, np.array([0, 1]), np.array([0, 1]), split="test")

    class FakeState:
        task_id = np.zeros(2, np.int32)

    with pytest.raises(EnvInputError, match=r"action: expected a float array of shape \(2, 7\)"):
        env.check_action(FakeState, np.zeros((2, 6), np.float32))
    with pytest.raises(EnvInputError, match="dtype int"):
        env.check_action(FakeState, np.zeros((2, 7), np.int32))


def test_robot_xml_option(tmp_path):
    from envs.scene import PANDA_XML, SceneError
    alt = tmp_path / "my_panda.xml"
    alt.write_text(PANDA_XML.read_text())
    sc = build_scene("object", tasks.suite_instances("object"), [], robot_xml=alt)
    assert sc.model.nu == 9
    bad = tmp_path / "renamed.xml"
    bad.write_text(PANDA_XML.read_text().replace('name="eef"', 'name="tcp"'))
    with pytest.raises(SceneError, match=r"missing site\(s\) \['eef'\]"):
        build_scene("object", tasks.suite_instances("object"), [], robot_xml=bad)
    with pytest.raises(SceneError, match="no such file"):
        build_scene("object", tasks.suite_instances("object"), [], robot_xml=tmp_path / "nope.xml")


def _ik_to(scene, d, pos, R_des, iters=150):
    """Damped least squares on the 7 arm joints until the eef site sits at (pos, R_des), with a
    null-space pull toward the home pose that keeps the joints off their limits. The rotation error
    is ``experts.rot_error_np``: calling the JAX one per iteration costs dispatch."""
    from envs import experts

    m = scene.model
    ids = scene.arm_jnt_ids
    adr, dof, lo, hi = m.jnt_qposadr[ids], m.jnt_dofadr[ids], m.jnt_range[ids, 0], m.jnt_range[ids, 1]
    home = np.asarray(scene_lib.HOME_QPOS)
    jp, jr = np.zeros((3, m.nv)), np.zeros((3, m.nv))
    for _ in range(iters):
        mujoco.mj_kinematics(m, d)
        R = d.site_xmat[scene.eef_site].reshape(3, 3)
        w = experts.rot_error_np(R_des, R)
        err = np.concatenate([pos - d.site_xpos[scene.eef_site], w])
        mujoco.mj_comPos(m, d)
        mujoco.mj_jacSite(m, d, jp, jr, scene.eef_site)
        J = np.concatenate([jp, jr])[:, dof]
        Jp = J.T @ np.linalg.inv(J @ J.T + 1e-4 * np.eye(6))
        dq = Jp @ err + (np.eye(7) - Jp @ J) @ (0.1 * (home - d.qpos[adr]))
        dq *= min(1.0, 0.1 / max(np.linalg.norm(dq), 1e-9))
        d.qpos[adr] = np.clip(d.qpos[adr] + dq, lo, hi)
    mujoco.mj_forward(m, d)
    return np.linalg.norm(err[:3]) + np.linalg.norm(err[3:]) * 0.1


@pytest.mark.parametrize("suite", tasks.SUITES)
def test_grasp_contacts_survive_the_mjx_broadphase_cull(suite):
    """With the hand at each pick's grasp pose (initial state 0), every pad pair with the object
    that MJX-JAX's bounding-sphere cull sees as close ranks inside max_geom_pairs. (A table box
    and colliding drawers once pushed them out, and the fingers closed through a bowl's wall.)"""
    from envs import experts
    from envs.env import make_env
    env = make_env(suite)
    sc, m, prog = env.scene, env.model, env.programs
    st = initstates.generate(sc, num=1)
    d = mujoco.MjData(m)
    pads = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, n) for n in ("panda_leftpad", "panda_rightpad")]
    bad = []
    for t, task in enumerate(env.tasks):
        for k, step in enumerate(task.program):
            if step.kind != "pick_place":
                continue
            d.qpos[:], d.mocap_pos[:], d.mocap_quat[:] = st.qpos[t, 0], st.mocap_pos[t, 0], st.mocap_quat[t, 0]
            mujoco.mj_forward(m, d)
            ob = int(prog.obj[t, k])
            Ro = d.xmat[ob].reshape(3, 3)
            g = d.xpos[ob] + Ro @ prog.grasp[t, k]
            psi = np.arctan2(Ro[1, 0], Ro[0, 0]) + prog.grasp_yaw[t, k]
            q0 = d.qpos.copy()
            for turn in (0.0, np.pi):   # the grasp is symmetric under a half turn
                d.qpos[:] = q0
                R_des = experts.down_frame_np(psi + turn)
                _ik_to(sc, d, g + np.array([0.0, 0.0, 0.15]), R_des)   # from above, as the expert comes
                if _ik_to(sc, d, g, R_des) < 5e-3:
                    break
            else:
                raise AssertionError(f"{task.name}: IK did not reach the grasp of {step.obj}")
            obj_geoms = {i for i in range(m.ngeom) if m.geom_bodyid[i] == ob}
            for _, other, rank, sphere_gap, cap in scene_lib.broadphase_ranks(m, d, pads):
                if other in obj_geoms and sphere_gap < 0 and rank >= cap:
                    bad.append((task.name, step.obj, mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, other), rank))
    assert not bad, f"pad pairs culled (task, object, geom, rank): {bad}"


def test_gripper_for_finger_inverts_finger_command():
    from envs import controller
    for f in (controller.FINGER_OPEN, 0.025, 0.0, controller.FINGER_CLOSED):
        assert float(controller.finger_command(controller.gripper_for_finger(f))) == pytest.approx(f, abs=1e-7)
    assert controller.gripper_for_finger(1.0) == -1.0 and controller.gripper_for_finger(-1.0) == 1.0


def test_eef_axis_angle_is_continuous_about_the_home_pose(goal_scene):
    """LIBERO's state holds the eef's axis-angle from the hand body's quaternion, which MuJoCo
    composes along the arm: at home the hand points down (a half turn, w = 0) and a small tilt
    either way, or a turn of the wrist, must move it a little, not flip it between +pi and -pi as
    a w >= 0 quaternion did. And it must still be the eef's rotation (Rodrigues)."""
    import jax.numpy as jnp

    from envs.env import eef_axis_angle
    from envs.scene import HOME_QPOS

    sc = goal_scene
    m, d = sc.model, mujoco.MjData(sc.model)
    body, site_quat = m.site_bodyid[sc.eef_site], m.site_quat[sc.eef_site]
    for joint, span in ((5, 0.1), (3, 0.1), (6, 0.55 * np.pi)):       # tilts and the wrist's yaw
        xquat, xmat = [], []
        for a in np.linspace(-span, span, 81):
            d.qpos[:] = m.qpos0
            d.qpos[sc.arm_qpos_adr] = HOME_QPOS
            d.qpos[sc.arm_qpos_adr[joint]] += a
            mujoco.mj_kinematics(m, d)
            xquat.append(d.xquat[body].copy())
            xmat.append(d.site_xmat[sc.eef_site].reshape(3, 3).copy())
        aa = np.asarray(eef_axis_angle(jnp.asarray(np.stack(xquat), jnp.float32), site_quat), np.float64)
        step, delta = np.abs(np.diff(aa, axis=0)).max(), 2 * span / 80
        # near a half turn the axis-angle moves about pi/2 per radian of yaw; a flip moves it 2 pi
        assert step < 2 * delta + 0.01, f"arm joint {joint}: the eef's axis-angle jumps by {step:.3f} in one {delta:.4f} rad step"
        ang = np.linalg.norm(aa, axis=-1)
        k = aa / ang[:, None]
        K = np.zeros((len(k), 3, 3))
        K[:, 0, 1], K[:, 0, 2], K[:, 1, 2] = -k[:, 2], k[:, 1], -k[:, 0]
        K = K - K.transpose(0, 2, 1)
        back = np.eye(3) + np.sin(ang)[:, None, None] * K + (1 - np.cos(ang))[:, None, None] * K @ K
        np.testing.assert_allclose(back, np.stack(xmat), atol=2e-3)


def test_privileged_state_holds_every_free_body_relative_to_the_eef(goal_scene):
    """The state policy's input ends in each free body's position minus the eef's, in the scene's
    free-joint order and zero-padded; the entries before it are the proprio, lead, velocities and
    padded qpos, unchanged."""
    import jax.numpy as jnp

    from envs.env import PRIVILEGED_DIM, PRIVILEGED_FREE, PRIVILEGED_QPOS, privileged_features

    sc = goal_scene
    m = sc.model
    free = [j for j in range(m.njnt) if m.jnt_type[j] == mujoco.mjtJoint.mjJNT_FREE]
    assert list(sc.free_qpos_adr) == [int(m.jnt_qposadr[j]) for j in free] and len(free) >= 4
    rng = np.random.default_rng(0)
    qpos = rng.normal(size=(3, m.nq)).astype(np.float32)
    proprio, lead, vel = (rng.normal(size=(3, n)).astype(np.float32) for n in (8, 7, 7))
    out = np.asarray(privileged_features(jnp.asarray(proprio), jnp.asarray(lead), jnp.asarray(vel),
                                         jnp.asarray(qpos), sc.free_qpos_adr))
    assert out.shape == (3, PRIVILEGED_DIM)
    base = 22 + PRIVILEGED_QPOS
    np.testing.assert_array_equal(out[:, :8], proprio)
    np.testing.assert_array_equal(out[:, 22:22 + m.nq], qpos)
    assert not out[:, 22 + m.nq:base].any()
    rel = out[:, base:].reshape(3, PRIVILEGED_FREE, 3)
    for i, j in enumerate(free):
        a = m.jnt_qposadr[j]
        np.testing.assert_allclose(rel[:, i], qpos[:, a:a + 3] - proprio[:, :3], atol=1e-6)
    assert not rel[:, len(free):].any()
    with pytest.raises(EnvInputError, match="PRIVILEGED_FREE"):
        privileged_features(jnp.asarray(proprio), jnp.asarray(lead), jnp.asarray(vel), jnp.asarray(qpos),
                            np.arange(PRIVILEGED_FREE + 1))
