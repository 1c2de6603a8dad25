"""Our scripted experts in real LIBERO (eval/libero_expert.py, eval/libero_demos.py): the geometry
they read from LIBERO's scene, one expert episode on a LIBERO init state, the primitives run on the host (the
stove's knob, a drawer pushed shut, the plate's push), and a demonstration written in OpenVLA's RLDS layout and read
back by our loader. The LIBERO parts are skipped, saying how to install it, without the optional
extra ``libero``; they share one worker, which builds each env once (object 0, goal 7, long 3, goal 5,
spatial 0), and take about two minutes on 2 CPU cores."""

from __future__ import annotations

import json
import math
import os

import numpy as np
import pytest

from eval import libero as lib
from eval import libero_expert as lx

MISSING = lib.missing_libero()


# ---------------------------------------------------------------------- without LIBERO

def test_yaw_frame_keeps_the_heading_and_stands_upright():
    psi = 0.7
    c, s = np.cos(psi), np.sin(psi)
    Rz = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])
    tilt = np.array([[1, 0, 0], [0, np.cos(0.2), -np.sin(0.2)], [0, np.sin(0.2), np.cos(0.2)]])
    np.testing.assert_allclose(lx._yaw_frame(Rz @ tilt), Rz, atol=1e-12)
    # a body lying on its side (x axis vertical): the heading comes from its y axis
    side = np.array([[0, 0, -1.0], [0, 1, 0], [1, 0, 0]])
    F = lx._yaw_frame(Rz @ side)
    np.testing.assert_allclose(F[:, 2], [0, 0, 1])
    assert abs(np.arctan2(F[1, 0], F[0, 0]) - (psi + np.pi / 2)) < 1e-9


def test_collision_box_of_a_yawed_body_in_its_own_frame():
    import mujoco

    xml = """<mujoco><worldbody>
      <body name="thing" pos="0.3 0.1 0.9" euler="0 0 40">
        <geom type="box" size="0.05 0.02 0.03" pos="0.01 0 0.03"/>
        <geom type="box" size="0.01 0.01 0.01" contype="0" conaffinity="0" pos="0.5 0 0"/>
        <body name="part" pos="0 0 0.06"><geom type="box" size="0.01 0.01 0.02" pos="0 0 0.02"/></body>
      </body></worldbody></mujoco>"""
    m = mujoco.MjModel.from_xml_string(xml)
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    lo, hi, F = lx.collision_box(m, d, m.body("thing").id)
    # the visual-only geom is left out; the child body's geom counts; the box is in the body's yaw frame
    np.testing.assert_allclose(lo, [-0.04, -0.02, 0.0], atol=1e-9)
    np.testing.assert_allclose(hi, [0.06, 0.02, 0.10], atol=1e-9)
    assert abs(np.degrees(np.arctan2(F[1, 0], F[0, 0])) - 40) < 1e-6
    part = lx._Part(m, d, m.body("thing").id)
    np.testing.assert_allclose(part.half, [0.05, 0.02, 0.10], atol=1e-9)
    pos, _ = part.pose(d)
    np.testing.assert_allclose(pos, d.xpos[m.body("thing").id] + F @ [0.01, 0, 0], atol=1e-9)


def test_grasp_turns_where_the_long_sides_disagree():
    from envs.objects import get as get_spec
    from envs.tasks import Step

    half = np.array([0.03, 0.045, 0.035])   # a LIBERO box of the cookie box, long along y where ours is long along x
    spec = get_spec("cookie_box")
    (gx, gy, gz), yaw = lx.scaled_grasp(spec, Step("pick_place", "cookie_box_1", "plate_1"), half)
    # ours closes across the short side (yaw pi/2, along y); turned, across LIBERO's short side (x)
    assert abs(np.cos(yaw)) > 0.999 and abs(gx) < 1e-9 and abs(gy) < 1e-9
    assert gz == pytest.approx(max(spec.grasp.pos[2] * 0.035 / spec.half_extents[2], 0.035 - 0.028))


def test_lean_turns_the_fingers_towards_a_direction():
    u = np.array([0.0, 1.0, 0.0])
    L = lx._lean(u, 0.5)
    np.testing.assert_allclose(L @ [0, 0, -1.0], [0, np.sin(0.5), -np.cos(0.5)], atol=1e-12)
    np.testing.assert_allclose(L @ L.T, np.eye(3), atol=1e-12)
    np.testing.assert_allclose(L @ np.cross([0, 0, -1.0], u), np.cross([0, 0, -1.0], u), atol=1e-12)   # the axis stays


def test_a_rim_grasp_in_a_drawer_runs_along_the_drawer_front():
    """spatial 4: our turn of the bowl's rim grasp suits our drawer; in LIBERO's, which opens along
    +y, the grasp goes on the bowl's side wall whose closing axis runs along the drawer's front,
    the side nearer the hand (here the -x side); a bowl outside every drawer keeps its turn."""
    import dataclasses
    import math

    import mujoco

    from envs.objects import get as get_spec
    from envs.tasks import Step

    xml = """<mujoco><worldbody>
      <site name="grip" pos="-0.3 0.05 1.2"/>
      <body name="f1" pos="-0.3 0.06 1.2"><geom type="box" size="0.005 0.005 0.005" contype="0" conaffinity="0"/></body>
      <body name="f2" pos="-0.3 0.04 1.2"><geom type="box" size="0.005 0.005 0.005" contype="0" conaffinity="0"/></body>
      <body name="drawer" pos="0.05 -0.05 0.95"><joint type="slide" axis="0 -1 0"/>
        <geom type="box" size="0.1 0.08 0.01"/></body>
      <body name="bowl" pos="0.06 -0.04 0.97"><freejoint/><geom type="cylinder" size="0.05 0.02"/></body>
      <body name="bowl2" pos="0.4 0.3 0.92"><freejoint/><geom type="cylinder" size="0.05 0.02"/></body>
    </worldbody></mujoco>"""
    m = mujoco.MjModel.from_xml_string(xml)
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    ex = _bare_expert(m)
    ex.fingers = (m.body("f1").id, m.body("f2").id)
    spec = get_spec("akita_black_bowl")
    st = Step("pick_place", "akita_black_bowl_1", "plate_1", grasp_turn=0.55 * math.pi)
    base = math.atan2(spec.grasp.pos[1], spec.grasp.pos[0])
    turned = ex._in_drawer_turn(st, spec, lx._Part(m, d, m.body("bowl").id, round_=True), d)
    side = base + turned.grasp_turn
    assert abs(math.sin(side)) < 1e-9 and math.cos(side) < 0, side      # along x, on the -x side
    assert dataclasses.replace(turned, grasp_turn=st.grasp_turn) == st
    assert ex._in_drawer_turn(st, spec, lx._Part(m, d, m.body("bowl2").id, round_=True), d) is st


def _bare_expert(m):
    """A LiberoExpert over a plain MuJoCo model with a site named "grip" (no LIBERO env): enough for
    the grasp helpers, which read only the model, the data they are given and the grip site."""
    import mujoco

    ex = object.__new__(lx.LiberoExpert)
    ex.m, ex._mj, ex.eef_site = m, mujoco, m.site("grip").id
    return ex


def test_names_that_libero_spells_differently():
    assert lx.libero_name("ramekin_1") == "glazed_rim_porcelain_ramekin_1"
    assert lx.libero_name("akita_black_bowl_1") == "akita_black_bowl_1"


def test_tasks_with_unmapped_primitives_are_reported_not_run(monkeypatch):
    """Every primitive of the 40 programs is mapped; one that is not (here ``open``, taken out of
    SUPPORTED) is reported per task and refused by the demonstrations, before any worker starts."""
    from envs.tasks import SUITES, suite_tasks
    from eval.libero_demos import collect_libero_demos, expert_success_libero

    assert [(s, i) for s in SUITES for i, t in enumerate(suite_tasks(s)) if lx.unmapped(t.program)] == []
    monkeypatch.setattr(lx, "SUPPORTED", tuple(k for k in lx.SUPPORTED if k != "open"))
    r = expert_success_libero(("goal",), tasks=[0, 3], episodes_per_task=1, workers=1, progress=False)
    rows = r["suites"]["goal"]["tasks"]
    assert [x["not_implemented"] for x in rows] == [["open"], ["open"]]
    assert r["suites"]["goal"]["success"] is None and r["suites"]["goal"]["tasks_not_implemented"] == [0, 3]
    with pytest.raises(NotImplementedError, match=r"tasks \[0\] yet \(\['open'\]\); pass --tasks"):
        collect_libero_demos("goal", tasks=[0], episodes_per_task=1, workers=1, progress=False)
    with pytest.raises(lib.LiberoError, match="--episodes-per-task: expected an int in 1..50"):
        expert_success_libero(("spatial",), episodes_per_task=51)


def test_a_tipped_bowl_is_grasped_where_its_rim_crosses_the_tilt_axis():
    """spatial 5: LIBERO's bowl on the ramekin tips by about 50 degrees at the start. The rim grasp
    measured upright (on the -x side) then moves, once the bowl leans past TIP_ANGLE, to the rim
    point on the tilt's axis nearer the hand, closing along that axis; it then stays on that side of
    the bowl as the bowl moves. An upright bowl keeps its grasp untouched."""
    import jax.numpy as jnp
    import mujoco

    xml = """<mujoco><worldbody>
      <site name="grip" pos="-0.3 0.3 1.2"/>
      <body name="bowl" pos="-0.25 0.2 0.92"><freejoint/><geom type="cylinder" size="0.05 0.025" pos="0 0 0.025"/></body>
    </worldbody></mujoco>"""
    m = mujoco.MjModel.from_xml_string(xml)
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    b = m.body("bowl").id
    ex = _bare_expert(m)
    part = lx._Part(m, d, b, round_=True)
    np.testing.assert_allclose(part.pose(d)[0], [-0.25, 0.2, 0.92], atol=1e-9)
    grasp = np.array([-0.045, 0.0, 0.04], np.float32)
    ex.parts = [part, None, None]
    ex.rims = {0: lx._Rim(d, part, grasp)}
    ex.fields = {"grasp": jnp.asarray(grasp[None, None]), "grasp_yaw": jnp.zeros((1, 1), jnp.float32)}
    ex.state = (jnp.int32(0), jnp.int32(1), jnp.int32(0), jnp.zeros(3))
    ex._retarget_rim(0, d)                                  # upright: untouched
    np.testing.assert_array_equal(np.asarray(ex.fields["grasp"])[0, 0], grasp)
    assert ex.rims[0].side is None
    # tip it by 50 degrees about the world y axis, the top towards -x (so the -x rim goes down)
    th = np.radians(50.0)
    d.qpos[3:7] = [np.cos(th / 2), 0.0, -np.sin(th / 2), 0.0]
    mujoco.mj_forward(m, d)
    R = np.asarray(d.xmat[b]).reshape(3, 3)
    assert R[0, 2] < -0.7                                   # the bowl's axis leans towards -x
    ex._retarget_rim(0, d)
    point = part.pose(d)[0] + np.asarray(ex.fields["grasp"])[0, 0]
    # on the rim circle at the grasp's radius and height, on the tilt axis (world y), on the side
    # of the hand (+y)
    np.testing.assert_allclose(point - d.xpos[b], [0.0, 0.045, 0.0] + 0.04 * R[:, 2], atol=1e-6)
    assert abs(abs(np.sin(float(ex.fields["grasp_yaw"][0, 0]))) - 1.0) < 1e-6     # closing along y
    # the side is kept in the bowl's frame: the bowl slides, the grasp goes with it
    d.qpos[:3] += [0.05, -0.02, 0.0]
    mujoco.mj_forward(m, d)
    ex.state = (jnp.int32(0), jnp.int32(3), jnp.int32(0), jnp.zeros(3))
    ex._retarget_rim(0, d)
    point2 = part.pose(d)[0] + np.asarray(ex.fields["grasp"])[0, 0]
    np.testing.assert_allclose(point2 - point, [0.05, -0.02, 0.0], atol=1e-6)


# ---------------------------------------------------------------------- with LIBERO

@pytest.fixture(scope="module")
def pool():
    """One worker at 64 px for the file: each env is built once (object 0, spatial 0)."""
    if MISSING is not None:
        pytest.skip(f"real LIBERO checks skipped: {MISSING}")
    with lib.LiberoPool(1, 64) as p:
        yield p


def test_the_expert_solves_a_libero_init_state(pool):
    from eval.libero_demos import expert_success_libero

    # object 0 (the alphabet soup into the basket): 10 of LIBERO's first 10 states in the committed run
    r = expert_success_libero(("object",), tasks=[0], episodes_per_task=1, progress=False, pool=pool)
    t = r["suites"]["object"]["tasks"][0]
    assert t["successes"] == 1 and t["episodes"] == 1, t
    assert t["mean_steps"] < lib.MAX_STEPS["object"]
    assert r["suites"]["object"]["ci95"][1] == 1.0
    # the physics' peak buffers, read from the sim that robosuite's hard reset built anew: a grasp
    # and a place touch, and every frictional contact is several constraint rows
    bp = t["buffer_peaks"]
    assert 0 < bp["ncon"] < bp["nefc"] and r["suites"]["object"]["buffer_peaks"] == bp, bp


@pytest.mark.parametrize("suite, task, prims", [("goal", 7, ["turn_on"]), ("long", 3, ["pick_place", "close"]),
                                                ("goal", 5, ["push"]), ("goal", 0, ["open"])])
def test_host_primitives_in_libero(pool, suite, task, prims):
    """The knob (a hinge swept by _Sweeper), a bowl placed into an open drawer that _Slider then
    pushes shut, the plate pushed from inside by _Pusher past the cabinet that stands behind it, and
    the middle drawer pulled open by its bar, grasped from the front by _Puller, on LIBERO's state 0:
    LIBERO's own check_success, within its step limit."""
    from envs.tasks import suite_tasks

    assert [st.kind for st in suite_tasks(suite)[task].program] == prims
    _, success, steps, info = pool.call(0, ("expert", suite, task, 0, lib.MAX_STEPS[suite], None, False))
    assert info["error"] is None and success, (steps, info["prim"], info["phase"])
    assert info["prim"] == len(prims) - 1


def test_a_libero_demonstration_round_trips_through_rlds(tmp_path, pool):
    from eval.libero_demos import collect_libero_demos
    from train.data import rlds

    demos = collect_libero_demos("object", tasks=[0], episodes_per_task=1, resolution=64, progress=False, pool=pool)
    with pytest.raises(lib.LiberoError, match="resolution 128: the pool given renders at 64"):
        collect_libero_demos("object", tasks=[0], episodes_per_task=1, resolution=128, progress=False, pool=pool)
    assert demos.num_episodes == 1 and demos.summary["sim"] == "libero" and demos.split == "train"
    n = int(demos.lengths[0])
    assert demos.frames.shape == (n, 2, 64, 64, 3) and demos.state.shape == (n, 8) and demos.action.shape == (n, 7)
    assert set(np.unique(demos.action[:, 6])) <= {-1.0, 1.0}
    path = rlds.write_demos(demos, str(tmp_path / "libero_object_cogvla"))
    assert json.load(open(os.path.join(path, "summary.json")))["episodes_kept"] == 1
    src = rlds.open_dataset(str(tmp_path / "libero_object_cogvla"))
    assert int(src.num_steps) == n


def test_demonstrations_start_from_none_of_the_evaluation_states(pool):
    from eval.libero_demos import TRAIN_SEED

    states = lib.init_states("spatial", 0)
    for k in range(2):
        rng = np.random.RandomState(TRAIN_SEED + k).get_state()
        _, _, _, info = pool.call(0, ("expert", "spatial", 0, None, 1, rng, False))
        start = info["start_state"]
        assert start.shape == states.shape[1:]
        # the objects' free joints differ from every one of LIBERO's 50 evaluation states
        assert np.min(np.abs(states - start).max(axis=1)) > 1e-3
    _, _, _, info = pool.call(0, ("expert", "spatial", 0, 3, 1, None, False))
    np.testing.assert_allclose(info["start_state"], states[3])


def test_a_wide_mug_is_grasped_on_its_wall_away_from_the_handle():
    """LIBERO's mugs are wider than the fingers open (long 4, 6 and 9): the grasp goes on the wall,
    MUG_DEPTH below the rim, on the side nearest the hand of those at least 100 degrees from the
    handle, closing across the wall. A mug the fingers span keeps its centre grasp (None)."""
    import mujoco

    def mug(radius):
        ring = "".join(f'<geom type="box" size="0.012 0.006 0.05" pos="{radius * math.cos(a):.4f} {radius * math.sin(a):.4f} 0.05" '
                       f'euler="0 0 {a:.4f}"/>' for a in np.arange(12) * np.pi / 6)
        handle = f'<geom type="box" size="0.006 0.02 0.025" pos="0 {radius + 0.025:.4f} 0.06"/>'
        xml = f"""<mujoco><worldbody><site name="grip" pos="-0.4 0.0 1.2"/>
          <body name="mug" pos="0.1 0.2 0.9"><freejoint/>{ring}{handle}</body></worldbody></mujoco>"""
        m = mujoco.MjModel.from_xml_string(xml)
        d = mujoco.MjData(m)
        mujoco.mj_forward(m, d)
        ex = _bare_expert(m)
        part = lx._Part(m, d, m.body("mug").id)
        return ex, part, d

    ex, part, d = mug(0.05)
    local, yaw = ex._mug_wall(part, d)
    pos, F = part.pose(d)
    world = pos + F @ np.asarray(local)
    world_yaw = math.atan2(*(F @ [math.cos(yaw), math.sin(yaw), 0.0])[1::-1])
    # the handle is on +y and the hand towards -x: -x itself is only 90 degrees from the handle
    assert abs(world_yaw - (-3 * math.pi / 4)) < 1e-6, world_yaw
    np.testing.assert_allclose(world[:2], [0.1 + 0.05 * math.cos(world_yaw), 0.2 + 0.05 * math.sin(world_yaw)], atol=2e-3)
    assert abs(world[2] - (pos[2] + part.half[2] - lx.MUG_DEPTH)) < 1e-6
    ex, part, d = mug(0.03)
    assert ex._mug_wall(part, d) is None


# a microwave-like box open on its -y side (in its own frame) with a door on a child body in front of
# the opening, and a mug (a ring of 12 wall boxes, a handle on +y) on the table beside it
_OVEN = """
      <body name="oven" pos="0.2 0.4 0.9" euler="0 0 {yaw}">
        <geom type="box" size="0.01 0.09 0.09" pos="-0.11 0 0.09"/>
        <geom type="box" size="0.01 0.09 0.09" pos="0.11 0 0.09"/>
        <geom type="box" size="0.1 0.01 0.09" pos="0 0.08 0.09"/>
        <geom type="box" size="0.1 0.09 0.01" pos="0 0 0.01"/>
        <geom type="box" size="0.1 0.09 0.01" pos="0 0 0.17"/>
        {extra}
        <body name="door" pos="-0.12 -0.1 0.09"><geom type="box" size="0.005 0.09 0.08" pos="0 -0.09 0"/></body>
      </body>"""


def _oven_and_mug(yaw_deg: float = 0.0, closed: bool = False):
    import mujoco

    ring = "".join(f'<geom type="box" size="0.012 0.006 0.05" pos="{0.05 * math.cos(a):.4f} {0.05 * math.sin(a):.4f} 0.05" '
                   f'euler="0 0 {a:.4f}"/>' for a in np.arange(12) * np.pi / 6)
    extra = '<geom type="box" size="0.1 0.01 0.09" pos="0 -0.1 0.09"/>' if closed else ""
    xml = f"""<mujoco><worldbody><site name="grip" pos="-0.4 0.0 1.2"/>{_OVEN.format(yaw=yaw_deg, extra=extra)}
      <body name="mug" pos="0.0 -0.1 0.9"><freejoint/>{ring}
        <geom type="box" size="0.006 0.02 0.025" pos="0 0.075 0.06"/></body></worldbody></mujoco>"""
    m = mujoco.MjModel.from_xml_string(xml)
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    return m, d


def test_the_cavity_of_a_fixture_open_on_one_side():
    """LIBERO's microwave, read off its geoms (long 9): the open side is the one of four with no wall
    (the door, a child body, does not count), the centre lies midway between the side walls, the
    floor and ceiling are the faces above and below, the mouth the geoms' farthest reach out."""
    for yaw in (0.0, 30.0):
        m, d = _oven_and_mug(yaw)
        c = lx.cavity(m, d, m.body("oven").id, d.xpos[m.body("oven").id] + [0.0, 0.0, 0.09])
        a = math.radians(yaw)
        into = np.array([-math.sin(a), math.cos(a), 0.0])        # the body's +y
        np.testing.assert_allclose(c.u, into, atol=1e-9)
        o = np.asarray(d.xpos[m.body("oven").id])
        assert abs(c.mouth - (o @ into - 0.09)) < 1e-9 and abs(c.back - (o @ into + 0.07)) < 1e-9
        assert abs(c.floor - 0.92) < 1e-9 and abs(c.ceiling - 1.06) < 1e-9
        np.testing.assert_allclose(c.centre[:2], o[:2], atol=1e-9)
    m, d = _oven_and_mug(closed=True)
    with pytest.raises(lx.LiberoExpertError, match="0 open sides"):
        lx.cavity(m, d, m.body("oven").id, d.xpos[m.body("oven").id] + [0.0, 0.0, 0.09])


def test_a_mug_goes_into_a_side_opening_by_its_handle():
    """long 9: the fingers close across the handle's outer bar, BAR of the way up it, and the hand
    turns so that at the place the handle points out of the opening; the place is done once the mug's
    centre is past the mouth, short of the back wall and below the ceiling."""
    import mujoco

    m, d = _oven_and_mug(yaw_deg=90.0)          # the opening now faces +x: u = -x
    ex = _bare_expert(m)
    ex.env, ex.C = _sim(m, d), np.eye(3)
    part = lx._Part(m, d, m.body("mug").id, round_=True)
    ex.parts = [part, None, None]
    mug = lx.mug_geometry(m, d, part)
    np.testing.assert_allclose(mug.mid, [0.0, -0.1], atol=1e-3)
    assert len(mug.handle) == 1
    room = lx.cavity(m, d, m.body("oven").id, d.xpos[m.body("oven").id] + [0.0, 0.0, 0.09])
    hp = lx._HandlePlace(ex, 0, mug, room)
    grasp = hp._world(hp.grasp_local)
    # the handle's box spans 0.055-0.095 from the axis, 0.035-0.085 up: the bar's centre, 0.8 of the way up
    np.testing.assert_allclose(grasp, [0.0, -0.1 + 0.075, 0.9 + 0.035 + 0.8 * 0.05], atol=2e-3)
    assert abs(hp.reach - 0.075) < 2e-3
    # the closing axis across the handle (+y): along x; at the place the handle points out of the
    # opening, +x: the hand turns a quarter turn clockwise
    assert lx._angle_apart(hp.psi_grasp, 0.0) < 1e-6 or lx._angle_apart(hp.psi_grasp, np.pi) < 1e-6
    assert abs(((hp.psi_place - hp.psi_grasp + np.pi) % (2 * np.pi) - np.pi) - (-np.pi / 2)) < 1e-6
    assert not hp.finished()
    d.qpos[:3] = [0.2 - 0.03, 0.4, 0.925]          # the mug's origin moved inside the oven
    mujoco.mj_forward(m, d)
    assert hp.finished()


def _sim(m, d):
    from types import SimpleNamespace

    return SimpleNamespace(env=SimpleNamespace(sim=SimpleNamespace(data=SimpleNamespace(_data=d))))


def test_a_wall_side_is_refused_where_the_wrist_cannot_turn_to_it():
    """long 4's second mug: the side nearest the hand needed joint 7 past its limit. A turn of the
    closing yaw (the nearer of psi and psi + pi, as the phase machine turns) is allowed only where
    the last joint, turning about the pointing-down axis, stays WRIST_ROOM inside its range."""
    import mujoco

    xml = f"""<mujoco><compiler angle="radian"/><worldbody><body name="hand" pos="0 0 1.2">
      <joint name="{lx.WRIST_JOINT}" type="hinge" axis="0 0 -1" limited="true" range="-2.9 2.9"/>
      <geom type="box" size="0.01 0.05 0.01"/><site name="grip"/></body></worldbody></mujoco>"""
    m = mujoco.MjModel.from_xml_string(xml)
    d = mujoco.MjData(m)
    d.qpos[0] = 2.6
    mujoco.mj_forward(m, d)
    ex = _bare_expert(m)
    ex.env, ex.C = _sim(m, d), np.eye(3)
    R = ex.hand()[1]
    now = math.atan2(R[1, 1], R[0, 1])
    assert abs(now - (math.pi / 2 - 2.6)) < 1e-9        # the closing (site y) axis turns with -q about z
    assert not ex._wrist_allows(now - 0.3)               # joint 7 to 2.9: past 2.9 - WRIST_ROOM
    assert not ex._wrist_allows(now - 0.3 + math.pi)     # the same turn, the fingers swapped
    assert ex._wrist_allows(now + 0.3)                   # away from the limit
    assert ex._wrist_allows(now + 0.1 - math.pi)


def test_a_carry_rises_over_what_already_stands_at_the_place():
    """long 8: the second moka pot, carried at the machine's height, met the first on the stove. The
    carry's lift is raised so that the held object's bottom clears, by CARRY_ROOM, the top of every
    other free object within CARRY_NEAR of the place; one farther away does not count."""
    import jax.numpy as jnp
    import mujoco
    from types import SimpleNamespace

    xml = """<mujoco><worldbody><site name="grip" pos="0.0 0.0 1.05"/>
      <site name="place" pos="0.3 0.0 0.9" size="0.05 0.05 0.001" type="box"/>
      <body name="held" pos="0.0 0.0 0.95"><freejoint/><geom type="box" size="0.03 0.03 0.05" pos="0 0 0.05"/></body>
      <body name="first" pos="0.35 0.05 0.9"><freejoint/><geom type="box" size="0.04 0.04 0.08" pos="0 0 0.08"/></body>
      <body name="far" pos="-0.3 0.0 0.9"><freejoint/><geom type="box" size="0.04 0.04 0.3" pos="0 0 0.3"/></body>
      </worldbody></mujoco>"""
    m = mujoco.MjModel.from_xml_string(xml)
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    ex = _bare_expert(m)
    ex.env, ex.C, ex.dz = _sim(m, d), np.eye(3), 0.0
    ex.program = [SimpleNamespace(kind="pick_place", lift=0.06)]
    ex.parts = [lx._Part(m, d, m.body("held").id), lx._Site(m, m.site("place").id), None]
    ex.free = {m.body(n).id: lx.colliding_geoms(m, m.body(n).id) for n in ("held", "first", "far")}
    ex.fields = {"offset": jnp.zeros((1, 1, 2)), "lift": jnp.full((1, 1), 0.06)}
    start = 1.0                                         # the TCP where the lift began
    ex.state = (jnp.asarray(0), jnp.asarray(3), jnp.asarray(0), jnp.asarray([0.0, 0.0, start]))
    ex._raise_carry(0, d)
    hang = 1.05 - 0.95                                  # the TCP above the held box's bottom
    want = 0.9 + 0.16 + lx.CARRY_ROOM + hang - start    # the first box's top, not the far one's
    assert abs(float(ex.fields["lift"][0, 0]) - want) < 1e-6
    d.qpos[m.jnt_qposadr[m.body("first").jntadr[0]]] = 0.6     # moved away: the program's own lift
    mujoco.mj_forward(m, d)
    ex.fields["lift"] = jnp.full((1, 1), 0.06)
    ex._raise_carry(0, d)
    assert abs(float(ex.fields["lift"][0, 0]) - 0.06) < 1e-6


def test_a_place_offset_keeps_the_object_inside_a_basket():
    """long 7, state 0: our program puts the soup can 4 cm from the basket's centre; LIBERO's basket
    is 12.2 cm across inside, and the 6.2 cm can met the wall and tipped the basket over. The
    offset is pulled in, axis by axis, to keep the footprint FIT_MARGIN inside; a yawed box's
    footprint is taken in the world's axes, and a centred offset stays."""
    I = np.eye(3)
    np.testing.assert_allclose(lx.fit_offset([0.0, 0.04], [0.031, 0.031], I, [0.061, 0.061], I),
                               [0.0, 0.061 - 0.031 - lx.FIT_MARGIN])
    np.testing.assert_allclose(lx.fit_offset([0.0, -0.05], [0.041, 0.022], I, [0.061, 0.061], I),
                               [0.0, -(0.061 - 0.022 - lx.FIT_MARGIN)])
    c, s = np.cos(np.pi / 2), np.sin(np.pi / 2)
    yawed = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])        # the box turned: its long side along y
    np.testing.assert_allclose(lx.fit_offset([0.03, -0.05], [0.041, 0.022], yawed, [0.061, 0.061], I),
                               [0.03, -(0.061 - 0.041 - lx.FIT_MARGIN)], atol=1e-12)   # x within 0.031: kept
    np.testing.assert_allclose(lx.fit_offset([0.0, 0.0], [0.031, 0.031], I, [0.061, 0.061], I), [0.0, 0.0])
    # an object wider than the region: the centre, never past it
    np.testing.assert_allclose(lx.fit_offset([0.02, 0.02], [0.07, 0.01], I, [0.061, 0.061], I), [0.0, 0.02])


def test_a_rim_grasp_moves_to_the_side_with_room_for_the_hand():
    """goal 1, state 0: LIBERO's wine bottle stands 9 cm from the bowl, on the -x side our rim grasp
    takes, and the finger landed on it. The 21 cm hand's footprint is checked on 8 sides: the
    program's side is kept where it has room, else the side with the most room is taken."""
    import mujoco

    from envs.objects import get as get_spec
    from envs.tasks import Step

    def scene(bottle: bool):
        extra = '<body name="bottle" pos="-0.19 0.0 0.9"><geom type="box" size="0.03 0.03 0.12" pos="0 0 0.12"/></body>' if bottle else ""
        xml = f"""<mujoco><worldbody><site name="grip" pos="-0.4 0.0 1.2"/>
          <body name="bowl" pos="-0.09 0.0 0.9"><freejoint/><geom type="cylinder" size="0.055 0.0225" pos="0 0 0.0225"/></body>
          {extra}</worldbody></mujoco>"""
        m = mujoco.MjModel.from_xml_string(xml)
        d = mujoco.MjData(m)
        mujoco.mj_forward(m, d)
        ex = _bare_expert(m)
        return ex, lx._Part(m, d, m.body("bowl").id, round_=True), d

    spec = get_spec("akita_black_bowl")
    st = Step("pick_place", "akita_black_bowl_1", "plate_1")
    ex, part, d = scene(bottle=False)
    assert ex._clear_rim_turn(st, spec, part, d) is st               # room on the program's side
    ex, part, d = scene(bottle=True)
    moved = ex._clear_rim_turn(st, spec, part, d)
    side = math.atan2(spec.grasp.pos[1], spec.grasp.pos[0]) + moved.grasp_turn
    # off the bottle's side and its diagonals: on +y or -y (the hand, radial and 21 cm long, reaches
    # back over the bowl from +x to within 1.4 cm of the bottle, so +x has less room than +-y)
    assert abs(math.sin(side)) > 1 - 1e-9, side
