"""LIBERO's scenes exported for MJX (envs/libero/scene.py): the gripper's format_action and the content
hash without LIBERO; then, with real LIBERO (spatial task 0 built once for the module, long task 2
once in its own test), the export against the live model, LIBERO's init states, the cache, damaged
sidecars, and the C-MuJoCo stepper in lockstep with LIBERO's ``env.step``. The LIBERO part is skipped,
saying how to install it, without the optional extra ``libero``; it takes ~20 s on 2 CPU cores.

Measured (float64): the exported XML compiles to the live model except for compile-time quantities
that LIBERO's later fixture moves leave behind (EXPECTED_DIFFERENCES: the massless fixture bodies'
inertial frames, trackcom camera offsets, inverse weights at 1e-16); init states give identical
qpos/qvel and body poses. From reset (robosuite's stale first step included) the end effector agrees to
~2e-10 m over 8 steps. In lockstep after a warm-up step, 20 steps without arm-object contact (the
objects dropping onto the table) keep the objects bit-identical and the end effector within ~2e-10 m:
the orientation goal differs by a float32 ulp (robosuite's numba quat2mat, envs/libero/osc.py); with
robosuite's goal fed in, within 2e-16 m. Then 25 steps pushing a bowl 21 cm: EE within ~1e-6 m, objects
~7e-6 m. Contact amplifies differences (a 1e-15 rad/s nudge to one joint grows to ~6e-10 m here); on
other action sequences tried while writing this, the same ~1e-10 grew to mm within ~10 contact steps, and
so did the nudge: pointwise parity through contact depends on the trajectory, for any non-bitwise port.
"""

from __future__ import annotations

import dataclasses
import json
import os
import shutil
import time

import numpy as np
import pytest

from envs.libero import osc, scene
from eval import libero as lib

MISSING = lib.missing_libero()
OFF = np.r_[np.zeros(6), -1.0]


# ---------------------------------------------------------------------- without LIBERO

def _ref_format_action(current, action, speed=0.01):
    """robosuite's PandaGripper.format_action, verbatim."""
    return np.clip(current + np.array([-1.0, 1.0]) * speed * np.sign(action), -1.0, 1.0)


def test_gripper_format_action_and_ctrl_follow_robosuite():
    import jax

    cur = np.zeros(2)
    ref = np.zeros(1)                     # robosuite starts from zeros(dof) and broadcasts
    for a in [0.7] * 30 + [0.0] * 3 + [-2.0] * 250 + [1e-9] * 4:
        with jax.enable_x64(True):
            cur = np.asarray(scene.gripper_format_action(cur, a, 0.01))
        ref = _ref_format_action(ref, np.array([a]))
        np.testing.assert_array_equal(cur, ref)
    np.testing.assert_array_equal(cur, [0.96, -0.96])          # from open (1, -1) 4 substeps towards closed
    low, high = np.array([0.0, -0.04]), np.array([0.04, 0.0])  # the Panda fingers' ctrlrange
    with jax.enable_x64(True):
        ctrl = np.asarray(scene.gripper_ctrl(np.array([-1.0, 1.0]), low, high))
        batch = jax.vmap(scene.gripper_format_action, (0, 0, None))(np.zeros((3, 2)), np.array([-1.0, 0, 1]), 0.01)
    np.testing.assert_array_equal(ctrl, [0.0, 0.0])              # (-1, 1): closed, both fingers' targets at 0
    np.testing.assert_array_equal(np.asarray(batch), [[0.01, -0.01], [0, 0], [-0.01, 0.01]])


def test_content_hash_covers_xml_and_asset_bytes(tmp_path):
    mesh = tmp_path / "m.stl"
    mesh.write_bytes(b"solid a\nendsolid a\n")
    xml = f'<mujoco><asset><mesh name="m" file="{mesh}"/></asset><worldbody/></mujoco>'
    assert scene.asset_files(xml) == (str(mesh),)
    h = scene.content_hash(xml, scene.asset_files(xml))
    assert h == scene.content_hash(xml, [str(mesh)]) and len(h) == 64
    assert scene.content_hash(xml.replace("<worldbody/>", "<worldbody></worldbody>"), [str(mesh)]) != h
    mesh.write_bytes(b"solid b\nendsolid b\n")
    assert scene.content_hash(xml, [str(mesh)]) != h            # a changed asset: a new hash, a new file
    mesh.unlink()
    with pytest.raises(scene.SceneError, match="asset file .*m.stl is missing"):
        scene.content_hash(xml, [str(mesh)])
    with pytest.raises(NotImplementedError, match="relative path"):
        scene.asset_files('<mujoco><asset><texture name="t" file="wood.png"/></asset></mujoco>')


def test_unknown_suites_and_tasks_are_refused(tmp_path):
    with pytest.raises(ValueError, match=r"suite: expected one of \['goal', 'long', 'object', 'spatial'\].*got 'kitchen'"):
        scene.export_task("kitchen", 0, tmp_path)
    for bad in ("0", 1.0, True):
        with pytest.raises(ValueError, match="task: expected an int task index"):
            scene.export_task("spatial", bad, tmp_path)
    with pytest.raises(ValueError, match="seed: expected an int"):
        scene.export_task("spatial", 0, tmp_path, seed="0")
    if MISSING is None:
        for bad in (10, -1):
            with pytest.raises(ValueError, match=rf"task: expected an index in \[0, 10\) for libero_spatial, got {bad}"):
                scene.export_task("libero_spatial", bad, tmp_path)
    assert not any(tmp_path.iterdir())


def test_observed_substep_follows_robosuites_sampling_clock():
    # LIBERO's clock after set_init_state (measured): 0.004 s in, already sampled -> the update after
    # the 24th mj_step of every 25 (0-based 23), for as long as an episode runs
    liberos = dict(sampling_timestep=0.05, timer=0.004, sampled=True, delay=0.0)
    assert scene.observed_substep(liberos, 25, 0.002) == 23
    assert scene.observed_substep(dict(liberos, timer=0.0), 25, 0.002) == 0
    assert scene.observed_substep(dict(liberos, timer=0.0, sampled=False), 25, 0.002) == 0
    with pytest.raises(NotImplementedError, match="observation delay 0.001"):
        scene.observed_substep(dict(liberos, delay=0.001), 25, 0.002)
    with pytest.raises(NotImplementedError, match="sampled at substeps .* of different policy steps"):
        scene.observed_substep(dict(liberos, sampling_timestep=0.03), 25, 0.002)   # 3 samples in 2 steps


# ---------------------------------------------------------------------- with LIBERO

@dataclasses.dataclass
class _Task:
    env: object
    scene: scene.TaskScene
    cache: object

    @property
    def live(self):           # robosuite's hard reset rebuilds the sim: always read the current one
        return self.env.sim.model._model, self.env.sim.data._data


@pytest.fixture(scope="module")
def spatial(tmp_path_factory):
    if MISSING is not None:
        pytest.skip(f"real LIBERO checks skipped: {MISSING}")
    t = time.perf_counter()
    env = scene.build_env("spatial", 0)
    cache = tmp_path_factory.mktemp("scenes")
    ts = scene.export_task("spatial", 0, cache, env=env)
    print(f"\nspatial 0: env and export in {time.perf_counter() - t:.1f} s")
    yield _Task(env, ts, cache)
    env.close()


def _free_ids(m, ts):
    return [m.body(b).id for b in ts.free_bodies]


def _copy_state(src_m, src_d, dst_m, dst_d):
    """LIBERO's whole integration state (qpos, qvel, act, warmstart, ctrl, applied forces, time)."""
    import mujoco

    spec = mujoco.mjtState.mjSTATE_INTEGRATION
    assert mujoco.mj_stateSize(src_m, spec) == mujoco.mj_stateSize(dst_m, spec)
    buf = np.zeros(mujoco.mj_stateSize(src_m, spec))
    mujoco.mj_getState(src_m, src_d, buf, spec)
    mujoco.mj_setState(dst_m, dst_d, buf, spec)


def _positions(m, d, ts):
    """(EE site position, free objects' positions), from d's qpos."""
    import mujoco

    mujoco.mj_kinematics(m, d)
    return d.site_xpos[ts.arm.eef_site_id].copy(), d.xpos[_free_ids(m, ts)].copy()


def test_export_files_and_cache_reuse(spatial, monkeypatch):
    ts, cache = spatial.scene, spatial.cache
    assert ts.xml_path.parent == cache and ts.hash[:16] in ts.xml_path.name
    assert sorted(p.name for p in cache.iterdir()) == sorted([ts.xml_path.name, ts.sidecar_path.name])  # no temp files
    assert scene.content_hash(ts.xml_path.read_text(), ts.assets) == ts.hash
    assert len(ts.assets) > 50 and all(os.path.isabs(a) and os.path.isfile(a) for a in ts.assets)
    meta = json.loads(ts.sidecar_path.read_text())
    assert meta["init_states"]["layout"] == scene.STATE_LAYOUT and ts.init_states.shape == (50, 1 + ts.nq + ts.nv)

    def no_build(*a, **k):
        raise AssertionError("built an env")

    monkeypatch.setattr(scene, "build_env", no_build)
    t = time.perf_counter()
    again = scene.export_task("libero_spatial", 0, cache)                  # LIBERO's name, unchanged scene
    print(f"\nreused the cached export in {time.perf_counter() - t:.2f} s")
    assert again == ts and np.array_equal(again.init_states, ts.init_states)

    real = scene._file_digest                                             # one asset's bytes change
    changed = ts.assets[len(ts.assets) // 2]
    monkeypatch.setattr(scene, "_file_digest", lambda p: "changed" if p == changed else real(p))
    with pytest.raises(AssertionError, match="built an env"):
        scene.export_task("spatial", 0, cache)
    new = scene.export_task("spatial", 0, cache, env=spatial.env)          # re-exported from the live env
    assert new.hash != ts.hash and new.xml_path != ts.xml_path and new.xml_path.is_file()
    assert new.xml_path.read_text() == ts.xml_path.read_text()             # same scene text, a new file
    assert scene.load_scene(ts.sidecar_path) == new
    monkeypatch.setattr(scene, "_file_digest", real)
    assert scene.export_task("spatial", 0, cache, env=spatial.env) == ts   # back to the first file's hash
    ts.xml_path.unlink()                                                  # a stale cache: its XML gone
    with pytest.raises(AssertionError, match="built an env"):
        scene.export_task("spatial", 0, cache)
    assert scene.export_task("spatial", 0, cache, env=spatial.env) == ts and ts.xml_path.is_file()
    with pytest.raises(ValueError, match="env: expected LIBERO's ControlEnv for libero_spatial task 1"):
        scene.export_task("spatial", 1, cache, env=spatial.env)


def _check_model(live, m):
    """The exported model against the live one: only EXPECTED_DIFFERENCES, and only where harmless."""
    diffs = scene.model_differences(live, m)
    assert set(diffs) <= set(scene.EXPECTED_DIFFERENCES), diffs
    assert scene.unexpected_differences(live, m) == {}
    for f in ("nq", "nv", "nu", "na", "nbody", "ngeom", "njnt", "nmesh", "opt.timestep", "opt.impratio",
              "opt.cone", "opt.solver", "opt.iterations", "opt.tolerance", "opt.ls_iterations", "opt.noslip_iterations",
              "opt.integrator", "opt.gravity", "opt.o_margin", "stat.meaninertia", "body_mass", "body_inertia",
              "body_pos", "body_quat", "geom_size", "geom_friction", "geom_solref", "geom_solimp", "geom_margin",
              "geom_pos", "geom_quat", "geom_contype", "geom_conaffinity", "dof_damping", "dof_armature",
              "dof_frictionloss", "jnt_range", "jnt_stiffness", "qpos0", "actuator_gear", "actuator_ctrlrange",
              "actuator_gainprm", "actuator_biasprm", "mesh_vert", "mesh_face", "names"):
        assert f not in diffs, f
    moved = np.flatnonzero(np.any(live.body_ipos != m.body_ipos, 1) | (live.body_sameframe != m.body_sameframe))
    assert np.all(live.body_mass[moved] == 0) and np.all(live.body_inertia[moved] == 0)
    return diffs, moved


def test_exported_model_matches_the_live_one(spatial):
    import mujoco

    live, _ = spatial.live
    m = spatial.scene.model()
    diffs, moved = _check_model(live, m)
    print(f"\nexported vs live model differs in {diffs} (bodies {[live.body(int(i)).name for i in moved]})")
    assert {f.body for f in spatial.scene.fixtures} == {"wooden_cabinet_1_main", "flat_stove_1_main"}
    # the text robosuite compiled, without LIBERO's later edits, puts the fixtures elsewhere
    raw = mujoco.MjModel.from_xml_string(spatial.env.env.model.get_xml())
    assert "body_pos" in scene.model_differences(live, raw)
    assert scene.unexpected_differences(live, raw)


def test_init_states_match_set_init_state(spatial):
    import mujoco

    ts = spatial.scene
    m = ts.model()
    d = mujoco.MjData(m)
    for i in (0, 31, 49):
        spatial.env.set_init_state(ts.init_states[i])
        live, ld = spatial.live
        qpos, qvel = ts.init_state(i)
        d.qpos[:], d.qvel[:] = qpos, qvel
        mujoco.mj_forward(m, d)
        np.testing.assert_array_equal(ld.qpos, qpos)
        np.testing.assert_array_equal(ld.qvel, qvel)
        for f in ("xpos", "xquat", "site_xpos", "geom_xpos"):
            np.testing.assert_allclose(getattr(d, f), getattr(ld, f), rtol=0, atol=1e-12, err_msg=f)
    with pytest.raises(IndexError, match=r"init_state: expected an int index in \[0, 50\) for libero_spatial task 0, got 50"):
        ts.init_state(50)
    with pytest.raises(IndexError, match="got -1"):
        ts.init_state(-1)


def test_reset_and_first_steps_match_libero(spatial):
    """env.reset() + set_init_state(0), where robosuite's first step reads the arm it cached at reset."""
    ts = spatial.scene
    spatial.env.seed(ts.seed)
    spatial.env.reset()                                  # the same fixture placement as the export's
    _check_model(spatial.live[0], ts.model())
    spatial.env.set_init_state(ts.init_states[0])
    c = spatial.env.robots[0].controller
    assert not c.new_update                              # robosuite still holds its reset cache
    st = scene.CStepper(ts)
    state = st.reset(0)
    for f in ("ee_pos", "ee_ori_mat", "ee_pos_vel", "ee_ori_vel", "J_pos", "J_ori", "mass_matrix", "joint_pos", "joint_vel"):
        np.testing.assert_allclose(getattr(state.stale, f), getattr(c, f), rtol=0, atol=1e-13, err_msg=f)
    np.testing.assert_array_equal(state.goal_ori, c.goal_ori)
    m, d = spatial.live
    rng = np.random.default_rng(3)
    dev = 0.0
    for _ in range(8):
        a = np.r_[rng.uniform(-0.5, 0.5, 6), rng.choice([-1.0, 1.0])]
        spatial.env.step(a)
        state = st.step(state, a)
        ee, _ = _positions(m, d, ts)
        ours, _ = _positions(st.model, st.data, ts)
        dev = max(dev, np.abs(ee - ours).max())
    print(f"\nfrom reset, 8 steps: EE max deviation {dev:.1e} m")
    assert dev < 1e-8


def _arm_touches_an_object(m, d, ts) -> bool:
    free = set(_free_ids(m, ts))
    robot = {int(m.body_rootid[m.site_bodyid[ts.arm.eef_site_id]])}
    for c in d.contact[:d.ncon]:
        roots = {int(m.body_rootid[m.geom_bodyid[c.geom1]]), int(m.body_rootid[m.geom_bodyid[c.geom2]])}
        if roots & robot and roots & free:
            return True
    return False


def _warm_start(spatial, i: int):
    """LIBERO reset with the export's seed, init state ``i`` set and one no-op step taken (past
    robosuite's stale first step): (scene, env, live model, live data)."""
    ts, env = spatial.scene, spatial.env
    env.seed(ts.seed)
    env.reset()
    env.set_init_state(ts.init_states[i])
    env.step(OFF)
    return (ts, env, *spatial.live)


def test_lockstep_with_libero(spatial):
    """After one warm-up env.step, LIBERO's state copied in, then 45 steps of one action sequence: 5
    random steps while the objects land, a reach to 10 cm above the first bowl with random turns, down
    beside it with the gripper closing, a push sideways. A second stepper starts 1e-15 rad/s off."""
    ts, env, live, ld = _warm_start(spatial, 0)
    ours, nudged = scene.CStepper(ts), scene.CStepper(ts)
    for st in (ours, nudged):
        _copy_state(live, ld, st.model, st.data)
    nudged.data.qvel[0] += 1e-15
    state = nudged_state = scene.control_state_from_robosuite(env)
    g = env.robots[0].gripper
    rng = np.random.default_rng(0)
    rows = []
    for k in range(45):
        ee, objs = _positions(live, ld, ts)
        if k == 5:
            start, target = objs.copy(), objs[0].copy()
        if k < 5:
            a = np.r_[rng.uniform(-0.3, 0.3, 6), rng.choice([-1.0, 1.0])]
        else:
            j = k - 5
            goal = target + ([0, 0, 0.10] if j < 10 else [0, 0, 0.03] if j < 18 else [0.0, 0.2, 0.03])
            a = np.r_[np.clip((goal - ee) / 0.05, -1, 1), rng.uniform(-0.2, 0.2, 3), 1.0 if 12 < j < 30 else -1.0]
        env.step(a)
        state, nudged_state = ours.step(state, a), nudged.step(nudged_state, a)
        np.testing.assert_array_equal(state.gripper, np.broadcast_to(g.current_action, (2,)))
        np.testing.assert_array_equal(ours.data.ctrl[7:], ld.ctrl[7:])
        ee, objs = _positions(live, ld, ts)
        (e1, o1), (e2, o2) = _positions(ours.model, ours.data, ts), _positions(nudged.model, nudged.data, ts)
        rows.append((_arm_touches_an_object(live, ld, ts), np.abs(e1 - ee).max(), np.abs(o1 - objs).max(),
                     np.abs(e2 - e1).max(), np.abs(o2 - o1).max(), np.abs(ours.data.ctrl[:7] - ld.ctrl[:7]).max()))
    touch = [r[0] for r in rows]
    first = touch.index(True)
    free_phase, contact_phase = np.array(rows[:first])[:, 1:], np.array(rows[first:])[:, 1:]
    pushed = np.linalg.norm(objs - start, axis=1).max()
    print(f"\nlockstep: {first} steps before the arm touches an object: EE max {free_phase[:, 0].max():.1e} m, "
          f"objects max {free_phase[:, 1].max():.1e} m, arm torques max {free_phase[:, 4].max():.1e} Nm; "
          f"in {len(contact_phase)} steps of contact: EE max {contact_phase[:, 0].max():.1e} m, objects max "
          f"{contact_phase[:, 1].max():.1e} m (a 1e-15 rad/s nudge: EE {contact_phase[:, 2].max():.1e} m, objects "
          f"{contact_phase[:, 3].max():.1e} m); the bowl pushed {pushed:.3f} m")
    assert first >= 15
    assert free_phase[:, 0].max() < 1e-8 and free_phase[:, 1].max() < 1e-12 and free_phase[:, 4].max() < 1e-4
    assert free_phase[:, 2].max() < 1e-13 and free_phase[:, 3].max() < 1e-13
    assert pushed > 0.03                                    # the contact phase did push the bowl
    # In contact, differences grow (measured here: 1.2e-6 m at the hand, 7.2e-6 m at the objects, and
    # a 1e-15 rad/s nudge grows to 6e-10 m; on other action sequences ~1e-10 grew to mm in ten contact
    # steps), so the bound is only a coarse one that a wrong gripper or contact model would break,
    # not a chaotic one that another CPU's rounding could
    assert contact_phase[:, 0].max() < 5e-3 and contact_phase[:, 1].max() < 5e-3


def test_lockstep_with_robosuites_goal_is_exact_until_contact(spatial, monkeypatch):
    """The stepper itself, without the float32 ulp of the orientation goal: robosuite's goal fed in."""
    ts, env, live, ld = _warm_start(spatial, 1)
    ours = scene.CStepper(ts)
    _copy_state(live, ld, ours.model, ours.data)
    state = scene.control_state_from_robosuite(env)
    c = env.robots[0].controller
    rng = np.random.default_rng(1)
    dev = [0.0, 0.0]
    for _ in range(20):
        a = np.r_[rng.uniform(-0.6, 0.6, 6), rng.choice([-1.0, 1.0])]
        env.step(a)
        goal = c.goal_pos.copy(), c.goal_ori.copy()
        monkeypatch.setattr(osc, "goal", lambda *args: goal)
        state = ours.step(state, a)
        monkeypatch.undo()
        assert not _arm_touches_an_object(live, ld, ts)
        (ee, objs), (e, o) = _positions(live, ld, ts), _positions(ours.model, ours.data, ts)
        dev = [max(dev[0], np.abs(e - ee).max()), max(dev[1], np.abs(o - objs).max())]
        np.testing.assert_array_equal(state.goal_ori, c.goal_ori)
    print(f"\nwith robosuite's goal, 20 steps: EE max {dev[0]:.1e} m, objects max {dev[1]:.1e} m")
    assert dev[0] < 1e-13 and dev[1] < 1e-13


def _damage(spatial, tmp_path, edit, name="s.json"):
    meta = json.loads(spatial.scene.sidecar_path.read_text())
    shutil.copy(spatial.scene.xml_path, tmp_path / spatial.scene.xml_path.name)
    edit(meta)
    (tmp_path / name).write_text(json.dumps(meta))
    return tmp_path / name


def test_damaged_sidecars_are_refused_by_file_and_field(spatial, tmp_path, monkeypatch):
    def rows(m):
        m["init_states"]["states"] = [r[:-1] for r in m["init_states"]["states"]]

    cases = [(lambda m: m["arm"].pop("qpos_adr"), r"field 'arm.qpos_adr': expected a list of 7 ints, but it is missing"),
             (lambda m: m["gripper"].update(speed="fast"), r"field 'gripper.speed': expected a float, got 'fast'"),
             (lambda m: m["arm"].update(torque_low=[-80.0] * 6), r"field 'arm.torque_low': expected a list of 7 floats"),
             (rows, r"field 'init_states.states': expected 50 lists of 92 finite numbers .*shape \(50, 91\)"),
             (lambda m: m.update(xml_file="../elsewhere.xml"), r"field 'xml_file': expected the name of an XML file"),
             (lambda m: m["controller"].update(type="IK_POSE"), r"field 'controller': .*only OSC_POSE is ported"),
             (lambda m: m.update(hash="abc"), r"field 'hash': expected a sha256 hex digest"),
             (lambda m: m["observation"].update(sampled=1), r"field 'observation.sampled': expected true or false"),
             (lambda m: m["observation"].update(delay=0.01), r"field 'observation': observation delay 0.01"),
             (lambda m: m["arm"].update(hand_body_id=-1), r"field 'arm.hand_body_id': expected a body id >= 0")]
    for edit, match in cases:
        path = _damage(spatial, tmp_path, edit)
        with pytest.raises(scene.SceneError, match=rf"{path}: {match}"):
            scene.load_scene(path)
    (tmp_path / "bad.json").write_text('{"format": 1, "suite": ')
    with pytest.raises(scene.SceneError, match=rf"{tmp_path / 'bad.json'}: not valid JSON"):
        scene.load_scene(tmp_path / "bad.json")
    # a stepper checks the ids against the model
    path = _damage(spatial, tmp_path, lambda m: m["arm"].update(actuator_ids=[1, 0, 2, 3, 4, 5, 6]))
    with pytest.raises(scene.SceneError, match=r"field 'arm.actuator_ids': expected the model's ids \(0, 1,"):
        scene.CStepper(scene.load_scene(path))
    # a damaged sidecar in the cache is reported, not silently re-exported
    monkeypatch.setattr(scene, "build_env", lambda *a, **k: pytest.fail("built an env"))
    path = _damage(spatial, tmp_path, lambda m: m["sizes"].update(nq="48"), spatial.scene.sidecar_path.name)
    with pytest.raises(scene.SceneError, match=rf"{path}: field 'sizes.nq': expected an int, got '48'"):
        scene.export_task("spatial", 0, tmp_path)


def test_a_second_scene_long_2(tmp_path):
    """A kitchen with a stove and a moka pot, in its own env: the export, init states, and 10 steps
    from reset in lockstep."""
    if MISSING is not None:
        pytest.skip(f"real LIBERO checks skipped: {MISSING}")
    import mujoco

    env = scene.build_env("long", 2)
    try:
        ts = scene.export_task("long", 2, tmp_path, env=env)
        assert ts.suite == "libero_10" and "stove" in ts.language
        live, ld = env.sim.model._model, env.sim.data._data
        diffs, _ = _check_model(live, ts.model())
        env.set_init_state(ts.init_states[7])
        st = scene.CStepper(ts)
        state = st.reset(7)
        np.testing.assert_array_equal(st.data.qpos, ld.qpos)
        np.testing.assert_allclose(st.data.xpos, ld.xpos, rtol=0, atol=1e-12)
        rng = np.random.default_rng(5)
        dev = [0.0, 0.0]
        for _ in range(10):
            a = np.r_[rng.uniform(-0.5, 0.5, 6), rng.choice([-1.0, 1.0])]
            env.step(a)
            state = st.step(state, a)
            (ee, objs), (e, o) = _positions(live, ld, ts), _positions(st.model, st.data, ts)
            dev = [max(dev[0], np.abs(e - ee).max()), max(dev[1], np.abs(o - objs).max())]
        mujoco.mj_forward(st.model, st.data)
        print(f"\nlong 2: model differences {sorted(diffs)}; 10 steps from reset: EE max {dev[0]:.1e} m, "
              f"objects max {dev[1]:.1e} m")
        assert dev[0] < 1e-8 and dev[1] < 1e-10
    finally:
        env.close()
