"""LIBERO's success predicates (On, In, Open, Close, Turnon), compiled into static per-suite
tables and evaluated batched under jit.

Semantics (LIBERO's):
* On(a, object b): b is below a, they touch, and their xy distance is under 0.03 m.
* On(a, region): in the region frame a's z is in (size_z - 0.005, size_z + 0.10) and
  |x|, |y| < size_xy; the region's fixture (or the table) touches a.
* In(a, region): a's position is inside the region box with its lower z bound lowered by 0.01,
  and a touches the region's fixture part.
* Open/Close: drawer qpos < -0.14 / > 0.0; door qpos < -1.3 / > -0.005. Turnon: knob qpos >= 0.5.
Positions are body origins (the bottom centre of every object). Contact comes from MuJoCo contact
sensors, one per (geom of a, geom of b) pair, so the same code runs on MJX-JAX, MJX-Warp and C MuJoCo.
"""

from __future__ import annotations

import dataclasses

import jax.numpy as jnp
import numpy as np

from envs import tasks as tasks_lib
from envs.objects import get as get_spec
from envs.scene import instance_kind

NONE, ON_OBJ, ON_REGION, IN_REGION, Q_BELOW, Q_ABOVE = range(6)
MAX_GOALS = 3
MAX_SENSORS = 24
THRESHOLDS = {("drawer", "Open"): -0.14, ("drawer", "Close"): 0.0, ("door", "Open"): -1.3,
              ("door", "Close"): -0.005, ("knob", "Turnon"): 0.5 - 1e-6}
TABLE_REGION_HZ = 0.01


@dataclasses.dataclass(frozen=True)
class RegionRef:
    body: str                 # body name in the scene
    pos: tuple[float, float, float]
    half: tuple[float, float, float]
    geoms: tuple[str, ...]    # scene geom names that count as touching the region


def region_ref(task: tasks_lib.Task, ref: str) -> RegionRef:
    """Resolve "instance/region" or "main_table/<region>" of a task to scene names."""
    inst, _, region = ref.partition("/")
    if inst == "main_table":
        r = task.table_regions[region]
        return RegionRef("main_table", (r.x, r.y, -TABLE_REGION_HZ), (r.hx, r.hy, TABLE_REGION_HZ),
                         ("main_table/top",))
    spec = get_spec(instance_kind(inst))
    if region not in spec.regions:
        raise KeyError(f"{inst}: no region {region!r}; it has {sorted(spec.regions)}")
    r = spec.regions[region]
    body = f"{inst}/{r.body}" if r.body else inst
    return RegionRef(body, tuple(r.pos), tuple(r.half_size), tuple(f"{inst}/{g}" for g in r.contact_geoms))


def object_geoms(inst: str) -> tuple[str, ...]:
    spec = get_spec(instance_kind(inst))
    return tuple(f"{inst}/{g}" for g in spec.contact_geoms)


def sensor_pairs_for(suite: str) -> list[tuple[str, str]]:
    """Every (geom1, geom2) contact sensor the suite's goals read, in a fixed order."""
    pairs: list[tuple[str, str]] = []
    for task in tasks_lib.suite_tasks(suite):
        for g in task.goals:
            for p in _goal_pairs(task, g):
                if p not in pairs:
                    pairs.append(p)
    return pairs


def _goal_pairs(task, g) -> list[tuple[str, str]]:
    if g.pred == "On" and "/" not in g.b:
        other = object_geoms(g.b)
    elif g.pred in ("On", "In"):
        other = region_ref(task, g.b).geoms
    else:
        return []
    return [(a, b) for a in object_geoms(g.a) for b in other]


@dataclasses.dataclass(frozen=True)
class GoalTable:
    """Static arrays, shape (num_tasks, MAX_GOALS[, ...])."""

    kind: np.ndarray      # int32
    a_body: np.ndarray    # int32
    b_body: np.ndarray    # int32 (object b, or the region's body)
    r_pos: np.ndarray     # (T, G, 3) region centre in b_body's frame
    r_half: np.ndarray    # (T, G, 3)
    qadr: np.ndarray      # int32
    thresh: np.ndarray    # float32
    sensors: np.ndarray   # (T, G, MAX_SENSORS) int32, -1 padded


def compile_goals(scene) -> GoalTable:
    tasks = tasks_lib.suite_tasks(scene.suite)
    T = len(tasks)
    z = lambda *s, dt=np.int32: np.zeros((T, MAX_GOALS, *s), dt)  # noqa: E731
    kind, a_body, b_body, qadr = z(), z(), z(), z()
    r_pos, r_half, thresh = z(3, dt=np.float32), z(3, dt=np.float32), z(dt=np.float32)
    sensors = np.full((T, MAX_GOALS, MAX_SENSORS), -1, np.int32)
    for t, task in enumerate(tasks):
        if len(task.goals) > MAX_GOALS:
            raise ValueError(f"{task.name}: more than {MAX_GOALS} goals")
        for k, g in enumerate(task.goals):
            if g.pred in ("On", "In"):
                a_body[t, k] = scene.body(g.a)
                pairs = _goal_pairs(task, g)
                if len(pairs) > MAX_SENSORS:
                    raise ValueError(f"{task.name}: goal {g.text()} needs {len(pairs)} contact sensors")
                sensors[t, k, :len(pairs)] = [scene.sensor_index(*p) for p in pairs]
                if g.pred == "On" and "/" not in g.b:
                    kind[t, k], b_body[t, k] = ON_OBJ, scene.body(g.b)
                else:
                    r = region_ref(task, g.b)
                    kind[t, k] = ON_REGION if g.pred == "On" else IN_REGION
                    b_body[t, k], r_pos[t, k], r_half[t, k] = scene.body(r.body), r.pos, r.half
            else:
                inst, _, joint = g.a.partition("/")
                jspec = get_spec(instance_kind(inst)).joints[joint]
                qadr[t, k] = scene.joint_qpos_adr(f"{inst}/{jspec.joint}")
                thresh[t, k] = THRESHOLDS[(jspec.kind, g.pred)]
                kind[t, k] = Q_BELOW if g.pred == "Open" else Q_ABOVE
    return GoalTable(kind, a_body, b_body, r_pos, r_half, qadr, thresh, sensors)


def goal_status(table: GoalTable, task_id, xpos, xmat, qpos, sensordata):
    """Per-goal truth for one environment: (MAX_GOALS,) bool (padding slots are True)."""
    kind = jnp.asarray(table.kind)[task_id]
    a = jnp.asarray(table.a_body)[task_id]
    b = jnp.asarray(table.b_body)[task_id]
    pa, pb, Rb = xpos[a], xpos[b], xmat[b]
    sens = jnp.asarray(table.sensors)[task_id]
    found = jnp.where(sens >= 0, sensordata[jnp.maximum(sens, 0)] > 0, False)
    touch = found.any(-1)
    on_obj = touch & (pa[:, 2] > pb[:, 2]) & (jnp.linalg.norm(pa[:, :2] - pb[:, :2], axis=-1) < 0.03)
    center = pb + jnp.einsum("gij,gj->gi", Rb, jnp.asarray(table.r_pos)[task_id])
    local = jnp.einsum("gji,gj->gi", Rb, pa - center)
    half = jnp.asarray(table.r_half)[task_id]
    in_xy = (jnp.abs(local[:, :2]) < half[:, :2]).all(-1)
    on_region = touch & in_xy & (local[:, 2] > half[:, 2] - 0.005) & (local[:, 2] < half[:, 2] + 0.10)
    in_region = touch & in_xy & (local[:, 2] > -half[:, 2] - 0.01) & (local[:, 2] < half[:, 2])
    q = qpos[jnp.asarray(table.qadr)[task_id]]
    th = jnp.asarray(table.thresh)[task_id]
    return jnp.select([kind == ON_OBJ, kind == ON_REGION, kind == IN_REGION, kind == Q_BELOW, kind == Q_ABOVE],
                      [on_obj, on_region, in_region, q < th, q > th], True)
