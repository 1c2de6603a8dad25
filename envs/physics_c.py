"""C MuJoCo physics behind the jitted Env API: ``physics="mujoco"``.

The environment's ``State.data`` is an ``mjx.Data`` in MJX-JAX's layout on every backend, so the
controller, the predicates, the expert, ``proprio`` and the renderer read the same fields and stay
one definition. With this backend a control step's substeps run in MuJoCo's C engine instead of
``mjx.step``:

* one batched ``jax.pure_callback`` per control step hands the physics state of all B
  environments to the host;
* a pool of threads (one per core by default, ``$COGVLA_MUJOCO_THREADS`` to set), each with one
  scratch ``MjData``, takes a contiguous share of the batch. For each environment it runs
  mujoco's ``rollout`` on its own data: state, warm start and controls in, ``substeps`` calls of
  ``mj_step`` in C without the GIL (a Python loop over ``mj_step`` holds the GIL between calls and
  got 1.5x from two threads where this gets 1.8x), and the data keeps the last step, whose fields
  are copied into the batch's output rows.

The callback is a pure function of its arguments. Every input of ``mj_step`` that the State holds
travels with each call (``INPUTS``: time, qpos, qvel, act, history, qacc_warmstart, plugin_state,
ctrl, qfrc_applied, xfrc_applied, eq_active, mocap poses, userdata), so a scratch ``MjData`` carries
nothing from one environment or one call to the next: a batch gives the same bits whatever the
thread count or the split, and JAX may replay or drop the call (tests/test_physics_c.py).

What comes back (``Host.outputs``) is every per-environment field that MJX's public ``Data`` and
``MjData`` share, except the inputs that ``mj_step`` leaves alone: the integration state and
every derived quantity (poses of bodies, geoms, sites and cameras, sensors, forces, ``qacc``).
After ``mj_step`` the derived fields describe the state before the last substep's integration,
exactly as they do after ``mjx.step``. MJX-JAX's private fields (``Data._impl``: contacts,
constraint rows, the mass matrix) are not filled; nothing above the physics reads them.

Differences from using C MuJoCo directly:

* **No auto-reset.** MuJoCo resets a data whose state blows up to ``qpos0`` and carries on. The
  host model sets ``mjDSBL_AUTORESET``, so a blow-up stays visible; and where MuJoCo's own check
  fires (a bad qpos, qvel or qacc warning, which also stops the rollout) the environment's qpos
  comes back NaN. The environment's divergence rule (``envs.env``: non-finite, or ``|qvel| >=
  MAX_QVEL``) then marks the episode and freezes it, as on MJX. Any other warning is an error.
* **float32 between control steps.** The State is float32 (JAX's default); the C engine steps in
  float64 within a control step and the result is rounded once per control step.
* **The default floating-point environment.** JAX runs callbacks on threads with flush-to-zero
  set; the workers reset it, so results equal plain ``mj_step`` bit for bit.
* **Warnings go to the console only.** MuJoCo also appends every warning to ``MUJOCO_LOG.TXT``
  in the working directory; building a Host turns that file off for the process (MuJoCo's global
  ``MjLogConfig.logto_file``), so a diverged episode does not leave a file wherever it ran.

Against MJX-Warp (the GPU default, stepped on Warp's CPU device), the same actions give end-effector
and object trajectories within about 5e-5 m over 50 control steps; MJX-JAX differs by centimetres,
because its implicitfast step does (docs/envs.md, Physics backends).
"""

from __future__ import annotations

import copy
import ctypes
import dataclasses
import functools
import os
import sys
import threading
from concurrent.futures import ThreadPoolExecutor

import jax
import mujoco
import numpy as np
from mujoco import mjx

# The State's inputs of mj_step, in mjtState bit order: FULLPHYSICS (the integration state, which
# mj_step advances and which also comes back), the warm start, and USER (held constant over a
# control step's substeps).
FULLPHYSICS = (("time", 1), ("qpos", 2), ("qvel", 4), ("act", 8), ("history", 16), ("plugin_state", 8192))
USER = (("ctrl", 64), ("qfrc_applied", 128), ("xfrc_applied", 256), ("eq_active", 512), ("mocap_pos", 1024),
        ("mocap_quat", 2048), ("userdata", 4096))
STATE = tuple(n for n, _ in FULLPHYSICS) + ("qacc_warmstart",)
INPUTS = STATE + tuple(n for n, _ in USER)
USER_SPEC = int(mujoco.mjtState.mjSTATE_USER)
FULLPHYSICS_SPEC = int(mujoco.mjtState.mjSTATE_FULLPHYSICS)
# MuJoCo's own blow-up checks; after one of these the step counts as diverged (see _run_rows)
BAD = tuple(int(w) for w in (mujoco.mjtWarning.mjWARN_BADQPOS, mujoco.mjtWarning.mjWARN_BADQVEL,
                             mujoco.mjtWarning.mjWARN_BADQACC))
THREADS_ENV = "COGVLA_MUJOCO_THREADS"


def default_threads() -> int:
    """Worker threads: ``$COGVLA_MUJOCO_THREADS``, else the cores this process may run on."""
    v = os.environ.get(THREADS_ENV)
    if v:
        try:
            n = int(v)
        except ValueError:
            n = 0
        if n <= 0:
            raise ValueError(f"{THREADS_ENV}: expected a positive int, got {v!r}")
        return n
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not Linux
        return max(1, os.cpu_count() or 1)


def _default_fp_env() -> None:
    """This thread's floating-point environment to the C default (glibc's ``fesetenv(FE_DFL_ENV)``:
    no flush-to-zero, no denormals-are-zero, round to nearest). Elsewhere the thread keeps what it
    inherited from the thread that built the Host."""
    lib = _libm()
    if lib is not None:
        lib.fesetenv(ctypes.c_void_p(-1))        # FE_DFL_ENV is ((const fenv_t *) -1) in glibc


@functools.lru_cache(maxsize=1)
def _libm():
    if not sys.platform.startswith("linux"):
        return None
    try:
        lib = ctypes.CDLL("libm.so.6")
        lib.fesetenv.argtypes = [ctypes.c_void_p]
        return lib
    except (OSError, AttributeError):
        return None


def _layout(model: mujoco.MjModel) -> dict[str, tuple[tuple[int, ...], np.dtype]]:
    """Per-environment (shape, dtype) of every public ``mjx.Data`` field that ``MjData`` also has."""
    d = mjx.make_data(model, impl="jax")
    probe = mujoco.MjData(model)
    out = {}
    for f in dataclasses.fields(d):
        if f.name.startswith("_"):
            continue
        v = getattr(d, f.name)
        if not hasattr(v, "shape") or not hasattr(probe, f.name):
            continue
        c = np.asarray(getattr(probe, f.name))
        if c.size != int(np.prod(v.shape)):
            raise RuntimeError(f"physics_c: field {f.name!r} has {c.size} values in MjData and shape "
                               f"{tuple(v.shape)} in mjx.Data; this mujoco/mujoco-mjx pair is not supported")
        out[f.name] = (tuple(v.shape), np.dtype(v.dtype))
    return out


class _Scratch:
    """One thread's MjData, numpy views of its fields in MJX's layout, and the rollout driver."""

    def __init__(self, model, layout, names):
        from mujoco import rollout
        self.data = mujoco.MjData(model)
        self.views = {n: np.asarray(getattr(self.data, n)).reshape(layout[n][0]) for n in names if n != "time"}  # outputs
        self.roll = rollout.Rollout(nthread=0)      # runs on the calling thread, without the GIL
        self.models, self.datas = [model], [self.data]


class Host:
    """Batched C MuJoCo for one model: ``step(d)`` and ``forward(d)`` on a batched ``mjx.Data``,
    traceable (each lowers to one ``jax.pure_callback``)."""

    def __init__(self, model: mujoco.MjModel, substeps: int, threads: int | None = None):
        if not isinstance(substeps, int) or substeps <= 0:
            raise ValueError(f"substeps: expected a positive int, got {substeps!r}")
        self.model = copy.copy(model)
        self.model.opt.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_AUTORESET)
        log = mujoco.MjLogConfig.get()
        log.logto_file = False                      # console only (module docstring)
        mujoco.MjLogConfig.set(log)
        self.substeps = substeps
        self.threads = default_threads() if threads is None else threads
        if not isinstance(self.threads, int) or self.threads <= 0:
            raise ValueError(f"threads: expected a positive int, got {threads!r}")
        self.layout = layout = _layout(self.model)
        size = {n: int(np.prod(s)) for n, (s, _) in layout.items()}
        present = [n for n in layout if size[n] > 0]
        self.inputs = tuple(n for n in INPUTS if n in present)
        self.outputs = tuple(n for n in present if n not in INPUTS or n in STATE)
        self._full = [n for n, _ in FULLPHYSICS if n in self.inputs]
        self._user = [n for n, _ in USER if n in self.inputs]
        if (sum(size[n] for n in self._full) != mujoco.mj_stateSize(self.model, FULLPHYSICS_SPEC)
                or sum(size[n] for n in self._user) != mujoco.mj_stateSize(self.model, USER_SPEC)):
            raise RuntimeError("physics_c: mjx.Data's fields do not add up to MuJoCo's state vectors; "
                               "this mujoco/mujoco-mjx pair is not supported")
        self._local = threading.local()
        # Always our own threads, even for one: the thread that runs a JAX callback may have too
        # small a stack for MuJoCo's collision routines (mj_forward segfaulted there at batch 1),
        # and it runs with flush-to-zero and denormals-are-zero set, which a thread it starts
        # inherits. The workers are started now and reset to the default floating-point
        # environment, so every call steps as plain C MuJoCo does, bit for bit.
        self._pool = ThreadPoolExecutor(max_workers=self.threads, thread_name_prefix="mujoco",
                                        initializer=_default_fp_env)
        started = threading.Barrier(self.threads + 1)
        for _ in range(self.threads):
            self._pool.submit(started.wait)
        started.wait()

    # ----- traced side -----
    def step(self, d: mjx.Data) -> mjx.Data:
        """``substeps`` C ``mj_step`` calls per environment of a batched (B, ...) ``mjx.Data``."""
        return self._call(d, self.substeps)

    def forward(self, d: mjx.Data) -> mjx.Data:
        """C ``mj_forward`` per environment: the derived fields of each state."""
        return self._call(d, 0)

    def _call(self, d: mjx.Data, nstep: int) -> mjx.Data:
        B = d.qpos.shape[0]
        args = tuple(getattr(d, n) for n in self.inputs)
        shapes = tuple(jax.ShapeDtypeStruct((B, *self.layout[n][0]), self.layout[n][1]) for n in self.outputs)
        outs = jax.pure_callback(lambda *a: self.run_host(a, nstep), shapes, *args, vmap_method="sequential")
        return d.replace(**dict(zip(self.outputs, outs)))

    # ----- host side -----
    def pack(self, fields: dict) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(B, nstate) FULLPHYSICS states, (B, nv) warm starts and (B, nuser) USER vectors, float64,
        from batched fields in MJX's layout (MuJoCo's mj_getState order)."""
        B = fields["qpos"].shape[0]

        def cat(names):
            parts = [np.asarray(fields[n], np.float64).reshape(B, -1) for n in names]
            return np.ascontiguousarray(np.concatenate(parts, 1)) if parts else np.zeros((B, 0))

        return cat(self._full), cat(["qacc_warmstart"]), cat(self._user)

    def _scratch(self) -> _Scratch:
        s = getattr(self._local, "scratch", None)
        if s is None:
            s = self._local.scratch = _Scratch(self.model, self.layout, self.outputs)
        return s

    def run_host(self, args, nstep: int) -> tuple[np.ndarray, ...]:
        """numpy in, numpy out: ``args`` in ``self.inputs`` order, each (B, ...); ``nstep`` 0 means
        ``mj_forward``. Returns the ``self.outputs`` arrays, (B, ...)."""
        fields = {n: np.asarray(a) for n, a in zip(self.inputs, args)}
        B = fields["qpos"].shape[0]
        packed = self.pack(fields)
        if nstep:   # each substep's USER inputs: the control step's, held
            packed = packed[:2] + (np.ascontiguousarray(np.repeat(packed[2][:, None], nstep, 1)),)
        outs = [np.empty((B, *self.layout[n][0]), self.layout[n][1]) for n in self.outputs]
        bounds = np.linspace(0, B, min(self.threads, B) + 1).astype(int)
        futs = [self._pool.submit(self._run_rows, packed, outs, int(lo), int(hi), nstep)
                for lo, hi in zip(bounds[:-1], bounds[1:]) if hi > lo]
        for f in futs:
            f.result()
        return tuple(outs)

    def _run_rows(self, packed, outs, lo: int, hi: int, nstep: int) -> None:
        s = self._scratch()
        m, d = self.model, s.data
        state0, warm0, user = packed
        out_pairs = [(s.views.get(n), y) for n, y in zip(self.outputs, outs)]
        dt, iq = m.opt.timestep, self.outputs.index("qpos")
        for i in range(lo, hi):
            cut = False
            if nstep:
                # mj_setState, warm start, USER inputs per substep, nstep mj_step calls, all in C
                # without the GIL (mujoco's rollout on this thread's data, which keeps the last step)
                s.roll.rollout(s.models, s.datas, state0[i:i + 1], user[i:i + 1], control_spec=USER_SPEC,
                               skip_checks=True, nstep=nstep, initial_warmstart=warm0[i:i + 1], chunk_size=1)
                t = state0[i, 0]
                for _ in range(nstep):
                    t += dt                   # mj_step's own clock update, so equal when all ran
                cut = d.time != t             # a warning stopped the rollout early
                if cut:
                    self._warned([w.number for w in d.warning], i)
            else:
                mujoco.mj_setState(m, d, state0[i], FULLPHYSICS_SPEC)
                mujoco.mj_setState(m, d, user[i], USER_SPEC)
                d.qacc_warmstart[:] = warm0[i]
                mujoco.mj_forward(m, d)
            for v, y in out_pairs:
                y[i] = d.time if v is None else v
            if cut:
                outs[iq][i] = np.nan          # MuJoCo's blow-up check fired: diverged

    def _warned(self, warned, i: int) -> None:
        """A warning stops mujoco's rollout before its last step. A blow-up (BAD*) is a divergence,
        marked as one; any other warning means the substeps were cut short, which is an error. (A
        warning in the last substep stops nothing; a blow-up there still fails the divergence rule.)"""
        other = [mujoco.mjtWarning(k).name for k, n in enumerate(warned) if n and k not in BAD]
        if other:
            raise RuntimeError(f"physics_c: C MuJoCo warned {other} in environment {i}, which stops its "
                               f"rollout before the control step's {self.substeps} substeps; raise the "
                               "model's memory (<size memory=...>) or fix the model")
