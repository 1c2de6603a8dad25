"""Typed metadata for the MJCF objects and fixtures under ``envs/assets/objects``.

Conventions every object file follows (the scene builder and the tests rely on them):

* One file per kind, ``<mujoco model="KIND"><worldbody><body name="KIND">...``. The body
  carries no joint: the scene builder adds a free joint to movable objects and makes fixtures
  mocap bodies, so a layout can place either per episode.
* The body origin is the bottom centre of the object; +z is up; a fixture's front (drawers,
  door, knob) faces -x, toward the robot when the fixture is placed with yaw 0.
* Geom groups: 1 = visual only (``contype="0" conaffinity="0" mass="0"``), 2 = collision and
  visible, 3 = collision and hidden. The scene builder sets contype/conaffinity of groups 2/3.
  Collision geoms are boxes, spheres or capsules only (MJX-JAX has no cylinder-box collision).
* Names inside a file are local; the scene builder prefixes them with the instance name.
"""

from __future__ import annotations

import dataclasses

Vec3 = tuple[float, float, float]


@dataclasses.dataclass(frozen=True)
class Grasp:
    """A top-down grasp, in the object frame.

    pos: where the tool centre point (between the finger pads) goes at the grasp.
    yaw: angle about +z of the finger-closing axis (0 = the fingers close along x).
    width: distance between the finger pads once they touch the object (m).
    """

    pos: Vec3
    yaw: float
    width: float


@dataclasses.dataclass(frozen=True)
class Region:
    """An axis-aligned box in the object frame (LIBERO's region sites).

    For On(a, region) the box's top face is the supporting surface; for In(a, region) the box
    is the containing volume. ``contact_geoms`` are this object's local geom names that count
    as touching the region. ``body`` is the local body the box is fixed to ("" = the object's
    root body); a drawer's interior region moves with the drawer.
    """

    pos: Vec3
    half_size: Vec3
    contact_geoms: tuple[str, ...]
    body: str = ""


@dataclasses.dataclass(frozen=True)
class JointSpec:
    """An articulated part of a fixture.

    joint: local joint name. kind: "drawer" (slide, open is negative qpos), "door" (hinge, open is
    negative qpos) or "knob" (hinge, on is positive qpos). handle_site: local site the expert
    engages (drawer handle gap, door edge, knob fin tip). qpos0: the resting closed/off value.
    """

    joint: str
    kind: str
    handle_site: str
    qpos0: float = 0.0


@dataclasses.dataclass(frozen=True)
class ObjectSpec:
    """One object or fixture kind.

    half_extents: (hx, hy, height) of the collision AABB in the object frame, x in [-hx, hx],
    y in [-hy, hy], z in [0, height]. contact_geoms: local geom names that touch a support when
    the object rests on it (used by On/In). grasp: None for fixtures.
    """

    kind: str
    file: str
    fixture: bool
    half_extents: Vec3
    contact_geoms: tuple[str, ...]
    rgba: tuple[float, float, float, float]
    grasp: Grasp | None = None
    regions: dict[str, Region] = dataclasses.field(default_factory=dict)
    joints: dict[str, JointSpec] = dataclasses.field(default_factory=dict)
    mass: float = 0.0
