"""Per-task initial states, regenerated deterministically (like LIBERO's init files).

Three splits, from one generator with the same noise and disjoint seed streams:

* ``eval``: state i of a task comes from ``numpy.random.default_rng([INIT_STATES_VERSION, suite#,
  task, i])``, 50 per task. Policies are scored on these, as on LIBERO's fixed init files.
* ``train``: ``default_rng([INIT_STATES_VERSION, suite#, task, i, TRAIN_STREAM])``, 100 per task.
  Demonstrations start from these, so a policy never sees an evaluation state in training
  (tests/test_envs.py checks that no training state equals an evaluation state, task by task).
* ``val``: ``default_rng([INIT_STATES_VERSION, suite#, task, i, VAL_STREAM])``, 50 per task. No
  demonstration starts from these either: a run's checkpoints are compared on them
  (``cogvla eval --split val``), so that the one chosen is then scored on ``eval`` states that
  played no part in choosing it. (The same test checks all three pairs.)

Movable objects placed on the table get +-1.5 cm of xy noise and +-0.15 rad of yaw, stacked
objects +-0.5 cm, fixtures +-0.5 cm. The layout is then settled for 0.25 s in C MuJoCo with the
robot holding its home pose, so every state starts at rest. Changing layouts or noise means
bumping ``tasks.INIT_STATES_VERSION``.
"""

from __future__ import annotations

import dataclasses
import hashlib

import mujoco
import numpy as np

from envs import tasks as tasks_lib
from envs.objects import get as get_spec
from envs.scene import GRIPPER_OPEN, HOME_QPOS, TABLE_Z, Scene, instance_kind, park_position

SETTLE_STEPS = 50
TRAIN_STREAM = 1      # the train split's extra seed word
VAL_STREAM = 2        # the validation split's
STREAMS = {"eval": (), "train": (TRAIN_STREAM,), "val": (VAL_STREAM,)}


@dataclasses.dataclass(frozen=True)
class InitStates:
    qpos: np.ndarray        # (T, N, nq)
    mocap_pos: np.ndarray   # (T, N, nmocap, 3)
    mocap_quat: np.ndarray  # (T, N, nmocap, 4)

    def digest(self) -> str:
        h = hashlib.sha256()
        for a in (self.qpos, self.mocap_pos, self.mocap_quat):
            h.update(np.ascontiguousarray(a, np.float32).tobytes())
        return h.hexdigest()[:16]


def num_states(split: str) -> int:
    """Initial states per task of a split."""
    if split not in tasks_lib.SPLITS:
        raise ValueError(f"split: expected one of {list(tasks_lib.SPLITS)}, got {split!r}")
    return {"eval": tasks_lib.NUM_INIT_STATES, "train": tasks_lib.NUM_TRAIN_STATES, "val": tasks_lib.NUM_VAL_STATES}[split]


def yaw_quat(yaw: float) -> np.ndarray:
    return np.array([np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2)])


def _support_top(scene: Scene, d: mujoco.MjData, task, ref: str, inside: bool) -> tuple[np.ndarray, np.ndarray]:
    """World (centre xy, surface z) and rotation of a support named by a placement's ``on``."""
    from envs.predicates import region_ref  # local: predicates imports tasks/objects only
    if "/" in ref:
        r = region_ref(task, ref)
        b = scene.body(r.body)
        R = d.xmat[b].reshape(3, 3)
        c = d.xpos[b] + R @ np.asarray(r.pos)
        top = c + R @ np.array([0, 0, -r.half[2] if inside else r.half[2]])
        return top, R
    b = scene.body(ref)
    height = get_spec(instance_kind(ref)).half_extents[2]
    return d.xpos[b] + np.array([0, 0, height]), d.xmat[b].reshape(3, 3)


def generate(scene: Scene, num: int | None = None, settle: int = SETTLE_STEPS, split: str = "eval") -> InitStates:
    """``num`` states per task of ``split`` (default: the split's full count)."""
    full = num_states(split)          # checks the split
    num = full if num is None else num
    stream = STREAMS[split]
    m = scene.model
    tasks = tasks_lib.suite_tasks(scene.suite)
    suite_no = tasks_lib.SUITES.index(scene.suite)
    d = mujoco.MjData(m)
    qpos = np.zeros((len(tasks), num, m.nq))
    mpos = np.zeros((len(tasks), num, m.nmocap, 3))
    mquat = np.zeros((len(tasks), num, m.nmocap, 4))
    for t, task in enumerate(tasks):
        for i in range(num):
            rng = np.random.default_rng([tasks_lib.INIT_STATES_VERSION, suite_no, t, i, *stream])
            place(scene, d, task, rng)
            for _ in range(settle):
                mujoco.mj_step(m, d)
            d.qvel[:] = 0.0
            qpos[t, i], mpos[t, i], mquat[t, i] = d.qpos, d.mocap_pos, d.mocap_quat
    return InitStates(qpos, mpos, mquat)


def place(scene: Scene, d: mujoco.MjData, task, rng: np.random.Generator) -> None:
    """Write one perturbed layout of ``task`` into ``d`` (robot at home, others parked)."""
    m = scene.model
    mujoco.mj_resetData(m, d)
    d.qpos[scene.arm_qpos_adr] = HOME_QPOS
    d.qpos[scene.finger_qpos_adr] = GRIPPER_OPEN
    d.ctrl[scene.arm_act] = HOME_QPOS
    d.ctrl[scene.finger_act] = GRIPPER_OPEN
    for k, inst in enumerate(scene.instances):
        b = scene.body(inst.name)
        pos = np.asarray(park_position(k))
        if m.body_mocapid[b] >= 0:
            d.mocap_pos[m.body_mocapid[b]] = pos
            d.mocap_quat[m.body_mocapid[b]] = (1, 0, 0, 0)
        else:
            adr = m.jnt_qposadr[m.body_jntadr[b]]
            d.qpos[adr:adr + 3] = pos
            d.qpos[adr + 3:adr + 7] = (1, 0, 0, 0)
    for name, val in task.joints.items():
        inst, _, joint = name.partition("/")
        d.qpos[scene.joint_qpos_adr(f"{inst}/{get_spec(instance_kind(inst)).joints[joint].joint}")] = val
    # fixtures first, then objects on the table, then stacked objects (supports before dependents)
    order = sorted(task.layout.items(), key=lambda kv: (not get_spec(instance_kind(kv[0])).fixture,
                                                          kv[1].on is not None))
    for name, p in order:
        spec = get_spec(instance_kind(name))
        b = scene.body(name)
        noise = 0.005 if (spec.fixture or p.on) else 0.015
        dx, dy = rng.uniform(-noise, noise, 2)
        dyaw = 0.0 if spec.fixture else rng.uniform(-0.15, 0.15)
        mujoco.mj_kinematics(m, d)
        if p.on is None:
            pos = np.array([p.x + dx, p.y + dy, TABLE_Z])
            yaw = p.yaw + dyaw
        else:
            top, R = _support_top(scene, d, task, p.on, p.inside)
            pos = top + np.array([p.x + dx, p.y + dy, 0.002])
            yaw = p.yaw + dyaw + np.arctan2(R[1, 0], R[0, 0])
        if m.body_mocapid[b] >= 0:
            d.mocap_pos[m.body_mocapid[b]] = pos
            d.mocap_quat[m.body_mocapid[b]] = yaw_quat(yaw)
        else:
            adr = m.jnt_qposadr[m.body_jntadr[b]]
            d.qpos[adr:adr + 3] = pos
            d.qpos[adr + 3:adr + 7] = yaw_quat(yaw)
    mujoco.mj_forward(m, d)


def layout_overlaps(task, margin: float = 0.005) -> list[tuple[str, str]]:
    """Pairs of table-level objects in a task's nominal layout whose footprints overlap
    (rotated rectangles from half_extents, grown by the perturbation range plus ``margin``)."""

    def corners(name, p):
        hx, hy, _ = get_spec(instance_kind(name)).half_extents
        c, s = np.cos(p.yaw), np.sin(p.yaw)
        R = np.array([[c, -s], [s, c]])
        pts = np.array([[hx, hy], [hx, -hy], [-hx, hy], [-hx, -hy]]) @ R.T
        return pts + np.array([p.x, p.y])

    def separated(a, b, axes):
        for ax in axes:
            pa, pb = a @ ax, b @ ax
            if pa.max() + margin + 0.02 <= pb.min() or pb.max() + margin + 0.02 <= pa.min():
                return True
        return False

    placed = [(n, p) for n, p in task.layout.items() if p.on is None]
    out = []
    for i in range(len(placed)):
        for j in range(i + 1, len(placed)):
            (na, pa), (nb, pb) = placed[i], placed[j]
            A, B = corners(na, pa), corners(nb, pb)
            axes = [np.array([np.cos(y), np.sin(y)]) for p in (pa, pb) for y in (p.yaw, p.yaw + np.pi / 2)]
            if not separated(A, B, axes):
                out.append((na, nb))
    return out
