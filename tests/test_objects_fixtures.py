"""Fixture MJCF assets: file conventions, metadata consistency, and articulation in C MuJoCo."""

from __future__ import annotations

import pathlib
import xml.etree.ElementTree as ET

import mujoco
import numpy as np
import pytest

from envs.objects_fixtures import FIXTURES

ASSETS = pathlib.Path(__file__).resolve().parents[1] / "envs" / "assets" / "objects"
KINDS = sorted(FIXTURES)
CABINETS = [k for k in KINDS if FIXTURES[k].joints and all(j.kind == "drawer" for j in FIXTURES[k].joints.values())]
COLLISION_TYPES = {"box", "sphere", "capsule"}
# as envs/scene.py composes a suite's model
COMPILER = '<compiler angle="radian" autolimits="true"/>'
OPTION = ('<option timestep="0.005" iterations="5" ls_iterations="8" gravity="0 0 -9.81" integrator="implicitfast" '
          'cone="pyramidal"/>')
STATIC, MOVABLE = (1, 4), (2, 3)  # fixture roots / articulated parts and free objects
BOX_HALF = 0.025  # the test box is a 0.05 cube


def _root(kind: str) -> ET.Element:
    return ET.parse(ASSETS / FIXTURES[kind].file).getroot()


def _fixture_body(kind: str, prefix: str = "", pos=(0.0, 0.0, 0.0)) -> ET.Element:
    """The fixture's root body as the scene builder would insert it: mocap, collision bits set, names prefixed."""
    body = _root(kind).find("worldbody/body")
    body.set("mocap", "true")
    body.set("pos", " ".join(map(str, pos)))
    root_geoms = set(body.findall("geom"))
    for g in body.iter("geom"):
        if g.get("group") in ("2", "3"):
            cls = STATIC if g in root_geoms else MOVABLE
            g.set("contype", str(cls[0]))
            g.set("conaffinity", str(cls[1]))
    if prefix:
        for el in body.iter():
            if "name" in el.attrib:
                el.set("name", prefix + el.get("name"))
    return body


def _scene(kinds, box_pos=None, spacing=1.0) -> mujoco.MjModel:
    mj = ET.Element("mujoco", model="fixture_scene")
    mj.append(ET.fromstring(COMPILER))
    mj.append(ET.fromstring(OPTION))
    world = ET.SubElement(mj, "worldbody")
    for i, kind in enumerate(kinds):
        world.append(_fixture_body(kind, prefix=f"{kind}/" if len(kinds) > 1 else "", pos=(0.0, spacing * i, 0.0)))
    if box_pos is not None:
        b = ET.SubElement(world, "body", name="test_box", pos=" ".join(map(str, box_pos)))
        ET.SubElement(b, "freejoint", name="test_box")
        ET.SubElement(b, "geom", name="test_box", type="box", size=f"{BOX_HALF} {BOX_HALF} {BOX_HALF}", mass="0.1",
                      contype=str(MOVABLE[0]), conaffinity=str(MOVABLE[1]), friction="1 0.01 0.001", condim="3")
    return mujoco.MjModel.from_xml_string(ET.tostring(mj, encoding="unicode"))


def _id(m, objtype, name: str) -> int:
    i = mujoco.mj_name2id(m, objtype, name)
    assert i >= 0, f"missing {objtype} {name!r}"
    return i


def _collision_aabb(m, d, body_ids=None):
    """World AABB (lo, hi) of all colliding geoms (optionally only those of ``body_ids``)."""
    lo, hi = np.full(3, np.inf), np.full(3, -np.inf)
    for g in range(m.ngeom):
        if (m.geom_contype[g] == 0 and m.geom_conaffinity[g] == 0) or (body_ids is not None and m.geom_bodyid[g] not in body_ids):
            continue
        glo, ghi = _geom_aabb(m, d, g)
        lo, hi = np.minimum(lo, glo), np.maximum(hi, ghi)
    return lo, hi


def _geom_aabb(m, d, g):
    rot = d.geom_xmat[g].reshape(3, 3)
    c = d.geom_xpos[g] + rot @ m.geom_aabb[g, :3]
    h = np.abs(rot) @ m.geom_aabb[g, 3:]
    return c - h, c + h


def _region_world(m, d, kind: str, name: str):
    r = FIXTURES[kind].regions[name]
    b = _id(m, mujoco.mjtObj.mjOBJ_BODY, r.body or kind)
    rot = d.xmat[b].reshape(3, 3)
    return d.xpos[b] + rot @ np.array(r.pos), np.array(r.half_size)


# ------------------------------------------------------------------------------------------- files and metadata


@pytest.mark.parametrize("kind", KINDS)
def test_file_conventions(kind):
    spec = FIXTURES[kind]
    assert spec.fixture and spec.grasp is None and spec.file == f"{kind}.xml"
    root = _root(kind)
    assert root.tag == "mujoco" and root.get("model") == kind
    for tag in ("default", "option", "asset", "include"):
        assert root.find(tag) is None, f"{kind}: <{tag}> not allowed"
    # joint ranges are radians, as in the scene the builder composes (its <compiler angle="radian">)
    assert root.find("compiler") is not None and root.find("compiler").get("angle") == "radian"
    bodies = root.findall("worldbody/body")
    assert len(bodies) == 1 and bodies[0].get("name") == kind and bodies[0].get("pos") == "0 0 0"
    top = bodies[0]
    assert top.find("joint") is None and top.find("freejoint") is None, "the root body carries no joint"
    n_coll = 0
    for el in top.iter():
        if el.tag in ("geom", "joint", "site", "body"):
            assert el.get("name"), f"{kind}: unnamed <{el.tag}>"
    for g in top.iter("geom"):
        group = g.get("group")
        assert g.get("type") != "mesh" and g.get("mesh") is None and g.get("material") is None
        if group == "1":
            assert (g.get("contype"), g.get("conaffinity"), g.get("mass")) == ("0", "0", "0"), g.get("name")
        else:
            assert group in ("2", "3"), g.get("name")
            assert g.get("type") in COLLISION_TYPES, f"{kind}: collision geom {g.get('name')} is {g.get('type')}"
            assert g.get("contype") is None and g.get("conaffinity") is None, "the scene builder sets these"
            assert g.get("friction") == "1 0.01 0.001" and g.get("condim") == "3" and g.get("mass") is not None
            n_coll += 1
    assert n_coll <= (26 if kind in CABINETS else 10), f"{kind}: {n_coll} collision geoms"
    # every articulated child is a direct child of the root (parent filtering keeps it off the carcass)
    for child in top.iter("body"):
        if child is not top:
            assert child in list(top), f"{kind}: {child.get('name')} is not a direct child of the root body"


@pytest.mark.parametrize("kind", KINDS)
def test_names_and_masses(kind):
    spec = FIXTURES[kind]
    m = mujoco.MjModel.from_xml_path(str(ASSETS / spec.file))
    root = _id(m, mujoco.mjtObj.mjOBJ_BODY, kind)
    assert m.body_parentid[root] == 0
    for g in spec.contact_geoms:
        assert m.geom_bodyid[_id(m, mujoco.mjtObj.mjOBJ_GEOM, g)] == root
    for name, r in spec.regions.items():
        b = _id(m, mujoco.mjtObj.mjOBJ_BODY, r.body) if r.body else root
        for g in r.contact_geoms:
            assert m.geom_bodyid[_id(m, mujoco.mjtObj.mjOBJ_GEOM, g)] == b, (name, g)
    for js in spec.joints.values():
        j = _id(m, mujoco.mjtObj.mjOBJ_JOINT, js.joint)
        s = _id(m, mujoco.mjtObj.mjOBJ_SITE, js.handle_site)
        assert m.site_bodyid[s] == m.jnt_bodyid[j], "the handle site moves with its joint"
        assert m.body_parentid[m.jnt_bodyid[j]] == root and m.jnt_limited[j]
        lo, hi = m.jnt_range[j]
        if js.kind == "drawer":
            assert m.jnt_type[j] == mujoco.mjtJoint.mjJNT_SLIDE and (lo, hi) == pytest.approx((-0.18, 0.01))
            assert np.allclose(m.jnt_axis[j], [1, 0, 0]) and m.dof_damping[m.jnt_dofadr[j]] == pytest.approx(5.0)
        elif js.kind == "knob":
            assert m.jnt_type[j] == mujoco.mjtJoint.mjJNT_HINGE and (lo, hi) == pytest.approx((0.0, 1.57))
            assert np.allclose(m.jnt_axis[j], [0, 0, 1])
        else:
            assert js.kind == "door" and m.jnt_type[j] == mujoco.mjtJoint.mjJNT_HINGE
            assert (lo, hi) == pytest.approx((-2.0, 0.01)) and np.allclose(m.jnt_axis[j], [0, 0, 1])
        assert lo <= js.qpos0 <= hi
    for b in range(1, m.nbody):
        if b != root:
            assert m.body_mass[b] > 0.0 and np.all(m.body_inertia[b] > 0.0)
    if kind in CABINETS:
        assert set(spec.joints) == {"top_drawer", "middle_drawer", "bottom_drawer"}
        assert {"top_side", "top_region", "middle_region", "bottom_region"} <= set(spec.regions)
        for level in ("top", "middle", "bottom"):
            assert spec.regions[f"{level}_region"].body == f"{level}_drawer"
            assert np.all(2 * np.array(spec.regions[f"{level}_region"].half_size) >= [0.15, 0.15, 0.05])


@pytest.mark.parametrize("kind", KINDS)
def test_half_extents_and_regions(kind):
    spec = FIXTURES[kind]
    m = _scene([kind])
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    lo, hi = _collision_aabb(m, d)
    hx, hy, h = spec.half_extents
    assert max(-lo[0], hi[0]) == pytest.approx(hx, abs=1e-3)
    assert max(-lo[1], hi[1]) == pytest.approx(hy, abs=1e-3)
    assert lo[2] == pytest.approx(0.0, abs=1e-6) and hi[2] == pytest.approx(h, abs=1e-3)
    for name in spec.regions:
        c, half = _region_world(m, d, kind, name)
        assert np.all(c - half >= [-hx - 1e-6, -hy - 1e-6, -1e-6]) and np.all(c + half <= [hx + 1e-6, hy + 1e-6, h + 1e-6]), name


# ---------------------------------------------------------------------------------------------- articulation


def _run(m, d, seconds, body=None, wrench=None):
    if body is not None:
        d.xfrc_applied[body] = wrench
    for _ in range(int(round(seconds / m.opt.timestep))):
        mujoco.mj_step(m, d)
    if body is not None:
        d.xfrc_applied[body] = 0.0


@pytest.mark.parametrize("kind", CABINETS)
def test_drawers_slide(kind):
    m = _scene([kind])
    for js in FIXTURES[kind].joints.values():
        d = mujoco.MjData(m)
        j = _id(m, mujoco.mjtObj.mjOBJ_JOINT, js.joint)
        q, b = m.jnt_qposadr[j], m.jnt_bodyid[j]
        _run(m, d, 1.0)
        assert np.allclose(d.qpos, 0.0, atol=1e-6), "drawers stay put at rest"
        lowest = 0.0
        d.xfrc_applied[b] = [-20.0, 0, 0, 0, 0, 0]
        for _ in range(100):
            mujoco.mj_step(m, d)
            lowest = min(lowest, d.qpos[q])
        d.xfrc_applied[b] = 0.0
        assert d.qpos[q] < -0.14, f"{js.joint} did not open: {d.qpos[q]}"
        # soft joint limit: a transient overshoot when the drawer hits the stop at ~3 m/s, ~1 mm under a steady 20 N
        assert lowest >= -0.18 - 0.015, f"{js.joint} overran its limit: {lowest}"
        assert d.qpos[q] >= -0.18 - 2e-3, f"{js.joint} is past its limit under 20 N: {d.qpos[q]}"
        _run(m, d, 0.3)
        assert -0.18 - 2e-4 <= d.qpos[q] < -0.14, f"an open drawer stays open, within its range: {d.qpos[q]}"
        others = [m.jnt_qposadr[k] for k in range(m.njnt) if k != j]
        assert np.allclose(d.qpos[others], 0.0, atol=1e-6), "the other drawers do not move"
        _run(m, d, 0.5, b, [20.0, 0, 0, 0, 0, 0])
        assert d.qpos[q] > 0.0, f"{js.joint} did not close: {d.qpos[q]}"
        _run(m, d, 0.3)
        assert d.qpos[q] > 0.0, "a drawer pushed fully in sits at positive qpos (Closed)"


def test_knob_turns_and_stays():
    m = _scene(["flat_stove"])
    d = mujoco.MjData(m)
    j = _id(m, mujoco.mjtObj.mjOBJ_JOINT, "knob")
    b = m.jnt_bodyid[j]
    _run(m, d, 0.5)
    assert d.qpos[0] == pytest.approx(0.0, abs=1e-6)
    # the fin points -x at qpos 0: pushing its tip toward -y turns the knob on (positive qpos)
    s = _id(m, mujoco.mjtObj.mjOBJ_SITE, "knob_fin")
    mujoco.mj_forward(m, d)
    assert d.site_xpos[s][0] < d.xpos[b][0] - 0.025
    _run(m, d, 0.5, b, [0, 0, 0, 0, 0, 0.2])
    assert d.qpos[0] >= 0.5
    _run(m, d, 1.0)
    assert d.qpos[0] >= 0.5, "the knob stays on after the push"


def test_microwave_door_closes():
    m = _scene(["microwave"])
    d = mujoco.MjData(m)
    j = _id(m, mujoco.mjtObj.mjOBJ_JOINT, "door")
    b = m.jnt_bodyid[j]
    d.qpos[m.jnt_qposadr[j]] = -1.6
    mujoco.mj_forward(m, d)
    # open: the door_edge site swung out toward the robot (-x), clear of the cavity
    s = _id(m, mujoco.mjtObj.mjOBJ_SITE, "door_edge")
    assert d.site_xpos[s][0] < -0.35
    _run(m, d, 0.5)
    assert d.qpos[0] == pytest.approx(-1.6, abs=1e-3), "an open door stays open"
    _run(m, d, 2.0, b, [0, 0, 0, 0, 0, 1.0])
    assert d.qpos[0] > -0.005


# --------------------------------------------------------------------------------------------- region support

REGION_CASES = [(k, r) for k in KINDS for r in FIXTURES[k].regions]


def _is_on(kind: str, region: str) -> bool:
    """On-regions (the box top face is the support); the others are In-regions (a containing volume)."""
    return region in ("top_side", "cook_region") or (kind, region) == ("wine_rack", "top_region")


@pytest.mark.parametrize("kind,region", REGION_CASES)
def test_box_rests_in_or_on_region(kind, region):
    spec = FIXTURES[kind]
    on = _is_on(kind, region)
    m0 = _scene([kind])
    d0 = mujoco.MjData(m0)
    mujoco.mj_forward(m0, d0)
    c, half = _region_world(m0, d0, kind, region)
    z0 = c[2] + half[2] + BOX_HALF + 0.002 if on else c[2] - half[2] + BOX_HALF + 0.002
    m = _scene([kind], box_pos=(c[0], c[1], z0))
    d = mujoco.MjData(m)
    _run(m, d, 1.0)
    b = _id(m, mujoco.mjtObj.mjOBJ_BODY, "test_box")
    p = d.xpos[b]
    c, half = _region_world(m, d, kind, region)
    assert np.all(np.abs(p[:2] - c[:2]) <= half[:2]), (kind, region, p, c)
    rel_bottom = p[2] - BOX_HALF - c[2]
    if on:
        assert half[2] - 0.005 < rel_bottom < half[2] + 0.10, (kind, region, rel_bottom)
    else:
        assert c[2] - half[2] - 0.01 <= p[2] <= c[2] + half[2], (kind, region, p[2])
    assert np.linalg.norm(d.qvel[-6:]) < 1e-2, "the box came to rest"
    if spec.joints:
        assert np.allclose(d.qpos[: m.nq - 7], 0.0, atol=1e-4), "the box did not move the fixture's joints"


# --------------------------------------------------------------------------------------- gripper / bowl access


# The Panda of envs/assets/panda.xml, pointing down, around its TCP (the eef site): finger pair (closed) and hand
# box half sizes along the hand's (thin, closing) axes, and their z spans relative to the TCP.
FINGERS = dict(half_thin=0.01, half_closing=0.012, z=(-0.0146, 0.0334))
HAND = dict(half_thin=0.03, half_closing=0.10, z=(0.0334, 0.0934))
DESCENT = 0.10  # the expert comes down onto a handle from 0.10 above it


def _hits(m, d, lo_box, hi_box, skip=()):
    """Names of the colliding geoms whose AABB overlaps the world box."""
    out = []
    for g in range(m.ngeom):
        if g in skip or (m.geom_contype[g] == 0 and m.geom_conaffinity[g] == 0):
            continue
        lo, hi = _geom_aabb(m, d, g)
        if np.all(lo < hi_box - 1e-6) and np.all(hi > lo_box + 1e-6):
            out.append(mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, g))
    return out


@pytest.mark.parametrize("kind", CABINETS)
def test_cabinet_handle_access(kind):
    """With every drawer closed, the closed fingers at a handle site and the hand above them, swept over the
    expert's descent from 0.10 above, meet no cabinet geom (the drawer expert closes the fingers along the
    cabinet's y axis, so the hand is thin along x); the site lies between bar and drawer front."""
    spec = FIXTURES[kind]
    m = _scene([kind])
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    for js in spec.joints.values():
        s = d.site_xpos[_id(m, mujoco.mjtObj.mjOBJ_SITE, js.handle_site)]
        for part in (FINGERS, HAND):
            half = np.array([part["half_thin"], part["half_closing"], 0.0])
            lo = s - half + [0, 0, part["z"][0]]
            hi = s + half + [0, 0, part["z"][1] + DESCENT]
            assert not _hits(m, d, lo, hi), (js.handle_site, _hits(m, d, lo, hi))
        bar = _geom_aabb(m, d, _id(m, mujoco.mjtObj.mjOBJ_GEOM, f"{js.joint}_handle"))
        front = _geom_aabb(m, d, _id(m, mujoco.mjtObj.mjOBJ_GEOM, f"{js.joint}_front"))
        assert bar[1][0] < s[0] < front[0][0] and bar[0][2] < s[2] < bar[1][2]
        assert bar[0][1] + FINGERS["half_closing"] <= s[1] <= bar[1][1] - FINGERS["half_closing"]
        assert s[0] - FINGERS["half_thin"] - bar[1][0] >= 0.015, "the fingers drop in clear of the bar"


@pytest.mark.parametrize("kind", CABINETS)
@pytest.mark.parametrize("level", ["top", "bottom"])
def test_cabinet_bowl_access(kind, level):
    """A bowl (r 0.055, 0.045 tall) fits the drawer interior, and with the drawer pulled out 0.16 (the others
    closed) the vertical cylinder of radius 0.06 around the region centre, from the drawer floor up, meets no
    collision geom but the drawer's own floor; so does the hand (0.2 x 0.06) holding the bowl from the robot's
    side (TCP 0.05 toward -x of the bowl centre, closing along x) or from its -y side (closing along y)."""
    m = _scene([kind])
    d = mujoco.MjData(m)
    j = _id(m, mujoco.mjtObj.mjOBJ_JOINT, f"{level}_drawer")
    d.qpos[m.jnt_qposadr[j]] = -0.16
    mujoco.mj_forward(m, d)
    c, half = _region_world(m, d, kind, f"{level}_region")
    assert np.all(half[:2] >= 0.06) and 2 * half[2] >= 0.045
    floor = _id(m, mujoco.mjtObj.mjOBJ_GEOM, f"{level}_drawer_bottom")
    z_floor = c[2] - half[2]
    for g in range(m.ngeom):
        if g == floor or (m.geom_contype[g] == 0 and m.geom_conaffinity[g] == 0):
            continue
        lo, hi = _geom_aabb(m, d, g)
        if hi[2] <= z_floor + 1e-6:
            continue
        gap = np.linalg.norm(np.maximum(0.0, np.maximum(lo[:2] - c[:2], c[:2] - hi[:2])))
        assert gap >= 0.06 - 1e-6, (level, mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, g), gap)
    tcp_z = z_floor + 0.033 + 0.012  # the bowl grasp height above its bottom, plus the expert release lift
    for offset, half_xy in (((-0.05, 0.0), (HAND["half_closing"], HAND["half_thin"])),
                            ((0.0, -0.05), (HAND["half_thin"], HAND["half_closing"]))):
        tcp = np.array([c[0] + offset[0], c[1] + offset[1], tcp_z])
        lo = tcp - [*half_xy, 0.0] + [0, 0, HAND["z"][0]]
        hi = tcp + [*half_xy, 1.0]
        assert not _hits(m, d, lo, hi), (level, offset, _hits(m, d, lo, hi))


# ---------------------------------------------------------------------------------------------------- MJX


def test_mjx_put_model_all_fixtures():
    from mujoco import mjx

    m = _scene(KINDS, box_pos=(0.0, -1.0, 0.5))
    assert m.nbody == 1 + sum(1 + len(FIXTURES[k].joints) for k in KINDS) + 1
    mx = mjx.put_model(m, impl="jax")
    assert mx.ngeom == m.ngeom
