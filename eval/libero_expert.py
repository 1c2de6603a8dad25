"""Our scripted experts, run in real LIBERO (issue 23, part 3).

The task programs of ``envs.tasks`` (pick_place, push, open, close, turn_on, close_door) and the
phase machine of ``envs.experts.expert_step`` are reused unchanged. What differs is where they
read the world from. Here that is LIBERO's live robosuite sim, and the action goes to robosuite's
OSC_POSE controller, whose 7-D delta action has the same scale as ours: 0.05 m and 0.5 rad per
unit, gripper -1 open and +1 close.

The phase machine addresses bodies by index into ``xpos``/``xmat``, and it assumes our object
convention: origin at the bottom centre, +z up, sizes from ``envs.objects``. LIBERO's meshes
follow none of that, so ``LiberoExpert`` builds a small *virtual* view each step:

* body 0 is the world (the "no fixture" root); then, per primitive, the object, the target and
  the target's fixture, each at the bottom centre of its collision geoms' box, in an upright
  frame that turns with the body's yaw;
* sizes come from those boxes, measured in LIBERO's scene at the episode's start (the grasp point
  of our object's spec is scaled to them);
* region targets are LIBERO's region sites (``basket_1_contain_region``: its floor for an
  ``In``, its top face otherwise);
* heights are shifted so that the scene's support surface (the table, or the floor of the object
  suite) lies at our ``TABLE_Z``, because the programs clear it by fixed heights;
* the commanded pose is the measured one: OSC_POSE's deltas are relative to where the hand is.

The joint primitives act on LIBERO's own joints and geoms, which are not ours (a drawer's handle
is a bar on two posts, the stove's knob a fin on a disc), so they run here, in NumPy, each a short
phase list of its own (``_JointPrim``), and hand the arm back to the phase machine when they end:
the knob's ``turn_on`` and the microwave's ``close_door`` sweep a hinge (``_Sweeper``), a drawer's
``close`` pushes its handle (``_Slider``). The push runs here too (``_Pusher``): the machine's push
from behind the object meets LIBERO's cabinet behind goal 5's plate, so the fingers push the plate's
front rim from inside. A drawer's ``open`` grasps the handle bar from the front, the hand leaning
72 degrees towards the cabinet, and pulls (``_Puller``). A mug placed into a fixture's side opening
(long 9's microwave, 14 cm high inside) goes in ahead of the hand, held by its handle
(``_HandlePlace``). ``LiberoExpert`` raises ``NotImplementedError`` for a program with a primitive
none of these implements.
"""

from __future__ import annotations

import dataclasses
import functools

import numpy as np

from envs import experts as X
from envs import tasks as tasks_lib
from envs.objects import get as get_spec
from envs.scene import TABLE_Z, instance_kind

# our instance names that LIBERO's BDDL files spell differently (docs/fidelity.md, Tasks)
LIBERO_NAMES = {
    "cookie_box_1": "cookies_1",
    "ramekin_1": "glazed_rim_porcelain_ramekin_1",
    "white_mug_1": "porcelain_mug_1",
    "yellow_white_mug_1": "white_yellow_mug_1",
    "red_mug_1": "red_coffee_mug_1",
    "book_1": "black_book_1",
    "frypan_1": "chefmate_8_frypan_1",
}
# primitives the jitted phase machine runs; those run here, on LIBERO's joints; all of them. The
# push reads its table like the machine's primitives but runs here too (_Pusher)
MACHINE = ("pick_place", "push")
JOINT_PRIMS = ("turn_on", "close_door", "close", "open")
SUPPORTED = MACHINE + JOINT_PRIMS
HOST_PRIMS = JOINT_PRIMS + ("push",)


@dataclasses.dataclass(frozen=True)
class Sweep:
    """How the hand turns one kind of LIBERO hinge (about the world's z axis) the way its goal wants.

    ``joint``: the suffix of LIBERO's joint on the fixture (``flat_stove_1`` + ``_button``);
    ``until``: the sweep ends once the joint's angle is above this (it turns the angle up);
    ``radius``: where the hand pushes, as a fraction of the moving body's reach from the axis;
    ``height``: as a fraction of the moving body's height; ``clear``: how far behind the push
    point the hand comes down, with its closing axis along the radius and, where ``across`` is
    given, across it (the hand is 21 cm long across its fingers, 6.4 cm thick)."""

    joint: str
    until: float
    radius: float
    height: float
    clear: float
    across: float | None = None


# our fixture joint -> its sweep. LIBERO's stove is on from 0.5 rad (default_turnon_ranges), its
# microwave shut above -0.005 (default_close_ranges)
SWEEPS = {
    "knob": Sweep("button", until=0.6, radius=0.85, height=0.6, clear=0.04, across=0.055),
    "door": Sweep("microjoint", until=-0.003, radius=0.7, height=0.6, clear=0.06),
}
# the supports LIBERO's scenes stand on: our main_table is whichever one the scene has
TABLES = ("main_table", "kitchen_table", "living_room_table", "study_table", "floor")
# OSC_POSE moves the hand a fraction of the commanded delta per control step (our servos all of
# it): the arm and wrist actions are scaled by this, then clipped to [-1, 1]
GAIN = 2.0
# pick_place's close phase and its wait (envs.experts: pp_wait); the fingers still close while their
# distance shrinks by more than this a step (m)
CLOSE_PHASE, CLOSE_WAIT, CLOSING_EPS = 2, 8, 0.001
# a round object whose axis leans further than this from upright gets its rim grasp moved (_Rim)
TIP_ANGLE = np.radians(20.0)
# m: the room the hand needs beside a rim grasp's footprint before the grasp moves (_clear_rim_turn)
RIM_ROOM = 0.01
# the hand's footprint about the grasp point: half its length along the closing axis, half its
# thickness across it (docs/fidelity.md: 21 cm by 6.4 cm)
HAND_HALF_LENGTH, HAND_HALF_THICKNESS = 0.105, 0.032
# LIBERO's mugs: the kinds whose wall is grasped where the fingers (about 8 cm open) cannot span them
# (LiberoExpert._mug_wall), how far below the rim, and the widest ring the fingers span
MUGS = ("white_mug", "yellow_white_mug", "red_mug")
MUG_DEPTH, MUG_SPAN = 0.022, 0.075
# pick_place's carry (envs.experts: lift, over, down to the place), during which the carry height is
# raised over the objects already near the place (LiberoExpert._raise_carry), and how far over them (m)
CARRY_PHASES, CARRY_ROOM, CARRY_NEAR = (3, 5), 0.03, 0.15
# a pick's approach is held while the hand is farther than this from above the grasp (m), for up to
# this many steps in all (the phase machine's own limit is X.PHASE_TIMEOUT)
APPROACH_TOL, APPROACH_STEPS = 0.02, 120
# the arm's last joint, which turns the hand's yaw while it points down, and the room a turn leaves it (rad)
WRIST_JOINT, WRIST_ROOM = "robot0_joint7", 0.15
# virtual bodies per primitive: the object, the target, the target's fixture
OBJ, TGT, ROOT = 0, 1, 2
PER_PRIM = 3


class LiberoExpertError(ValueError):
    """A task's program names something LIBERO's scene does not have."""


def libero_name(ours: str) -> str:
    return LIBERO_NAMES.get(ours, ours)


def unmapped(program) -> list[str]:
    """The primitives of a task's program (``envs.tasks.Step``s) this expert does not implement, sorted."""
    return sorted({st.kind for st in program} - set(SUPPORTED))


def _yaw_frame(R: np.ndarray) -> np.ndarray:
    """The upright frame that shares R's heading: R's x axis (or, for a body lying on its side,
    its y axis) projected onto the horizontal plane."""
    for col in (R[:, 0], R[:, 1]):
        h = np.array([col[0], col[1], 0.0])
        if np.linalg.norm(h) > 0.3:
            break
    psi = np.arctan2(h[1], h[0])
    c, s = np.cos(psi), np.sin(psi)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


# the 8 corners of a unit box, to scale by a geom's half sizes
_CORNERS = np.array([[i, j, k] for i in (-1, 1) for j in (-1, 1) for k in (-1, 1)], float)


def _subtree(m, root: int) -> list[int]:
    out = [root]
    for b in range(root + 1, m.nbody):
        p = b
        while p > 0 and p != root:
            p = int(m.body_parentid[p])
        if p == root:
            out.append(b)
    return out


def colliding_geoms(m, body: int) -> list[int]:
    """The geoms of the body and its subtree that collide (visual-only geoms left out)."""
    return [g for b in _subtree(m, body) for g in range(int(m.body_geomadr[b]), int(m.body_geomadr[b] + m.body_geomnum[b]))
            if not (m.geom_contype[g] == 0 and m.geom_conaffinity[g] == 0)]


def geom_corners(m, d, g: int) -> np.ndarray:
    """(8, 3): the world corners of geom g's bounding box."""
    c, h = m.geom_aabb[g, :3], m.geom_aabb[g, 3:]
    return np.asarray(d.geom_xpos[g]) + (c + _CORNERS * h) @ np.asarray(d.geom_xmat[g]).reshape(3, 3).T


def collision_box(m, d, body: int, frame: np.ndarray | None = None):
    """(lo, hi, frame): the box of the body's colliding geoms (its subtree's), in ``frame`` (3x3,
    default the body's upright yaw frame) about the body's origin."""
    R = np.asarray(d.xmat[body]).reshape(3, 3)
    frame = _yaw_frame(R) if frame is None else frame
    o = np.asarray(d.xpos[body])
    pts = [geom_corners(m, d, g) for g in colliding_geoms(m, body)]
    if not pts:
        raise LiberoExpertError(f"body {body} has no colliding geoms")
    local = (np.concatenate(pts) - o) @ frame
    return local.min(0), local.max(0), frame


class _Part:
    """A virtual body: a LIBERO body's collision box, with the origin at its bottom centre.

    ``round_``: a round object (a bowl, a plate): its frame is the world's, not its mesh's heading,
    which is arbitrary. Our layouts stand round objects at yaw 0, so that a rim grasp on the frame's
    -x side is the side that faces the robot; the same grasp here then takes the same side."""

    def __init__(self, m, d, body: int, round_: bool = False):
        self.body, self.round = body, round_
        lo, hi, _ = collision_box(m, d, body, self._frame(d))
        self.centre = np.array([(lo[0] + hi[0]) / 2, (lo[1] + hi[1]) / 2, lo[2]])   # in the frame
        self.half = np.array([(hi[0] - lo[0]) / 2, (hi[1] - lo[1]) / 2, hi[2] - lo[2]])

    def _frame(self, d):
        return np.eye(3) if self.round else _yaw_frame(np.asarray(d.xmat[self.body]).reshape(3, 3))

    def pose(self, d):
        F = self._frame(d)
        return np.asarray(d.xpos[self.body]) + F @ self.centre, F


def _is_round(spec) -> bool:
    """A round footprint (our spec's box is square) with a grasp off its centre: a rim grasp."""
    hx, hy, _ = spec.half_extents
    return spec.grasp is not None and abs(hx - hy) < 1e-6 and np.hypot(*spec.grasp.pos[:2]) > 1e-6


def scaled_grasp(spec, st, half) -> tuple[tuple[float, float, float], float]:
    """(grasp point, grasp yaw) in the object's frame: our spec's top-down grasp for step ``st``,
    scaled to LIBERO's box of the object (``half``: half x, half y, height), and turned by 90 degrees
    where the two boxes' long sides disagree."""
    hx, hy, h = spec.half_extents
    gx, gy, gz = spec.grasp.pos
    yaw = spec.grasp.yaw + st.grasp_turn
    Hx, Hy, H = half
    if (hx > hy * 1.1 and Hy > Hx * 1.1) or (hy > hx * 1.1 and Hx > Hy * 1.1):
        gx, gy, hx, hy, yaw = -gy, gx, hy, hx, yaw + np.pi / 2
    c, s = np.cos(st.grasp_turn), np.sin(st.grasp_turn)
    gx, gy = gx * Hx / hx, gy * Hy / hy
    gz = max(gz * H / h, H - X.HAND_CLEARANCE)
    gx, gy = c * gx - s * gy, s * gx + c * gy
    return (gx, gy, gz), yaw


# how far inside a basket's walls the held object's footprint stays (the fingers and the placing
# error take the rest)
FIT_MARGIN = 0.008


def fit_offset(offset, obj_half, obj_frame, region_half, region_frame, margin: float = FIT_MARGIN) -> np.ndarray:
    """A place offset (world xy, from a region's centre) pulled in so that the object's footprint
    (``obj_half`` in its yaw frame) stays ``margin`` inside the region's (``region_half`` in its
    frame), axis by axis: our programs put two objects 4-5 cm either side of a basket's centre, and
    LIBERO's basket is 12 cm across inside, where a 6 cm can so placed meets the wall and tips the
    basket over (long 7, state 0)."""
    foot = np.abs(np.asarray(obj_frame)[:2, :2]) @ np.asarray(obj_half, float)
    room = np.abs(np.asarray(region_frame)[:2, :2]) @ np.asarray(region_half, float)
    lim = np.maximum(room - foot - margin, 0.0)
    return np.clip(np.asarray(offset, float), -lim, lim)


@dataclasses.dataclass(frozen=True)
class Mug:
    """A LIBERO mug, measured where it stands: ``mid`` the ring's centre (world xy), ``radius`` the
    wall's, ``handle`` the corners (8, 3) of each geom above the base that is not the wall."""

    mid: np.ndarray
    radius: float
    handle: list


def mug_geometry(m, d, obj: "_Part") -> Mug | None:
    """The wall is the ring of geoms that stand most of the mug's height (at least 6); the handle,
    the rest that start above a fifth of it. None for a body without such a ring."""
    pos, _ = obj.pose(d)
    H = float(obj.half[2])
    ring, rest = [], []
    for g in colliding_geoms(m, obj.body):
        c = geom_corners(m, d, g)
        (ring if c[:, 2].max() - c[:, 2].min() > 0.6 * H else rest).append(c)
    if len(ring) < 6:
        return None
    centres = np.array([c.mean(0)[:2] for c in ring])
    mid = centres.mean(0)
    radius = float(np.mean(np.linalg.norm(centres - mid, axis=1)))
    return Mug(mid, radius, [c for c in rest if c[:, 2].min() > pos[2] + 0.2 * H])


@dataclasses.dataclass(frozen=True)
class Cavity:
    """The room inside a fixture with one open side (LIBERO's microwave), about a point inside it:
    ``u`` the horizontal unit direction into it through the opening; ``mouth`` the opening's plane
    (its distance along ``u`` from the world's origin); ``centre`` a world point midway between the
    side walls' inner faces (any height); ``floor`` and ``ceiling`` heights; ``back`` the back wall's
    inner face along ``u``."""

    u: np.ndarray
    mouth: float
    centre: np.ndarray
    floor: float
    ceiling: float
    back: float


def cavity(m, d, body: int, inside) -> Cavity:
    """Read off the fixture body's own colliding geoms (not its subtree's: a door is a child body) in
    its yaw frame: the walls are the geoms that span ``inside`` in height and across, each wholly to
    one side of it; the open side is the one of the four with no wall. Raises if not exactly one is
    open or the floor or ceiling is missing."""
    F = _yaw_frame(np.asarray(d.xmat[body]).reshape(3, 3))
    p = np.asarray(inside, float)
    boxes = []
    for g in range(int(m.body_geomadr[body]), int(m.body_geomadr[body] + m.body_geomnum[body])):
        if m.geom_contype[g] == 0 and m.geom_conaffinity[g] == 0:
            continue
        c = (geom_corners(m, d, g) - p) @ F
        boxes.append((c.min(0), c.max(0)))
    sides = {}        # (axis, sign) -> the inner face's distance from ``inside``
    for axis in (0, 1):
        other = 1 - axis
        for lo, hi in boxes:
            if not (lo[2] < 0 < hi[2] and lo[other] < 0 < hi[other]):
                continue
            for sign, face in ((1, lo[axis]), (-1, -hi[axis])):
                if face > 0:
                    sides[(axis, sign)] = min(sides.get((axis, sign), np.inf), face)
    open_ = [(a, s) for a in (0, 1) for s in (1, -1) if (a, s) not in sides]
    if len(open_) != 1:
        raise LiberoExpertError(f"body {body}: {len(open_)} open sides about {p.round(3).tolist()}, not one")
    axis, sign = open_[0]
    u = -sign * F[:, axis]
    other = 1 - axis
    lat = 0.5 * (sides[(other, 1)] - sides[(other, -1)])
    below = [hi[2] for lo, hi in boxes if hi[2] < 0 and lo[0] < 0 < hi[0] and lo[1] < 0 < hi[1]]
    above = [lo[2] for lo, hi in boxes if lo[2] > 0 and lo[0] < 0 < hi[0] and lo[1] < 0 < hi[1]]
    if not below or not above:
        raise LiberoExpertError(f"body {body}: no {'floor' if not below else 'ceiling'} about {p.round(3).tolist()}")
    # the opening's plane: the farthest reach towards the open side of the geoms around it
    reach = max(float((hi if sign > 0 else -lo)[axis]) for lo, hi in boxes
                if (lo[2] < 0 < hi[2] and lo[other] < 0 < hi[other]) or (lo[0] < 0 < hi[0] and lo[1] < 0 < hi[1]))
    return Cavity(u=u, mouth=float(p @ u) - reach, centre=p + lat * F[:, other], floor=float(p[2] + max(below)),
                  ceiling=float(p[2] + min(above)), back=float(p @ u) + sides[(axis, -sign)])


class _Site:
    """A region site as a virtual body: the site's centre, the site's upright yaw frame."""

    def __init__(self, m, site: int):
        self.site = site
        self.half = np.asarray(m.site_size[site], float)

    def pose(self, d):
        return np.asarray(d.site_xpos[self.site]), _yaw_frame(np.asarray(d.site_xmat[self.site]).reshape(3, 3))


@functools.lru_cache(maxsize=1)
def _jitted_step():
    import jax

    def step(fields, prim, phase, timer, anchor, view):
        import jax.numpy as jnp

        prog = X.ProgramTable(**fields)
        z = jnp.zeros((), jnp.int32)
        return X.expert_step(prog, z, prim, phase, timer, anchor, view)

    return jax.jit(step)


class LiberoExpert:
    """Our expert for ``envs.tasks.suite_tasks(suite)[task]``, stepping a built LIBERO env.

    ``reset()`` after ``env.set_init_state(...)`` (it measures the scene there), then ``act()``
    once per control step: it returns the 7-D action for ``env.step``."""

    def __init__(self, env, suite: str, task: int, gain: float = GAIN):
        import mujoco

        self.gain = float(gain)
        self.env, self.suite, self.task = env, suite, int(task)
        self.program = tasks_lib.suite_tasks(suite)[self.task].program
        bad = unmapped(self.program)
        if bad:
            raise NotImplementedError(
                f"{suite} task {task}: the LIBERO expert does not implement the {', '.join(bad)} "
                f"primitive (it implements {', '.join(SUPPORTED)})")
        self.m = env.env.sim.model._model
        self._mj = mujoco
        self.eef_site = self._id("site", "gripper0_grip_site")
        self.fingers = (self._id("body", "gripper0_leftfinger"), self._id("body", "gripper0_rightfinger"))

    def _id(self, kind: str, name: str) -> int:
        obj = {"body": self._mj.mjtObj.mjOBJ_BODY, "site": self._mj.mjtObj.mjOBJ_SITE,
               "joint": self._mj.mjtObj.mjOBJ_JOINT}[kind]
        i = self._mj.mj_name2id(self.m, obj, name)
        if i < 0:
            raise LiberoExpertError(f"{self.suite} task {self.task}: LIBERO's scene has no {kind} {name!r} "
                                    f"(the program's names are mapped by eval.libero_expert.LIBERO_NAMES)")
        return i

    def _region_site(self, root: str, region: str) -> int:
        """LIBERO's site of ``root/region``; our ``main_table`` is whichever support the scene has."""
        if root != "main_table":
            return self._id("site", f"{libero_name(root)}_{region}")
        names = [self._mj.mj_id2name(self.m, self._mj.mjtObj.mjOBJ_SITE, i) or "" for i in range(self.m.nsite)]
        hits = [i for i, n in enumerate(names) if n in {f"{t}_{region}" for t in TABLES}]
        if len(hits) != 1:
            raise LiberoExpertError(f"{self.suite} task {self.task}: LIBERO's scene has {len(hits)} sites named "
                                    f"<table>_{region} (tables: {', '.join(TABLES)})")
        return hits[0]

    def _in_drawer_turn(self, st, spec, obj: "_Part", d):
        """``st``, with the rim grasp of a round object that starts inside a drawer turned for LIBERO's
        drawer. Our programs turn it (``grasp_turn``) so that the hand stays clear of our drawer's
        front panel; LIBERO's drawers open another way, and the same turn put the hand, 21 cm long
        across its fingers, over the cabinet's top board (spatial 4: it stopped 10 cm above the
        grasp). Here the grasp goes on the side wall whose closing axis runs along the drawer's
        front, of the two such the one nearer the hand."""
        if not (st.grasp_turn and obj.round and spec.grasp is not None):
            return st
        pos = obj.pose(d)[0]
        for j in range(self.m.njnt):
            if self.m.jnt_type[j] != self._mj.mjtJoint.mjJNT_SLIDE or self.m.jnt_bodyid[j] in self.fingers:
                continue
            b = int(self.m.jnt_bodyid[j])
            lo, hi, F = collision_box(self.m, d, b)
            local = (pos - np.asarray(d.xpos[b])) @ F
            if not (np.all(local[:2] > lo[:2]) and np.all(local[:2] < hi[:2])):
                continue
            u = np.asarray(d.xaxis[j][:2], float)
            base = np.arctan2(spec.grasp.pos[1], spec.grasp.pos[0])
            tcp = np.asarray(d.site_xpos[self.eef_site][:2], float)
            sides = [np.arctan2(u[1], u[0]) + o for o in (np.pi / 2, -np.pi / 2)]
            r = np.hypot(spec.grasp.pos[0], spec.grasp.pos[1])
            near = min(sides, key=lambda a: np.linalg.norm(pos[:2] + r * np.array([np.cos(a), np.sin(a)]) - tcp))
            return dataclasses.replace(st, grasp_turn=float(near - base))
        return st

    def _hand_room(self, obj: "_Part", d, z: float):
        """``room(centre, angle)``: how far the hand's footprint, a grasp's closing axis through
        ``centre`` (world xy) at ``angle``, clears the boxes of every other geom that rises above the
        grasp height ``z`` less 1 cm (negative: it overlaps one). The hand is 21 cm long along its
        closing axis and 6.4 cm thick."""
        m = self.m
        mine = set(_subtree(m, obj.body))
        rects = []
        for g in range(m.ngeom):
            b = int(m.geom_bodyid[g])
            if b == 0 or b in mine or (m.geom_contype[g] == 0 and m.geom_conaffinity[g] == 0):
                continue
            name = self._mj.mj_id2name(m, self._mj.mjtObj.mjOBJ_BODY, b) or ""
            if name.startswith(("robot0_", "gripper0_", "mount0_")):
                continue
            c = geom_corners(m, d, g)
            if c[:, 2].max() > z - 0.01:
                rects.append((c[:, :2].min(0), c[:, :2].max(0)))

        def room(centre, angle: float) -> float:
            if not rects:
                return np.inf
            v = np.array([np.cos(angle), np.sin(angle)])
            pts = np.asarray(centre)[None, :2] + np.linspace(-HAND_HALF_LENGTH, HAND_HALF_LENGTH, 15)[:, None] * v
            gaps = [np.linalg.norm(np.maximum(np.maximum(lo - pts, pts - hi), 0.0), axis=1).min() for lo, hi in rects]
            return float(min(gaps)) - HAND_HALF_THICKNESS

        return room

    def _clear_rim_turn(self, st, spec, obj: "_Part", d):
        """``st``, its rim grasp moved to the side of the round object where the hand has room, when
        the side our program picks has none. The hand is 21 cm long along a rim grasp's closing
        axis, which is radial, and 6.4 cm thick; LIBERO's layouts are tighter than ours (goal 1,
        state 0: the wine bottle stands 9 cm from the bowl's centre, on the side our grasp takes).
        The hand's footprint on each of 8 sides is checked against the boxes of every other geom
        that rises above the grasp point less 1 cm (``_hand_room``); the program's side is kept if
        it clears them by ``RIM_ROOM``, else the side with the most room is taken."""
        pos, _ = obj.pose(d)
        gx, gy, gz = spec.grasp.pos
        r = float(np.hypot(gx, gy)) * float(obj.half[0]) / float(spec.half_extents[0])
        room = self._hand_room(obj, d, pos[2] + float(obj.half[2]) * gz / float(spec.half_extents[2]))
        base = float(np.arctan2(gy, gx))

        def at(side: float) -> float:
            return room(pos[:2] + r * np.array([np.cos(side), np.sin(side)]), side)

        keep = base + st.grasp_turn
        if at(keep) >= RIM_ROOM:
            return st
        sides = keep + np.arange(8) * np.pi / 4
        best = max(sides, key=lambda a: (round(at(a), 3), -_angle_apart(a, keep)))
        return dataclasses.replace(st, grasp_turn=float(best - base))

    def _opened_drawer_turn(self, st):
        """``st`` without its ``grasp_turn`` where it places into a drawer that this program opened
        first (goal 3). Our programs turn that rim grasp to clear our drawer's front panel; in LIBERO
        the open drawer hangs over the bowl's far half, and the turned grasp put a finger on the
        drawer's side wall, 22 cm above the table."""
        root, _, region = st.target.partition("/")
        opened = {p.obj for p in self.program if p.kind == "open"}
        if st.kind == "pick_place" and region and f"{root}/{region.partition('_')[0]}_drawer" in opened:
            return dataclasses.replace(st, grasp_turn=0.0)
        return st

    def _wrist_allows(self, psi: float) -> bool:
        """Whether the phase machine's turn of the hand to closing yaw ``psi`` (the nearer of psi and
        psi + pi, as ``envs.experts`` turns it) keeps the wrist's last joint ``WRIST_ROOM`` inside its
        range, the turn made by that joint alone. True where the model has no such joint."""
        j = self._mj.mj_name2id(self.m, self._mj.mjtObj.mjOBJ_JOINT, WRIST_JOINT)
        if j < 0 or not self.m.jnt_limited[j]:
            return True
        d = self.env.env.sim.data._data
        R = self.hand()[1]
        turn = (psi - np.arctan2(R[1, 1], R[0, 1]) + np.pi / 2) % np.pi - np.pi / 2
        axis_z = float(d.xaxis[j][2])
        if abs(axis_z) < 0.5:            # the hand is not pointing down: the yaw is not this joint's alone
            return True
        q = float(d.qpos[self.m.jnt_qposadr[j]]) + turn / axis_z
        lo, hi = self.m.jnt_range[j]
        return bool(lo + WRIST_ROOM < q < hi - WRIST_ROOM)

    def _mug_wall(self, obj: "_Part", d, mug: "Mug | None" = None):
        """(grasp point in the object's frame, grasp yaw) on the wall of a LIBERO mug too wide for the
        fingers, or None for one they span. LIBERO's mugs are 9.6-10.6 cm across (ours 5.8), and a grasp
        at the centre put a finger on the rim (long 4's second mug, long 9). Here one finger goes
        inside, ``MUG_DEPTH`` below the rim, on the wall nearest the hand of those at least 100
        degrees from the handle, closing across the wall as a bowl's rim grasp does. The wall is the
        ring of geoms that stand most of the mug's height; the handle, the rest above its base
        (``mug``: as ``mug_geometry`` measured it, measured here if not given)."""
        mug = mug_geometry(self.m, d, obj) if mug is None else mug
        if mug is None or 2 * mug.radius < MUG_SPAN:
            return None
        pos, F = obj.pose(d)
        H, mid, radius = float(obj.half[2]), mug.mid, mug.radius
        up = [c.mean(0)[:2] for c in mug.handle]
        tcp = np.asarray(d.site_xpos[self.eef_site][:2], float)
        toward = tcp - mid
        choices = [a for a in np.arange(8) * np.pi / 4]
        if up:
            hd = np.mean(up, axis=0) - mid
            hyaw = np.arctan2(hd[1], hd[0])
            choices = [a for a in choices if _angle_apart(a, hyaw) >= np.radians(100)]
        # of those, the ones the wrist can turn to (long 4's second mug: the nearest side needed joint 7
        # past its limit, and the hand stopped 4 cm short of it), unless none
        choices = [a for a in choices if self._wrist_allows(a)] or choices
        a = min(choices, key=lambda a: _angle_apart(a, _yaw_of(toward)))
        v = np.array([np.cos(a), np.sin(a), 0.0])
        world = np.array([mid[0], mid[1], pos[2] + H - MUG_DEPTH]) + radius * v
        local = F.T @ (world - pos)
        lv = F.T @ v
        return tuple(float(x) for x in local), float(np.arctan2(lv[1], lv[0]))

    def _drawer_front(self, root: str, region: str) -> np.ndarray:
        """The xy shift of a place into a drawer of LIBERO's cabinets towards the drawer's open side.
        The drawer's region site lies 6 cm in front of the cabinet's face, so a bowl placed on it
        reaches back under the cabinet and jams the drawer when it is pushed shut (long 3, state 0)."""
        level = region.partition("_")[0]
        if f"{level}_drawer" not in SLIDES:
            return np.zeros(2)
        j = self._mj.mj_name2id(self.m, self._mj.mjtObj.mjOBJ_JOINT, f"{libero_name(root)}_{SLIDES[f'{level}_drawer'].joint}")
        if j < 0 or self.m.jnt_type[j] != self._mj.mjtJoint.mjJNT_SLIDE:
            return np.zeros(2)
        u = np.asarray(self.env.env.sim.data._data.xaxis[j][:2], float)
        return -DRAWER_FRONT * u / np.linalg.norm(u)

    def _body(self, ours: str) -> int:
        return self._id("body", f"{libero_name(ours)}_main")

    def reset(self) -> None:
        import jax.numpy as jnp

        m, d = self.m, self.env.env.sim.data._data
        # the finger-closing axis in the grip site's frame (ours is the hand frame's y axis)
        Rs = np.asarray(d.site_xmat[self.eef_site]).reshape(3, 3)
        close = np.asarray(d.xpos[self.fingers[0]]) - np.asarray(d.xpos[self.fingers[1]])
        y = Rs.T @ (close / np.linalg.norm(close))
        y = np.round(y)
        if np.abs(y).sum() != 1:
            raise LiberoExpertError(f"the gripper's fingers close along {y} of the grip site's frame, not along an axis")
        zc = np.array([0.0, 0.0, 1.0])
        self.C = np.stack([np.cross(y, zc), y, zc], axis=1)    # grip site frame -> our hand frame
        tab = X.zero_table(1)
        self.parts: list = []
        self.rims: dict[int, _Rim] = {}    # prim -> the rim grasp of its round object
        self.handle_places: dict = {}      # prim -> (Mug, Cavity) of a place by the handle (_HandlePlace)
        self.walls: set = set()            # prims whose mug is grasped on its wall (_mug_wall)
        for k, st in enumerate(self.program):
            base = 1 + PER_PRIM * k
            tab["kind"][0, k] = X.KINDS[st.kind]
            if st.kind in JOINT_PRIMS:       # run by a _JointPrim, never by the phase machine
                self.parts += [None] * PER_PRIM
                continue
            spec = get_spec(instance_kind(st.obj))
            obj = _Part(m, d, self._body(st.obj), round_=_is_round(spec))
            mug = mug_geometry(m, d, obj) if instance_kind(st.obj) in MUGS else None
            tab["obj"][0, k] = base + OBJ
            tab["offset"][0, k] = st.offset
            tab["lift"][0, k] = st.lift
            tab["front"][0, k] = st.front
            tab["radius"][0, k] = obj.half[0]
            tab["height"][0, k] = obj.half[2]
            if spec.grasp is not None:
                turned = self._opened_drawer_turn(self._in_drawer_turn(st, spec, obj, d))
                if turned is st and obj.round:
                    turned = self._clear_rim_turn(st, spec, obj, d)
                tab["grasp"][0, k], tab["grasp_yaw"][0, k] = scaled_grasp(spec, turned, obj.half)
                if mug is not None:
                    wall = self._mug_wall(obj, d, mug)
                    if wall is not None:
                        self.walls.add(k)
                        tab["grasp"][0, k], tab["grasp_yaw"][0, k] = wall
                if obj.round:
                    self.rims[k] = _Rim(d, obj, tab["grasp"][0, k])
            root_name, _, region = st.target.partition("/")
            if region:
                tgt = _Site(m, self._region_site(root_name, region))
                inside = X.get_region_is_container(st.target)
                tab["tgt_local"][0, k] = (0.0, 0.0, -tgt.half[2] if inside else tgt.half[2])
                tab["offset"][0, k] += self._drawer_front(root_name, region)
                if inside and region.endswith("contain_region"):
                    tab["offset"][0, k, :2] = fit_offset(tab["offset"][0, k, :2], obj.half[:2], obj.pose(d)[1],
                                                         tgt.half[:2], tgt.pose(d)[1])
            else:
                tgt = _Part(m, d, self._body(st.target))
                tab["tgt_local"][0, k] = (0.0, 0.0, tgt.half[2])
            tab["tgt"][0, k] = base + TGT
            root = None
            if root_name != "main_table":
                root = _Part(m, d, self._body(root_name))
                tab["root"][0, k] = base + ROOT
                tab["root_h"][0, k] = root.half[2]
            if st.front and region and root is not None and mug is not None and mug.handle:
                # into a fixture's side opening by the handle (_HandlePlace), not by the phase machine
                self.handle_places[k] = (mug, cavity(m, d, root.body, tgt.pose(d)[0]))
            self.parts += [obj, tgt, root]
        tab["n_prims"] = np.array([len(self.program)], np.int32)
        self.fields = {k: jnp.asarray(v) for k, v in tab.items()}
        # the support surface: where most of the scene's free objects rest at the start (one held up
        # by a stove or in a drawer does not move it)
        free = sorted({int(m.jnt_bodyid[j]) for j in range(m.njnt) if m.jnt_type[j] == self._mj.mjtJoint.mjJNT_FREE})
        # the free bodies' colliding geoms, walked once here for _raise_carry's every carry step
        self.free = {b: geoms for b in free if (geoms := colliding_geoms(m, b))}
        z = [_Part(m, d, b).pose(d)[0][2] for b in free]
        self.dz = float(np.median(z)) - TABLE_Z
        self.state = (jnp.zeros((), jnp.int32), jnp.zeros((), jnp.int32), jnp.zeros((), jnp.int32),
                      jnp.zeros(3, jnp.float32))
        self.joint = None        # the running joint primitive, if any
        self._gap = None         # the fingers' distance at the last step
        self._approach = 0       # steps in the running pick's approach (phase 0)

    def view(self) -> dict:
        import jax.numpy as jnp

        d = self.env.env.sim.data._data
        shift = np.array([0.0, 0.0, self.dz])
        xpos = [np.zeros(3)]
        xmat = [np.eye(3)]
        for p in self.parts:
            pos, F = p.pose(d) if p is not None else (np.zeros(3), np.eye(3))
            xpos.append(pos - shift)
            xmat.append(F)
        tcp = np.asarray(d.site_xpos[self.eef_site]) - shift
        R = np.asarray(d.site_xmat[self.eef_site]).reshape(3, 3) @ self.C
        f = lambda a: jnp.asarray(np.asarray(a, np.float32))  # noqa: E731
        return dict(tcp=f(tcp), tcp_cmd=f(tcp), w_cmd=f(np.zeros(3)), R=f(R), xpos=f(np.stack(xpos)),
                    xmat=f(np.stack(xmat)), site_xpos=f(np.zeros((1, 3))), site_xmat=f(np.eye(3)[None]),
                    qpos=f(np.zeros(1)))

    def hand(self) -> tuple[np.ndarray, np.ndarray]:
        """(TCP position, hand frame in our convention: y the finger-closing axis, z along the fingers)."""
        d = self.env.env.sim.data._data
        return (np.asarray(d.site_xpos[self.eef_site], float).copy(),
                np.asarray(d.site_xmat[self.eef_site]).reshape(3, 3) @ self.C)

    def finger_gap(self) -> float:
        """The distance between the two finger bodies (m): about 0.08 open, under 0.005 shut on nothing."""
        d = self.env.env.sim.data._data
        return float(np.linalg.norm(np.asarray(d.xpos[self.fingers[0]]) - np.asarray(d.xpos[self.fingers[1]])))

    def servo(self, target, psi: float, speed: float, grip: float, tilt=None) -> np.ndarray:
        """The action toward ``target`` with the hand pointing down and closing along world yaw
        ``psi``: the phase machine's formula (steps of at most ``speed`` m and 0.15 rad), scaled by
        the gain as ``act`` scales the machine's."""
        tcp, R = self.hand()
        dp = np.asarray(target, float) - tcp
        dp *= min(1.0, speed / max(np.linalg.norm(dp), 1e-9))
        R_des = X.down_frame_np(psi)
        if tilt is not None:       # (horizontal direction, angle): the fingers lean that way from pointing down
            R_des = _lean(np.asarray(tilt[0], float), float(tilt[1])) @ R_des
        w = X.rot_error_np(R_des, R)
        w *= min(1.0, 0.15 / max(np.linalg.norm(w), 1e-9))
        a = np.concatenate([np.clip(np.concatenate([dp / 0.05, w / 0.5]) * self.gain, -1.0, 1.0), [grip]])
        return a

    def act(self) -> np.ndarray:
        import jax.numpy as jnp

        k = int(self.state[0])
        if k < len(self.program) and (self.program[k].kind in HOST_PRIMS or k in self.handle_places):
            if self.joint is None:
                st = self.program[k]
                self.joint = (_HandlePlace(self, k, *self.handle_places[k]) if k in self.handle_places else
                              _Pusher(self, k) if st.kind == "push" else _Puller(self, st) if st.kind == "open" else
                              _Slider(self, st) if st.kind == "close" else _Sweeper(self, st))
            act, done = self.joint.act()
            if done:      # the phase machine takes the next primitive, from where the hand is now
                anchor = self.hand()[0] - np.array([0.0, 0.0, self.dz])
                z = jnp.zeros((), jnp.int32)
                self.state = (jnp.asarray(k + 1, jnp.int32), z, z, jnp.asarray(anchor, jnp.float32))
                self.joint = None
            return act
        # robosuite's gripper closes at about 0.7 cm a step, so the close phase's 8 steps (enough
        # for our servos) end with the fingers still 2 cm apart on a bowl's rim, and the lift then
        # pulls the wall out of a grip not yet made (spatial 5 and 7). Hold the close phase while
        # the fingers still move, as long as the phase's own timeout allows
        d = self.env.env.sim.data._data
        gap = self.finger_gap()
        closing = self._gap is not None and self._gap - gap > CLOSING_EPS
        self._gap = gap
        if (closing and self.program[k].kind == "pick_place" and int(self.state[1]) == CLOSE_PHASE
                and int(self.state[2]) < X.PHASE_TIMEOUT - 1):
            self.state = (self.state[0], self.state[1], jnp.minimum(self.state[2], CLOSE_WAIT - 1), self.state[3])
        # OSC_POSE crosses the table more slowly than our servos: a pick's approach (phase 0) that
        # ran out of its steps with the hand still beside the grasp came down on the diagonal and
        # swept the fingers into the mug (long 4, state 4). Hold the approach while the hand is
        # more than APPROACH_TOL from above the grasp, up to APPROACH_STEPS in all
        approach = k < len(self.program) and self.program[k].kind == "pick_place" and int(self.state[1]) == 0
        self._approach = self._approach + 1 if approach else 0
        if self._approach == 1 and k > 0 and k in self.walls:    # the wrist has turned since reset
            wall = self._mug_wall(self.parts[PER_PRIM * k + OBJ], d)
            if wall is not None:
                self.fields["grasp"] = self.fields["grasp"].at[0, k].set(np.asarray(wall[0], np.float32))
                self.fields["grasp_yaw"] = self.fields["grasp_yaw"].at[0, k].set(np.float32(wall[1]))
        if approach and self._approach < APPROACH_STEPS and int(self.state[2]) >= X.PHASE_TIMEOUT - 2:
            pos, F = self.parts[PER_PRIM * k + OBJ].pose(d)
            g = pos + F @ np.asarray(self.fields["grasp"][0, k], float)
            if np.linalg.norm(self.hand()[0][:2] - g[:2]) > APPROACH_TOL:
                self.state = (self.state[0], self.state[1], jnp.asarray(X.PHASE_TIMEOUT - 2, jnp.int32), self.state[3])
        if k in self.rims:
            self._retarget_rim(k, d)
        if k < len(self.program) and self.program[k].kind == "pick_place" and CARRY_PHASES[0] <= int(self.state[1]) <= CARRY_PHASES[1]:
            self._raise_carry(k, d)
        act, *state = _jitted_step()(self.fields, *self.state, self.view())
        self.state = tuple(state)
        act = np.array(act, np.float64)
        act[:6] = np.clip(act[:6] * self.gain, -1.0, 1.0)
        return act

    def _raise_carry(self, k: int, d) -> None:
        """Raise prim ``k``'s carry (its ``lift`` above the grasp) so that the held object's bottom
        clears by ``CARRY_ROOM`` the top of every other free object within ``CARRY_NEAR`` of the place.
        Long 8: the second moka pot, carried at the machine's height, met the first one already on the
        stove and knocked it off (init states 5 and 7)."""
        obj, tgt = self.parts[PER_PRIM * k + OBJ], self.parts[PER_PRIM * k + TGT]
        place = tgt.pose(d)[0][:2] + np.asarray(self.fields["offset"][0, k], float)
        top = -np.inf
        for b, geoms in self.free.items():
            if b == obj.body:
                continue
            pts = np.concatenate([geom_corners(self.m, d, g) for g in geoms])
            if np.linalg.norm(pts[:, :2].mean(0) - place) < CARRY_NEAR:
                top = max(top, float(pts[:, 2].max()))
        if not np.isfinite(top):
            return
        tcp = np.asarray(d.site_xpos[self.eef_site], float)
        hang = tcp[2] - obj.pose(d)[0][2]              # the TCP above the held object's bottom
        start = float(self.state[3][2]) + self.dz       # the TCP where the lift began (LIBERO's heights)
        lift = max(float(self.program[k].lift), top + CARRY_ROOM + hang - start)
        self.fields["lift"] = self.fields["lift"].at[0, k].set(np.float32(lift))

    def _retarget_rim(self, k: int, d) -> None:
        """Move prim ``k``'s rim grasp to where the rim is now, once its round object has tipped.

        On spatial 5 the bowl, resting on the ramekin in LIBERO's init states, tips over by about
        50 degrees within five steps of the start (with no action; mujoco 3.17). A rim grasp on the
        frame's -x side then points at the rim's lowest part, where the wall lies nearly flat, and the
        descending hand knocks the bowl off the ramekin. Here the grasp goes to the rim where it
        crosses the tilt's axis, where the wall still stands upright across the fingers' closing
        direction, of the two such points the one nearer the hand; the side is chosen before the
        fingers close and then kept, in the bowl's own frame."""
        rim, ph = self.rims[k], int(self.state[1])
        R = np.asarray(d.xmat[rim.body]).reshape(3, 3)
        axis = R @ rim.up
        if rim.side is None:
            if ph > 1 or axis[2] > np.cos(TIP_ANGLE):
                return
            t = axis[:2] / max(np.linalg.norm(axis[:2]), 1e-9)
            bottom = np.asarray(d.xpos[rim.body]) + R @ rim.bottom
            tcp = np.asarray(d.site_xpos[self.eef_site])
            sides = [np.array([-t[1], t[0], 0.0]), np.array([t[1], -t[0], 0.0])]
            near = min(sides, key=lambda v: np.linalg.norm((bottom + rim.radius * v)[:2] - tcp[:2]))
            rim.side = R.T @ near
        bottom = np.asarray(d.xpos[rim.body]) + R @ rim.bottom
        side = R @ rim.side
        point = bottom + rim.radius * side + rim.height * axis
        pos = self.parts[PER_PRIM * k + OBJ].pose(d)[0]     # the virtual body's origin (a world frame)
        self.fields["grasp"] = self.fields["grasp"].at[0, k].set(np.asarray(point - pos, np.float32))
        self.fields["grasp_yaw"] = self.fields["grasp_yaw"].at[0, k].set(np.float32(np.arctan2(side[1], side[0])))

    @property
    def phase(self) -> tuple[int, int]:
        if self.joint is not None:
            return int(self.state[0]), self.joint.phase
        return int(self.state[0]), int(self.state[1])


class _Rim:
    """A round object's rim grasp in the object's own frame, measured at the episode's start: the
    bottom centre and the up axis in the body's frame, the grasp's distance from the axis and its
    height above the bottom; ``side`` (the body frame's direction to the grasp) once it has tipped."""

    def __init__(self, d, part: "_Part", grasp):
        R = np.asarray(d.xmat[part.body]).reshape(3, 3)
        pos, _ = part.pose(d)
        self.body = part.body
        self.up = R.T @ np.array([0.0, 0.0, 1.0])
        self.bottom = R.T @ (pos - np.asarray(d.xpos[part.body]))
        self.radius = float(np.hypot(grasp[0], grasp[1]))
        self.height = float(grasp[2])
        self.side = None


class _Stroke:
    """A primitive in four phases, as the machine's joint primitives: above the start point, down
    to it, the stroke (until ``finished()``, or ``STROKE_TIMEOUT`` steps), away from it. A stroke
    that ran out of steps first starts over from above. Before it goes to the start point the hand
    rises straight up to the approach height: after a place into the microwave or a drawer it
    starts low, beside the fixture. Subclasses set ``ex``, ``phase``, ``timer`` and ``anchor`` and
    give the geometry: ``start()``, the stroke's next target ``stroke(tcp)``, the hand's yaw
    ``psi()``, its ``tilt()``, the ``away`` offset and ``finished()``."""

    away = np.array([0.0, 0.0, 0.10])

    def tilt(self):
        return None

    def act(self) -> tuple[np.ndarray, bool]:
        up = np.array([0.0, 0.0, 1.0])
        tcp, _ = self.ex.hand()
        if self.phase == 0:
            target, speed, tol = self.start() + 0.08 * up, X.FAST, 0.008
            if tcp[2] < target[2] - 0.03 and np.linalg.norm(tcp[:2] - target[:2]) > 0.04:
                target = np.array([tcp[0], tcp[1], target[2]])   # straight up first, then across
        elif self.phase == 1:
            target, speed, tol = self.start(), X.SLOW, 0.008
        elif self.phase == 2:
            target, speed, tol = self.stroke(tcp), X.SLOW, 0.0
        else:
            target, speed, tol = self.anchor + self.away, X.FAST, 0.02
        act = self.ex.servo(target, self.psi(), speed, X.CLOSE_G, self.tilt())
        self.timer += 1
        if self.phase == 2:
            nxt = self.finished() or self.timer >= X.STROKE_TIMEOUT
        else:
            nxt = float(np.linalg.norm(target - tcp)) < tol or self.timer >= X.PHASE_TIMEOUT
        done = False
        if nxt:
            self.phase, self.timer, self.anchor = self.phase + 1, 0, tcp
            if self.phase == 4:
                done = self.finished()
                self.phase = 4 if done else 0
        return act, done


class _JointPrim(_Stroke):
    """A joint primitive in LIBERO (``_Stroke``'s four phases): the stroke ends once the joint's
    angle or travel passes ``until``."""

    def __init__(self, ex: LiberoExpert, st, table: dict):
        inst, _, joint = st.obj.partition("/")
        if joint not in table:
            raise LiberoExpertError(f"{ex.suite} task {ex.task}: no LIBERO joint is mapped for {st.obj!r} "
                                    f"(mapped: {sorted(table)})")
        self.spec = table[joint]
        self.j = ex._id("joint", f"{libero_name(inst)}_{self.spec.joint}")
        self.ex, self.d = ex, ex.env.env.sim.data._data
        self.body, self.qadr = int(ex.m.jnt_bodyid[self.j]), int(ex.m.jnt_qposadr[self.j])
        self.phase, self.timer, self.anchor = 0, 0, ex.hand()[0]

    @property
    def q(self) -> float:
        return float(self.d.qpos[self.qadr])

    def finished(self) -> bool:
        return self.q > self.spec.until


class _Pusher(_Stroke):
    """``push`` in LIBERO: slide a flat object (goal 5's plate) to a region by pushing it from inside.

    The phase machine pushes from behind the object, ``radius + 3 cm`` back along the line to the
    target. In LIBERO's goal 5 that point lies against the wooden cabinet, which stands right behind
    the plate, and the hand stops on the cabinet 16 cm above the table. Here the closed fingers come
    down *inside* the plate, ``INSET`` in from its back rim, just above its floor, and push its
    front rim from within: each target is 3 cm ahead along the line from the plate's centre to the
    region's, pulled back onto that line. The hand's long side (its closing axis) lies across the
    push, as the machine's does. The stroke ends once the object's centre is within ``tol`` of the
    region's centre, or after ``STROKE_TIMEOUT`` steps; then the hand rises. An object not there
    by then is pushed again from above."""

    INSET, TOL, CLEAR, LEAD, RIDE, TURN = 0.03, 0.012, 0.006, 0.01, 0.01, 0.06

    def __init__(self, ex: "LiberoExpert", k: int):
        self.ex, self.d = ex, ex.env.env.sim.data._data
        self.obj, self.tgt = ex.parts[PER_PRIM * k + OBJ], ex.parts[PER_PRIM * k + TGT]
        self.radius = float(max(self.obj.half[0], self.obj.half[1]))
        self.phase, self.timer, self.anchor = 0, 0, ex.hand()[0]

    def _line(self) -> tuple[np.ndarray, np.ndarray, float]:
        """(the object's bottom centre, the unit xy direction to the target, the distance left)."""
        po = self.obj.pose(self.d)[0]
        v = self.tgt.pose(self.d)[0][:2] - po[:2]
        dist = float(np.linalg.norm(v))
        v = np.array([v[0], v[1], 0.0]) / max(dist, 1e-9)
        return po, v, dist

    def start(self) -> np.ndarray:
        po, v, _ = self._line()
        p = po - v * (self.radius - self.INSET)
        p[2] = po[2] + self.CLEAR
        return p

    def stroke(self, tcp) -> np.ndarray:
        po, v, _ = self._line()
        along = float((tcp - po) @ v)
        # 3 cm ahead, but never more than LEAD past the front rim. A hand that rode up the rim's
        # inner slope and onto it (its centre within RIDE of the rim) rises off it and backs off
        # 4 cm, then comes down inside the plate again and pushes anew
        if along > self.radius - self.RIDE:
            target = po + v * (along - 0.04)
            target[2] = po[2] + self.CLEAR + 0.03
        else:
            target = po + v * min(along + 0.03, self.radius + self.LEAD)
            target[2] = po[2] + self.CLEAR
        return target

    def psi(self) -> float:
        """The hand's long side (21 cm, its closing axis) across the push while it is within TURN of
        the start point, clear of the cabinet behind the plate; along the push after that, clear of
        what stands beside the plate's path (goal 5, state 4: the bowl, which the hand across the
        push met 6 cm from the line)."""
        _, v, _ = self._line()
        tcp = self.ex.hand()[0]
        turned = self.phase == 2 and float(np.linalg.norm((tcp - self.start())[:2])) > self.TURN
        return _yaw_of(v) + (0.0 if turned else np.pi / 2)

    def finished(self) -> bool:
        return self._line()[2] < self.TOL


class _HandlePlace:
    """``pick_place`` of a mug into a fixture that opens on one side (long 9: the microwave), by the
    handle, the mug ahead of the hand.

    The microwave's inside is 14.4 cm high and the mug 10.3 cm: a hand above the mug (its body
    starts 3.3 cm above the tool centre point and rises 7 cm more) meets the opening's top edge, and
    a grasp on the wall puts the hand's 21 cm across the fingers into the opening. In every one of
    LIBERO's init states the handle points away from the microwave, so the fingers close across the
    handle's outer bar, ``BAR`` of the way up it, the hand's long side along the opening; the mug
    then goes in ahead of the hand, and the hand stays ``MOUTH`` outside the opening's plane (half
    its 6.4 cm thickness and 4 mm). Phases: above the bar (fingers open, until the hand has
    turned), down to it, close, up until the mug clears the fixture's floor by ``CLEAR``, in front
    of the opening (the mug's centre ``AHEAD`` out of it, between the side walls, the hand turned
    so the handle points out), in (as deep as the hand's limit allows, the mug ``BACK`` from the
    back wall), down to ``DROP`` above the floor, let go, back out along the way in, up. The
    targets follow the mug's own centre, so a mug that swings in the fingers is still placed."""

    BAR, MOUTH, CLEAR, AHEAD, BACK, DROP = 0.8, 0.036, 0.02, 0.03, 0.01, 0.004
    GRIP, RELEASE, TURNED, EMPTY = 10, 8, 0.05, 0.005

    def __init__(self, ex: "LiberoExpert", k: int, mug: "Mug", room: "Cavity"):
        self.ex, self.d = ex, ex.env.env.sim.data._data
        self.obj = ex.parts[PER_PRIM * k + OBJ]
        self.room, self.radius = room, mug.radius
        pos, _ = self.obj.pose(self.d)
        body = self.obj.body
        R, o = np.asarray(self.d.xmat[body]).reshape(3, 3), np.asarray(self.d.xpos[body])
        self.bottom = float(pos[2])
        h = np.mean([c.mean(0)[:2] for c in mug.handle], axis=0) - mug.mid
        h = np.array([h[0], h[1], 0.0]) / np.linalg.norm(h)
        bar = max(mug.handle, key=lambda c: float(c.mean(0) @ h))      # the handle's outer bar
        out = float(np.max((bar - np.r_[mug.mid, 0.0]) @ h))
        half_bar = 0.5 * float(np.ptp(bar @ h))
        z0, z1 = float(bar[:, 2].min()), float(bar[:, 2].max())
        grasp = np.r_[mug.mid, 0.0] + (out - half_bar) * h
        grasp[2] = z0 + self.BAR * (z1 - z0)
        # in the mug body's own frame, so that both follow the mug
        self.grasp_local = R.T @ (grasp - o)
        self.mid_local = R.T @ (np.r_[mug.mid, pos[2]] - o)
        self.reach = out - half_bar                      # the grasp's distance from the mug's axis
        self.lift = grasp[2] - pos[2]                    # the grasp's height above the mug's bottom
        # the hand closes across the handle: of the two such yaws, the one nearer the hand's
        tcp_R = ex.hand()[1]
        now = float(np.arctan2(tcp_R[1, 1], tcp_R[0, 1]))
        cands = [_yaw_of(h) + np.pi / 2, _yaw_of(h) - np.pi / 2]
        self.psi_grasp = min(cands, key=lambda a: _angle_apart(a, now))
        # at the place the handle points out of the opening (-u): the hand turns by as much
        turn = (_yaw_of(-room.u) - _yaw_of(h) + np.pi) % (2 * np.pi) - np.pi
        self.psi_place = self.psi_grasp + turn
        self.phase, self.timer, self.anchor = 0, 0, ex.hand()[0]

    def _world(self, local) -> np.ndarray:
        b = self.obj.body
        return np.asarray(self.d.xpos[b]) + np.asarray(self.d.xmat[b]).reshape(3, 3) @ local

    def _mug_target(self, tcp, centre) -> np.ndarray:
        """The hand's target that brings the mug's bottom centre to ``centre``."""
        return tcp + (np.asarray(centre, float) - self._world(self.mid_local))

    def finished(self) -> bool:
        c = self._world(self.mid_local)
        r = self.room
        return bool(r.mouth < float(c @ r.u) < r.back and c[2] < r.ceiling)

    def act(self) -> tuple[np.ndarray, bool]:
        r, tcp = self.room, self.ex.hand()[0]
        grip, psi, tol = X.CLOSE_G, self.psi_place, 0.01
        low = r.floor + self.CLEAR                       # the mug's bottom on the way in
        lateral = r.centre - (r.centre @ r.u) * r.u
        if self.phase == 0:           # above the handle's bar, fingers open, turning the hand; across
            # at no less than the height it starts at (the hand's 21 cm met the open door's top edge)
            target, speed, grip, psi = self._world(self.grasp_local) + np.array([0, 0, 0.08]), X.FAST, X.OPEN_G, self.psi_grasp
            target[2] = max(target[2], self.anchor[2])
        elif self.phase == 1:         # down to it
            target, grip, psi, tol = self._world(self.grasp_local), X.OPEN_G, self.psi_grasp, 0.006
            speed = X.FAST if tcp[2] > target[2] + 0.04 else X.SLOW
        elif self.phase == 2:         # close
            target, speed, psi, tol = self.anchor, X.SLOW, self.psi_grasp, -1.0
        elif self.phase == 3:         # up, the mug's bottom above the fixture's floor
            target, speed, psi = tcp + np.array([0, 0, low - self._world(self.mid_local)[2]]), X.SLOW, self.psi_grasp
            target[2] = max(target[2], tcp[2])
        elif self.phase == 4:         # in front of the opening, the handle turned to point out
            c = lateral + (r.mouth - self.radius - self.AHEAD) * r.u
            c[2] = low
            target, speed = self._mug_target(tcp, c), X.SLOW
        elif self.phase == 5:         # in, the hand outside the opening's plane
            depth = min(r.mouth - self.MOUTH + self.reach, r.back - self.radius - self.BACK)
            c = lateral + depth * r.u
            c[2] = low
            target, speed, tol = self._mug_target(tcp, c), X.SLOW, 0.006
            limit = r.mouth - self.MOUTH
            if float(target @ r.u) > limit:
                target = target - (float(target @ r.u) - limit) * r.u
        elif self.phase == 6:         # down onto the floor
            c = self._world(self.mid_local)
            c[2] = r.floor + self.DROP
            target, speed, tol = self._mug_target(tcp, c), X.SLOW, 0.004
        elif self.phase == 7:         # let go
            target, speed, grip, tol = self.anchor, X.SLOW, X.OPEN_G, -1.0
        elif self.phase == 8:         # back out along the way in
            target, speed, grip, tol = self.anchor - 0.08 * r.u, X.FAST, X.OPEN_G, 0.02
        else:                         # up
            target, speed, grip, tol = self.anchor + np.array([0, 0, 0.06]), X.FAST, X.OPEN_G, 0.02
        act = self.ex.servo(target, psi, speed, grip)
        self.timer += 1
        if self.phase in (0, 4):      # turned, too
            turned = float(np.linalg.norm(X.rot_error_np(X.down_frame_np(psi), self.ex.hand()[1])))
            nxt = (float(np.linalg.norm(target - tcp)) < tol and turned < self.TURNED) or self.timer >= X.PHASE_TIMEOUT
        elif self.phase in (2, 7):
            nxt = self.timer >= (self.GRIP if self.phase == 2 else self.RELEASE)
        else:
            nxt = float(np.linalg.norm(target - tcp)) < tol or self.timer >= X.PHASE_TIMEOUT
        done = False
        if nxt:
            self.phase, self.timer, self.anchor = self.phase + 1, 0, tcp
            if self.phase == 3 and self.ex.finger_gap() < self.EMPTY:
                self.phase = 0        # the fingers shut on nothing: again from above
            if self.phase == 10:
                done = True
        return act, done


def _lean(direction: np.ndarray, angle: float) -> np.ndarray:
    """The rotation that turns the world's -z towards the horizontal ``direction`` by ``angle``."""
    k = np.cross(np.array([0.0, 0.0, -1.0]), direction)
    k /= np.linalg.norm(k)
    K = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    return np.eye(3) + np.sin(angle) * K + (1.0 - np.cos(angle)) * K @ K


def _yaw_of(v) -> float:
    return float(np.arctan2(v[1], v[0]))


def _angle_apart(a: float, b: float) -> float:
    """The angle between yaws ``a`` and ``b`` (rad, 0..pi)."""
    return abs((a - b + np.pi) % (2 * np.pi) - np.pi)


class _Sweeper(_JointPrim):
    """``turn_on``, ``close_door``: push a hinge's moving part round its axis (``SWEEPS``).

    The hand, fingers closed, comes down behind the push point (the stove knob's fin near its long
    end, the microwave door's outer face towards its free edge) and sweeps along the circle that
    point turns on: each target is 3 cm ahead on the circle, pulled back onto its radius. The
    hand's yaw follows the moving part, on whichever of its two axes (along the radius, across it)
    the hand is nearer at the start, where both are allowed: the other can need a wrist turn past
    joint 7's limit."""

    def __init__(self, ex: LiberoExpert, st):
        super().__init__(ex, st, SWEEPS)
        self.axis = np.asarray(self.d.xanchor[self.j], float).copy()
        lo, hi, _ = collision_box(ex.m, self.d, self.body, np.asarray(self.d.xmat[self.body]).reshape(3, 3))
        # the moving part's long end: the body axis (+-x, +-y) its geoms reach farthest along
        reach = [hi[0], -lo[0], hi[1], -lo[1]]
        self.end = int(np.argmax(reach))
        self.radius = self.spec.radius * reach[self.end]
        self.z = self.axis[2] + lo[2] + self.spec.height * (hi[2] - lo[2])
        R = ex.hand()[1]
        off = [abs((np.arctan2(R[1, 1], R[0, 1]) - _yaw_of(self._end_dir()) - o + np.pi / 2) % np.pi - np.pi / 2)
               for o in (0.0, np.pi / 2)]
        self.across = self.spec.across is not None and bool(off[1] < off[0])   # closing axis along the tangent
        self.clear = self.spec.across if self.across else self.spec.clear

    def _end_dir(self) -> np.ndarray:
        Rb = np.asarray(self.d.xmat[self.body]).reshape(3, 3)
        v = (Rb[:, 0], -Rb[:, 0], Rb[:, 1], -Rb[:, 1])[self.end].copy()
        v[2] = 0.0
        return v / np.linalg.norm(v)

    def start(self) -> np.ndarray:
        e = self._end_dir()
        t = np.cross(np.asarray(self.d.xaxis[self.j], float), e)   # where the end moves as the angle grows
        p = self.axis + self.radius * e - self.clear * t
        p[2] = self.z
        return p

    def stroke(self, tcp) -> np.ndarray:
        r = tcp[:2] - self.axis[:2]
        rn = max(np.linalg.norm(r), 1e-9)
        rh = np.array([r[0] / rn, r[1] / rn, 0.0])
        target = tcp + 0.03 * np.cross(np.asarray(self.d.xaxis[self.j], float), rh) + (self.radius - rn) * rh
        target[2] = self.z
        return target

    def psi(self) -> float:
        return _yaw_of(self._end_dir()) + (np.pi / 2 if self.across else 0.0)


class _Drawer(_JointPrim):
    """A drawer primitive: the joint's positive direction ``u`` in the horizontal plane (into the
    cabinet: LIBERO's drawers open to negative travel), and the handle bar, the drawer's colliding
    geom that reaches farthest out of the cabinet (the drawer's geoms slide together, so it stays so)."""

    def __init__(self, ex: LiberoExpert, st, table: dict):
        super().__init__(ex, st, table)
        self.u = np.asarray(self.d.xaxis[self.j], float).copy()
        self.u[2] = 0.0
        self.u /= np.linalg.norm(self.u)
        geoms = colliding_geoms(ex.m, self.body)
        if not geoms:
            raise LiberoExpertError(f"{ex.suite} task {ex.task}: the drawer has no colliding geoms")
        self.bar = max(geoms, key=lambda g: float(np.max(geom_corners(ex.m, self.d, g) @ -self.u)))

    def _bar_corners(self) -> np.ndarray:
        return geom_corners(self.ex.m, self.d, self.bar)


class _Slider(_Drawer):
    """``close``: push a drawer shut by its handle (``SLIDES``).

    LIBERO's drawer handle is a bar on two posts: the colliding geom of the drawer that reaches
    farthest out of the cabinet. The hand, fingers closed and closing along the bar, comes down
    ``clear`` in front of the bar's centre, at its height, and pushes along the drawer's axis
    (3 cm ahead of the hand, held on the bar's centre line) until the joint passes ``until``; it
    leaves backwards and up."""

    def __init__(self, ex: LiberoExpert, st):
        super().__init__(ex, st, SLIDES)
        self.away = -0.05 * self.u + np.array([0.0, 0.0, 0.10])

    def _bar(self) -> tuple[np.ndarray, float]:
        """(the bar's centre, its outer face's distance out of the cabinet along -u)."""
        pts = self._bar_corners()
        return pts.mean(0), float(np.max(pts @ -self.u))

    def start(self) -> np.ndarray:
        c, out = self._bar()
        return c - self.u * (out - float(c @ -self.u) + self.spec.clear)

    def stroke(self, tcp) -> np.ndarray:
        c, _ = self._bar()
        # along the axis from where the hand is; across it and in height, on the bar's centre
        side = c - tcp
        side -= (side @ self.u) * self.u
        return tcp + 0.03 * self.u + side

    def psi(self) -> float:
        return _yaw_of(self.u) + np.pi / 2

    def tilt(self):
        return (self.u, self.spec.tilt)


@dataclasses.dataclass(frozen=True)
class Slide:
    """How the hand pushes one of LIBERO's drawers shut: ``joint``, the suffix of LIBERO's joint
    (``white_cabinet_1`` + ``_bottom_level``); ``until``: the push ends once the travel is above
    this; ``clear``: the hand's centre in front of the bar's outer face (the hand is 6.4 cm thick)."""

    joint: str
    until: float
    clear: float = 0.045
    tilt: float = 0.0


# m: how far a place into one of LIBERO's drawers goes towards its open side (LiberoExpert._drawer_front)
DRAWER_FRONT = 0.03
# LIBERO's drawers are shut above 0.0 (default_close_ranges), their travel limited to 0.01
SLIDES = {f"{level}_drawer": Slide(f"{level}_level", until=0.001, tilt=0.5) for level in ("top", "middle", "bottom")}


class _Puller(_Drawer):
    """``open``: pull a drawer open by its handle bar (``PULLS``), grasped from the front.

    From above the hand cannot reach LIBERO's bar: it is 21 cm long across its fingers and 10 cm of
    it rises above the tool centre point, so over the middle drawer it comes down onto the top
    drawer's bar, 7 cm higher, and over the top drawer onto the cabinet's top board. Here the
    fingers point into the cabinet and close across the bar, the hand leaning ``lean`` from
    pointing down towards the drawer's axis (``servo``'s tilt). Measured on goal 0, state 0: at 90
    degrees the arm ran into its reach (joint 2 at its limit) and the hand's lower end onto the
    plate on the table; at 60 the upper finger met the top drawer's bar; 69 and 80 degrees both
    open it in 85-96 steps. Phases: in front of the bar (``standoff`` out, fingers open, until the
    hand has turned), in to it, close, pull along the axis until the travel is below ``until``
    (or the fingers shut on nothing: again from the front), let go, back out along the axis, and
    up while the hand turns to point down again, since the phase machine turns only its yaw."""

    GRIP, RELEASE, TURNED, PULL, EMPTY = 10, 6, 0.05, 0.02, 0.005

    def __init__(self, ex: LiberoExpert, st):
        super().__init__(ex, st, PULLS)

    def finished(self) -> bool:
        return self.q < self.spec.until

    def act(self) -> tuple[np.ndarray, bool]:
        tcp, _ = self.ex.hand()
        c = self._bar_corners().mean(0)
        grip = X.OPEN_G
        if self.phase == 0:           # out in front of the bar, at its height, turning the hand
            target, speed, tol = c - self.spec.standoff * self.u, X.FAST, 0.01
        elif self.phase == 1:         # in, the bar between the fingers
            target, speed, tol = c, X.SLOW, 0.006
        elif self.phase == 2:         # close
            target, speed, tol, grip = c, X.SLOW, -1.0, X.CLOSE_G
        elif self.phase == 3:         # pull along the axis
            target, speed, tol, grip = tcp - 0.03 * self.u, self.PULL, -1.0, X.CLOSE_G
        elif self.phase == 4:         # let go
            target, speed, tol = self.anchor, X.SLOW, -1.0
        elif self.phase == 5:         # back out along the axis
            target, speed, tol = self.anchor - 0.06 * self.u, X.FAST, 0.02
        else:                         # up, pointing down again: the phase machine turns only the yaw
            target, speed, tol = self.anchor + np.array([0.0, 0.0, 0.05]), X.FAST, 0.02
        tilt = (self.u, self.spec.lean) if self.phase < 6 else None
        act = self.ex.servo(target, _yaw_of(self.u), speed, grip, tilt)
        self.timer += 1
        if self.phase in (0, 6):      # turned, too: a hand still turning drifts sideways on the way in
            want = X.down_frame_np(_yaw_of(self.u))
            want = _lean(*tilt) @ want if tilt is not None else want
            turned = float(np.linalg.norm(X.rot_error_np(want, self.ex.hand()[1])))
            nxt = (float(np.linalg.norm(target - tcp)) < tol and turned < self.TURNED) or self.timer >= X.PHASE_TIMEOUT
        elif self.phase in (2, 4):    # robosuite's fingers take about 10 steps to close on the bar
            nxt = self.timer >= (self.GRIP if self.phase == 2 else self.RELEASE)
        elif self.phase == 3:         # pulled far enough, out of steps, or the fingers shut on nothing
            nxt = self.finished() or self.timer >= X.STROKE_TIMEOUT or self.ex.finger_gap() < self.EMPTY
        else:
            nxt = float(np.linalg.norm(target - tcp)) < tol or self.timer >= X.PHASE_TIMEOUT
        done = False
        if nxt:
            self.phase, self.timer, self.anchor = self.phase + 1, 0, tcp
            if self.phase == 4 and not self.finished():
                self.phase = 0         # the pull ran out of steps (or slipped): again from the front
            if self.phase == 7:
                done = self.finished()
                self.phase = 7 if done else 0
        return act, done


@dataclasses.dataclass(frozen=True)
class Pull:
    """How the hand pulls one of LIBERO's drawers open: ``joint`` as ``Slide``'s; ``until``: the
    pull ends once the travel is below this; ``standoff``: where the hand turns, in front of the
    bar's centre; ``lean``:
    the hand's angle from pointing down, towards the cabinet (rad)."""

    joint: str
    until: float
    standoff: float = 0.10
    lean: float = 1.25


# LIBERO's drawers are open below -0.14 (default_open_ranges), their travel limited to -0.16
PULLS = {f"{level}_drawer": Pull(f"{level}_level", until=-0.15) for level in ("top", "middle", "bottom")}
