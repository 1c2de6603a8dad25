"""LIBERO's own scenes, exported once from a live LIBERO env, and a C-MuJoCo stepper that reproduces
LIBERO's ``env.step`` on them (issue 24).

``export_task`` builds LIBERO's cameraless ``ControlEnv`` for a task on the CPU, seeds it, resets it
and writes to a cache directory:

- the scene MJCF: the text robosuite compiled the live sim from (``env.env.model.get_xml()``, the
  task model's XML, which ``_initialize_sim`` passes to ``MjModel.from_xml_string``), with the edits
  LIBERO makes to the compiled model afterwards written into it. LIBERO's reset places the fixtures
  (cabinets, stoves, ...) by writing ``sim.model.body_pos``/``body_quat``, sampled afresh on every
  reset, and ``visualize`` hides robosuite's sites by negating their ``site_rgba`` alpha. robosuite's
  own ``env.sim.model.get_xml()`` (``mj_saveLastXML``) is not used: it rounds numbers (armature by
  3e-6, inertias) and reads MuJoCo's global last-loaded model.
- a JSON sidecar (``load_scene`` reads and checks it) with what a stepper needs (arm, gripper,
  controller, timing), LIBERO's 50 init states of the task and a content hash over the XML text and
  the bytes of every asset file it names.

Fixture poses are not part of LIBERO's init states (robosuite flattened sim states: time, qpos,
qvel): each ``env.reset()`` samples them, so an evaluation's scene differs from episode to episode by
up to a few cm. An export holds those of the first reset after ``env.seed(seed)``.

``CStepper`` runs one policy step as robosuite's ``env.step`` does (environments/base.py ``step``,
robots/single_arm.py ``control``): for each of the 25 substeps ``mj_forward``, the OSC goal on the
first substep (``osc.goal``), OSC torques on every substep (``osc.torques``), the gripper's
``format_action`` and ctrl, then ``mj_step``. The controller's and gripper's memory between steps
(orientation goal, the gripper's ``current_action``) is a ``ControlState`` the caller carries.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import os
import tempfile
import warnings
import xml.etree.ElementTree as ET
from pathlib import Path
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from envs.libero import osc
from envs.libero import real as lib

FORMAT = 2                           # 2: arm.hand_body, the observation clock, the goal
STATE_LAYOUT = "robosuite MjSimState.flatten(): [time, qpos (nq), qvel (nv)]; no act, ctrl or warmstart"
GRIPPER_SIGNS = (-1.0, 1.0)          # PandaGripper.format_action: finger 1 closes down, finger 2 up

# Fields in which the exported XML, compiled afresh, differs from the live model, and why that does
# not matter. MuJoCo computes them at compile time from the fixtures' poses, which LIBERO sets after
# compiling (the live model keeps the values for the compile-time poses):
EXPECTED_DIFFERENCES = {
    "body_ipos": "inertial frame of the massless fixture root bodies LIBERO moves (mass 0: no dynamics)",
    "body_iquat": "as body_ipos",
    "body_sameframe": "as body_ipos (a flag for the same massless bodies)",
    "cam_poscom0": "camera offsets from the subtree com at qpos0: only 'trackcom' cameras, rendering",
    "light_poscom0": "as cam_poscom0, for lights",
    "body_invweight0": "compile-time inverse weights, rounding (~1e-17): the constraint regularizer's scale",
    "dof_invweight0": "as body_invweight0",
    "dof_M0": "as body_invweight0 (diagonal of the mass matrix at qpos0)",
}
_ROUNDING = ("body_invweight0", "dof_invweight0", "dof_M0")
_ROUNDING_RTOL = 1e-12
_BAKED_EDITS = {"body_pos": ("body", "pos"), "body_quat": ("body", "quat"), "site_rgba": ("site", "rgba"),
                "geom_rgba": ("geom", "rgba")}


class SceneError(ValueError):
    """An exported scene (its XML or sidecar) that is missing, damaged or does not match."""


# ---------------------------------------------------------------------- the exported scene

@dataclasses.dataclass(frozen=True)
class ArmSpec:
    joints: tuple[str, ...]              # robosuite's robot_joints
    joint_ids: tuple[int, ...]
    qpos_adr: tuple[int, ...]
    dof_adr: tuple[int, ...]
    actuators: tuple[str, ...]           # torque actuators, in joint order
    actuator_ids: tuple[int, ...]
    torque_low: tuple[float, ...]        # robosuite's torque_limits (the actuators' ctrlrange)
    torque_high: tuple[float, ...]
    initial_joint: tuple[float, ...]     # the controller's null-space posture
    reset_qpos: tuple[float, ...]        # robot.init_qpos, set by env.reset()
    eef_site: str                        # the controller's eef_name
    eef_site_id: int
    hand_body: str                       # robot_model.eef_name: the body whose xquat is LIBERO's robot0_eef_quat
    hand_body_id: int


@dataclasses.dataclass(frozen=True)
class GripperSpec:
    model_class: str                     # robosuite's gripper class (only PandaGripper is ported)
    joints: tuple[str, ...]
    qpos_adr: tuple[int, ...]
    dof_adr: tuple[int, ...]
    actuators: tuple[str, ...]
    actuator_ids: tuple[int, ...]
    ctrl_low: tuple[float, ...]          # actuator_ctrlrange, which grip_action maps [-1, 1] onto
    ctrl_high: tuple[float, ...]
    speed: float                         # format_action's step per substep
    reset_qpos: tuple[float, ...]        # gripper.init_qpos, set by env.reset()


@dataclasses.dataclass(frozen=True)
class Fixture:
    body: str                            # a body LIBERO's reset places by editing the compiled model
    pos: tuple[float, ...]
    quat: tuple[float, ...]


@dataclasses.dataclass(frozen=True)
class TaskScene:
    """One exported LIBERO task: paths and what a stepper needs (``load_scene`` reads it)."""

    suite: str                           # LIBERO's suite name (libero_spatial, ...)
    task: int
    task_name: str
    language: str
    seed: int                            # the env.seed before the reset that placed the fixtures
    xml_path: Path
    sidecar_path: Path
    hash: str                            # sha256 over the XML text and its asset files' bytes
    nq: int
    nv: int
    nu: int
    na: int
    arm: ArmSpec
    gripper: GripperSpec
    osc_config: osc.OscConfig
    control_freq: float
    model_timestep: float
    substeps: int
    free_bodies: tuple[str, ...]         # bodies on free joints (the movable objects)
    fixtures: tuple[Fixture, ...]
    assets: tuple[str, ...]              # absolute paths of the asset files the XML names
    observed_substep: int                # the substep after whose mj_step robosuite samples the observation
    goal: object                         # envs.libero.goals.GoalSpec: LIBERO's success check in model ids
    init_states: np.ndarray = dataclasses.field(compare=False, repr=False)   # (50, 1 + nq + nv)

    @property
    def num_init_states(self) -> int:
        return int(self.init_states.shape[0])

    def model(self):
        """The scene as a ``mujoco.MjModel``, compiled from the exported XML."""
        import mujoco

        return mujoco.MjModel.from_xml_path(str(self.xml_path))

    def init_state(self, i: int) -> tuple[np.ndarray, np.ndarray]:
        """LIBERO's init state ``i`` as (qpos (nq,), qvel (nv,))."""
        n = self.num_init_states
        if not isinstance(i, (int, np.integer)) or isinstance(i, bool) or not 0 <= i < n:
            raise IndexError(f"init_state: expected an int index in [0, {n}) for {self.suite} task {self.task}, "
                             f"got {i!r}")
        s = self.init_states[int(i)]
        return s[1:1 + self.nq].copy(), s[1 + self.nq:].copy()


def default_cache() -> str:
    """Where exports are cached unless a command says otherwise: ~/.cache/cogvla/libero-scenes."""
    return os.path.join(os.path.expanduser("~"), ".cache", "cogvla", "libero-scenes")


def _sha256_file(path: str) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


_file_digest = _sha256_file          # one name for the tests to replace


def asset_files(xml_text: str) -> tuple[str, ...]:
    """The asset files (meshes, textures, height fields, skins) an MJCF text names, sorted. The
    exported scenes name them by absolute path; relative ones are refused."""
    files = sorted({e.get("file") for e in ET.fromstring(xml_text).iter() if e.get("file")})
    rel = [f for f in files if not os.path.isabs(f)]
    if rel:
        raise NotImplementedError(f"asset files named by relative path are not supported (meshdir/texturedir "
                                  f"resolution is not ported): {rel[:3]}")
    return tuple(files)


def content_hash(xml_text: str, assets) -> str:
    """sha256 over the XML text and, for each asset file, its path and the sha256 of its bytes."""
    h = hashlib.sha256(b"cogvla libero scene v%d\0" % FORMAT)
    h.update(xml_text.encode())
    for path in sorted(assets):
        if not os.path.isfile(path):
            raise SceneError(f"asset file {path} is missing")
        h.update(b"\0" + path.encode() + b"\0" + _file_digest(path).encode())
    return h.hexdigest()


def _atomic_write(path: Path, text: str) -> None:
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "w") as f:
            f.write(text)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


# ---------------------------------------------------------------------- comparing models

def model_differences(a, b) -> dict[str, float]:
    """{field: max |a - b|} over every array of two MjModels, their options and statistics
    (inf where shapes differ); fields that are equal are left out."""
    out = {}

    def cmp(name, x, y):
        x, y = np.asarray(x), np.asarray(y)
        if x.shape != y.shape:
            out[name] = math.inf
        elif not np.array_equal(x, y, equal_nan=True):
            out[name] = float(np.abs(x.astype(np.float64) - y.astype(np.float64)).max())

    for name in dir(a):
        if name.startswith("_"):
            continue
        x = getattr(a, name)
        if isinstance(x, np.ndarray) or isinstance(x, (int, float)) and not isinstance(x, bool):
            cmp(name, x, getattr(b, name))
    for group in ("opt", "stat"):
        ga, gb = getattr(a, group), getattr(b, group)
        for name in dir(ga):
            if not name.startswith("_") and isinstance(getattr(ga, name), (np.ndarray, int, float)):
                cmp(f"{group}.{name}", getattr(ga, name), getattr(gb, name))
    return out


def unexpected_differences(live, exported) -> dict[str, float]:
    """The differences ``EXPECTED_DIFFERENCES`` does not explain: any other field, the inertial frame
    of a body with mass, or compile-time weights beyond rounding."""
    diffs = model_differences(live, exported)
    bad = {k: v for k, v in diffs.items() if k not in EXPECTED_DIFFERENCES}
    if any(k in diffs for k in ("body_ipos", "body_iquat", "body_sameframe")):
        moved = np.any(live.body_ipos != exported.body_ipos, 1) | np.any(live.body_iquat != exported.body_iquat, 1) \
            | (live.body_sameframe != exported.body_sameframe)
        if np.any(live.body_mass[moved] != 0) or np.any(live.body_inertia[moved] != 0):
            bad["body_ipos"] = diffs.get("body_ipos", 0.0)
    for k in _ROUNDING:
        if k in diffs:
            x, y = getattr(live, k), getattr(exported, k)
            if not np.allclose(x, y, rtol=_ROUNDING_RTOL, atol=0):
                bad[k] = diffs[k]
    return bad


def _bake_edits(xml_text: str, live, compiled) -> tuple[str, dict[str, list[str]]]:
    """The XML with the live model's post-compile edits (``_BAKED_EDITS``) written into it."""
    root = ET.fromstring(xml_text)
    diffs = model_differences(live, compiled)
    other = sorted(set(diffs) - set(_BAKED_EDITS))
    if other:
        raise NotImplementedError(f"LIBERO changed the compiled model's {other} after compiling; exporting such "
                                  f"edits is not implemented (only {sorted(_BAKED_EDITS)})")
    baked: dict[str, list[str]] = {}
    for field in sorted(set(diffs) & set(_BAKED_EDITS)):
        tag, attr = _BAKED_EDITS[field]
        x, y = getattr(live, field), getattr(compiled, field)
        for i in np.where(np.any(x != y, axis=1))[0]:
            name = getattr(live, tag)(int(i)).name
            elems = [e for e in root.iter(tag) if e.get("name") == name]
            if not name or len(elems) != 1:
                raise SceneError(f"cannot write {field}[{i}] into the XML: expected one <{tag}> named {name!r}, "
                                 f"found {len(elems)}")
            elems[0].set(attr, " ".join(repr(float(v)) for v in x[i]))
            baked.setdefault(field, []).append(name)
    return ET.tostring(root, encoding="unicode"), baked


# ---------------------------------------------------------------------- building LIBERO's env

def _task_info(suite: str, task: int):
    """(LIBERO suite name, its benchmark task, bddl path, init states) after checking both names."""

    ours = lib.suite_name(suite) if isinstance(suite, str) else None
    if ours not in lib.LIBERO_SUITES:
        raise ValueError(f"suite: expected one of {sorted(lib.LIBERO_SUITES)} or LIBERO's "
                         f"{sorted(lib.LIBERO_SUITES.values())}, got {suite!r}")
    if not isinstance(task, (int, np.integer)) or isinstance(task, bool):
        raise ValueError(f"task: expected an int task index, got {task!r}")
    lib.require_libero()
    with lib.quiet_stdout():
        from libero.libero import benchmark, get_libero_path

        name = lib.LIBERO_SUITES[ours]
        bench = benchmark.get_benchmark_dict()[name]()
        if not 0 <= task < bench.n_tasks:
            raise ValueError(f"task: expected an index in [0, {bench.n_tasks}) for {name}, got {task}")
        t = bench.get_task(int(task))
        bddl = os.path.join(get_libero_path("bddl_files"), t.problem_folder, t.bddl_file)
        states = np.asarray(bench.get_task_init_states(int(task)), np.float64)
    return name, t, bddl, states


def build_env(suite: str, task: int):
    """LIBERO's ControlEnv for a task with OffScreenRenderEnv's physics and controller, no cameras."""
    import logging


    _, _, bddl, _ = _task_info(suite, task)
    log = logging.getLogger("robosuite_logs")
    log.disabled = True          # robosuite warns at import that it has no private macro file
    try:
        with lib.quiet_stdout(), warnings.catch_warnings():
            warnings.filterwarnings("ignore", "The 'warn' method is deprecated", DeprecationWarning)  # ... by Logger.warn
            from libero.libero.envs.env_wrapper import ControlEnv

            return ControlEnv(bddl_file_name=bddl, use_camera_obs=False, has_offscreen_renderer=False)
    finally:
        log.disabled = False


def _source(suite: str, task: int, seed: int, bddl: str, states: np.ndarray) -> dict:
    """What the export depends on besides its XML and assets: a changed value means a new export."""

    return dict(format=FORMAT, suite=suite, task=int(task), seed=int(seed), bddl_file=bddl,
                bddl_sha256=_sha256_file(bddl), init_states_sha256=hashlib.sha256(states.tobytes()).hexdigest(),
                init_states_shape=list(states.shape), versions=lib.versions())


def _gripper_spec(m, robot) -> GripperSpec:
    from robosuite.models.grippers.panda_gripper import PandaGripper

    g = robot.gripper
    if type(g).format_action is not PandaGripper.format_action or g.dof != 1:
        raise NotImplementedError(f"gripper {type(g).__name__}: only PandaGripper's format_action is ported")
    ids = [m.actuator(a).id for a in g.actuators]
    jids = [m.joint(j).id for j in robot.gripper_joints]
    return GripperSpec(model_class=type(g).__name__, joints=tuple(robot.gripper_joints),
                       qpos_adr=tuple(int(m.jnt_qposadr[j]) for j in jids),
                       dof_adr=tuple(int(m.jnt_dofadr[j]) for j in jids),
                       actuators=tuple(g.actuators), actuator_ids=tuple(ids),
                       ctrl_low=tuple(float(x) for x in m.actuator_ctrlrange[ids, 0]),
                       ctrl_high=tuple(float(x) for x in m.actuator_ctrlrange[ids, 1]),
                       speed=float(g.speed), reset_qpos=tuple(float(x) for x in g.init_qpos))


def _controller_config(c: dict) -> dict:
    skip = {"sim", "eef_name", "joint_indexes", "actuator_range", "robot_name", "ndim"}
    return {k: (np.asarray(v).tolist() if isinstance(v, (np.ndarray, tuple, list)) else v)
            for k, v in c.items() if k not in skip}


def _sidecar(env, name, t, task, seed, states, source, xml_file, digest, assets, baked, diffs) -> dict:
    import mujoco

    m = env.sim.model._model
    base = env.env
    if base._xml_processor is not None:
        raise NotImplementedError("an env with an XML processor (robosuite's set_xml_processor) is not supported")
    if len(base.robots) != 1:
        raise NotImplementedError(f"only one-robot tasks are supported, this one has {len(base.robots)}")
    r = base.robots[0]
    c = r.controller
    if states.ndim != 2 or states.shape[1] != 1 + m.nq + m.nv:
        raise SceneError(f"{name} task {task}: init states of shape {states.shape}, expected (N, 1 + nq + nv = "
                         f"{1 + m.nq + m.nv}) ({STATE_LAYOUT})")
    jids = [m.joint(j).id for j in r.robot_joints]
    acts = [int(i) for i in r._ref_joint_actuator_indexes]
    low, high = r.torque_limits
    arm = ArmSpec(joints=tuple(r.robot_joints), joint_ids=tuple(jids),
                  qpos_adr=tuple(int(m.jnt_qposadr[j]) for j in jids), dof_adr=tuple(int(m.jnt_dofadr[j]) for j in jids),
                  actuators=tuple(m.actuator(i).name for i in acts), actuator_ids=tuple(acts),
                  torque_low=tuple(map(float, low)), torque_high=tuple(map(float, high)),
                  initial_joint=tuple(map(float, c.initial_joint)), reset_qpos=tuple(map(float, r.init_qpos)),
                  eef_site=c.eef_name, eef_site_id=int(m.site(c.eef_name).id),
                  hand_body=r.robot_model.eef_name, hand_body_id=int(m.body(r.robot_model.eef_name).id))
    free = [m.body(int(m.jnt_bodyid[j])).name for j in range(m.njnt) if m.jnt_type[j] == mujoco.mjtJoint.mjJNT_FREE]
    fixtures = [dict(body=b, pos=m.body(b).pos.tolist(), quat=m.body(b).quat.tolist())
                for b in sorted(set(baked.get("body_pos", [])) | set(baked.get("body_quat", [])))]
    return dict(
        format=FORMAT, suite=name, task=int(task), task_name=t.name, language=t.language, seed=int(seed),
        hash=digest, xml_file=xml_file, assets=list(assets), source=source,
        sizes=dict(nq=m.nq, nv=m.nv, nu=m.nu, na=m.na),
        arm=dataclasses.asdict(arm), gripper=dataclasses.asdict(_gripper_spec(m, r)),
        controller=_controller_config(r.controller_config),
        control=dict(control_freq=float(base.control_freq), model_timestep=float(base.model_timestep),
                     substeps=int(base.control_timestep / base.model_timestep)),
        free_bodies=free, fixtures=fixtures,
        export=dict(xml_source="env.env.model.get_xml() (the text robosuite compiled the live sim from)",
                    baked_edits=baked, live_model_differences=diffs),
        init_states=dict(layout=STATE_LAYOUT, shape=list(states.shape), states=states.tolist()))


def _observation_timing(env, states: np.ndarray) -> dict:
    """robosuite's observables' sampling clock after ``set_init_state`` (what an episode starts from):
    every observable samples its sensor in the update after some substep's ``sim.step``, on one clock."""
    env.set_init_state(states[0])
    clocks = {(ob._sampling_timestep, ob._time_since_last_sample, ob._sampled, ob._current_delay)
              for ob in env.env._observables.values() if ob.is_enabled()}
    if len(clocks) != 1:
        raise NotImplementedError(f"observables on {len(clocks)} different sampling clocks: only one is ported")
    period, timer, sampled, delay = clocks.pop()
    return dict(sampling_timestep=float(period), timer=float(timer), sampled=bool(sampled), delay=float(delay))


def observed_substep(timing: dict, substeps: int, model_timestep: float, steps: int = 5000) -> int:
    """The substep (0-based) after whose ``mj_step`` robosuite's observables sample, in every policy step:
    robosuite's ``Observable.update`` clock (float64, as it runs) over ``steps`` policy steps. After that
    ``mj_step`` the sim's kinematics (site and body poses, what a camera sees) are those of the substep's
    start and qpos is one integration further. Raises NotImplementedError if the substep drifts."""
    if timing["delay"] != 0.0:
        raise NotImplementedError(f"observation delay {timing['delay']}: only undelayed sampling is ported")
    period, t, sampled = timing["sampling_timestep"], timing["timer"], timing["sampled"]
    seen = set()
    for k in range(steps * substeps):
        t += model_timestep
        if not sampled and period >= t:
            seen.add(k % substeps)
            sampled = True
        if t >= period:
            if not sampled:
                seen.add(k % substeps)
            t %= period
            sampled = False
    if len(seen) != 1:
        raise NotImplementedError(f"robosuite's observations are sampled at substeps {sorted(seen)} of different "
                                  f"policy steps: only a fixed substep is ported")
    return seen.pop()


def export_task(suite: str, task: int, cache_dir, *, seed: int = 0, env=None) -> TaskScene:
    """LIBERO's scene for a task (our suite name or LIBERO's), exported to ``cache_dir``, or reused from
    it without building an env when the sources (bddl file, init states, package versions, seed), the
    XML and the assets' bytes are unchanged. Files: ``<suite>-taskNN-seedS.json``, the sidecar, and
    ``<suite>-taskNN-seedS-<hash>.xml``; a re-export with a new hash leaves the older XML in place.
    ``env``: an already built ``build_env(suite, task)`` to export from (it is seeded and reset);
    otherwise one is built and closed. A damaged sidecar in the cache raises ``SceneError``."""
    import mujoco

    if not isinstance(seed, (int, np.integer)) or isinstance(seed, bool):
        raise ValueError(f"seed: expected an int, got {seed!r}")
    name, t, bddl, states = _task_info(suite, task)
    cache = Path(cache_dir)
    cache.mkdir(parents=True, exist_ok=True)
    stem = f"{name}-task{int(task):02d}-seed{int(seed)}"
    sidecar_path = cache / f"{stem}.json"
    source = _source(name, task, seed, bddl, states)
    cached = _cached(sidecar_path, source)
    if cached is not None:
        return cached

    own = env is None
    env = build_env(suite, task) if own else env
    got = getattr(getattr(env, "env", None), "bddl_file_name", None)
    if not own and (got is None or os.path.realpath(got) != os.path.realpath(bddl)):
        raise ValueError(f"env: expected LIBERO's ControlEnv for {name} task {task} ({bddl}), got one for {got!r}")
    try:
        env.seed(int(seed))
        env.reset()
        live = env.sim.model._model
        src = env.env.model.get_xml()
        xml_text, baked = _bake_edits(src, live, mujoco.MjModel.from_xml_string(src))
        exported = mujoco.MjModel.from_xml_string(xml_text)
        bad = unexpected_differences(live, exported)
        if bad:
            raise SceneError(f"{name} task {task}: the exported XML does not reproduce the live model in {bad}")
        assets = asset_files(xml_text)
        digest = content_hash(xml_text, assets)
        xml_file = f"{stem}-{digest[:16]}.xml"
        meta = _sidecar(env, name, t, task, seed, states, source, xml_file, digest, assets, baked,
                        model_differences(live, exported))
        from envs.libero import goals

        meta["goal"] = goals.compile_goals(env).to_json()
        meta["observation"] = _observation_timing(env, states)
    finally:
        if own:
            env.close()
    _atomic_write(cache / xml_file, xml_text)      # the XML first: a sidecar never names a missing file
    _atomic_write(sidecar_path, json.dumps(meta, indent=1))
    return load_scene(sidecar_path)


# ---------------------------------------------------------------------- reading a sidecar

def _cached(sidecar_path: Path, source: dict) -> TaskScene | None:
    """The cached export if it is current; None where it is missing or stale (another format, its XML or
    an asset file gone, changed sources or bytes); a damaged sidecar raises ``SceneError``."""
    if not sidecar_path.exists():
        return None
    try:
        meta = json.loads(sidecar_path.read_text())
    except ValueError:
        meta = None                                  # load_scene says what is wrong
    if isinstance(meta, dict):
        fmt, xml = meta.get("format"), meta.get("xml_file")
        if isinstance(fmt, int) and fmt != FORMAT:
            return None
        if isinstance(xml, str) and os.path.basename(xml) == xml and not (sidecar_path.parent / xml).is_file():
            return None
    cached = load_scene(sidecar_path)
    if meta.get("source") != source:
        return None
    try:
        current = content_hash(cached.xml_path.read_text(), cached.assets)
    except SceneError:
        return None
    return cached if current == cached.hash else None


class _Reader:
    def __init__(self, path: Path, meta):
        self.path, self.meta = path, meta

    def fail(self, field, want, got):
        raise SceneError(f"{self.path}: field {field!r}: expected {want}, got {got!r:.80}")

    def get(self, field, kind, n=None):
        """The value at a dotted ``field``: a "str", "int" or "float", or a "list of <those>s" (of ``n``)."""
        item = kind[len("list of "):-1] if kind.startswith("list of ") else None
        want = (f"a list of {n if n is not None else 'any number of'} {kind[len('list of '):]}" if item
                else f"{'an' if kind == 'int' else 'a'} {kind}")
        node = self.meta
        for part in field.split("."):
            if not isinstance(node, dict) or part not in node:
                raise SceneError(f"{self.path}: field {field!r}: expected {want}, but it is missing")
            node = node[part]
        ok = {"str": lambda v: isinstance(v, str),
              "int": lambda v: isinstance(v, int) and not isinstance(v, bool),
              "float": lambda v: isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)}
        if item:
            if not isinstance(node, list) or (n is not None and len(node) != n) or not all(ok[item](v) for v in node):
                self.fail(field, want, node)
            return tuple(node)
        if not ok[kind](node):
            self.fail(field, want, node)
        return node


def load_scene(sidecar_path) -> TaskScene:
    """A ``TaskScene`` from an exported sidecar, every field checked (``SceneError`` names the file
    and the field)."""
    path = Path(sidecar_path)
    try:
        meta = json.loads(path.read_text())
    except FileNotFoundError:
        raise SceneError(f"{path}: no such scene sidecar") from None
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        raise SceneError(f"{path}: not valid JSON ({e})") from None
    r = _Reader(path, meta)
    if not isinstance(meta, dict):
        r.fail("(top level)", "a JSON object", meta)
    if r.get("format", "int") != FORMAT:
        r.fail("format", f"{FORMAT} (this code's sidecar format)", meta["format"])
    sizes = {k: r.get(f"sizes.{k}", "int") for k in ("nq", "nv", "nu", "na")}
    n = len(r.get("arm.joints", "list of strs"))
    arm = ArmSpec(**{f.name: r.get(f"arm.{f.name}", kind, None if f.name == "joints" else n)
                     for f, kind in zip(dataclasses.fields(ArmSpec), (
                         "list of strs", "list of ints", "list of ints", "list of ints", "list of strs", "list of ints",
                         "list of floats", "list of floats", "list of floats", "list of floats", "str", "int",
                         "str", "int"))})
    if arm.eef_site_id < 0:
        r.fail("arm.eef_site_id", "a site id >= 0", arm.eef_site_id)
    if arm.hand_body_id < 0:
        r.fail("arm.hand_body_id", "a body id >= 0", arm.hand_body_id)
    k = len(r.get("gripper.actuators", "list of strs"))
    g = len(r.get("gripper.joints", "list of strs"))
    kinds = {"model_class": ("str", None), "joints": ("list of strs", g), "qpos_adr": ("list of ints", g),
             "dof_adr": ("list of ints", g), "actuators": ("list of strs", k), "actuator_ids": ("list of ints", k),
             "ctrl_low": ("list of floats", k), "ctrl_high": ("list of floats", k), "speed": ("float", None),
             "reset_qpos": ("list of floats", g)}
    grip = GripperSpec(**{f: r.get(f"gripper.{f}", kind, m) for f, (kind, m) in kinds.items()})
    if grip.model_class != "PandaGripper" or k != len(GRIPPER_SIGNS):
        r.fail("gripper.model_class", "PandaGripper with 2 actuators (the only gripper ported)", grip.model_class)
    control = {f: r.get(f"control.{f}", kind) for f, kind in
               (("control_freq", "float"), ("model_timestep", "float"), ("substeps", "int"))}
    if not isinstance(meta.get("controller"), dict):
        r.fail("controller", "robosuite's controller config (an object)", meta.get("controller"))
    try:
        cfg = osc.OscConfig.from_robosuite(meta["controller"], model_timestep=control["model_timestep"])
    except (ValueError, NotImplementedError) as e:
        raise SceneError(f"{path}: field 'controller': {e}") from None
    if cfg.substeps != control["substeps"]:
        r.fail("control.substeps", f"{cfg.substeps} (1 / control_freq / model_timestep)", control["substeps"])
    raw_fixtures = meta.get("fixtures")
    if not isinstance(raw_fixtures, list):
        r.fail("fixtures", "a list of {body, pos, quat}", raw_fixtures)
    fixtures = []
    for i, f in enumerate(raw_fixtures):
        sub = _Reader(path, {f"fixtures[{i}]": f})
        fixtures.append(Fixture(sub.get(f"fixtures[{i}].body", "str"), sub.get(f"fixtures[{i}].pos", "list of floats", 3),
                                sub.get(f"fixtures[{i}].quat", "list of floats", 4)))
    timing = {f: r.get(f"observation.{f}", "float") for f in ("sampling_timestep", "timer", "delay")}
    timing["sampled"] = meta["observation"].get("sampled")
    if not isinstance(timing["sampled"], bool):
        r.fail("observation.sampled", "true or false", timing["sampled"])
    if not timing["sampling_timestep"] > 0:
        r.fail("observation.sampling_timestep", "a period > 0 s", timing["sampling_timestep"])
    try:
        seen_at = observed_substep(timing, control["substeps"], control["model_timestep"])
    except NotImplementedError as e:
        raise SceneError(f"{path}: field 'observation': {e}") from None
    from envs.libero import goals

    try:
        goal = goals.GoalSpec.from_json(meta.get("goal"))
    except goals.GoalSpecError as e:
        raise SceneError(f"{path}: field 'goal': {e}") from None
    width = 1 + sizes["nq"] + sizes["nv"]
    count = r.get("init_states.shape", "list of ints", 2)[0]
    try:
        states = np.asarray(meta["init_states"]["states"], np.float64)
    except (KeyError, TypeError, ValueError):
        states = None
    if states is None or states.shape != (count, width) or count < 1 or not np.all(np.isfinite(states)):
        r.fail("init_states.states", f"{count} lists of {width} finite numbers ({STATE_LAYOUT})",
               "something else" if states is None else f"an array of shape {states.shape}")
    states.setflags(write=False)
    xml_file = r.get("xml_file", "str")
    xml_path = path.parent / xml_file
    if os.path.basename(xml_file) != xml_file or not xml_path.is_file():
        r.fail("xml_file", f"the name of an XML file next to the sidecar", xml_file)
    digest = r.get("hash", "str")
    if len(digest) != 64 or any(ch not in "0123456789abcdef" for ch in digest):
        r.fail("hash", "a sha256 hex digest", digest)
    return TaskScene(
        suite=r.get("suite", "str"), task=r.get("task", "int"), task_name=r.get("task_name", "str"),
        language=r.get("language", "str"), seed=r.get("seed", "int"), xml_path=xml_path, sidecar_path=path,
        hash=digest, **sizes, arm=arm, gripper=grip, osc_config=cfg, **control,
        free_bodies=r.get("free_bodies", "list of strs"), fixtures=tuple(fixtures),
        assets=r.get("assets", "list of strs"), observed_substep=seen_at, goal=goal, init_states=states)


# ---------------------------------------------------------------------- the gripper

@jax.jit
def gripper_format_action(current, action, speed):
    """robosuite's PandaGripper.format_action: each call (one per physics substep) moves the two
    fingers' normalized command (2,) by ``speed`` towards closed (action > 0) or open (< 0), in [-1, 1]."""
    signs = jnp.asarray(GRIPPER_SIGNS, jnp.result_type(current, float))
    return jnp.clip(current + signs * speed * jnp.sign(action), -1.0, 1.0)


@jax.jit
def gripper_ctrl(current, ctrl_low, ctrl_high):
    """robosuite's grip_action: the normalized command mapped onto the actuators' ctrlrange."""
    bias = 0.5 * (ctrl_high + ctrl_low)
    weight = 0.5 * (ctrl_high - ctrl_low)
    return bias + weight * current


# ---------------------------------------------------------------------- the C-MuJoCo stepper

class ControlState(NamedTuple):
    """What robosuite's controller and gripper remember between policy steps."""

    goal_ori: np.ndarray                 # (3, 3) OSC orientation goal, kept when an action asks no rotation
    gripper: np.ndarray                  # (2,) the gripper's current_action, in [-1, 1]
    stale: osc.Robot | None = None       # the arm state the controller cached at reset, read on the
    #                                      first substep after set_init_state (with live qfrc_bias); None: live


class CStepper:
    """LIBERO's ``env.step`` on an exported scene in C MuJoCo (float64; the OSC law in JAX under x64).
    ``self.data`` is the state; ``step`` advances it one policy step."""

    def __init__(self, scene: TaskScene, model=None):
        import mujoco

        self.scene = scene
        self.model = scene.model() if model is None else model
        self.data = mujoco.MjData(self.model)
        m, a, g = self.model, scene.arm, scene.gripper
        if (m.nq, m.nv, m.nu, m.na) != (scene.nq, scene.nv, scene.nu, scene.na):
            raise SceneError(f"{scene.sidecar_path}: field 'sizes': expected the model's "
                             f"{(m.nq, m.nv, m.nu, m.na)} (nq, nv, nu, na), got {(scene.nq, scene.nv, scene.nu, scene.na)}")
        for field, names, ids, kind in (("arm.joint_ids", a.joints, a.joint_ids, "joint"),
                                        ("arm.actuator_ids", a.actuators, a.actuator_ids, "actuator"),
                                        ("gripper.actuator_ids", g.actuators, g.actuator_ids, "actuator"),
                                        ("arm.eef_site_id", (a.eef_site,), (a.eef_site_id,), "site"),
                                        ("arm.hand_body_id", (a.hand_body,), (a.hand_body_id,), "body")):
            try:
                found = tuple(getattr(m, kind)(nm).id for nm in names)
            except KeyError:
                found = None
            if found != tuple(ids):
                raise SceneError(f"{scene.sidecar_path}: field {field!r}: expected the model's ids {found} "
                                 f"of {kind}s {names}, got {ids}")
        if not math.isclose(m.opt.timestep, scene.model_timestep, rel_tol=0, abs_tol=1e-15):
            raise SceneError(f"{scene.sidecar_path}: field 'control.model_timestep': expected the model's "
                             f"{m.opt.timestep}, got {scene.model_timestep}")
        self.cfg = scene.osc_config
        self._torque_range = (np.array(a.torque_low), np.array(a.torque_high))
        self._initial_joint = np.array(a.initial_joint)
        self._arm_act, self._grip_act = np.array(a.actuator_ids), np.array(g.actuator_ids)
        self._grip_range = np.array(g.ctrl_low), np.array(g.ctrl_high)

    def robot(self) -> osc.Robot:
        """The arm as robosuite's controller reads it, from ``self.data`` as it stands (no mj_forward)."""
        a = self.scene.arm
        return osc.robot_from_mujoco(self.model, self.data, a.joint_ids, a.eef_site_id, self._initial_joint,
                                     self._torque_range, forward=False)

    def reset(self, i: int) -> ControlState:
        """``env.reset()`` then ``set_init_state(init state i)``: the data at init state i, and the control
        state robosuite is left in. Its controller cached the arm at reset (arm at ``reset_qpos``, the
        rest at qpos0, at rest) and reads that cache on the next step's first substep."""
        import mujoco

        m, d = self.model, self.data
        qpos, qvel = self.scene.init_state(i)
        mujoco.mj_resetData(m, d)
        d.qpos[list(self.scene.arm.qpos_adr)] = self.scene.arm.reset_qpos
        mujoco.mj_forward(m, d)
        cached = self.robot()
        mujoco.mj_resetData(m, d)
        d.time = self.scene.init_states[i, 0]
        d.qpos[:], d.qvel[:] = qpos, qvel
        mujoco.mj_forward(m, d)
        return ControlState(goal_ori=np.array(cached.ee_ori_mat), gripper=np.zeros(2), stale=cached)

    def step(self, state: ControlState, action, after_substep=None) -> ControlState:
        """One policy step of a 7-D action (6 OSC_POSE deltas in [-1, 1], the gripper's sign).
        ``after_substep(data)``, if given, sees the data after each of its ``mj_step`` calls."""
        import mujoco

        action = np.asarray(action, np.float64)
        if action.shape != (7,) or not np.all(np.isfinite(action)):
            raise ValueError(f"action: expected 7 finite numbers (dx dy dz dax day daz gripper), got {action!r}")
        if not isinstance(state, ControlState):
            raise TypeError(f"state: expected a ControlState, got {type(state).__name__}")
        m, d, cfg = self.model, self.data, self.cfg
        goal_ori, grip = np.asarray(state.goal_ori, np.float64), np.asarray(state.gripper, np.float64)
        with jax.enable_x64(True):
            for k in range(cfg.substeps):
                mujoco.mj_forward(m, d)                          # robosuite: sim.forward() (and update()'s)
                r = self.robot()
                if k == 0 and state.stale is not None:           # the cache, with live torque_compensation
                    r = state.stale._replace(bias=r.bias)
                if k == 0:
                    goal_pos, goal_ori = (np.asarray(x) for x in osc.goal(cfg, action[:6], r.ee_pos, r.ee_ori_mat,
                                                                          goal_ori))
                d.ctrl[self._arm_act] = np.asarray(osc.torques(cfg, goal_pos, goal_ori, r))
                grip = np.asarray(gripper_format_action(grip, action[6], self.scene.gripper.speed))
                d.ctrl[self._grip_act] = np.asarray(gripper_ctrl(grip, *self._grip_range))
                mujoco.mj_step(m, d)
                if after_substep is not None:
                    after_substep(d)
        return ControlState(goal_ori=goal_ori, gripper=grip, stale=None)


def buffer_peaks(scene: TaskScene, init_ids, steps: int, seed: int = 0) -> dict:
    """The most contacts (``ncon``) and constraint rows (``nefc``) C MuJoCo holds after any substep
    of ``steps`` policy steps of uniform random actions in [-1, 1] (``bench sim``'s), from each of
    ``init_ids``: what MJX-Warp's per-episode buffers (``MjxStepper``'s ``contacts_per_env`` and
    ``constraints_per_env``) must hold for that motion. -> {"ncon", "nefc", "per_state": [[ncon,
    nefc], ...], ...}."""
    ids = [int(i) for i in init_ids]
    if not ids or min(ids) < 0 or max(ids) >= scene.num_init_states:
        raise ValueError(f"init_ids: expected ids in 0..{scene.num_init_states - 1}, got {ids!r}")
    if not isinstance(steps, int) or isinstance(steps, bool) or steps < 1:
        raise ValueError(f"steps: expected a positive int, got {steps!r}")
    stepper, rng, per = CStepper(scene), np.random.default_rng(seed), []
    for i in ids:
        peak = [0, 0]

        def seen(d):
            peak[0], peak[1] = max(peak[0], int(d.ncon)), max(peak[1], int(d.nefc))
        state = stepper.reset(i)
        for _ in range(steps):
            state = stepper.step(state, rng.uniform(-1.0, 1.0, 7), after_substep=seen)
        per.append(peak)
    return {"engine": "C MuJoCo", "actions": "uniform in [-1, 1]", "seed": seed, "init_ids": ids, "steps": steps,
            "ncon": max(p[0] for p in per), "nefc": max(p[1] for p in per), "per_state": per}


def control_state_from_robosuite(env) -> ControlState:
    """The ``ControlState`` of a live LIBERO env's robot (after at least one ``env.step``, when its
    controller reads the live sim)."""
    r = env.robots[0]
    if not r.controller.new_update:
        raise NotImplementedError("copying a controller that still holds its reset cache (no env.step since "
                                  "set_init_state) is not implemented: use CStepper.reset")
    return ControlState(goal_ori=np.array(r.controller.goal_ori),
                        gripper=np.broadcast_to(np.asarray(r.gripper.current_action, np.float64), (2,)).copy())
