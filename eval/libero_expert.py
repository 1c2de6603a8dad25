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

The joint primitives (drawers, the stove's knob, the microwave's door) need LIBERO's handle
geometry, which this module does not map yet: ``LiberoExpert`` raises ``NotImplementedError``
for tasks that use them, naming the primitive.
"""

from __future__ import annotations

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
SUPPORTED = ("pick_place", "push")
# the supports LIBERO's scenes stand on: our main_table is whichever one the scene has
TABLES = ("main_table", "kitchen_table", "living_room_table", "study_table", "floor")
# OSC_POSE moves the hand a fraction of the commanded delta per control step (our servos all of
# it): the arm and wrist actions are scaled by this, then clipped to [-1, 1]
GAIN = 2.0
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


def _subtree(m, root: int) -> list[int]:
    out = [root]
    for b in range(root + 1, m.nbody):
        p = b
        while p > 0 and p != root:
            p = int(m.body_parentid[p])
        if p == root:
            out.append(b)
    return out


def collision_box(m, d, body: int, frame: np.ndarray | None = None):
    """(lo, hi, frame): the box of the body's colliding geoms (its subtree's), in ``frame`` (3x3,
    default the body's upright yaw frame) about the body's origin."""
    R = np.asarray(d.xmat[body]).reshape(3, 3)
    frame = _yaw_frame(R) if frame is None else frame
    o = np.asarray(d.xpos[body])
    signs = np.array([[i, j, k] for i in (-1, 1) for j in (-1, 1) for k in (-1, 1)], float)
    pts = []
    for b in _subtree(m, body):
        for g in range(int(m.body_geomadr[b]), int(m.body_geomadr[b] + m.body_geomnum[b])):
            if m.geom_contype[g] == 0 and m.geom_conaffinity[g] == 0:
                continue
            c, h = m.geom_aabb[g, :3], m.geom_aabb[g, 3:]
            gR = np.asarray(d.geom_xmat[g]).reshape(3, 3)
            pts.append(np.asarray(d.geom_xpos[g]) + (c + signs * h) @ gR.T)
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
                f"primitive yet (only {', '.join(SUPPORTED)}): LIBERO's drawer handles, knob and door are not mapped")
        self.m = env.env.sim.model._model
        self._mj = mujoco
        self.eef_site = self._id("site", "gripper0_grip_site")
        self.fingers = (self._id("body", "gripper0_leftfinger"), self._id("body", "gripper0_rightfinger"))

    def _id(self, kind: str, name: str) -> int:
        obj = {"body": self._mj.mjtObj.mjOBJ_BODY, "site": self._mj.mjtObj.mjOBJ_SITE}[kind]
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

    def _body(self, ours: str) -> int:
        return self._id("body", f"{libero_name(ours)}_main")

    def reset(self) -> None:
        import jax.numpy as jnp

        m, d = self.m, self.env.env.sim.data._data
        tab = X.zero_table(1)
        self.parts: list = []
        for k, st in enumerate(self.program):
            base = 1 + PER_PRIM * k
            spec = get_spec(instance_kind(st.obj))
            obj = _Part(m, d, self._body(st.obj), round_=_is_round(spec))
            tab["kind"][0, k] = X.KINDS[st.kind]
            tab["obj"][0, k] = base + OBJ
            tab["offset"][0, k] = st.offset
            tab["lift"][0, k] = st.lift
            tab["front"][0, k] = st.front
            tab["radius"][0, k] = obj.half[0]
            tab["height"][0, k] = obj.half[2]
            if spec.grasp is not None:
                tab["grasp"][0, k], tab["grasp_yaw"][0, k] = scaled_grasp(spec, st, obj.half)
            root_name, _, region = st.target.partition("/")
            if region:
                tgt = _Site(m, self._region_site(root_name, region))
                inside = X.get_region_is_container(st.target)
                tab["tgt_local"][0, k] = (0.0, 0.0, -tgt.half[2] if inside else tgt.half[2])
            else:
                tgt = _Part(m, d, self._body(st.target))
                tab["tgt_local"][0, k] = (0.0, 0.0, tgt.half[2])
            tab["tgt"][0, k] = base + TGT
            root = None
            if root_name != "main_table":
                root = _Part(m, d, self._body(root_name))
                tab["root"][0, k] = base + ROOT
                tab["root_h"][0, k] = root.half[2]
            self.parts += [obj, tgt, root]
        tab["n_prims"] = np.array([len(self.program)], np.int32)
        self.fields = {k: jnp.asarray(v) for k, v in tab.items()}
        # the support surface: where most of the scene's free objects rest at the start (one held up
        # by a stove or in a drawer does not move it)
        free = sorted({int(m.jnt_bodyid[j]) for j in range(m.njnt) if m.jnt_type[j] == self._mj.mjtJoint.mjJNT_FREE})
        z = [_Part(m, d, b).pose(d)[0][2] for b in free]
        self.dz = float(np.median(z)) - TABLE_Z
        # the finger-closing axis in the grip site's frame (ours is the hand frame's y axis)
        Rs = np.asarray(d.site_xmat[self.eef_site]).reshape(3, 3)
        close = np.asarray(d.xpos[self.fingers[0]]) - np.asarray(d.xpos[self.fingers[1]])
        y = Rs.T @ (close / np.linalg.norm(close))
        y = np.round(y)
        if np.abs(y).sum() != 1:
            raise LiberoExpertError(f"the gripper's fingers close along {y} of the grip site's frame, not along an axis")
        zc = np.array([0.0, 0.0, 1.0])
        self.C = np.stack([np.cross(y, zc), y, zc], axis=1)    # grip site frame -> our hand frame
        self.state = (jnp.zeros((), jnp.int32), jnp.zeros((), jnp.int32), jnp.zeros((), jnp.int32),
                      jnp.zeros(3, jnp.float32))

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

    def act(self) -> np.ndarray:
        act, *state = _jitted_step()(self.fields, *self.state, self.view())
        self.state = tuple(state)
        act = np.array(act, np.float64)
        act[:6] = np.clip(act[:6] * self.gain, -1.0, 1.0)
        return act

    @property
    def phase(self) -> tuple[int, int]:
        return int(self.state[0]), int(self.state[1])
