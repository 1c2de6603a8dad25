"""LIBERO's success check, its BDDL goal predicates, in JAX for batched MJX-Warp data (issue 24).

LIBERO decides success in ``env._check_success()`` (libero/libero/envs/problems/*.py, the same in
all six problem classes): the conjunction over the BDDL file's ``parsed_problem["goal_state"]`` of
predicates (envs/predicates/base_predicates.py) evaluated on object states
(envs/object_states/base_object_states.py: ``ObjectState`` for objects and fixtures,
``SiteObjectState`` for regions, which are MuJoCo sites), with the region geometry of
envs/objects/site_object.py and target_zones.py and the articulation thresholds of
envs/objects/articulated_objects.py. Across the 40 tasks of the four suites the goals use ``on``
(24 atoms), ``in`` (20), ``open`` (1), ``close`` (2) and ``turnon`` (3); those are ported.

``compile_goals(env)`` reads a live LIBERO env once and writes each goal atom down in model ids
(a ``GoalSpec``, frozen and JSON-serialisable); ``success(spec, d)`` / ``atoms(spec, d)`` evaluate it
on the batched MJX-Warp data ``MjxStepper`` steps, jittable, B worlds at a time;
``atoms_mujoco(spec, d)`` is the same for one C-MuJoCo ``MjData`` (float64, numpy).

What each atom computes, LIBERO's code as it stands (quirks kept):

- ``on(a, b)``, b an object: ``b.check_ontop(a)``: the root bodies' frame origins (``body_xpos``,
  not the centres of mass) with z_b <= z_a, the xy distance < 0.03, and a contact between the two
  objects' contact geoms (``OnObject``);
- ``on(a, r)``, r a region: ``r.check_ontop(a)``: every region is a ``SiteObject``, so its
  ``hasattr(.., "under")`` branch is always taken (the ``return True`` fallback is dead code):
  ``under``, whose offset is ``site_xmat @ (p - site_xpos)`` (the matrix, not its transpose) against
  the site's unrotated half sizes, size_z - 0.005 < dz < size_z + 0.10 and |dx|, |dy| < size_xy;
  and, for a region of an object (not a table's ``TargetZone``, whose parent is None), a contact
  between the parent object's contact geoms, all of them, and a's (``OnSite``);
- ``in(a, r)``: ``r.check_contact(a)`` is True for any region (no contact needed: an object held
  in the air inside counts) and ``r.check_contain(a)`` is ``in_box``: the point strictly between
  site_xpos -/+ |site_xmat @ size| (the rotated size vector, not a rotated box), the lower z bound
  0.01 lower (``InSite``). ``in`` with an object as container calls a method LIBERO's objects do
  not have, and is refused;
- ``open`` / ``close`` / ``turnon`` of an object: over its joints (for a region: the site's
  joints, with the parent's thresholds) ``open`` and ``turnon`` hold if any joint passes, ``close``
  if all do (so no joints: open False, close True); each class's own comparison (strict or not,
  either direction) against the min or max of its ``object_properties["articulation"]`` ranges
  (``Articulation``; ``_joint_rules`` lists the implementations ported, keyed by the method itself).

Contacts are robosuite's ``env.check_contact(obj_1, obj_2)``: any of ``sim.data.contact[:ncon]``
joining a geom of one object's ``contact_geoms`` (its group-0 geoms, by name) with one of the
other's. MuJoCo 3.17 lists a contact when its distance is below margin + gap, penetrating or not,
including the gap contacts that make no constraint; MuJoCo-Warp's list holds the same (its
``write_contact``: "detected" = dist < margin + gap, flagged CONSTRAINT). Under ``jax.vmap`` MJX
keeps Warp's contact arrays unbatched (``DATA_NON_VMAP``): one pool of ``naconmax`` contacts for all
B worlds, ``contact__geom`` (naconmax, 2), ``contact__worldid`` (naconmax,), ``contact__type``,
``nacon`` (1,) the count over all worlds (its atomic counter goes on past ``naconmax`` on overflow);
only the first min(nacon, naconmax) entries are this step's, whatever the buffer holds past them.
Entries without the CONSTRAINT flag (Warp's contacts kept only for collision sensors) are left out;
LIBERO's scenes have no collision sensors.

When: LIBERO checks success after ``env.step``, whose last ``mj_step`` leaves positions and
contacts of the state before its integration; ``MjxStepper.step`` leaves its data the same way,
so ``success`` on it reads what LIBERO's check reads. After setting qpos (as the tests do), run
``mjx.forward`` first, as LIBERO's ``sim.forward()``.

Exactness: the predicates' formulas are LIBERO's; ``atoms_mujoco`` (float64) agrees with LIBERO's
predicate functions bit for bit on every state tried. Joint thresholds are exact in float32 too (a
float64 threshold is replaced by the float32 neighbour that decides every float32 qpos alike,
``_threshold``). What float32 Warp can decide otherwise is a position within ~1e-6 m of a bound
or a contact within ~1e-5 m of touching, where Warp's collision and C MuJoCo's differ.

Measured (tests/test_libero_goals.py, 2-core CPU, Warp's CPU device, float32, against LIBERO's
float64 on the same states copied into its sim): the goal scene (libero_goal's, with the goal atoms
of all ten goal tasks: on an object, on a cabinet's/stove's/rack's region, on a table zone, in a
drawer, open, close, turnon), long 9 (in the microwave and close it) and long 0 (two objects in the
basket), 65 states over 5 steps (init states settling; objects dropped onto, into and beside their
targets; joints set across their thresholds): all 430 atom evaluations and 335 successes agree with
LIBERO's predicate functions and ``_check_success()``. Run to 12 steps (156 states, 1032 atoms),
one atom differs: a wine bottle tipping on the wine rack, touching it 7.6e-6 m deep in C MuJoCo, in
no contact in Warp. ``python -m envs.libero.check_goals`` compiles all 40 tasks' specs from live envs (65 s).
"""

from __future__ import annotations

import dataclasses
import json
import math
import operator
import os
from typing import ClassVar, Union

import numpy as np

FORMAT = 1
PREDICATES = ("on", "in", "open", "close", "turnon")
OPS = {"<": operator.lt, ">": operator.gt, ">=": operator.ge, "<=": operator.le}
QUANTIFIERS = ("any", "all")
WARP_CONSTRAINT = 1              # mujoco_warp's ContactType.CONSTRAINT bit (types.py)


class GoalSpecError(ValueError):
    """A goal spec (its JSON) that is malformed, or data that does not fit it."""


# ---------------------------------------------------------------------- the spec

@dataclasses.dataclass(frozen=True)
class OnObject:
    """``on(a, b)`` with b an object: ``ObjectState(b).check_ontop(a)``."""

    kind: ClassVar[str] = "on_object"
    predicate: str                   # "on"
    args: tuple[str, ...]            # (a, b): a on top of b
    body: int                        # a's root body
    base_body: int                   # b's root body
    geoms: tuple[int, ...]           # a's contact geoms
    base_geoms: tuple[int, ...]      # b's contact geoms
    xy_tol: float                    # 0.03: xy distance of the body origins below this


@dataclasses.dataclass(frozen=True)
class OnSite:
    """``on(a, r)`` with r a region: ``SiteObjectState(r).check_ontop(a)``: ``under`` and, when the
    region has a parent object, contact of the parent with a."""

    kind: ClassVar[str] = "on_site"
    predicate: str                   # "on"
    args: tuple[str, ...]            # (a, r)
    body: int                        # a's root body
    site: int                        # r's site
    size: tuple[float, ...]          # r's half sizes as LIBERO holds them (SiteObject.size)
    below: float                     # 0.005: dz above size_z - below
    height: float                    # 0.10 (under's other_height): dz below size_z + height
    parent: str | None               # r's parent object, None for a table's TargetZone
    parent_geoms: tuple[int, ...] | None   # the parent's contact geoms (None: no contact needed)
    geoms: tuple[int, ...]           # a's contact geoms


@dataclasses.dataclass(frozen=True)
class InSite:
    """``in(a, r)`` with r a region: ``SiteObjectState(r).check_contain(a)`` (``in_box``)."""

    kind: ClassVar[str] = "in_site"
    predicate: str                   # "in"
    args: tuple[str, ...]            # (a, r)
    body: int                        # a's root body
    site: int                        # r's site
    size: tuple[float, ...]          # r's half sizes (SiteObject.size)
    z_slack: float                   # 0.01: the lower z bound lowered by this


@dataclasses.dataclass(frozen=True)
class Articulation:
    """``open`` / ``close`` / ``turnon`` of an object or region: each joint's qpos against a threshold,
    any or all of them."""

    kind: ClassVar[str] = "articulation"
    predicate: str                   # open, close or turnon
    args: tuple[str, ...]            # (object or region,)
    joints: tuple[str, ...]
    qpos_adr: tuple[int, ...]
    op: str                          # one of OPS: qpos OP threshold
    threshold: float
    quantifier: str                  # "any" or "all" joints


Atom = Union[OnObject, OnSite, InSite, Articulation]
ATOM_KINDS = {c.kind: c for c in (OnObject, OnSite, InSite, Articulation)}


@dataclasses.dataclass(frozen=True)
class GoalSpec:
    """A LIBERO task's goal, the conjunction of ``atoms``, in the ids of its model."""

    problem: str                     # LIBERO's problem class
    bddl_file: str                   # the BDDL file's name
    language: str
    nbody: int                       # the model's sizes, which the ids index
    ngeom: int
    nsite: int
    nq: int
    atoms: tuple[Atom, ...]
    format: int = FORMAT

    def to_json(self) -> dict:
        """A JSON-serialisable dict (``from_json`` reads it back)."""
        out = {f.name: getattr(self, f.name) for f in dataclasses.fields(self) if f.name != "atoms"}
        out["atoms"] = [{"kind": a.kind, **{f.name: (list(v) if isinstance(v := getattr(a, f.name), tuple) else v)
                                             for f in dataclasses.fields(a)}} for a in self.atoms]
        return out

    @classmethod
    def from_json(cls, obj) -> "GoalSpec":
        """The spec ``to_json`` wrote (a dict, or its JSON text), every field checked: a
        ``GoalSpecError`` names the field and the form expected."""
        if isinstance(obj, (str, bytes)):
            try:
                obj = json.loads(obj)
            except ValueError as e:
                raise GoalSpecError(f"goal spec: not valid JSON ({e})") from None
        return _read_spec(obj)

    def check_model(self, m) -> None:
        """Raise unless ``m`` (a ``mujoco.MjModel``) has the sizes the ids were taken in."""
        got = (m.nbody, m.ngeom, m.nsite, m.nq)
        if got != (self.nbody, self.ngeom, self.nsite, self.nq):
            want = (self.nbody, self.ngeom, self.nsite, self.nq)
            raise GoalSpecError(f"model: expected sizes (nbody, ngeom, nsite, nq) = {want} of {self.bddl_file}'s "
                                f"scene, got {got}")


# ---------------------------------------------------------------------- reading JSON

def _fail(field, want, got):
    raise GoalSpecError(f"goal spec: field {field!r}: expected {want}, got {got!r:.80}")


def _int(field, v, lo=0, hi=None, what="an int"):
    if not isinstance(v, int) or isinstance(v, bool) or v < lo or (hi is not None and v >= hi):
        _fail(field, f"{what} in [{lo}, {'inf' if hi is None else hi})", v)
    return v


def _float(field, v, positive=False):
    if not isinstance(v, (int, float)) or isinstance(v, bool) or not math.isfinite(v) or (positive and v <= 0):
        _fail(field, f"a finite {'positive ' if positive else ''}number", v)
    return float(v)


def _str(field, v, choices=None):
    if not isinstance(v, str) or (choices is not None and v not in choices):
        _fail(field, f"one of {list(choices)}" if choices else "a string", v)
    return v


def _list(field, v, n=None, what="items"):
    if not isinstance(v, list) or (n is not None and len(v) != n):
        _fail(field, f"a list of {n if n is not None else 'any number of'} {what}", v)
    return v


def _read_atom(field, a, sizes):
    if not isinstance(a, dict):
        _fail(field, "an object with a 'kind'", a)
    kind = _str(f"{field}.kind", a.get("kind"), ATOM_KINDS)
    cls = ATOM_KINDS[kind]
    names = {f.name for f in dataclasses.fields(cls)}
    extra = sorted(set(a) - names - {"kind"})
    if extra:
        _fail(f"{field}.{extra[0]}", f"no such field in a {kind} atom (fields: {sorted(names)})", a[extra[0]])
    for n in sorted(names):
        if n not in a:
            raise GoalSpecError(f"goal spec: field {field + '.' + n!r}: missing from an {kind} atom")
    f = lambda n: f"{field}.{n}"                                   # noqa: E731
    ids = lambda n, kind_: tuple(_int(f"{f(n)}[{i}]", v, 0, sizes[kind_], f"a {kind_[1:]} id")     # noqa: E731
                                 for i, v in enumerate(_list(f(n), a[n], what=f"{kind_[1:]} ids")))
    arity = 1 if kind == "articulation" else 2
    args = tuple(_str(f"{f('args')}[{i}]", v) for i, v in enumerate(_list(f("args"), a["args"], arity, "names")))
    out = {"args": args}
    if kind == "articulation":
        out["predicate"] = _str(f("predicate"), a["predicate"], ("open", "close", "turnon"))
        out["joints"] = tuple(_str(f"{f('joints')}[{i}]", v) for i, v in enumerate(_list(f("joints"), a["joints"],
                                                                                           what="joint names")))
        out["qpos_adr"] = tuple(_int(f"{f('qpos_adr')}[{i}]", v, 0, sizes["nq"], "a qpos address")
                                for i, v in enumerate(_list(f("qpos_adr"), a["qpos_adr"], len(out["joints"]),
                                                            "qpos addresses (one per joint)")))
        out["op"] = _str(f("op"), a["op"], OPS)
        out["threshold"] = _float(f("threshold"), a["threshold"])
        out["quantifier"] = _str(f("quantifier"), a["quantifier"], QUANTIFIERS)
        return cls(**out)
    out["predicate"] = _str(f("predicate"), a["predicate"], ("in",) if kind == "in_site" else ("on",))
    out["body"] = _int(f("body"), a["body"], 0, sizes["nbody"], "a body id")
    if kind == "on_object":
        out["base_body"] = _int(f("base_body"), a["base_body"], 0, sizes["nbody"], "a body id")
        out["geoms"], out["base_geoms"] = ids("geoms", "ngeom"), ids("base_geoms", "ngeom")
        out["xy_tol"] = _float(f("xy_tol"), a["xy_tol"], positive=True)
        return cls(**out)
    out["site"] = _int(f("site"), a["site"], 0, sizes["nsite"], "a site id")
    out["size"] = tuple(_float(f"{f('size')}[{i}]", v) for i, v in enumerate(_list(f("size"), a["size"], 3,
                                                                                     "half sizes")))
    if kind == "in_site":
        out["z_slack"] = _float(f("z_slack"), a["z_slack"])
        return cls(**out)
    out["below"], out["height"] = _float(f("below"), a["below"]), _float(f("height"), a["height"])
    out["geoms"] = ids("geoms", "ngeom")
    if a["parent"] is None:
        if a["parent_geoms"] is not None:
            _fail(f("parent_geoms"), "null when parent is null (a TargetZone: no contact needed)", a["parent_geoms"])
        out["parent"], out["parent_geoms"] = None, None
    else:
        out["parent"] = _str(f("parent"), a["parent"])
        out["parent_geoms"] = ids("parent_geoms", "ngeom")
    return cls(**out)


def _read_spec(obj) -> GoalSpec:
    if not isinstance(obj, dict):
        _fail("(top level)", "a JSON object", obj)
    names = {f.name for f in dataclasses.fields(GoalSpec)}
    extra = sorted(set(obj) - names)
    if extra:
        _fail(extra[0], f"no such field (fields: {sorted(names)})", obj[extra[0]])
    for n in sorted(names):
        if n not in obj:
            raise GoalSpecError(f"goal spec: field {n!r}: missing")
    if obj["format"] != FORMAT or isinstance(obj["format"], bool):
        _fail("format", f"{FORMAT} (this code's goal spec format)", obj["format"])
    sizes = {n: _int(n, obj[n], 1, None, "an int size") for n in ("nbody", "ngeom", "nsite", "nq")}
    atoms = tuple(_read_atom(f"atoms[{i}]", a, sizes) for i, a in enumerate(_list("atoms", obj["atoms"],
                                                                                      what="atoms")))
    return GoalSpec(problem=_str("problem", obj["problem"]), bddl_file=_str("bddl_file", obj["bddl_file"]),
                    language=_str("language", obj["language"]), **sizes, atoms=atoms)


# ---------------------------------------------------------------------- compiling from a live env

def _joint_rules() -> dict:
    """{predicate: {LIBERO's method: (op, reduce over the ranges, articulation key)}}: the object
    classes' ``is_open`` / ``is_close`` / ``turn_on`` ported, each as its code reads
    (envs/objects/articulated_objects.py)."""
    from libero.libero.envs.objects import articulated_objects as A

    lt_max, gt_min, ge_min = ("<", "max"), (">", "min"), (">=", "min")
    rules = {"open": {}, "close": {}, "turnon": {}}
    for cls, opened, closed in ((A.Microwave, lt_max, gt_min), (A.ShortCabinet, gt_min, lt_max),
                                (A.ShortFridge, gt_min, lt_max), (A.WoodenCabinet, lt_max, gt_min),
                                (A.YellowCabinet, lt_max, gt_min), (A.WhiteCabinet, lt_max, gt_min)):
        rules["open"][cls.is_open] = (*opened, "default_open_ranges")
        rules["close"][cls.is_close] = (*closed, "default_close_ranges")
    for cls in (A.FlatStove, A.YellowStove):
        rules["turnon"][cls.turn_on] = (*ge_min, "default_turnon_ranges")
    return rules


_METHOD = {"open": "is_open", "close": "is_close", "turnon": "turn_on"}
_QUANTIFIER = {"open": "any", "close": "all", "turnon": "any"}


def _geoms(m, obj) -> tuple[int, ...]:
    """The geom ids robosuite's check_contact counts as ``obj``'s: those whose name
    (``geom_id2name``, None for an unnamed geom) is in its ``contact_geoms``."""
    names = list(obj.contact_geoms)
    return tuple(g for g in range(m.ngeom) if m.geom_id2name(g) in names)


def _check_classes():
    """Refuse a LIBERO whose predicate functions are not the ported ones; the object-state and region
    classes the atoms' arguments are checked against (``_compile_atom``, ``_site_object``)."""
    from libero.libero.envs import predicates as P
    from libero.libero.envs.object_states import base_object_states as S
    from libero.libero.envs.objects.site_object import SiteObject
    from libero.libero.envs.objects.target_zones import TargetZone

    fns = P.get_predicate_fn_dict()
    for name, cls in (("on", P.On), ("in", P.In), ("open", P.Open), ("close", P.Close), ("turnon", P.TurnOn)):
        if type(fns.get(name)).__call__ is not cls.__call__:
            raise NotImplementedError(f"LIBERO's predicate {name!r} is not base_predicates.{cls.__name__}: not ported")
    return S, SiteObject, TargetZone


def _site_object(env, name, SiteObject, TargetZone):
    """LIBERO's SiteObject for a region, checked to be one whose in_box/under are ported."""
    r = env.object_sites_dict[name]
    in_box = {TargetZone: TargetZone.in_box, SiteObject: SiteObject.in_box}.get(type(r))
    if in_box is None or type(r).in_box is not in_box or type(r).under is not SiteObject.under:
        raise NotImplementedError(f"region {name!r}: a {type(r).__name__}, not a SiteObject or TargetZone with "
                                  f"LIBERO's in_box/under: not ported")
    size = np.asarray(r.size, np.float64).reshape(-1)
    if size.shape != (3,):
        raise NotImplementedError(f"region {name!r}: size {r.size!r}, not 3 half sizes (LIBERO's in_box needs 3)")
    return tuple(float(v) for v in size)


def _articulation(env, pred, name, state, S, rules) -> Articulation:
    m = env.sim.model
    if isinstance(state, S.SiteObjectState):
        if pred == "turnon":
            raise NotImplementedError(f"turnon({name}): LIBERO's SiteObjectState has no turn_on")
        owner, joints = env.get_object(state.parent_name), env.object_sites_dict[name].joints
        if owner is None or joints is None:
            raise NotImplementedError(f"{pred}({name}): a table's region, with no joints (LIBERO iterates None)")
        kind = f"region {name!r} of {state.parent_name!r}"
    else:
        owner = env.get_object(name)
        joints = list(owner.joints)
        kind = f"object {name!r}"
    method = getattr(type(owner), _METHOD[pred], None)
    rule = rules[pred].get(method)
    if rule is None:
        raise NotImplementedError(f"{pred}({name}): {kind}, a {type(owner).__name__}, whose {_METHOD[pred]} is not "
                                  f"among those ported ({sorted({f.__qualname__ for f in rules[pred]})})")
    op, reduce, key = rule
    ranges = owner.object_properties["articulation"][key]
    threshold = float(min(ranges) if reduce == "min" else max(ranges))
    adr = []
    for j in joints:
        jid = m.joint_name2id(j)
        if int(m.jnt_type[jid]) not in (2, 3):                          # mjJNT_SLIDE, mjJNT_HINGE
            raise NotImplementedError(f"{pred}({name}): joint {j!r} is not a hinge or slide (LIBERO compares a "
                                      f"multi-dof joint's qpos array to a number)")
        adr.append(int(m.jnt_qposadr[jid]))
    return Articulation(predicate=pred, args=(name,), joints=tuple(joints), qpos_adr=tuple(adr), op=op,
                        threshold=threshold, quantifier=_QUANTIFIER[pred])


def _compile_atom(env, state_, rules, classes) -> Atom:
    S, SiteObject, TargetZone = classes
    m = env.sim.model
    states = env.object_states_dict
    if not isinstance(state_, (list, tuple)) or len(state_) not in (2, 3):
        raise NotImplementedError(f"goal atom {state_!r}: not a unary or binary predicate")
    pred, *args = state_
    if pred not in PREDICATES:
        raise NotImplementedError(f"predicate {pred!r} (in {state_!r}) is not ported (only {list(PREDICATES)})")
    for a in args:
        if a not in states:
            raise NotImplementedError(f"{pred}{tuple(args)}: {a!r} has no object state in this env")
        if type(states[a]) not in (S.ObjectState, S.SiteObjectState):
            raise NotImplementedError(f"{pred}{tuple(args)}: {a!r} is a {type(states[a]).__name__}, not ported")
    if pred in ("open", "close", "turnon"):
        if len(args) != 1:
            raise NotImplementedError(f"{pred}{tuple(args)}: expected one argument")
        return _articulation(env, pred, args[0], states[args[0]], S, rules)
    if len(args) != 2:
        raise NotImplementedError(f"{pred}{tuple(args)}: expected two arguments")
    a, b = args
    if not isinstance(states[a], S.ObjectState):
        raise NotImplementedError(f"{pred}({a}, {b}): the first argument is a region; LIBERO reads an object's body")
    body = int(env.obj_body_id[a])
    geoms = _geoms(m, env.get_object(a))
    if isinstance(states[b], S.ObjectState):
        if pred == "in":
            raise NotImplementedError(f"in({a}, {b}) with an object (not a region) as the container: LIBERO's "
                                      f"ObjectState.check_contain calls {type(env.get_object(b)).__name__}.in_box, "
                                      f"which is not ported")
        return OnObject(predicate="on", args=(a, b), body=body, base_body=int(env.obj_body_id[b]), geoms=geoms,
                        base_geoms=_geoms(m, env.get_object(b)), xy_tol=0.03)
    size = _site_object(env, b, SiteObject, TargetZone)
    site = int(m.site_name2id(b))
    if pred == "in":
        return InSite(predicate="in", args=(a, b), body=body, site=site, size=size, z_slack=0.01)
    parent = env.get_object(states[b].parent_name)
    return OnSite(predicate="on", args=(a, b), body=body, site=site, size=size, below=0.005, height=0.10,
                  parent=None if parent is None else states[b].parent_name,
                  parent_geoms=None if parent is None else _geoms(m, parent), geoms=geoms)


def compile_goals(env, goal_state=None) -> GoalSpec:
    """The goal of a live LIBERO env (its ControlEnv or the env inside, after ``env.reset()``) as a
    ``GoalSpec``. ``goal_state``: other atoms to compile instead of the BDDL goal (LIBERO's form,
    e.g. ``[["open", "wooden_cabinet_1_top_region"]]``). A predicate, object or region kind not
    ported raises ``NotImplementedError`` naming it."""
    base = getattr(env, "env", env)
    if not hasattr(base, "parsed_problem") or not hasattr(base, "object_states_dict"):
        raise ValueError(f"env: expected a LIBERO env (ControlEnv or its BDDL env), got {type(env).__name__}")
    if getattr(base, "sim", None) is None or not hasattr(base, "obj_body_id"):
        raise ValueError("env: LIBERO's env has no sim yet: call env.reset() first")
    classes = _check_classes()
    rules = _joint_rules()
    goal = base.parsed_problem["goal_state"] if goal_state is None else goal_state
    m = base.sim.model
    lang = base.parsed_problem.get("language_instruction", "")
    return GoalSpec(problem=type(base).__name__, bddl_file=os.path.basename(base.bddl_file_name),
                    language=" ".join(lang) if isinstance(lang, (list, tuple)) else str(lang),
                    nbody=int(m.nbody), ngeom=int(m.ngeom), nsite=int(m.nsite), nq=int(m.nq),
                    atoms=tuple(_compile_atom(base, s, rules, classes) for s in goal))


def check_bddl(bddl_file) -> tuple[str, ...]:
    """The static half of ``compile_goals``, from a BDDL file alone (no env): each goal atom's
    predicate and argument kinds, e.g. ``"on(object, site of WoodenCabinet)"``; raises
    ``NotImplementedError`` where ``compile_goals`` would on a predicate or an object class whose
    method is not ported. A region is a table's TargetZone ("zone") when its target is no LIBERO object
    class (the workspace), else a site of its target. Geometry and ids need the live env."""
    from envs.libero import real as lib

    with lib.quiet_stdout():
        from libero.libero.envs import bddl_utils
        from libero.libero.envs.objects import OBJECTS_DICT

        parsed = bddl_utils.robosuite_parse_problem(str(bddl_file))
    _check_classes()
    rules = _joint_rules()
    category = {n: c for group in ("objects", "fixtures") for c, names in parsed[group].items() for n in names}
    regions = parsed["regions"]

    def cls_of(name):
        c = category.get(name)
        return OBJECTS_DICT.get(c.lower()) if c is not None else None

    def kind(name):
        if name in regions:
            parent = cls_of(regions[name]["target"])
            return ("zone", None) if parent is None else (f"site of {parent.__name__}", parent)
        if cls_of(name) is None:
            raise NotImplementedError(f"{name!r}: neither a LIBERO object nor a region of "
                                      f"{os.path.basename(bddl_file)}")
        return "object", cls_of(name)

    out = []
    for atom in parsed["goal_state"]:
        pred, *args = atom
        if pred not in PREDICATES:
            raise NotImplementedError(f"predicate {pred!r} (in {atom!r}) is not ported (only {list(PREDICATES)})")
        kinds = [kind(a) for a in args]
        if pred in ("open", "close", "turnon"):
            (k, owner), = kinds
            if k == "zone" or (pred == "turnon" and k != "object"):
                raise NotImplementedError(f"{pred}({args[0]}): a {k}: not ported")
            if rules[pred].get(getattr(owner, _METHOD[pred], None)) is None:
                raise NotImplementedError(f"{pred}({args[0]}): a {owner.__name__}, whose {_METHOD[pred]} is not ported")
        elif kinds[0][0] != "object" or (pred == "in" and kinds[1][0] == "object"):
            raise NotImplementedError(f"{pred}{tuple(args)}: argument kinds {[k for k, _ in kinds]} are not ported")
        out.append(f"{pred}({', '.join(k for k, _ in kinds)})")
    return tuple(out)


# ---------------------------------------------------------------------- evaluating: JAX, batched Warp data

def _mask(n: int, ids) -> np.ndarray:
    out = np.zeros(n, bool)
    out[list(ids)] = True
    return out


class _Contacts:
    """Per world, whether any valid contact of a batched Warp data joins two geom sets."""

    def __init__(self, d, B: int, ngeom: int):
        import jax.numpy as jnp

        impl = d._impl
        need = ("contact__geom", "contact__worldid", "contact__type", "nacon")
        if not all(hasattr(impl, f) for f in need):
            raise NotImplementedError(f"contacts of MJX data with impl {type(impl).__name__}: only MJX-Warp's "
                                      f"(impl='warp') contact list is read")
        geom = impl.contact__geom
        cap = geom.shape[0]
        n = jnp.minimum(jnp.reshape(impl.nacon, (-1,))[0], cap)
        valid = (jnp.arange(cap) < n) & ((impl.contact__type & WARP_CONSTRAINT) != 0)
        valid = valid & jnp.all((geom >= 0) & (geom < ngeom), axis=1)      # flex contacts have geom -1
        world = impl.contact__worldid
        self.world = jnp.where(valid & (world >= 0) & (world < B), world, B)   # B: a slot for the rest
        self.g = jnp.clip(geom, 0, ngeom - 1)
        self.B, self.ngeom = B, ngeom

    def __call__(self, geoms_1, geoms_2):
        import jax.numpy as jnp

        m1, m2 = jnp.asarray(_mask(self.ngeom, geoms_1)), jnp.asarray(_mask(self.ngeom, geoms_2))
        a, b = self.g[:, 0], self.g[:, 1]
        hit = (m1[a] & m2[b]) | (m1[b] & m2[a])
        return jnp.zeros((self.B + 1,), bool).at[self.world].max(hit)[:self.B]


def _check_data(spec: GoalSpec, d) -> int:
    want = {"xpos": (spec.nbody, 3), "site_xpos": (spec.nsite, 3), "qpos": (spec.nq,)}
    shapes = {k: tuple(getattr(d, k).shape) for k in (*want, "site_xmat")}
    B = shapes["qpos"][0] if len(shapes["qpos"]) == 2 else None
    ok = B is not None and all(shapes[k] == (B, *w) for k, w in want.items()) and \
        shapes["site_xmat"] in ((B, spec.nsite, 3, 3), (B, spec.nsite, 9))
    if not ok:
        raise GoalSpecError(f"d: expected batched MJX data of {spec.bddl_file}'s scene (qpos (B, {spec.nq}), xpos "
                            f"(B, {spec.nbody}, 3), site_xpos (B, {spec.nsite}, 3)), got shapes {shapes}")
    return B


def _threshold(op: str, t: float, dtype) -> float:
    """The threshold in ``dtype`` with which ``q OP t`` on a value q of that dtype decides as LIBERO's
    float64 comparison does: a float64 threshold between two float32 values is replaced by the
    neighbour below (for > and <=) or above (for >= and <)."""
    dtype = np.dtype(dtype)
    if dtype == np.float64 or float(dtype.type(t)) == t:
        return t
    lo, hi = (np.nextafter(dtype.type(t), dtype.type(-np.inf)), dtype.type(t)) if float(dtype.type(t)) > t else \
        (dtype.type(t), np.nextafter(dtype.type(t), dtype.type(np.inf)))
    return float(lo if op in (">", "<=") else hi)


def atoms(spec: GoalSpec, d):
    """(B, n_atoms) bool: each goal atom in each world of batched MJX-Warp data (jittable)."""
    import jax.numpy as jnp

    B = _check_data(spec, d)
    xpos, sxpos, qpos = d.xpos, d.site_xpos, d.qpos
    sxmat = d.site_xmat.reshape(B, spec.nsite, 3, 3)
    contacts = None

    def contact(g1, g2):
        nonlocal contacts
        if contacts is None:
            contacts = _Contacts(d, B, spec.ngeom)
        return contacts(g1, g2)

    cols = []
    for a in spec.atoms:
        if isinstance(a, OnObject):
            top, base = xpos[:, a.body], xpos[:, a.base_body]
            xy = jnp.sqrt(jnp.sum((base[:, :2] - top[:, :2]) ** 2, axis=-1))
            cols.append((base[:, 2] <= top[:, 2]) & contact(a.base_geoms, a.geoms) & (xy < a.xy_tol))
            continue
        if isinstance(a, Articulation):
            q = qpos[:, list(a.qpos_adr)]
            hit = OPS[a.op](q, jnp.asarray(_threshold(a.op, a.threshold, q.dtype), q.dtype))
            cols.append(jnp.any(hit, axis=1) if a.quantifier == "any" else jnp.all(hit, axis=1))
            continue
        p, s, R = xpos[:, a.body], sxpos[:, a.site], sxmat[:, a.site]
        size = jnp.asarray(a.size, p.dtype)
        if isinstance(a, InSite):
            total = jnp.abs(jnp.sum(R * size, axis=-1))                 # |R @ size|
            lb = (s - total).at[:, 2].add(-a.z_slack)
            cols.append(jnp.all(p > lb, axis=1) & jnp.all(p < s + total, axis=1))
            continue
        delta = jnp.sum(R * (p - s)[:, None, :], axis=-1)                # R @ (p - s)
        under = (size[2] - a.below < delta[:, 2]) & (delta[:, 2] < size[2] + a.height) & \
            jnp.all(jnp.abs(delta[:, :2]) < size[:2], axis=1)
        cols.append(under if a.parent_geoms is None else under & contact(a.parent_geoms, a.geoms))
    return jnp.stack(cols, axis=1) if cols else jnp.zeros((B, 0), bool)


def success(spec: GoalSpec, d):
    """(B,) bool: LIBERO's ``_check_success()`` (every atom holds) in each world (jittable)."""
    import jax.numpy as jnp

    return jnp.all(atoms(spec, d), axis=1)


# ---------------------------------------------------------------------- evaluating: one C-MuJoCo MjData

def atoms_mujoco(spec: GoalSpec, d) -> np.ndarray:
    """(n_atoms,) bool: the atoms on one ``mujoco.MjData`` (after ``mj_forward``), in float64."""
    if (d.qpos.shape, d.xpos.shape, d.site_xpos.shape) != ((spec.nq,), (spec.nbody, 3), (spec.nsite, 3)):
        raise GoalSpecError(f"d: expected an MjData of {spec.bddl_file}'s scene (nq {spec.nq}, nbody {spec.nbody}, "
                            f"nsite {spec.nsite}), got qpos {d.qpos.shape}, xpos {d.xpos.shape}")
    pairs = np.asarray(d.contact.geom[:d.ncon], int).reshape(-1, 2)

    def contact(g1, g2):
        m1, m2 = _mask(spec.ngeom, g1), _mask(spec.ngeom, g2)
        a, b = pairs[:, 0], pairs[:, 1]
        return bool(np.any((m1[a] & m2[b]) | (m1[b] & m2[a])))

    out = []
    for a in spec.atoms:
        if isinstance(a, OnObject):
            top, base = d.xpos[a.body], d.xpos[a.base_body]
            out.append(base[2] <= top[2] and contact(a.base_geoms, a.geoms)
                       and np.linalg.norm(base[:2] - top[:2]) < a.xy_tol)
        elif isinstance(a, Articulation):
            hit = [OPS[a.op](d.qpos[i], a.threshold) for i in a.qpos_adr]
            out.append(any(hit) if a.quantifier == "any" else all(hit))
        else:
            p, s, R, size = d.xpos[a.body], d.site_xpos[a.site], d.site_xmat[a.site].reshape(3, 3), np.array(a.size)
            if isinstance(a, InSite):
                total = np.abs(R @ size)
                lb, ub = s - total, s + total
                lb[2] -= a.z_slack
                out.append(bool(np.all(p > lb) and np.all(p < ub)))
            else:
                delta = R @ (p - s)
                under = size[2] - a.below < delta[2] < size[2] + a.height and bool(np.all(np.abs(delta[:2]) < size[:2]))
                out.append(under and (a.parent_geoms is None or contact(a.parent_geoms, a.geoms)))
    return np.array(out, bool)
