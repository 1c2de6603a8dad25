"""LIBERO's success check in JAX (envs/libero/goals.py). Without LIBERO: the spec's JSON round trip
and its errors; Warp's batched contact list on a toy scene (one pool for the batch, entries past
nacon and sensor-only ones ignored) against C MuJoCo. With real LIBERO: the articulation rules
against LIBERO's own is_open / is_close / turn_on; the region geometry (under, in_box) against
LIBERO's SiteObject methods on random rotated sites; every goal of the four suites' 40 tasks parsed
(``check_bddl``); parity with LIBERO's ``_check_success()`` and its predicate functions on states
stepped in MJX-Warp (MjxStepper, LIBERO's wait action) and copied into the live env's sim: the goal
scene (task 0's env with the goal atoms of all ten goal tasks, which between them cover every
predicate and region kind, and ``close``), long 9 (in the microwave and close it) and long 0 (two
objects in the moving basket); and what compile_goals refuses. The LIBERO part is skipped, saying how
to install it, without the optional extra ``libero``.

Measured (2-core CPU, Warp's CPU device, float32): 65 states over 5 steps (goal scene 6 worlds, long
9 4, long 0 3), 430 atom evaluations and 335 goal checks: every one agrees with LIBERO, and
``atoms_mujoco`` (float64) agrees bit for bit. A disagreement is allowed only where the state is
within CONTACT_TOL of touching or GEOMETRY_TOL of a bound (float32 Warp against float64 C MuJoCo):
none in these 5 steps; run to 12, 1 of 1032 (a wine bottle tipping on the rack, 7.6e-6 m deep in C,
no contact in Warp). The module takes 70-110 s (77 s of CPU; the range is other jobs sharing the 2
cores), most of it building the three envs and compiling their MJX steps.
"""

from __future__ import annotations

import copy
import dataclasses
import json

import numpy as np
import pytest

from envs.libero import goals
from eval import libero as lib

MISSING = lib.missing_libero()
DUMMY = np.r_[np.zeros(6), -1.0]          # LIBERO's wait action: the arm holds, the gripper open
STEPS = 5                                 # policy steps (0.25 s) for dropped objects to land and settle




def _quiet():
    from envs.libero import real

    return real.quiet_stdout()


# ---------------------------------------------------------------------- without LIBERO

TOY = """
<mujoco>
  <option timestep="0.002"/>
  <worldbody>
    <geom name="floor" type="plane" size="1 1 0.1"/>
    <body name="base" pos="0 0 0.05">
      <freejoint/>
      <geom name="base_g" type="box" size="0.05 0.05 0.05" mass="1"/>
      <site name="top" pos="0 0 0.05" size="0.04 0.04 0.002" type="box"/>
    </body>
    <body name="cube" pos="0 0 0.12">
      <freejoint/>
      <geom name="cube_g1" type="box" size="0.02 0.02 0.02" mass="0.1"/>
      <geom name="cube_g2" type="sphere" pos="0 0 0.02" size="0.01" mass="0.01"/>
    </body>
    <body name="door" pos="0.5 0 0.1">
      <joint name="hinge" type="hinge" axis="0 0 1" range="-2 2"/>
      <geom type="box" size="0.1 0.01 0.1" contype="0" conaffinity="0" mass="1"/>
    </body>
  </worldbody>
</mujoco>
"""


def _toy_spec(m) -> goals.GoalSpec:
    base, cube = m.body("base").id, m.body("cube").id
    g = lambda *names: tuple(m.geom(n).id for n in names)               # noqa: E731
    return goals.GoalSpec(
        problem="Toy", bddl_file="toy.bddl", language="put the cube on the base", nbody=m.nbody, ngeom=m.ngeom,
        nsite=m.nsite, nq=m.nq, atoms=(
            goals.OnObject(predicate="on", args=("cube", "base"), body=cube, base_body=base,
                           geoms=g("cube_g1", "cube_g2"), base_geoms=g("base_g"), xy_tol=0.03),
            goals.OnSite(predicate="on", args=("cube", "top"), body=cube, site=m.site("top").id,
                         size=(0.04, 0.04, 0.002), below=0.005, height=0.10, parent="base",
                         parent_geoms=g("base_g"), geoms=g("cube_g1", "cube_g2")),
            goals.OnSite(predicate="on", args=("cube", "top"), body=cube, site=m.site("top").id,
                         size=(0.04, 0.04, 0.002), below=0.005, height=0.10, parent=None, parent_geoms=None,
                         geoms=g("cube_g1", "cube_g2")),
            goals.InSite(predicate="in", args=("cube", "top"), body=cube, site=m.site("top").id,
                         size=(0.04, 0.04, 0.1), z_slack=0.01),
            goals.Articulation(predicate="open", args=("door",), joints=("hinge",),
                               qpos_adr=(int(m.joint("hinge").qposadr[0]),), op="<", threshold=-0.14,
                               quantifier="any"),
            goals.OnObject(predicate="on", args=("cube", "floor"), body=cube, base_body=0, geoms=g("cube_g1"),
                           base_geoms=g("floor"), xy_tol=1.0)))


def test_spec_json_round_trip_and_bad_input():
    import mujoco

    spec = _toy_spec(mujoco.MjModel.from_xml_string(TOY))
    obj = spec.to_json()
    text = json.dumps(obj)
    assert goals.GoalSpec.from_json(json.loads(text)) == spec and goals.GoalSpec.from_json(text) == spec
    assert obj["atoms"][2]["parent_geoms"] is None and obj["atoms"][0]["kind"] == "on_object"

    def bad(edit, match):
        o = copy.deepcopy(obj)
        edit(o)
        with pytest.raises(goals.GoalSpecError, match=match):
            goals.GoalSpec.from_json(o)

    bad(lambda o: o.update(format=2), r"field 'format': expected 1 \(this code's goal spec format\), got 2")
    bad(lambda o: o.pop("nq"), r"field 'nq': missing")
    bad(lambda o: o.update(nbody=0), r"field 'nbody': expected an int size in \[1, inf\), got 0")
    bad(lambda o: o.update(extra=1), r"field 'extra': expected no such field")
    bad(lambda o: o.update(atoms={}), r"field 'atoms': expected a list of any number of atoms")
    bad(lambda o: o["atoms"][0].update(kind="under"), r"field 'atoms\[0\].kind': expected one of \['on_object'")
    bad(lambda o: o["atoms"][0].update(body=spec.nbody),
        rf"field 'atoms\[0\].body': expected a body id in \[0, {spec.nbody}\)")
    bad(lambda o: o["atoms"][0]["geoms"].append(-1), r"field 'atoms\[0\].geoms\[2\]': expected a geom id in \[0, ")
    bad(lambda o: o["atoms"][0].update(xy_tol=0), r"field 'atoms\[0\].xy_tol': expected a finite positive number")
    bad(lambda o: o["atoms"][0].pop("base_geoms"), r"field 'atoms\[0\].base_geoms': missing from an on_object atom")
    bad(lambda o: o["atoms"][0].update(predicate="in"), r"field 'atoms\[0\].predicate': expected one of \['on'\]")
    bad(lambda o: o["atoms"][1].update(size=[0.1, 0.1]), r"field 'atoms\[1\].size': expected a list of 3 half sizes")
    bad(lambda o: o["atoms"][1].update(parent=None),
        r"field 'atoms\[1\].parent_geoms': expected null when parent is null")
    bad(lambda o: o["atoms"][2].update(parent=3), r"field 'atoms\[2\].parent': expected a string, got 3")
    bad(lambda o: o["atoms"][3].update(z_slack="0.01"), r"field 'atoms\[3\].z_slack': expected a finite number")
    bad(lambda o: o["atoms"][4].update(op="!="), r"field 'atoms\[4\].op': expected one of \['<', '>', '>=', '<='\]")
    bad(lambda o: o["atoms"][4].update(qpos_adr=[0, 1]),
        r"field 'atoms\[4\].qpos_adr': expected a list of 1 qpos addresses")
    bad(lambda o: o["atoms"][4].update(args=["a", "b"]), r"field 'atoms\[4\].args': expected a list of 1 names")
    bad(lambda o: o["atoms"][4].update(quantifier="some"),
        r"field 'atoms\[4\].quantifier': expected one of \['any', 'all'\]")
    bad(lambda o: o["atoms"][4].update(threshold=float("nan")),
        r"field 'atoms\[4\].threshold': expected a finite number")
    with pytest.raises(goals.GoalSpecError, match=r"field '\(top level\)': expected a JSON object, got \[\]"):
        goals.GoalSpec.from_json([])
    with pytest.raises(goals.GoalSpecError, match="not valid JSON"):
        goals.GoalSpec.from_json("{")


def _toy_states(m):
    """Three worlds: the cube resting on the base (every contact atom true); lifted 5 cm clear of it
    (in the air: only in_box holds); on the floor beside it (the cube-floor contact only). The door
    open past -0.14 in the first two."""
    base_q, cube_q, hinge = m.jnt_qposadr[m.body("base").jntadr[0]], m.jnt_qposadr[m.body("cube").jntadr[0]], \
        m.joint("hinge").qposadr[0]
    q = np.tile(m.qpos0, (3, 1))
    q[:, base_q:base_q + 3] = [0, 0, 0.0499]
    q[0, cube_q:cube_q + 3] = [0.005, 0, 0.1198]          # 0.2 mm into the base
    q[1, cube_q:cube_q + 3] = [0.005, 0, 0.17]
    q[2, cube_q:cube_q + 3] = [0.2, 0, 0.0199]
    q[:, hinge] = [-0.2, -0.15, -0.1]
    return q


def test_warp_contact_list_of_a_batch_on_a_toy_scene():
    """Warp's contacts under vmap: one pool for the batch (contact__geom (naconmax, 2), worldid,
    nacon (1,)); entries past nacon, and sensor-only ones, are not contacts."""
    import jax
    import jax.numpy as jnp
    import mujoco
    from mujoco import mjx

    m = mujoco.MjModel.from_xml_string(TOY)
    spec = _toy_spec(m)
    q = _toy_states(m)
    want = []
    for row in q:
        d = mujoco.MjData(m)
        d.qpos[:] = row
        mujoco.mj_forward(m, d)
        want.append(goals.atoms_mujoco(spec, d))
    want = np.array(want)
    np.testing.assert_array_equal(want, [[1, 1, 1, 1, 1, 0], [0, 0, 1, 1, 1, 0], [0, 0, 0, 0, 0, 1]])

    mx = mjx.put_model(m, impl="warp")
    blank = jax.jit(jax.vmap(lambda _: mjx.make_data(m, impl="warp", naconmax=3 * 16, njmax=64)))(jnp.arange(3))
    fwd = jax.jit(jax.vmap(mjx.forward, (None, 0)))
    ev = jax.jit(lambda d: (goals.atoms(spec, d), goals.success(spec, d)))
    d = fwd(mx, blank.replace(qpos=jnp.asarray(q, jnp.float32)))
    impl = d._impl
    assert impl.contact__geom.shape == (48, 2) and impl.contact__worldid.shape == (48,) and impl.nacon.shape == (1,)
    n = int(impl.nacon[0])
    worlds = np.asarray(impl.contact__worldid[:n])
    assert set(worlds.tolist()) == {0, 1, 2} and d.qpos.shape == (3, m.nq)
    got, ok = ev(d)
    np.testing.assert_array_equal(np.asarray(got), want)
    np.testing.assert_array_equal(np.asarray(ok), want.all(1))

    # entries past nacon hold older contacts: planting the cube-base pair there (for world 1) changes
    # nothing, nor does one flagged as a collision sensor's only; moving nacon over it does
    cube_base = [m.geom("cube_g2").id, m.geom("base_g").id]
    planted = impl.replace(contact__geom=impl.contact__geom.at[n].set(jnp.asarray(cube_base, jnp.int32)),
                           contact__worldid=impl.contact__worldid.at[n].set(1),
                           contact__type=impl.contact__type.at[n].set(1))
    np.testing.assert_array_equal(np.asarray(ev(d.replace(_impl=planted))[0]), want)
    counted = planted.replace(nacon=planted.nacon + 1)
    np.testing.assert_array_equal(np.asarray(ev(d.replace(_impl=counted))[0])[1], [1, 1, 1, 1, 1, 0])
    sensor = counted.replace(contact__type=counted.contact__type.at[n].set(2))
    np.testing.assert_array_equal(np.asarray(ev(d.replace(_impl=sensor))[0]), want)
    over = planted.replace(nacon=jnp.asarray([10 ** 6], jnp.int32))   # an overflowed count: the whole buffer
    np.testing.assert_array_equal(np.asarray(ev(d.replace(_impl=over))[0])[1], [1, 1, 1, 1, 1, 0])
    np.testing.assert_array_equal(np.asarray(goals.success(dataclasses.replace(spec, atoms=()), d)), [1, 1, 1])
    np.testing.assert_array_equal(np.asarray(jax.jit(goals.success, static_argnums=0)(spec, d)), want.all(1))
    with pytest.raises(goals.GoalSpecError, match=r"d: expected batched MJX data of toy.bddl's scene"):
        goals.atoms(spec, d.replace(xpos=d.xpos[0]))                    # one world's, unbatched
    other = mujoco.MjModel.from_xml_string(TOY.replace('<site name="top"', '<site name="x"/><site name="top"'))
    spec.check_model(m)
    with pytest.raises(goals.GoalSpecError, match=r"model: expected sizes \(nbody, ngeom, nsite, nq\)"):
        spec.check_model(other)


# ---------------------------------------------------------------------- with LIBERO, no env

@pytest.fixture(scope="module")
def libero():
    """Real LIBERO, imported with robosuite's import-time logger warnings off (as scene.build_env)."""
    import logging
    import warnings

    if MISSING is not None:
        pytest.skip(f"real LIBERO checks skipped: {MISSING}")
    log = logging.getLogger("robosuite_logs")
    log.disabled = True
    try:
        with _quiet(), warnings.catch_warnings():
            warnings.filterwarnings("ignore", "The 'warn' method is deprecated", DeprecationWarning)
            import libero.libero.envs  # noqa: F401
    finally:
        log.disabled = False


def test_joint_rules_match_libero_methods(libero):
    """Each ported is_open / is_close / turn_on against LIBERO's method on qpos about its threshold."""
    with _quiet():
        from libero.libero.envs.objects import articulated_objects as A
    owners = {f: cls for cls in vars(A).values() if isinstance(cls, type) and issubclass(cls, A.ArticulatedObject)
              for f in (vars(cls).get("is_open"), vars(cls).get("is_close"), vars(cls).get("turn_on")) if f}
    rules = goals._joint_rules()
    assert sum(len(r) for r in rules.values()) == 14
    for pred, table in rules.items():
        for method, (op, reduce, key) in table.items():
            obj = owners[method]()
            ranges = obj.object_properties["articulation"][key]
            t = float(min(ranges) if reduce == "min" else max(ranges))
            qs = sorted({t, t - 1e-9, t + 1e-9, t - 1, t + 1, *map(float, ranges), *(r + 1e-4 for r in ranges)})
            got = [bool(method(obj, q)) for q in qs]
            assert got == [goals.OPS[op](q, t) for q in qs], (method.__qualname__, qs, got)
            assert any(got) and not all(got)
    assert rules["close"][A.WoodenCabinet.is_close][:2] == (">", "min")       # a drawer at 0.0 is not closed


def test_region_geometry_matches_libero(libero):
    """``under`` and ``in_box`` (OnSite without a parent, InSite) in JAX and in ``atoms_mujoco``
    against LIBERO's SiteObject / TargetZone methods, on 3000 random rotated sites and points about
    them: LIBERO's ``site_xmat @ (p - s)`` (not the transpose) and ``|site_xmat @ size|`` included."""
    import types

    import jax

    from libero.libero.envs.objects.site_object import SiteObject
    from libero.libero.envs.objects.target_zones import TargetZone

    rng = np.random.default_rng(0)
    B = 3000
    quat = rng.normal(size=(B, 4))
    quat /= np.linalg.norm(quat, axis=1, keepdims=True)
    w, x, y, z = quat.T
    R = np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y),
                  2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x),
                  2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], 1).reshape(B, 3, 3)
    size = np.array([0.08, 0.05, 0.03])
    s = rng.uniform(-0.5, 0.5, (B, 3))
    p = s + rng.uniform(-0.1, 0.1, (B, 3))
    spec = goals.GoalSpec(problem="Regions", bddl_file="regions.bddl", language="", nbody=2, ngeom=1, nsite=1, nq=1,
                          atoms=(goals.OnSite(predicate="on", args=("a", "r"), body=1, site=0, size=tuple(size),
                                              below=0.005, height=0.10, parent=None, parent_geoms=None, geoms=()),
                                 goals.InSite(predicate="in", args=("a", "r"), body=1, site=0, size=tuple(size),
                                              z_slack=0.01)))
    region = SiteObject(name="r", size=" ".join(map(str, size)))
    zone = TargetZone(name="z", zone_size=tuple(size[:2]), zone_height=float(size[2]))
    want = np.array([[bool(region.under(s[i], R[i], p[i])), bool(region.in_box(s[i].copy(), R[i], p[i]))]
                     for i in range(B)])
    assert np.array_equal(want[:, 1], [bool(zone.in_box(s[i].copy(), R[i], p[i])) for i in range(B)])
    assert 100 < want.sum(0).min() and want.sum(0).max() < B - 100
    with jax.enable_x64(True):
        d = types.SimpleNamespace(xpos=np.stack([np.zeros((B, 3)), p], 1), site_xpos=s[:, None], site_xmat=R[:, None],
                                  qpos=np.zeros((B, 1)))
        got = np.asarray(goals.atoms(spec, d))
    np.testing.assert_array_equal(got, want)
    none = types.SimpleNamespace(geom=np.zeros((0, 2), int))
    for i in range(0, B, 10):
        one = types.SimpleNamespace(qpos=np.zeros(1), xpos=np.stack([np.zeros(3), p[i]]), site_xpos=s[i][None],
                                    site_xmat=R[i].reshape(1, 9), contact=none, ncon=0)
        np.testing.assert_array_equal(goals.atoms_mujoco(spec, one), want[i])
    # the transpose, what a world-to-site transform would use, decides otherwise on many of these
    with jax.enable_x64(True):
        flipped = types.SimpleNamespace(**{**vars(d), "site_xmat": R.transpose(0, 2, 1)[:, None]})
        transposed = np.asarray(goals.atoms(spec, flipped))
    assert (transposed != want).sum() > 100


def test_every_task_goal_is_covered(libero, tmp_path):
    """The 40 tasks' goals parsed (``check_bddl``): 24 on, 20 in, 1 open, 2 close, 3 turnon atoms,
    every one ported. ``python -m envs.libero.check_goals`` compiles all 40 from live envs (~65 s)."""
    import collections

    from envs.libero import scene

    count, kinds = collections.Counter(), collections.Counter()
    for suite in ("spatial", "object", "goal", "long"):
        for task in range(10):
            for k in goals.check_bddl(scene._task_info(suite, task)[2]):
                count[k.split("(")[0]] += 1
                kinds[k] += 1
    assert count == {"on": 24, "in": 20, "open": 1, "close": 2, "turnon": 3}, count
    assert kinds["on(object, zone)"] == 2 and kinds["in(object, site of Basket)"] == 16
    assert kinds["close(object)"] == 1 and kinds["close(site of WhiteCabinet)"] == 1
    text = open(scene._task_info("goal", 0)[2]).read()
    goal = "(Open wooden_cabinet_1_middle_region)"
    assert goal in text
    for new, match in (("(Turnoff flat_stove_1)",
                        r"predicate 'turnoff' \(in \['turnoff', 'flat_stove_1'\]\) is not ported"),
                       ("(Turnon wooden_cabinet_1_middle_region)",
                        r"turnon\(wooden_cabinet_1_middle_region\): a site of WoodenCabinet: not ported"),
                       ("(Open plate_1)", r"open\(plate_1\): a Plate, whose is_open is not ported"),
                       ("(In plate_1 akita_black_bowl_1)",
                        r"in\('plate_1', 'akita_black_bowl_1'\): argument kinds \['object', 'object'\]")):
        path = tmp_path / "edited.bddl"
        path.write_text(text.replace(goal, new))
        with pytest.raises(NotImplementedError, match=match):
            goals.check_bddl(path)


# ---------------------------------------------------------------------- with LIBERO: states stepped in MJX-Warp

@dataclasses.dataclass
class _Scene:
    env: object                  # LIBERO's ControlEnv, at the export's fixture placement
    ts: object                   # the exported scene
    st: object                   # its MjxStepper
    m: object                    # the exported model, for C MuJoCo

    @property
    def base(self):
        return self.env.env


def _scene(suite: str, task: int, cache) -> _Scene:
    from envs.libero import mjx_stepper, scene

    env = scene.build_env(suite, task)
    ts = scene.export_task(suite, task, cache, env=env)
    # the export's fixture placement, as LIBERO's reset writes it (a reset after env.seed need not give
    # the same: in long 9 the microwave moves by mm from one seeded reset to the next)
    m = env.sim.model
    for f in ts.fixtures:
        m.body_pos[m.body_name2id(f.body)], m.body_quat[m.body_name2id(f.body)] = f.pos, f.quat
    env.sim.forward()
    return _Scene(env, ts, mjx_stepper.MjxStepper(ts), ts.model())


class _States:
    """B worlds' qpos, from LIBERO's init states 0..B-1, edited: objects moved onto targets, joints set."""

    def __init__(self, sc: _Scene, B: int):
        self.sc, self.m = sc, sc.m
        self.q = np.stack([sc.ts.init_state(i)[0] for i in range(B)])

    def _kin(self, w):
        import mujoco

        d = mujoco.MjData(self.m)
        d.qpos[:] = self.q[w]
        mujoco.mj_kinematics(self.m, d)
        return d

    def site(self, w, name):
        return self._kin(w).site_xpos[self.m.site(name).id].copy()

    def pos(self, w, obj):
        return self._kin(w).xpos[self.sc.base.obj_body_id[obj]].copy()

    def put(self, w, obj, xyz):
        """The object's free joint to ``xyz`` (its orientation kept)."""
        j = self.m.body_jntadr[self.sc.base.obj_body_id[obj]]
        assert self.m.jnt_type[j] == 0, obj                          # mjJNT_FREE
        adr = self.m.jnt_qposadr[j]
        self.q[w, adr:adr + 3] = xyz

    def joint(self, w, name, value):
        self.q[w, self.m.joint(name).qposadr[0]] = value


def _rollout(sc: _Scene, q: np.ndarray, steps: int, fn):
    """``steps`` MjxStepper steps of LIBERO's wait action from qpos ``q`` (at rest); after each, the
    state (qpos, qvel as float64) and ``fn`` of the data after ``mjx.forward`` (as LIBERO's sim.forward)."""
    import jax
    import jax.numpy as jnp
    from mujoco import mjx

    st, B = sc.st, len(q)
    d, c = st.reset(np.arange(B))[:2]
    d = d.replace(qpos=jnp.asarray(q, jnp.float32), qvel=jnp.zeros_like(d.qvel))
    ev = jax.jit(lambda d: fn(jax.vmap(mjx.forward, (None, 0))(st.mx, d)))
    act = jnp.asarray(np.tile(DUMMY, (B, 1)), jnp.float32)
    out = []
    for _ in range(steps):
        d, c, overflow = st.step(d, c, act)[:3]
        st.check(overflow)
        out.append((np.asarray(d.qpos, np.float64), np.asarray(d.qvel, np.float64), jax.device_get(ev(d))))
    return out


def _libero_check(sc: _Scene, qpos, qvel, goal_states):
    """LIBERO on one state copied into its sim (qpos, qvel, ``sim.forward()``): each atom of the union
    of ``goal_states`` by its predicate function, and ``_check_success()`` for each goal."""
    from libero.libero.envs.predicates import eval_predicate_fn

    base = sc.base
    base.sim.data.qpos[:], base.sim.data.qvel[:] = qpos, qvel
    base.sim.forward()
    states = base.object_states_dict
    saved = base.parsed_problem["goal_state"]
    try:
        ok = []
        for g in goal_states:
            base.parsed_problem["goal_state"] = g
            ok.append(bool(base._check_success()))
    finally:
        base.parsed_problem["goal_state"] = saved
    return ok, lambda atom: bool(eval_predicate_fn(atom[0], *[states[a] for a in atom[1:]]))


def _c_data(sc: _Scene, qpos, qvel):
    import mujoco

    d = mujoco.MjData(sc.m)
    d.qpos[:], d.qvel[:] = qpos, qvel
    mujoco.mj_forward(sc.m, d)
    return d


CONTACT_TOL, GEOMETRY_TOL = 1e-4, 1e-5     # what float32 Warp against float64 C may decide otherwise


def _slack(sc: _Scene, a, d) -> tuple[float, float]:
    """How near one C-MuJoCo state is to flipping atom ``a``: the smallest slack of its comparisons of
    positions (m; inf for a joint's qpos, which both sides read bit-identical), and, for an atom that
    needs a contact, the smallest |signed distance| between the two geom sets (m)."""
    import mujoco

    sets, slack = None, [np.inf]
    if isinstance(a, goals.OnObject):
        top, base = d.xpos[a.body], d.xpos[a.base_body]
        slack += [top[2] - base[2], a.xy_tol - np.linalg.norm(top[:2] - base[:2])]
        sets = (a.base_geoms, a.geoms)
    elif not isinstance(a, goals.Articulation):
        p, s, R, size = d.xpos[a.body], d.site_xpos[a.site], d.site_xmat[a.site].reshape(3, 3), np.array(a.size)
        if isinstance(a, goals.InSite):
            total = np.abs(R @ size)
            slack += [*(p - (s - total - [0, 0, a.z_slack])), *(s + total - p)]
        else:
            dz, dxy = (R @ (p - s))[2], (R @ (p - s))[:2]
            slack += [dz - (size[2] - a.below), size[2] + a.height - dz, *(size[:2] - np.abs(dxy))]
            sets = None if a.parent_geoms is None else (a.parent_geoms, a.geoms)
    dist = np.inf
    if sets is not None:
        dist = min(abs(mujoco.mj_geomDistance(sc.m, d, g1, g2, 0.01, None)) for g1 in sets[0] for g2 in sets[1])
    return float(np.min(np.abs(slack))), float(dist)


def _compare(sc, spec, goal_states, rows):
    """Every state of ``rows`` through LIBERO (atoms by its predicate functions, each goal's
    ``_check_success()``) and through ``atoms_mujoco`` on the exported model. Returns LIBERO's atoms
    (steps, B, n); the disagreements of C MuJoCo, or of Warp's atoms and successes not explained by an
    atom within CONTACT_TOL / GEOMETRY_TOL of its flip (``bad``); and those explained (``near``)."""
    keys = [[a.predicate, *a.args] for a in spec.atoms]
    members = [[keys.index(list(x)) for x in g] for g in goal_states]
    libero_atoms, bad, near = [], [], []
    for k, (qpos, qvel, (ours, ours_ok)) in enumerate(rows):
        step = []
        for w in range(len(qpos)):
            ok, pred = _libero_check(sc, qpos[w], qvel[w], goal_states)
            theirs = np.array([pred(key) for key in keys])
            d = _c_data(sc, qpos[w], qvel[w])
            np.testing.assert_allclose(d.site_xpos, sc.base.sim.data.site_xpos, rtol=0, atol=1e-9)  # same scene
            step.append(theirs)
            c = goals.atoms_mujoco(spec, d)
            if not np.array_equal(c, theirs):
                bad.append((k, w, "atoms_mujoco", c.tolist(), theirs.tolist()))
            flipped = set()
            for i in np.flatnonzero(ours[w] != theirs):
                geometry, contact = _slack(sc, spec.atoms[i], d)
                row = (k, w, spec.atoms[i].args, bool(ours[w][i]), geometry, contact)
                if geometry < GEOMETRY_TOL or contact < CONTACT_TOL:
                    near.append(row)
                    flipped.add(int(i))
                else:
                    bad.append(row)
            for j, g in enumerate(members):
                if bool(ours_ok[w][j]) != ok[j] and not flipped & set(g):
                    bad.append((k, w, "success", goal_states[j], bool(ours_ok[w][j]), ok[j]))
        libero_atoms.append(step)
    return np.array(libero_atoms), bad, near


def _goal_states(suite, tasks):
    from envs.libero import scene

    with _quiet():
        from libero.libero.envs import bddl_utils

        return [bddl_utils.robosuite_parse_problem(scene._task_info(suite, t)[2])["goal_state"] for t in tasks]


@pytest.fixture(scope="module")
def goal_scene(libero, tmp_path_factory):
    sc = _scene("goal", 0, tmp_path_factory.mktemp("scenes"))
    yield sc
    sc.env.close()


BOWL, PLATE, CHEESE, BOTTLE = "akita_black_bowl_1", "plate_1", "cream_cheese_1", "wine_bottle_1"
TOP, MIDDLE, KNOB = "wooden_cabinet_1_top_level", "wooden_cabinet_1_middle_level", "flat_stove_1_button"


def test_goal_scene_atoms_match_libero(goal_scene):
    """libero_goal's scene (task 0's env): the goal atoms of all ten goal tasks (on an object, on a
    region of the cabinet, stove or rack, on a table zone, in a drawer, open, turnon) and close, each
    goal's success, on 6 worlds x 5 steps: the init state; the middle drawer opened and the bowl onto
    the cabinet; the bowl onto the stove, its knob on, the middle drawer short of open (-0.13); the top
    drawer opened, the bowl into it and the plate onto the stove's front zone; the bowl on the plate,
    the cheese on the bowl and the bottle on the cabinet; the bowl 4.5 cm off the plate's centre, the
    knob short of on (0.45), the top drawer closed and the bottle onto the wine rack."""
    sc = goal_scene
    goals_ = _goal_states("goal", range(10))
    extra = [["close", "wooden_cabinet_1_top_region"], ["close", "wooden_cabinet_1_middle_region"]]
    union = []
    for a in [a for g in goals_ for a in g] + extra:
        if a not in union:
            union.append(a)
    spec = goals.compile_goals(sc.env, union)
    own = goals.compile_goals(sc.env)
    assert own.atoms == (spec.atoms[0],) and own.atoms[0].args == ("wooden_cabinet_1_middle_region",)
    assert goals.GoalSpec.from_json(json.loads(json.dumps(spec.to_json()))) == spec
    per_goal = [goals.compile_goals(sc.env, g) for g in goals_]

    s = _States(sc, 6)
    s.joint(1, MIDDLE, -0.15)
    s.put(1, BOWL, s.site(1, "wooden_cabinet_1_top_side") + [0, 0, 0.01])
    s.put(2, BOWL, s.site(2, "flat_stove_1_cook_region") + [0, 0, 0.08])
    s.joint(2, KNOB, 1.0)
    s.joint(2, MIDDLE, -0.13)
    s.joint(3, TOP, -0.15)
    s.put(3, BOWL, s.site(3, "wooden_cabinet_1_top_region") + [0, 0, -0.02])
    s.put(3, CHEESE, s.pos(3, PLATE) * [1, 1, 0] + [0, 0, s.pos(3, CHEESE)[2]])
    s.put(3, PLATE, s.site(3, "main_table_stove_front_region") * [1, 1, 0] + [0, 0, s.pos(3, PLATE)[2]])
    s.put(4, BOWL, s.pos(4, PLATE) + [0, 0, 0.03])
    s.put(4, CHEESE, s.pos(4, PLATE) + [0, 0, 0.08])
    s.put(4, BOTTLE, s.site(4, "wooden_cabinet_1_top_side") + [0, 0, 0.01])
    s.put(5, BOWL, s.pos(5, PLATE) + [0.045, 0, 0.03])
    s.joint(5, KNOB, 0.45)
    s.joint(5, TOP, 0.0008)                        # closed: LIBERO's is_close is qpos > 0.0
    s.put(5, BOTTLE, s.site(5, "wine_rack_1_top_region") + [0, 0, 0.01])

    import jax.numpy as jnp

    rows = _rollout(sc, s.q, STEPS, lambda d: (goals.atoms(spec, d),
                                                jnp.stack([goals.success(g, d) for g in per_goal], axis=1)))
    theirs, bad, near = _compare(sc, spec, goals_, rows)
    n = theirs.size
    print(f"\ngoal scene: {n} atom evaluations ({theirs.shape[0]} steps x {theirs.shape[1]} worlds x {theirs.shape[2]} "
          f"atoms), {theirs.shape[0] * theirs.shape[1] * len(goals_)} goal checks; Warp disagrees on {len(near)} atoms "
          f"within {CONTACT_TOL:g} m of touching or {GEOMETRY_TOL:g} m of a bound: {near}")
    assert not bad, bad
    assert len(near) <= 0.02 * n
    final = theirs[-1]
    col = {tuple(a): i for i, a in enumerate(union)}
    want = {("open", "wooden_cabinet_1_middle_region"): 1, ("on", BOWL, "wooden_cabinet_1_top_side"): 1,
            ("on", BOWL, "flat_stove_1_cook_region"): 2, ("turnon", "flat_stove_1"): 2,
            ("in", BOWL, "wooden_cabinet_1_top_region"): 3, ("on", PLATE, "main_table_stove_front_region"): 3,
            ("on", BOWL, PLATE): 4, ("on", CHEESE, BOWL): 4, ("on", BOTTLE, "wooden_cabinet_1_top_side"): 4,
            ("on", BOTTLE, "wine_rack_1_top_region"): 5}
    for atom, w in want.items():                   # as set up, in LIBERO's eyes
        assert final[w, col[atom]], (atom, w)
    assert not final[0].any()                       # the init state: no goal atom holds
    assert not final[5, [col[("on", BOWL, PLATE)], col[("turnon", "flat_stove_1")]]].any()
    assert not final[2, col[("open", "wooden_cabinet_1_middle_region")]]          # -0.13: short of -0.14
    close = col[("close", "wooden_cabinet_1_top_region")]
    assert final[5, close] and not final[0, close]  # 0.0008 is closed; at 0.0, the init state's, LIBERO's > 0.0 is not
    every = theirs.reshape(-1, len(union))
    assert every.any(0)[:-1].all() and not every.all(0).any()     # each atom true somewhere, false elsewhere


@pytest.fixture(scope="module")
def microwave(libero, tmp_path_factory):
    sc = _scene("long", 9, tmp_path_factory.mktemp("scenes"))
    yield sc
    sc.env.close()


MUG, DOOR, HEATING = "white_yellow_mug_1", "microwave_1_microjoint", "microwave_1_heating_region"


def test_microwave_task_success_matches_libero(microwave):
    """long 9, "put the yellow and white mug in the microwave and close it": in(mug, heating region)
    and close(microwave), over 4 worlds x 5 steps: the init state (door open, mug on the table); the
    mug dropped into the microwave with the door shut (success); the door shut (-0.004, closed for
    LIBERO's qpos > -0.005), the mug outside; the mug in, the door at -0.006 (open)."""
    sc = microwave
    spec = goals.compile_goals(sc.env)
    assert [(a.kind, a.args) for a in spec.atoms] == [("in_site", (MUG, HEATING)), ("articulation", ("microwave_1",))]
    assert (spec.atoms[1].op, spec.atoms[1].threshold, spec.atoms[1].quantifier) == (">", -0.005, "all")
    s = _States(sc, 4)
    for w, door, inside in ((1, 0.0, True), (2, -0.004, False), (3, -0.006, True)):
        s.joint(w, DOOR, door)
        if inside:
            region = s.site(w, HEATING)
            s.put(w, MUG, region - [0, 0, spec.atoms[0].size[2] - 0.01])
    rows = _rollout(sc, s.q, STEPS, lambda d: (goals.atoms(spec, d), goals.success(spec, d)[:, None]))
    theirs, bad, near = _compare(sc, spec, [sc.base.parsed_problem["goal_state"]], rows)
    print(f"\nlong 9: {theirs.size} atom evaluations ({theirs.shape[0]} steps x {theirs.shape[1]} worlds x 2 atoms); "
          f"Warp disagrees on {len(near)} atoms near a flip: {near}")
    assert not bad, bad
    assert len(near) <= 0.02 * theirs.size
    np.testing.assert_array_equal(theirs[-1], [[0, 0], [1, 1], [0, 1], [1, 0]])
    ok = np.array([r[2][1][:, 0] for r in rows])
    np.testing.assert_array_equal(ok[-1], [0, 1, 0, 0])


def test_compile_refuses_what_is_not_ported(goal_scene):
    env = goal_scene.env
    refused = (
        ([["turnoff", "flat_stove_1"]], r"predicate 'turnoff' \(in \['turnoff', 'flat_stove_1'\]\) is not ported"),
        ([["in", BOWL, PLATE]], r"in\(akita_black_bowl_1, plate_1\) with an object \(not a region\) as the container"),
        ([["turnon", "wooden_cabinet_1_top_region"]],
         r"turnon\(wooden_cabinet_1_top_region\): LIBERO's SiteObjectState has no turn_on"),
        ([["open", PLATE]], r"open\(plate_1\): object 'plate_1', a Plate, whose is_open is not among those ported"),
        ([["on", "wooden_cabinet_1_top_region", PLATE]], r"the first argument is a region"),
        ([["on", BOWL, "no_such_region"]], r"'no_such_region' has no object state in this env"),
        ([["on", BOWL]], r"on\('akita_black_bowl_1',\): expected two arguments"),
        ([["open", "main_table_stove_front_region"]], r"open\(main_table_stove_front_region\): a table's region"))
    for goal, match in refused:
        with pytest.raises(NotImplementedError, match=match):
            goals.compile_goals(env, goal)
    assert goals.compile_goals(env, []).atoms == ()                  # LIBERO: an empty conjunction succeeds
    with pytest.raises(ValueError, match="env: expected a LIBERO env"):
        goals.compile_goals(object())


@pytest.fixture(scope="module")
def basket(libero, tmp_path_factory):
    sc = _scene("long", 0, tmp_path_factory.mktemp("scenes"))
    yield sc
    sc.env.close()


SOUP, SAUCE, BASKET = "alphabet_soup_1", "tomato_sauce_1", "basket_1_contain_region"


def test_basket_task_success_matches_libero(basket):
    """long 0, "put both the alphabet soup and the tomato sauce in the basket": two ``in`` atoms on a
    region of a movable object (the basket falls as the scene settles and its site with it), 3 worlds
    x 5 steps: the init state; both dropped into the basket (success); the soup in, the sauce beside
    the basket (a half size + 4 cm off its centre)."""
    sc = basket
    spec = goals.compile_goals(sc.env)
    assert [(a.kind, a.args) for a in spec.atoms] == [("in_site", (SOUP, BASKET)), ("in_site", (SAUCE, BASKET))]
    s = _States(sc, 3)
    for w in (1, 2):
        region = s.site(w, BASKET)
        s.put(w, SOUP, region + [0, -0.03, -0.03])
        s.put(w, SAUCE, region + ([0, 0.03, -0.03] if w == 1 else [spec.atoms[1].size[0] + 0.04, 0, -0.03]))
    rows = _rollout(sc, s.q, STEPS, lambda d: (goals.atoms(spec, d), goals.success(spec, d)[:, None]))
    theirs, bad, near = _compare(sc, spec, [sc.base.parsed_problem["goal_state"]], rows)
    print(f"\nlong 0: {theirs.size} atom evaluations ({theirs.shape[0]} steps x {theirs.shape[1]} worlds x 2 atoms); "
          f"Warp disagrees on {len(near)} atoms near a flip: {near}")
    assert not bad, bad
    assert len(near) <= 0.02 * theirs.size
    np.testing.assert_array_equal(theirs[-1], [[0, 0], [1, 1], [1, 0]])
    np.testing.assert_array_equal(np.array([r[2][1][:, 0] for r in rows])[-1], [0, 1, 0])
    z = s.m.jnt_qposadr[s.m.body_jntadr[sc.base.obj_body_id["basket_1"]]] + 2
    assert rows[-1][0][1, z] < s.q[1, z] - 0.02                     # the basket, and its region, moved
