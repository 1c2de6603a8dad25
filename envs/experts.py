"""Scripted experts: one jittable phase machine per task, over the same 7-D action interface.

A task's program is up to MAX_PRIMS primitives (``tasks.Step``): pick_place, open, close,
turn_on, push, close_door. Each primitive is a fixed list of phases; a phase has a target for the
tool centre point (computed every step from the live state, so it follows objects as they move),
a gripper command and a completion test. The memory is three integers per environment
(primitive, phase, steps in phase), kept in ``State.expert``. A pick whose object slips out of
the hand restarts from the approach.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from envs import tasks as tasks_lib
from envs.controller import POS_SCALE, ROT_SCALE
from envs.objects import get as get_spec
from envs.predicates import THRESHOLDS, region_ref
from envs.scene import TABLE_Z, Scene, instance_kind

MAX_PRIMS = 3
NONE, PICK_PLACE, OPEN, CLOSE, TURN_ON, PUSH, CLOSE_DOOR = range(7)
KINDS = {"pick_place": PICK_PLACE, "open": OPEN, "close": CLOSE, "turn_on": TURN_ON, "push": PUSH,
         "close_door": CLOSE_DOOR}
NUM_PHASES = 10
PHASE_TIMEOUT = 40         # steps; a phase that has not reached its target by then moves on
LAG_SLACK = 0.015          # m: how far the measured hand may trail a command that reached its target
STROKE_TIMEOUT = 120       # a joint primitive's stroke (phase 2) ends on its condition, or after this
FAST, SLOW, DOOR_PUSH = 0.025, 0.010, 0.015
DOOR_CLOSED = THRESHOLDS[("door", "Close")]
OPEN_G, CLOSE_G = -1.0, 1.0
# The most the experts tilt the hand (about world x and y) per control step, in rad. The home pose
# leans 0.08 rad off pointing down: a turn that also needs a large yaw spreads its correction over
# many steps (the norm limit below), but one with little yaw did it in a step or two, actions far
# outside what every other step of the suite does (pitch -0.136 against the suite's q01 of
# -0.011), which BOUNDS_Q99 clips out of the training targets: no policy could then reproduce it.
# Pick-and-place primitives only (expert_step says why).
MAX_TILT_RATE = 0.005
MAX_TURN = 0.15            # rad: the most the experts turn the hand per step (the norm of the whole rotation)
# The largest step the experts take in each arm dimension, in action units: translation at FAST,
# tilt at MAX_TILT_RATE (pick-and-place), turn at MAX_TURN. DART noise is scaled by it
# (envs.demos._record_fn), so that a noise level means the same share of the experts' own step in
# every dimension: an isotropic std of 0.05 is 5 times the tilt a pick-and-place expert corrects in a step.
ARM_STEP_MAX = (FAST / POS_SCALE,) * 3 + (MAX_TILT_RATE / ROT_SCALE,) * 2 + (MAX_TURN / ROT_SCALE,)
HAND_CLEARANCE = 0.028     # TCP to the bottom of the hand's collision box is 0.033 m


@struct.dataclass
class ExpertState:
    prim: jax.Array    # (B,) int32
    phase: jax.Array   # (B,) int32
    timer: jax.Array   # (B,) int32
    anchor: jax.Array  # (B, 3) the TCP position when the current phase began

    @classmethod
    def zeros(cls, batch: int) -> "ExpertState":
        z = jnp.zeros((batch,), jnp.int32)
        return cls(z, z, z, jnp.zeros((batch, 3), jnp.float32))


@dataclasses.dataclass(frozen=True)
class ProgramTable:
    """Static (T, MAX_PRIMS, ...) arrays describing every task's program."""

    kind: np.ndarray
    obj: np.ndarray
    grasp: np.ndarray       # (T, K, 3) grasp point in the object frame
    grasp_yaw: np.ndarray
    radius: np.ndarray      # object half extent in x (push standoff)
    height: np.ndarray      # object height (pre-grasp clearance)
    root: np.ndarray        # the target's root body (a fixture the target region belongs to)
    root_h: np.ndarray      # its height: a carry passes above it
    tgt: np.ndarray         # target body
    tgt_local: np.ndarray   # (T, K, 3) target surface point in the target body frame
    offset: np.ndarray      # (T, K, 2) xy offset in world axes
    lift: np.ndarray        # pick_place: rise at least this far above the grasp before carrying
    front: np.ndarray       # bool
    site: np.ndarray        # handle / fin / door-edge site
    fix: np.ndarray         # fixture body (for its axes)
    qadr: np.ndarray        # joint qpos address
    n_prims: np.ndarray     # (T,)


def zero_table(T: int) -> dict:
    """Zeroed (T, MAX_PRIMS, ...) arrays of every ``ProgramTable`` field but ``n_prims``, to fill in."""
    K = MAX_PRIMS
    i32 = lambda *s: np.zeros((T, K, *s), np.int32)  # noqa: E731
    f32 = lambda *s: np.zeros((T, K, *s), np.float32)  # noqa: E731
    return dict(kind=i32(), obj=i32(), grasp=f32(3), grasp_yaw=f32(), radius=f32(), height=f32(), root=i32(), root_h=f32(), tgt=i32(), tgt_local=f32(3),
                offset=f32(2), lift=f32(), front=np.zeros((T, K), bool), site=i32(), fix=i32(), qadr=i32())


def compile_programs(scene: Scene) -> ProgramTable:
    tasks = tasks_lib.suite_tasks(scene.suite)
    T, K = len(tasks), MAX_PRIMS
    tab = zero_table(T)
    n_prims = np.zeros((T,), np.int32)
    for t, task in enumerate(tasks):
        if len(task.program) > K:
            raise ValueError(f"{task.name}: more than {K} expert primitives")
        n_prims[t] = len(task.program)
        for k, st in enumerate(task.program):
            tab["kind"][t, k] = KINDS[st.kind]
            tab["offset"][t, k] = st.offset
            tab["lift"][t, k] = st.lift
            tab["front"][t, k] = st.front
            if st.kind in ("pick_place", "push"):
                spec = get_spec(instance_kind(st.obj))
                tab["obj"][t, k] = scene.body(st.obj)
                tab["radius"][t, k] = spec.half_extents[0]
                tab["height"][t, k] = spec.half_extents[2]
                if spec.grasp is not None:
                    gx, gy, gz = spec.grasp.pos
                    c, s_ = np.cos(st.grasp_turn), np.sin(st.grasp_turn)
                    # the hand box starts HAND_CLEARANCE above the TCP: grasp tall objects near the top
                    tab["grasp"][t, k] = (c * gx - s_ * gy, s_ * gx + c * gy,
                                          max(gz, spec.half_extents[2] - HAND_CLEARANCE))
                    tab["grasp_yaw"][t, k] = spec.grasp.yaw + st.grasp_turn
                root = st.target.partition("/")[0]
                if root != "main_table":
                    tab["root"][t, k] = scene.body(root)
                    tab["root_h"][t, k] = get_spec(instance_kind(root)).half_extents[2]
                if "/" in st.target:
                    r = region_ref(task, st.target)
                    inside = get_region_is_container(st.target)
                    tab["tgt"][t, k] = scene.body(r.body)
                    tab["tgt_local"][t, k] = (r.pos[0], r.pos[1], r.pos[2] + (-r.half[2] if inside else r.half[2]))
                else:
                    tab["tgt"][t, k] = scene.body(st.target)
                    tab["tgt_local"][t, k] = (0.0, 0.0, get_spec(instance_kind(st.target)).half_extents[2])
            else:
                inst, _, joint = st.obj.partition("/")
                j = get_spec(instance_kind(inst)).joints[joint]
                tab["site"][t, k] = scene.site(f"{inst}/{j.handle_site}")
                tab["fix"][t, k] = scene.body(inst)
                tab["qadr"][t, k] = scene.joint_qpos_adr(f"{inst}/{j.joint}")
    return ProgramTable(n_prims=n_prims, **tab)


def get_region_is_container(ref: str) -> bool:
    """In-regions (drawer interiors, basket, caddy, microwave) are filled from their floor."""
    region = ref.partition("/")[2]
    return region.endswith("contain_region") or region in (
        "top_region", "middle_region", "bottom_region", "heating_region") and not ref.startswith("wine_rack")


def _yaw_of(R):
    return jnp.arctan2(R[1, 0], R[0, 0])


def _nearest_mod_pi(target, current):
    d = (target - current + jnp.pi / 2) % jnp.pi - jnp.pi / 2
    return current + d


def _rot_error(R_des, R):
    """World-frame axis-angle of R_des R^T."""
    E = R_des @ R.T
    cos = jnp.clip((jnp.trace(E) - 1.0) / 2.0, -1.0, 1.0)
    angle = jnp.arccos(cos)
    v = jnp.array([E[2, 1] - E[1, 2], E[0, 2] - E[2, 0], E[1, 0] - E[0, 1]])
    s = jnp.sin(angle)
    axis = v / jnp.where(s > 1e-4, 2.0 * s, 1.0)
    return jnp.where(s > 1e-4, axis * angle, v / 2.0)


def rot_error_np(R_des, R) -> np.ndarray:
    """NumPy twin of ``_rot_error``, for per-step host code (a jitted call per step costs dispatch)."""
    E = np.asarray(R_des) @ np.asarray(R).T
    angle = np.arccos(np.clip((np.trace(E) - 1.0) / 2.0, -1.0, 1.0))
    v = np.array([E[2, 1] - E[1, 2], E[0, 2] - E[2, 0], E[1, 0] - E[0, 1]])
    s = np.sin(angle)
    return v * angle / (2.0 * s) if s > 1e-4 else v / 2.0


def down_frame_np(psi: float) -> np.ndarray:
    """NumPy twin of ``_down_frame``."""
    c, s = np.cos(psi), np.sin(psi)
    return np.stack([np.array([-s, c, 0.0]), np.array([c, s, 0.0]), np.array([0.0, 0.0, -1.0])], axis=1)


def _down_frame(psi):
    """Gripper pointing down with its finger-closing (site y) axis at world yaw psi."""
    c, s = jnp.cos(psi), jnp.sin(psi)
    return jnp.stack([jnp.array([-s, c, 0.0]), jnp.array([c, s, 0.0]), jnp.array([0.0, 0.0, -1.0])], axis=1)


def _phases(k, p, view):
    """(targets (P,3), grips (P,), speeds (P,), tols (P,), done (P,), yaw) for primitive kind k."""
    tcp, xpos, xmat, site_xpos, qpos = view["tcp"], view["xpos"], view["xmat"], view["site_xpos"], view["qpos"]
    up = jnp.array([0.0, 0.0, 1.0])

    # --- pick_place ---
    Ro = xmat[p["obj"]]
    g = xpos[p["obj"]] + Ro @ p["grasp"]
    Rt = xmat[p["tgt"]]
    q = xpos[p["tgt"]] + Rt @ p["tgt_local"] + jnp.concatenate([p["offset"], jnp.zeros(1)])
    held = tcp - xpos[p["obj"]]                      # TCP relative to the object's bottom centre
    h_off = jnp.where(view["phase"] >= 3, held[2], p["grasp"][2])
    place = jnp.concatenate([q[:2] + held[:2], q[2:] + h_off + 0.012])
    # high enough to clear the place surface and the surface the object was picked from
    over_root = jnp.where(p["front"], 0.0, xpos[p["root"]][2] + p["root_h"] + h_off + 0.04)
    carry_z = jnp.maximum(jnp.maximum(TABLE_Z + 0.25, over_root),
                          jnp.maximum(q[2] + h_off + 0.08, view["anchor"][2] + p["lift"]))
    entry = jnp.concatenate([place[:2] - jnp.array([0.25, 0.0]), place[2:] + 0.02])
    inside = jnp.concatenate([place[:2], place[2:] + 0.02])
    fr = p["front"]
    top = xpos[p["obj"]][2] + p["height"]
    pre = jnp.concatenate([g[:2], jnp.maximum(g[2] + 0.10, top + 0.06)[None]])
    # after another primitive (a drawer just opened, an object just placed) the hand starts low
    # beside fixtures: cross at the height it starts from, then descend, never on the diagonal
    far = jnp.linalg.norm(tcp[:2] - pre[:2]) > 0.04
    pre = pre.at[2].set(jnp.where((view["prim"] > 0) & far, jnp.maximum(pre[2], view["anchor"][2]), pre[2]))
    pp_t = jnp.stack([
        pre, g, g,
        jnp.concatenate([g[:2], carry_z[None]]),
        jnp.where(fr, jnp.concatenate([entry[:2], carry_z[None]]), jnp.concatenate([place[:2], carry_z[None]])),
        jnp.where(fr, entry, jnp.concatenate([place[:2], carry_z[None]])),
        jnp.where(fr, inside, place), place, place,
        jnp.where(fr, view["anchor"] + jnp.array([-0.25, 0.0, 0.02]), view["anchor"] + 0.10 * up)])
    # the gripper is only ever fully open or closed, as in LIBERO's demonstrations: a policy's
    # binarized gripper (OpenVLA-OFT's protocol) can then do what its demonstrations did. (An
    # approach "open just wider than the object" made every learned policy open wider than its
    # data and fail the drawer and cabinet picks: docs/eval.md, the state rung.)
    pp_g = jnp.asarray([OPEN_G] * 2 + [CLOSE_G] * 6 + [OPEN_G] * 2, jnp.float32)
    pp_s = jnp.array([FAST, SLOW, SLOW, FAST, FAST, FAST, SLOW, SLOW, SLOW, FAST])
    pp_tol = jnp.array([0.01, 0.006, 1.0, 0.02, 0.02, 0.015, 0.01, 0.012, 1.0, 0.02])
    pp_wait = jnp.array([0, 0, 8, 0, 0, 0, 0, 0, 8, 0])
    pp_yaw = _yaw_of(Ro) + p["grasp_yaw"]

    # --- joints: drawers, knob, door ---
    h = site_xpos[p["site"]]
    Rf = xmat[p["fix"]]
    u = Rf[:, 0]                                      # drawer axis (+x into the cabinet)
    qj = qpos[p["qadr"]]
    dr_yaw = _yaw_of(Rf) + jnp.pi / 2
    lift = view["anchor"] + 0.12 * up
    open_t = jnp.stack([h + 0.10 * up, h, h - 0.05 * u, lift] + [lift] * 6)
    close_t = jnp.stack([h + 0.10 * up, h, h + 0.05 * u, lift] + [lift] * 6)
    # knob: start on the fin's +y side (fixture frame), sweep toward -y
    ry = Rf[:, 1]
    knob_t = jnp.stack([h + 0.035 * ry + 0.08 * up, h + 0.035 * ry, tcp - 0.03 * ry, lift] + [lift] * 6)
    # door: push the outside face (door frame -x) at the free edge
    door_R = view["site_xmat"][p["site"]]
    n = -door_R[:, 0]
    door_pre = h + 0.05 * n + 0.22 * up       # 0.08 above the door top
    # the hand leaves the microwave low, inside the open door's swing: rise above the door first, then
    # cross to its outside face (a diagonal sweeps the door open to its limit, out of reach)
    low = (tcp[2] < door_pre[2] - 0.03) & (jnp.linalg.norm(tcp[:2] - door_pre[:2]) > 0.04)
    door_pre = jnp.where(low, jnp.concatenate([tcp[:2], door_pre[2:]]), door_pre)
    # descend beside the outside face: the hand is 0.06 thick along n, so 0.05 clears the door by 0.02
    door_t = jnp.stack([door_pre, h + 0.05 * n, h - 0.04 * n, lift] + [lift] * 6)
    door_yaw = jnp.arctan2(n[1], n[0]) + jnp.pi / 2
    # push: behind the object along the line to the target
    po = xpos[p["obj"]]
    v = q[:2] - po[:2]
    dist = jnp.linalg.norm(v)
    v = v / jnp.maximum(dist, 1e-6)
    behind = jnp.concatenate([po[:2] - v * (p["radius"] + 0.03), jnp.array([TABLE_Z + 0.016])])
    carrot = jnp.concatenate([po[:2] - v * (p["radius"] - 0.02), jnp.array([TABLE_Z + 0.016])])
    push_t = jnp.stack([behind + 0.10 * up, behind, carrot, lift] + [lift] * 6)
    push_yaw = jnp.arctan2(v[1], v[0]) + jnp.pi / 2

    j_g = jnp.full(NUM_PHASES, CLOSE_G)
    j_s = jnp.array([FAST, SLOW, SLOW, FAST] + [FAST] * 6)
    # a door's free edge sweeps ~0.6 m of arc between open and shut: push it faster
    door_s = j_s.at[2].set(DOOR_PUSH)
    j_tol = jnp.array([0.01, 0.012, 0.0, 0.02] + [0.02] * 6)   # phase 2 ends on its condition
    j_wait = jnp.zeros(NUM_PHASES, jnp.int32)
    never = jnp.zeros(NUM_PHASES, bool)
    cond_phase2 = never.at[2].set(True)
    ends = {
        OPEN: cond_phase2 & (qj < -0.172),
        CLOSE: cond_phase2 & (qj > 0.004),
        TURN_ON: cond_phase2 & (qj > 0.75),
        CLOSE_DOOR: cond_phase2 & (qj > 0.0),
        PUSH: cond_phase2 & (dist < 0.012),
    }
    table = {
        PICK_PLACE: (pp_t, pp_g, pp_s, pp_tol, pp_wait, never, pp_yaw, 10),
        OPEN: (open_t, j_g, j_s, j_tol, j_wait, ends[OPEN], dr_yaw, 4),
        CLOSE: (close_t, j_g, j_s, j_tol, j_wait, ends[CLOSE], dr_yaw, 4),
        TURN_ON: (knob_t, j_g, j_s, j_tol, j_wait, ends[TURN_ON], _yaw_of(Rf), 4),
        CLOSE_DOOR: (door_t, j_g, door_s, j_tol, j_wait, ends[CLOSE_DOOR], door_yaw, 4),
        PUSH: (push_t, j_g, j_s, j_tol, j_wait, ends[PUSH], push_yaw, 4),
    }
    pick = lambda i: jnp.stack([table[c][i] for c in sorted(table)])  # noqa: E731
    idx = jnp.clip(k - 1, 0, len(table) - 1)
    out = tuple(pick(i)[idx] for i in range(7))
    n_ph = jnp.array([table[c][7] for c in sorted(table)])[idx]
    return out, n_ph


def expert_step(prog: ProgramTable, task_id, es_prim, es_phase, es_timer, es_anchor, view):
    """One environment: (action (7,), prim, phase, timer, anchor)."""
    P = {f: jnp.asarray(getattr(prog, f))[task_id, jnp.minimum(es_prim, MAX_PRIMS - 1)]
         for f in ("kind", "obj", "grasp", "grasp_yaw", "radius", "height", "root", "root_h", "tgt", "tgt_local", "offset", "lift", "front", "site",
                   "fix", "qadr")}
    n_prims = jnp.asarray(prog.n_prims)[task_id]
    active = es_prim < n_prims
    view = dict(view, phase=es_phase, anchor=es_anchor, prim=es_prim)
    (targets, grips, speeds, tols, waits, ends, yaw), n_ph = _phases(P["kind"], P, view)
    ph = jnp.clip(es_phase, 0, NUM_PHASES - 1)
    tgt, grip, speed, tol = targets[ph], grips[ph], speeds[ph], tols[ph]
    tcp, R = view["tcp"], view["R"]
    dn = jnp.linalg.norm(tgt - tcp)
    # steer the commanded pose (where the servos are headed), not the lagging measured one
    dp = tgt - view["tcp_cmd"]
    dp = dp * jnp.minimum(1.0, speed / jnp.maximum(jnp.linalg.norm(dp), 1e-9))
    psi = _nearest_mod_pi(yaw, jnp.arctan2(R[1, 1], R[0, 1]))
    w = _rot_error(_down_frame(psi), R) - view["w_cmd"]
    w = w * jnp.minimum(1.0, MAX_TURN / jnp.maximum(jnp.linalg.norm(w), 1e-9))
    # pick-and-place only: with the rate on every primitive the push of goal 5 failed on 23 of 50
    # states (on 48 with the rate off during the stroke), and the joint primitives need no change
    tilt = jnp.linalg.norm(w[:2])
    limit = jnp.where(P["kind"] == PICK_PLACE, jnp.minimum(1.0, MAX_TILT_RATE / jnp.maximum(tilt, 1e-9)), 1.0)
    w = w.at[:2].multiply(limit)
    act = jnp.concatenate([dp / POS_SCALE, w / ROT_SCALE, grip[None]])
    act = jnp.clip(act, -1.0, 1.0)
    aligned = (jnp.linalg.norm(_rot_error(_down_frame(psi), R)) < 0.12) | (ph != 0)
    # the servos can trail the command by a centimetre and more at the workspace's edge (the stove,
    # the cabinet top): once the command is at the target, a trailing hand counts as arrived. A
    # wait for the measured pose there was 20-30 still steps whose end depends on nothing a policy
    # sees (the lag is not in its observation), and every learned policy stalled on them
    trailing = (jnp.linalg.norm(tgt - view["tcp_cmd"]) < 0.5 * tol) & (dn < tol + LAG_SLACK)
    reached = ((dn < tol) | trailing) & (es_timer >= waits[ph]) & aligned
    stroke = (P["kind"] != PICK_PLACE) & (ph == 2)
    advance = reached | ends[ph] | (es_timer >= jnp.where(stroke, STROKE_TIMEOUT, PHASE_TIMEOUT))
    # a pick that lost its object starts over
    obj_pt = view["xpos"][P["obj"]] + view["xmat"][P["obj"]] @ P["grasp"]
    lost = (P["kind"] == PICK_PLACE) & (ph >= 3) & (ph <= 5) & (jnp.linalg.norm(obj_pt - tcp) > 0.05)
    phase = jnp.where(lost, 0, jnp.where(advance, ph + 1, ph))
    timer = jnp.where(advance | lost, 0, es_timer + 1)
    next_prim = phase >= n_ph
    # a door that is still open after the stroke and the lift (the push slipped off, or timed out)
    # is closed again from the approach, not left open
    retry = next_prim & (P["kind"] == CLOSE_DOOR) & (view["qpos"][P["qadr"]] < DOOR_CLOSED)
    next_prim = next_prim & ~retry
    phase = jnp.where(retry, 0, phase)
    prim = jnp.where(active & next_prim, es_prim + 1, es_prim)
    phase = jnp.where(next_prim, 0, phase)
    # the anchor is the TCP where a phase began; pick_place keeps its lift height through the carry
    keep = (P["kind"] == PICK_PLACE) & (phase >= 4) & (phase <= 6)
    anchor = jnp.where((advance | lost) & ~keep, tcp, es_anchor)
    idle = jnp.concatenate([jnp.zeros(6), jnp.array([OPEN_G])])
    act = jnp.where(active, act, idle)
    return act, jnp.where(active, prim, es_prim), jnp.where(active, phase, es_phase), \
        jnp.where(active, timer, es_timer), jnp.where(active, anchor, es_anchor)
