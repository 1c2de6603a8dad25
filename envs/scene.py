"""Builds one MJCF model per suite: the table, the Panda, every object the suite's tasks use,
the cameras and the contact sensors the success predicates read.

All of a suite's objects live in one model so that its 10 tasks can be mixed in one batch. A
task places the objects it uses (movable objects through their free joints, fixtures as mocap
bodies) and parks the rest behind the agentview camera, out of every view.

Collision classes (contype / conaffinity bits):

* static: the table and the fixture carcasses, ``1 / 4`` (they touch movable objects and, unless
  ``robot_static_collisions`` is off, the gripper; never each other);
* movable: objects, ``2 / 3``;
* articulated: the moving parts of fixtures (drawers, knob, door), ``8 / 6``. They touch objects
  and the gripper, but not static geometry or each other: a drawer runs on its joint, and the
  parent-child filter already keeps it off its own carcass;
* robot: the hand and finger boxes, ``4 / 2``. The arm links carry no collision geometry.

The table top collides as a plane (a hidden group-3 geom; the visible top is a box), and parked
objects rest on that plane too. Planes skip MJX-JAX's broad-phase cull, which ranks the candidate
pairs of each collision function by bounding-sphere distance and keeps ``max_geom_pairs`` of them:
a table-sized box would win that ranking against every object and push the gripper's contacts out.

Fixtures without joints are mocap bodies. Fixtures with articulated parts are anchored free
bodies (see ``ANCHOR_*``), because MJX-JAX moves a mocap body without its children.
"""

from __future__ import annotations

import dataclasses
import math
import os
import xml.etree.ElementTree as ET
from pathlib import Path

import mujoco
import numpy as np

from envs import objects as objects_lib
from envs.objspec import ObjectSpec

ASSETS = Path(__file__).resolve().parent / "assets"
PANDA_XML = ASSETS / "panda.xml"

TABLE_Z = 0.90                     # table top height
TABLE_HALF = (0.40, 0.60)          # table top half extents (x, y)
ROBOT_BASE = (-0.50, 0.0, TABLE_Z)  # panda_link0, behind the table as in LIBERO
HOME_QPOS = (0.0, -0.161, 0.0, -2.4446, 0.0, 2.2268, math.pi / 4)
GRIPPER_OPEN = 0.04                # per-finger joint value, fully open
AGENTVIEW_POS = (0.78, 0.0, TABLE_Z + 0.72)
AGENTVIEW_TARGET = (-0.08, 0.0, TABLE_Z)
AGENTVIEW_FOVY = 45.0
CAMERAS = ("agentview", "wrist")  # the scene's cameras, in the order env.render stacks their frames
PARK_X0 = 1.6                      # parked objects sit on the table plane behind the agentview camera

STATIC = (1, 4)
ANCHOR_MASS = 200.0
ANCHOR_DAMPING = 1e5
MOVABLE = (2, 3)
ARTICULATED = (8, 6)
ROBOT = (4, 2)

ROBOT_REQUIRED = {
    "body": ["panda_link0", "panda_hand", "panda_leftfinger", "panda_rightfinger"],
    "joint": [f"panda_joint{i}" for i in range(1, 8)] + ["panda_finger_joint1", "panda_finger_joint2"],
    "actuator": [f"actuator{i}" for i in range(1, 8)] + ["finger1", "finger2"],
    "site": ["eef"],
    "camera": ["wrist"],
}


class SceneError(ValueError):
    """A scene or robot file that cannot be used; the message names what is wrong."""


@dataclasses.dataclass(frozen=True)
class Instance:
    name: str            # e.g. "akita_black_bowl_1"
    spec: ObjectSpec


def instance_kind(name: str) -> str:
    """`akita_black_bowl_2` -> `akita_black_bowl`."""
    base, _, idx = name.rpartition("_")
    if not base or not idx.isdigit():
        raise SceneError(f"instance name {name!r} must look like KIND_N (e.g. plate_1)")
    return base


def _fmt(v) -> str:
    return " ".join(f"{float(x):.6g}" for x in v)


def _look_at_xyaxes(pos, target) -> str:
    f = np.asarray(target, float) - np.asarray(pos, float)
    f /= np.linalg.norm(f)
    r = np.cross(f, [0.0, 0.0, 1.0])
    r /= np.linalg.norm(r)
    u = np.cross(r, f)
    return _fmt(np.concatenate([r, u]))


def _prefix_names(elem: ET.Element, prefix: str, root_name: str) -> None:
    """Prefix every name (and every reference to a name) inside one object's body tree."""
    for node in elem.iter():
        for attr in ("name", "joint", "site", "body", "geom1", "geom2"):
            if attr in node.attrib:
                val = node.attrib[attr]
                node.attrib[attr] = root_name if (attr == "name" and node is elem) else f"{prefix}{val}"


def _set_class(body: ET.Element, cls: tuple[int, int], articulated_cls: tuple[int, int] | None) -> None:
    """Set contype/conaffinity on the collision geoms (groups 2 and 3) of a body tree.

    Geoms in a child body that carries a joint (a drawer, a knob) get ``articulated_cls``.
    """

    def visit(node: ET.Element, c: tuple[int, int]) -> None:
        for child in node:
            if child.tag == "geom":
                group = int(child.attrib.get("group", "0"))
                if group in (2, 3):
                    child.attrib["contype"], child.attrib["conaffinity"] = str(c[0]), str(c[1])
                elif child.attrib.get("contype", "1") != "0" or child.attrib.get("conaffinity", "1") != "0":
                    raise SceneError(
                        f"geom {child.attrib.get('name')!r}: visual geoms (group 0/1) must set "
                        "contype=\"0\" conaffinity=\"0\"")
            elif child.tag == "body":
                has_joint = any(g.tag in ("joint", "freejoint") for g in child)
                visit(child, articulated_cls if (has_joint and articulated_cls) else c)

    visit(body, cls)


def _load_object_body(spec: ObjectSpec) -> ET.Element:
    path = ASSETS / "objects" / spec.file
    root = ET.parse(path).getroot()
    wb = root.find("worldbody")
    bodies = [] if wb is None else wb.findall("body")
    if len(bodies) != 1 or bodies[0].attrib.get("name") != spec.kind:
        raise SceneError(f"{path}: expected one top-level <body name=\"{spec.kind}\"> in <worldbody>")
    return bodies[0]


def _load_robot(path: Path) -> tuple[ET.Element, ET.Element | None, list[ET.Element]]:
    if not path.exists():
        raise SceneError(f"robot_xml: no such file {str(path)!r}")
    try:
        m = mujoco.MjModel.from_xml_path(str(path))
    except Exception as e:  # noqa: BLE001 - report the compiler's message with the field
        raise SceneError(f"robot_xml {str(path)!r} does not compile: {e}") from e
    for kind, names in ROBOT_REQUIRED.items():
        objtype = getattr(mujoco.mjtObj, f"mjOBJ_{kind.upper()}")
        missing = [n for n in names if mujoco.mj_name2id(m, objtype, n) < 0]
        if missing:
            raise SceneError(f"robot_xml {str(path)!r}: missing {kind}(s) {missing}; a replacement robot "
                             "must use the names of envs/assets/panda.xml")
    root = ET.parse(path).getroot()
    body = root.find("worldbody").find("body")
    for g in body.iter("geom"):
        if g.attrib.get("contype") == "0" and g.attrib.get("conaffinity") == "0":
            continue  # visual only
        g.attrib["contype"], g.attrib["conaffinity"] = str(ROBOT[0]), str(ROBOT[1])
    return body, root.find("actuator"), [e for e in root if e.tag in ("tendon", "equality", "contact")]


@dataclasses.dataclass(frozen=True)
class Scene:
    """A compiled suite model plus the index tables env code needs (all numpy, static)."""

    suite: str
    xml: str
    model: mujoco.MjModel
    instances: tuple[Instance, ...]
    sensor_pairs: tuple[tuple[str, str], ...]   # (geom1, geom2) of each contact sensor, in order
    arm_qpos_adr: np.ndarray     # (7,)
    arm_dof_adr: np.ndarray      # (7,)
    arm_jnt_ids: np.ndarray      # (7,)
    finger_qpos_adr: np.ndarray  # (2,)
    free_qpos_adr: np.ndarray    # (nfree,): where each free joint's position starts in qpos (objects and anchored fixtures, joint order)
    arm_act: np.ndarray          # (7,)
    finger_act: np.ndarray       # (2,)
    eef_site: int
    hand_body: int

    def body(self, name: str) -> int:
        i = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_BODY, name)
        if i < 0:
            raise SceneError(f"suite {self.suite!r} has no body {name!r}")
        return i

    def site(self, name: str) -> int:
        i = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_SITE, name)
        if i < 0:
            raise SceneError(f"suite {self.suite!r} has no site {name!r}")
        return i

    def joint_qpos_adr(self, name: str) -> int:
        i = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_JOINT, name)
        if i < 0:
            raise SceneError(f"suite {self.suite!r} has no joint {name!r}")
        return int(self.model.jnt_qposadr[i])

    def sensor_index(self, geom1: str, geom2: str) -> int:
        return self.sensor_pairs.index((geom1, geom2))

    def instance(self, name: str) -> Instance:
        for inst in self.instances:
            if inst.name == name:
                return inst
        raise SceneError(f"suite {self.suite!r} has no object {name!r}")


def build_xml(suite: str, instance_names: list[str], sensor_pairs: list[tuple[str, str]], *,
              robot_xml: str | os.PathLike | None = None, robot_static_collisions: bool = True,
              timestep: float = 0.005, iterations: int = 5, ls_iterations: int = 8,
              offscreen: int = 256, max_geom_pairs: int = 64,
              max_contact_points: int = 96) -> tuple[str, tuple[Instance, ...]]:
    """The MJCF text of one suite's scene."""
    instances = tuple(Instance(n, objects_lib.get(instance_kind(n))) for n in instance_names)
    root = ET.Element("mujoco", model=f"cogvla-{suite}")
    ET.SubElement(root, "compiler", angle="radian", autolimits="true")
    ET.SubElement(root, "option", timestep=f"{timestep}", iterations=str(iterations),
                  ls_iterations=str(ls_iterations), integrator="implicitfast", cone="pyramidal")
    vis = ET.SubElement(root, "visual")
    ET.SubElement(vis, "headlight", ambient="0.35 0.35 0.35", diffuse="0.45 0.45 0.45", specular="0.1 0.1 0.1")
    ET.SubElement(vis, "global", offwidth=str(offscreen), offheight=str(offscreen))
    ET.SubElement(vis, "map", znear="0.01")
    # MJX-JAX: broad-phase cull to the closest pairs per collision function, and cap the contacts.
    custom = ET.SubElement(root, "custom")
    ET.SubElement(custom, "numeric", name="max_geom_pairs", data=str(max_geom_pairs))
    ET.SubElement(custom, "numeric", name="max_contact_points", data=str(max_contact_points))
    wb = ET.SubElement(root, "worldbody")
    ET.SubElement(wb, "light", name="top", pos=f"0 0 {TABLE_Z + 1.5}", dir="0 0 -1", directional="true",
                  diffuse="0.55 0.55 0.55")
    s_cls = (STATIC[0], STATIC[1] if robot_static_collisions else 0)
    ET.SubElement(wb, "geom", name="floor", type="plane", size="6 6 0.1", rgba="0.32 0.30 0.28 1",
                  group="1", contype="0", conaffinity="0")
    table = ET.SubElement(wb, "body", name="main_table", pos=f"0 0 {TABLE_Z}")
    ET.SubElement(table, "geom", name="main_table/top", type="plane", size="6 6 0.1", group="3",
                  rgba="0.78 0.72 0.62 0", contype=str(s_cls[0]), conaffinity=str(s_cls[1]),
                  friction="1 0.01 0.001")
    ET.SubElement(table, "geom", name="main_table/top_vis", type="box",
                  size=f"{TABLE_HALF[0]} {TABLE_HALF[1]} 0.025", pos="0 0 -0.025",
                  rgba="0.78 0.72 0.62 1", group="1", contype="0", conaffinity="0", mass="0")
    for sx in (-1, 1):
        for sy in (-1, 1):
            ET.SubElement(table, "geom", name=f"main_table/leg{sx}{sy}", type="box", size="0.025 0.025 0.43",
                          pos=f"{sx * (TABLE_HALF[0] - 0.05)} {sy * (TABLE_HALF[1] - 0.05)} -0.48",
                          rgba="0.45 0.40 0.34 1", group="1", contype="0", conaffinity="0", mass="0")
    ET.SubElement(wb, "camera", name="agentview", mode="fixed", pos=_fmt(AGENTVIEW_POS),
                  xyaxes=_look_at_xyaxes(AGENTVIEW_POS, AGENTVIEW_TARGET), fovy=f"{AGENTVIEW_FOVY}")

    robot_path = Path(robot_xml) if robot_xml is not None else PANDA_XML
    robot_body, robot_act, robot_extra = _load_robot(robot_path)
    robot_body.attrib["pos"] = _fmt(ROBOT_BASE)
    # A replacement robot must not bring its own mount pose quirks into the table frame.
    robot_body.attrib.pop("quat", None)
    ET.SubElement(wb, "geom", name="robot_mount", type="box", size="0.11 0.11 0.45",
                  pos=_fmt((ROBOT_BASE[0], 0.0, TABLE_Z - 0.45)), rgba="0.2 0.2 0.22 1",
                  group="1", contype="0", conaffinity="0", mass="0")
    wb.append(robot_body)

    for k, inst in enumerate(instances):
        body = _load_object_body(inst.spec)
        body.attrib["name"] = inst.name
        _prefix_names(body, inst.name + "/", inst.name)
        body.attrib["pos"] = _fmt(park_position(k))
        if inst.spec.fixture and not inst.spec.joints:
            body.attrib["mocap"] = "true"
            _set_class(body, s_cls, ARTICULATED)
        elif inst.spec.fixture:
            # MJX-JAX places a mocap body but not its children, so an articulated fixture is an
            # "anchored" free body instead: heavy, gravity-compensated and damped so hard that the
            # robot moves it by well under a millimetre per second.
            body.attrib["gravcomp"] = "1"
            body.insert(0, ET.Element("inertial", pos="0 0 0.1", mass=str(ANCHOR_MASS),
                                      diaginertia=_fmt([ANCHOR_MASS / 10] * 3)))
            body.insert(0, ET.Element("joint", name=f"{inst.name}/anchor", type="free",
                                      damping=str(ANCHOR_DAMPING)))
            _set_class(body, s_cls, ARTICULATED)
        else:
            body.insert(0, ET.Element("freejoint", name=f"{inst.name}/free"))
            _set_class(body, MOVABLE, MOVABLE)
        wb.append(body)

    for e in robot_extra:
        root.append(e)
    if robot_act is not None:
        root.append(robot_act)
    if sensor_pairs:
        sens = ET.SubElement(root, "sensor")
        for i, (g1, g2) in enumerate(sensor_pairs):
            ET.SubElement(sens, "contact", name=f"touch{i}", geom1=g1, geom2=g2, data="found", num="1")
    ET.indent(root)
    return ET.tostring(root, encoding="unicode"), instances


def park_position(k: int) -> tuple[float, float, float]:
    """Where object number k waits when its task does not use it: on the table plane, behind the
    agentview camera, 0.45 m apart."""
    return (PARK_X0 + 0.45 * (k % 6), -1.2 + 0.45 * (k // 6), TABLE_Z)


def build_scene(suite: str, instance_names: list[str], sensor_pairs: list[tuple[str, str]], **kw) -> Scene:
    xml, instances = build_xml(suite, instance_names, sensor_pairs, **kw)
    try:
        model = mujoco.MjModel.from_xml_string(xml)
    except Exception as e:  # noqa: BLE001
        raise SceneError(f"suite {suite!r}: the composed scene does not compile: {e}") from e

    def ids(objtype, names):
        return np.array([mujoco.mj_name2id(model, objtype, n) for n in names], np.int32)

    arm_j = ids(mujoco.mjtObj.mjOBJ_JOINT, ROBOT_REQUIRED["joint"][:7])
    fin_j = ids(mujoco.mjtObj.mjOBJ_JOINT, ROBOT_REQUIRED["joint"][7:])
    return Scene(
        suite=suite, xml=xml, model=model, instances=instances, sensor_pairs=tuple(sensor_pairs),
        arm_qpos_adr=model.jnt_qposadr[arm_j].astype(np.int32),
        arm_dof_adr=model.jnt_dofadr[arm_j].astype(np.int32),
        arm_jnt_ids=arm_j,
        finger_qpos_adr=model.jnt_qposadr[fin_j].astype(np.int32),
        free_qpos_adr=model.jnt_qposadr[model.jnt_type == mujoco.mjtJoint.mjJNT_FREE].astype(np.int32),
        arm_act=ids(mujoco.mjtObj.mjOBJ_ACTUATOR, ROBOT_REQUIRED["actuator"][:7]),
        finger_act=ids(mujoco.mjtObj.mjOBJ_ACTUATOR, ROBOT_REQUIRED["actuator"][7:]),
        eef_site=int(mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, "eef")),
        hand_body=int(mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "panda_hand")),
    )



def broadphase_ranks(model: mujoco.MjModel, data: mujoco.MjData,
                     geoms) -> list[tuple[int, int, int, float, int]]:
    """Where the candidate pairs of ``geoms`` rank in MJX-JAX's broad-phase cull at ``data``'s pose.

    MJX-JAX groups candidate pairs by collision function and, when a group has more than
    ``max_geom_pairs`` pairs, collides only that many, ranked by bounding-sphere distance (centre
    distance minus the two ``geom_rbound``). Returns (geom, other geom, rank, sphere distance,
    max_geom_pairs) for every pair of a geom in ``geoms`` in a culled group; a rank >=
    max_geom_pairs means the pair is skipped. Uses MJX's private ``_geom_groups``, ``_numeric``
    and ``_GEOM_NO_BROADPHASE``, pinned with mujoco-mjx.
    """
    from mujoco.mjx._src import collision_driver as cd  # noqa: PLC0415

    k = cd._numeric(model, "max_geom_pairs")
    geoms = set(int(g) for g in geoms)
    out = []
    for key, pairs in cd._geom_groups(model).items():
        if k < 0 or len(pairs) <= k or set(key.types) & cd._GEOM_NO_BROADPHASE:
            continue
        p = np.asarray(pairs)[:, :2]
        dist = (np.linalg.norm(data.geom_xpos[p[:, 0]] - data.geom_xpos[p[:, 1]], axis=1)
                - model.geom_rbound[p[:, 0]] - model.geom_rbound[p[:, 1]])
        rank = np.empty(len(p), np.int64)
        rank[np.argsort(dist, kind="stable")] = np.arange(len(p))
        for (a, b), r, gap in zip(p, rank, dist):
            for g, other in ((a, b), (b, a)):
                if g in geoms:
                    out.append((int(g), int(other), int(r), float(gap), k))
    return out
