"""Fast checks of the movable object assets (envs/assets/objects/*.xml) against envs.objects_items.

C MuJoCo + numpy only, except one MJX put_model on a scene holding every item at once (proves no
collision pair the JAX backend lacks)."""

from __future__ import annotations

import functools
import math
import pathlib
import xml.etree.ElementTree as ET

import mujoco
import numpy as np
import pytest

from envs.objects_items import ITEMS

ASSETS = pathlib.Path(__file__).resolve().parents[1] / "envs" / "assets" / "objects"
KINDS = sorted(ITEMS)
COLLISION_GROUPS = (2, 3)
ALLOWED_COLLISION_TYPES = {int(mujoco.mjtGeom.mjGEOM_BOX), int(mujoco.mjtGeom.mjGEOM_SPHERE), int(mujoco.mjtGeom.mjGEOM_CAPSULE)}


@functools.lru_cache(maxsize=None)
def _model(kind: str) -> mujoco.MjModel:
    return mujoco.MjModel.from_xml_path(str(ASSETS / ITEMS[kind].file))


def _collision_ids(m: mujoco.MjModel) -> list[int]:
    return [i for i in range(m.ngeom) if m.geom_group[i] in COLLISION_GROUPS]


def _geom_name(m: mujoco.MjModel, i: int) -> str:
    return mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, i)


def _rot(m: mujoco.MjModel, i: int) -> np.ndarray:
    mat = np.zeros(9)
    mujoco.mju_quat2Mat(mat, m.geom_quat[i])
    return mat.reshape(3, 3)


def _aabb(m: mujoco.MjModel) -> tuple[np.ndarray, np.ndarray]:
    """Collision AABB in the body frame from geom_size/pos/quat."""
    lo, hi = np.full(3, np.inf), np.full(3, -np.inf)
    for i in _collision_ids(m):
        p, s, R = m.geom_pos[i], m.geom_size[i], _rot(m, i)
        t = m.geom_type[i]
        if t == mujoco.mjtGeom.mjGEOM_BOX:
            e = np.abs(R) @ s[:3]
        elif t == mujoco.mjtGeom.mjGEOM_SPHERE:
            e = np.full(3, s[0])
        else:  # capsule: segment along local z, half length s[1], radius s[0]
            e = np.abs(R[:, 2]) * s[1] + s[0]
        lo, hi = np.minimum(lo, p - e), np.maximum(hi, p + e)
    return lo, hi


def _inside(m: mujoco.MjModel, pts: np.ndarray, tol: float = 1e-9) -> np.ndarray:
    """Which points (N, 3), body frame, lie inside any collision geom."""
    inside = np.zeros(len(pts), bool)
    for i in _collision_ids(m):
        local = (pts - m.geom_pos[i]) @ _rot(m, i)  # rows: R^T (p - c)
        s, t = m.geom_size[i], m.geom_type[i]
        if t == mujoco.mjtGeom.mjGEOM_BOX:
            inside |= np.all(np.abs(local) <= s[:3] + tol, axis=1)
        elif t == mujoco.mjtGeom.mjGEOM_SPHERE:
            inside |= np.linalg.norm(local, axis=1) <= s[0] + tol
        else:
            z = np.clip(local[:, 2], -s[1], s[1])
            inside |= np.linalg.norm(local - np.stack([0 * z, 0 * z, z], 1), axis=1) <= s[0] + tol
    return inside


def _object_element(kind: str, prefix: str = "", pos=(0.0, 0.0, 0.0)) -> ET.Element:
    """The kind's body with a free joint, collision geoms contype=2 conaffinity=3, names prefixed."""
    body = ET.parse(ASSETS / ITEMS[kind].file).getroot().find("worldbody/body")
    body.set("name", prefix + body.get("name"))
    body.set("pos", " ".join(f"{v:.6g}" for v in pos))
    for g in body.iter("geom"):
        g.set("name", prefix + g.get("name"))
        if int(g.get("group", "0")) in COLLISION_GROUPS:
            g.set("contype", "2")
            g.set("conaffinity", "3")
    body.insert(0, ET.Element("freejoint", {"name": prefix + "free"}))
    return body


def _scene(bodies: list[ET.Element], floor_half: float = 1.0) -> str:
    return (
        '<mujoco model="scene"><option timestep="0.005" iterations="5" ls_iterations="8"/><worldbody>'
        f'<geom name="floor" type="box" size="{floor_half} {floor_half} 0.05" pos="0 0 -0.05" contype="1" '
        'conaffinity="0" friction="1 0.005 0.0001"/>'
        + "".join(ET.tostring(b, encoding="unicode") for b in bodies)
        + "</worldbody></mujoco>"
    )


def test_items_are_movable_and_filed():
    assert len(KINDS) == 21
    for kind, spec in ITEMS.items():
        assert spec.kind == kind and spec.file == f"{kind}.xml" and not spec.fixture
        assert (ASSETS / spec.file).is_file(), spec.file


@pytest.mark.parametrize("kind", KINDS)
def test_file_structure(kind):
    spec, m = ITEMS[kind], _model(kind)
    assert m.nbody == 2 and mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, 1) == kind
    assert m.njnt == 0 and m.nmesh == 0 and m.ntex == 0 and m.nmat == 0
    names = {_geom_name(m, i) for i in range(m.ngeom)}
    assert len(names) == m.ngeom and None not in names
    col = _collision_ids(m)
    col_names = {_geom_name(m, i) for i in col}
    assert 1 <= len(col) <= 10
    assert set(spec.contact_geoms) <= col_names
    for region in spec.regions.values():
        assert set(region.contact_geoms) <= col_names and region.body == ""
    for i in range(m.ngeom):
        assert m.geom_group[i] in (1, 2, 3), _geom_name(m, i)
        if m.geom_group[i] == 1:
            assert m.geom_contype[i] == 0 and m.geom_conaffinity[i] == 0
            assert ET.parse(ASSETS / spec.file).getroot().find(f".//geom[@name='{_geom_name(m, i)}']").get("mass") == "0"
        else:
            assert int(m.geom_type[i]) in ALLOWED_COLLISION_TYPES, _geom_name(m, i)
    assert 0.03 <= spec.mass <= 0.5
    assert m.body_subtreemass[1] == pytest.approx(spec.mass, abs=1e-6)
    assert len(spec.rgba) == 4 and all(0 <= c <= 1 for c in spec.rgba)


@pytest.mark.parametrize("kind", KINDS)
def test_half_extents_and_grasp(kind):
    spec, m = ITEMS[kind], _model(kind)
    lo, hi = _aabb(m)
    hx, hy, h = spec.half_extents
    assert abs(lo[2]) < 1e-6, "origin must be at the bottom"
    np.testing.assert_allclose([max(-lo[0], hi[0]), max(-lo[1], hi[1]), hi[2]], [hx, hy, h], atol=2e-3)
    g = spec.grasp
    assert g is not None and 0 < g.width <= 0.065
    p = np.asarray(g.pos)
    assert np.all(np.abs(p[:2]) <= np.array([hx, hy]) + 1e-6) and 0 <= p[2] <= h + 1e-6
    # Extent of the collision geometry along the closing axis through grasp.pos: the contiguous run
    # of the sampled line that contains grasp.pos.
    d = np.array([math.cos(g.yaw), math.sin(g.yaw), 0.0])
    step = 1e-4
    ts = np.arange(-0.2, 0.2 + step / 2, step)
    inside = _inside(m, p + ts[:, None] * d)
    c = len(ts) // 2
    assert inside[c], "grasp.pos must be inside the collision geometry"
    a = c
    while a > 0 and inside[a - 1]:
        a -= 1
    b = c
    while b < len(ts) - 1 and inside[b + 1]:
        b += 1
    assert 0 < a and b < len(ts) - 1
    assert ts[b] - ts[a] == pytest.approx(g.width, abs=3e-3)


@pytest.mark.parametrize("kind", KINDS)
def test_drop_rests_upright(kind):
    m = mujoco.MjModel.from_xml_string(_scene([_object_element(kind, pos=(0, 0, 0.01))]))
    d = mujoco.MjData(m)
    mujoco.mj_step(m, d, nstep=400)
    bid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, kind)
    assert d.xmat[bid][8] > 0.99, "tipped over"
    assert np.linalg.norm(d.qvel[:6]) < 1e-2, "not at rest"
    assert abs(d.xpos[bid][2]) < 3e-3
    assert np.linalg.norm(d.xpos[bid][:2]) < 5e-3, "slid sideways"


def test_mjx_put_model_all_items():
    from mujoco import mjx

    bodies = [_object_element(k, prefix=f"{k}/", pos=(0.45 * (i % 5) - 0.9, 0.45 * (i // 5) - 0.9, 0.005))
              for i, k in enumerate(KINDS)]
    m = mujoco.MjModel.from_xml_string(_scene(bodies, floor_half=1.2))
    assert m.nbody == len(KINDS) + 1
    mx = mjx.put_model(m, impl="jax")
    assert mx.nbody == m.nbody
