"""The training loop behind ``cogvla train``: one code path for one CPU, one GPU and many devices.

    run = train.config.get("tiny", {"train.optim.lr": "3e-4"})
    summary = train.trainer.train(run, sources, out="runs/tiny")       # sources: Episodes or a mixture

Per step: the loader builds the batch (host + one jitted transform), ``mesh.put_batch`` splits it
over (data, fsdp), the AOT-compiled step runs with the state donated, and the previous step's
metrics are fetched while this one runs (no host sync inside a step). Checkpoints are asynchronous. SIGINT or SIGTERM stops
the run between two steps and checkpoints the step it reached (``--resume`` continues it).
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import signal
import threading
import time

import jax
import jax.numpy as jnp
import numpy as np

from cogvla_jax import models
from cogvla_jax.config import ConfigError
from train import checkpoint as ckpt_lib
from train import lora as lora_lib
from train import mesh as mesh_lib
from train import metrics as metrics_lib
from train.config import RunConfig
from train.data import stats as stats_lib
from train.data.loader import Loader, LoaderConfig
from train.optim import make_optimizer
from train.step import TrainState, apply_precision, jit_train_step, make_train_step, precision_dtypes, state_shardings


class RunDirError(ValueError):
    """The output directory holds another run, or a run that does not match; the message says how."""


class _StopRequest:
    """While active (``with``, main thread only): SIGINT and SIGTERM set ``signal`` (its name)
    instead of raising, so the loop stops between two steps and checkpoints the step it reached; a
    second signal raises as usual. Elsewhere (another thread) the signals keep their handlers."""

    def __init__(self):
        self.signal = None
        self._old = {}

    def _handle(self, signum, frame):
        if self.signal is not None:             # asked twice: stop now, as without this handler
            for sig, h in self._old.items():
                signal.signal(sig, h)
            signal.raise_signal(signum)
            return
        self.signal = signal.Signals(signum).name

    def __enter__(self):
        if threading.current_thread() is threading.main_thread():
            for sig in (signal.SIGINT, signal.SIGTERM):
                self._old[sig] = signal.signal(sig, self._handle)
        return self

    def __exit__(self, *exc):
        for sig, h in self._old.items():
            signal.signal(sig, h)
        self._old = {}
        return False


def _diff(a: dict, b: dict, prefix: str = "") -> list[str]:
    out = []
    for k in sorted(set(a) | set(b)):
        va, vb = a.get(k), b.get(k)
        if isinstance(va, dict) and isinstance(vb, dict):
            out += _diff(va, vb, f"{prefix}{k}.")
        elif va != vb:
            out.append(f"{prefix}{k}: {vb!r} -> {va!r}")
    return out


def _check_run_dir(out: str, run_dict: dict, resume: bool) -> int:
    """-> the step to resume from (0: a fresh run). Raises RunDirError for a clash."""
    if os.path.exists(out) and not os.path.isdir(out):
        raise RunDirError(f"--out {out} is a file; expected a run directory (a new one, or a run's with --resume)")
    run_file = os.path.join(out, ckpt_lib.RUN_FILE)
    steps = ckpt_lib.steps_in(out)
    has_run = os.path.exists(run_file) or steps
    if not has_run:
        if resume:      # resuming nothing would silently train from step 0
            raise RunDirError(f"--resume: {out} holds no training run (no {ckpt_lib.RUN_FILE}, no checkpoints); "
                              f"drop --resume to start one there")
        return 0
    if not resume:
        raise RunDirError(f"--out {out} already holds a training run (checkpoints at steps {steps or 'none yet'}); "
                          f"pass --resume to continue it, or choose another --out")
    old = ckpt_lib.read_json(run_file, "training run").get("config")
    if not (isinstance(old, dict) and isinstance(old.get("train"), dict)):
        raise RunDirError(f"--resume: {run_file} holds no 'config' object with a 'train' section (a damaged run.json)")
    # a resumed run may change how long it runs and how it logs, not what it trains
    free = ("steps", "log_every", "ckpt_every", "keep", "tensorboard", "async_checkpoints", "time_budget_s")
    a = {**run_dict, "train": {k: v for k, v in run_dict["train"].items() if k not in free}}
    b = {**old, "train": {k: v for k, v in old["train"].items() if k not in free}}
    d = _diff(a, b)
    if d:
        raise RunDirError(f"--resume: the config differs from the run in {out}: " + "; ".join(d[:8])
                          + (" ..." if len(d) > 8 else ""))
    return steps[-1] if steps else 0


def _tokenizer(cfg, init_dir: str | None):
    """-> (tokenizer, the tokenizer.model to copy into the run, or None)."""
    from cogvla_jax.tokenizer import load_tokenizer

    if cfg.tokenizer == "byte":
        return load_tokenizer("byte"), None
    path = os.path.join(init_dir, "tokenizer.model") if init_dir else None
    if not path or not os.path.exists(path):
        raise ConfigError(f"config '{cfg.name}' uses the SentencePiece tokenizer: start from a checkpoint that has "
                          f"tokenizer.model beside it (--set train.init=DIR), or use a byte-tokenizer config")
    return load_tokenizer(cfg.tokenizer, init_dir), path


# config fields that may differ from train.init's without changing what the parameters mean
_INIT_FREE_FIELDS = ("name", "dtype", "param_dtype", "remat", "attention_impl")


def _initial_params(cfg, tcfg, log=print):
    if tcfg.init is None:
        return models.init_params(cfg, jax.random.PRNGKey(tcfg.seed))
    ld = ckpt_lib.load(tcfg.init, flag="train.init")
    from cogvla_jax.config import to_dict

    theirs, ours = to_dict(ld.config), to_dict(cfg)
    for k in _INIT_FREE_FIELDS:
        theirs.pop(k, None)
        ours.pop(k, None)
    diff = _diff(ours, theirs)   # "field: checkpoint's -> this run's"
    try:
        ckpt_lib.check_params(ld.params, cfg, f"train.init={tcfg.init}")
    except ckpt_lib.CheckpointError as e:
        hint = "; its config differs in " + ", ".join(diff) + " (set them with --set)" if diff else ""
        raise ckpt_lib.CheckpointError(f"{e}{hint}") from None
    if diff:
        log(f"note: train.init={tcfg.init} was saved with another config ({', '.join(diff)}): the parameters fit, "
            f"but these settings change what they compute (a converted CogVLA checkpoint sets the released code's)")
    return ld.params


def _scalars(m: dict) -> dict:
    out = {}
    for k, v in m.items():
        a = np.asarray(v)
        out[k] = a.tolist() if a.ndim else float(a)
    return out


def split_params(params, tcfg) -> tuple[dict, dict]:
    """-> (trainable {"params", "lora"?}, frozen) for ``train.mode`` (LoRA factors drawn from the seed)."""
    train_p, frozen = lora_lib.partition(params, tcfg.mode)
    trainable = {"params": train_p}
    if tcfg.mode == "lora":
        trainable["lora"] = lora_lib.init(params, tcfg.lora.rank, jax.random.fold_in(jax.random.PRNGKey(tcfg.seed), 1))
    return trainable, frozen


@dataclasses.dataclass
class Shapes:
    """Shapes and shardings of the train state and of the frozen parameters on one mesh."""

    state: TrainState          # of ShapeDtypeStructs
    state_sh: TrainState       # of NamedShardings
    frozen: dict
    frozen_sh: dict

    @classmethod
    def of(cls, trainable, frozen, optimizer, mesh, tcfg, frozen_dtype, horizon: bool = False) -> "Shapes":
        """``horizon``: the state carries where its schedule ends (a time-budgeted run)."""
        t_shapes = jax.tree_util.tree_map(lambda x: jax.ShapeDtypeStruct(x.shape, jnp.float32), trainable)
        st = jax.eval_shape(lambda t: TrainState(step=jnp.zeros((), jnp.int32), trainable=t, opt_state=optimizer.init(t),
                                                 rng=jax.random.PRNGKey(0), ema=t if tcfg.ema_decay > 0 else None,
                                                 horizon=jnp.zeros((), jnp.int32) if horizon else None),
                            t_shapes)
        f_shapes = jax.tree_util.tree_map(lambda x: jax.ShapeDtypeStruct(x.shape, frozen_dtype), frozen)
        return cls(state=st, state_sh=state_shardings(st, optimizer, mesh, tcfg.mesh.fsdp_min_size), frozen=f_shapes,
                   frozen_sh=mesh_lib.param_shardings(f_shapes, mesh, tcfg.mesh.fsdp_min_size))

    @staticmethod
    def _abstract(shapes, shardings):
        return jax.tree_util.tree_map(lambda s, sh: jax.ShapeDtypeStruct(s.shape, s.dtype, sharding=sh), shapes, shardings)

    def abstract_state(self):
        return self._abstract(self.state, self.state_sh)

    def abstract_frozen(self):
        return self._abstract(self.frozen, self.frozen_sh)

    def place(self, trainable, frozen, optimizer, seed: int, horizon: int | None = None):
        """Fresh state on the mesh: parameters cast and placed, optimizer state initialized sharded;
        ``horizon``: where the schedule ends, for a state that carries it."""
        # a copy: the step donates the state, and the caller's arrays (e.g. params passed in) must survive
        trainable = jax.device_put(jax.tree_util.tree_map(lambda x: jnp.array(x, jnp.float32, copy=True), trainable),
                                   self.state_sh.trainable)
        frozen = jax.device_put(jax.tree_util.tree_map(lambda x, s: jnp.asarray(x, s.dtype), frozen, self.frozen),
                                self.frozen_sh)
        opt_state = jax.jit(optimizer.init, out_shardings=self.state_sh.opt_state)(trainable)
        # the moving average starts at the initial weights (a copy: the step donates both trees)
        ema = None if self.state.ema is None else jax.jit(
            lambda t: jax.tree_util.tree_map(jnp.copy, t), out_shardings=self.state_sh.ema)(trainable)
        state = TrainState(step=jax.device_put(jnp.zeros((), jnp.int32), self.state_sh.step), trainable=trainable,
                           opt_state=opt_state, rng=jax.device_put(jax.random.PRNGKey(seed), self.state_sh.rng), ema=ema)
        return self.with_horizon(state, horizon), frozen

    def with_horizon(self, state: TrainState, horizon: int | None) -> TrainState:
        """``state`` whose schedule ends at ``horizon`` (a new replicated scalar: no recompile)."""
        if self.state.horizon is None:
            return state
        return state.replace(horizon=jax.device_put(jnp.asarray(horizon, jnp.int32), self.state_sh.horizon))


def preflight(run: RunConfig, out: str, resume: bool, devices=None):
    """The checks that need no data and no compilation: precision resolved for this platform, the
    mesh and the batch, and the output directory against ``--resume``.
    -> (resolved run, its JSON dict, mesh, step to resume from)."""
    tcfg = run.train
    cfg = apply_precision(run.model, tcfg, jax.devices()[0].platform)
    run = RunConfig(model=cfg, train=tcfg)
    run_dict = json.loads(json.dumps(run.to_dict()))  # as it reads back from run.json
    mesh = mesh_lib.make_mesh(tcfg.mesh.data, tcfg.mesh.fsdp, devices)
    mesh_lib.check_batch(tcfg.batch_size, mesh, tcfg.optim.accum_steps)
    start = _check_run_dir(os.path.abspath(out), run_dict, resume)
    if tcfg.init is not None and not start:
        ckpt_lib.load_config(tcfg.init, flag="train.init")     # its JSON reads, before any data or rollout
    return run, run_dict, mesh, start


def resume_loader(loader: Loader, loader_state: dict, data_info: dict | None, step: int, log=print) -> dict | None:
    """Put a resumed run's loader where its checkpoint left it. In-memory demonstrations
    (``data_info["in_memory"]``) are rolled out again on every ``--resume``; on a GPU, Warp's physics
    is not bit-reproducible, so the second rollout can differ from the first (episodes that end a
    step earlier or later change the dataset's fingerprint). Such a run goes on from ``step`` with
    the run's statistics and a fresh sample order, and says so (the returned note goes into
    run.json); any other dataset that changed under a run is an error.
    -> None, or the note {"step", "episodes", "steps"} of a resume on re-rolled demonstrations."""
    in_memory = bool(data_info) and "in_memory" in data_info
    if loader.set_state(loader_state, other_data="restart" if in_memory else "error"):
        return None
    n_eps, n_steps = (int(sum(getattr(x, a) for x in loader.sources)) for a in ("num_episodes", "num_steps"))
    log(f"resume: the in-memory demonstrations rolled out again differ from the run's first rollout ({n_eps} "
        f"episodes, {n_steps} steps now; GPU physics is not bit-reproducible): training goes on from step {step} "
        f"with the run's saved statistics and a fresh sample order, so its batches from here on are not those of "
        f"an uninterrupted run")
    return {"step": int(step), "episodes": n_eps, "steps": n_steps}


def _probe_batch(cfg, tcfg, tokenizer, mesh):
    """The abstract batch (shapes, dtypes and shardings) that this run's loader makes, from a
    one-episode store of random frames and actions in the layout every source has (both cameras,
    8-D proprio, 7-D actions): what the step can be compiled for before the real data exist. None
    for a state policy, whose privileged state's width comes with the data."""
    if models.is_state_policy(cfg):
        return None
    from train.data import memory

    n, S = 2 * cfg.action.chunk, cfg.image_size
    rng = np.random.default_rng(0)
    f32 = lambda *shape: rng.uniform(-1, 1, shape).astype(np.float32)  # noqa: E731
    frames = lambda: rng.integers(0, 256, (n, S, S, 3), dtype=np.uint8)  # noqa: E731
    probe = memory.from_arrays("probe", np.asarray([n]), f32(n, 7), f32(n, 8), f32(n, 7), ["probe"], ["probe/ep0"],
                               frames(), frames())
    loader = Loader(probe, LoaderConfig.for_model(cfg, tcfg.batch_size, augment=tcfg.augment), tokenizer, seed=tcfg.seed)
    batch = mesh_lib.put_batch(next(loader), mesh)
    return jax.tree_util.tree_map(lambda x: jax.ShapeDtypeStruct(x.shape, x.dtype, sharding=x.sharding), batch)


def _same_spec(spec, batch) -> bool:
    """Whether ``batch`` has the tree, shapes, dtypes and shardings of the abstract ``spec``."""
    a, ta = jax.tree_util.tree_flatten(spec)
    b, tb = jax.tree_util.tree_flatten(batch)
    return ta == tb and all((x.shape, x.dtype, x.sharding) == (y.shape, y.dtype, y.sharding) for x, y in zip(a, b))


class _BackgroundCompile:
    """``lower().compile()`` in a thread (XLA compiles outside the GIL), started before a slow data
    source is made, so that the two overlap; ``get()`` waits for it and re-raises its error. Not a
    daemon: XLA aborts the process if a compile is still running when the interpreter exits, so an
    error raised meanwhile waits for the compile to end before the process does."""

    def __init__(self, lower, spec):
        self.spec, self.compiled, self.error, self.seconds = spec, None, None, None
        self._thread = threading.Thread(target=self._run, args=(lower,), name="compile-train-step")
        self._thread.start()

    def _run(self, lower):
        t0 = time.perf_counter()
        try:
            self.compiled = lower().compile()
        except BaseException as e:  # noqa: BLE001 - re-raised by get(), in the caller's thread
            self.error = e
        self.seconds = time.perf_counter() - t0

    def wait(self):
        self._thread.join()

    def get(self):
        """-> (the compiled step, its compile seconds, the seconds this call waited for it)."""
        t0 = time.perf_counter()
        self.wait()
        if self.error is not None:
            raise self.error
        return self.compiled, self.seconds, time.perf_counter() - t0


# ``stopped_by`` of a run that train.time_budget_s stopped (a signal's name otherwise)
TIME_BUDGET_STOP = "the time budget"


class _TimeBudget:
    """``train.time_budget_s``: where a run's learning-rate schedule ends (its horizon), chosen while
    it runs, and where it stops if the time is up.

    The step time is measured over ``MEASURE_STEPS`` steps from the run's ``MEASURE_FROM``-th (one
    device sync at each end), early in the warm-up, whose learning rates do not depend on where the
    cosine ends: the schedule is then the one a run told that many steps from the start would have
    had. The horizon is the last step that fits in the time left, less ``RESERVE_S`` for the last
    checkpoint, at ``SAFETY`` of the measured pace and ``CKPT_COST_S`` per periodic checkpoint, at
    most ``train.steps``. The first steps run slower than the rest (run 8, an H100: 118 ms over
    the 40 timed, a median of 106 over the run, which left about 85 s of its budget unused), so
    where the warm-up is long enough the pace is timed again over ``REFINE_STEPS`` more and the
    horizon set anew, longer or shorter: no step has yet run at a rate that depends on it. At
    each checkpoint at least ``MEASURE_STEPS`` after the last measurement, the pace since then is
    measured again and the horizon only ever shortened (the cosine then steps down a little);
    where the time left falls below ``RESERVE_S`` the run stops and checkpoints, as on SIGINT. A resumed run keeps the
    horizon its run.json records."""

    MEASURE_FROM = 3        # the first steps of a call run slower (allocations, autotuned kernels' first calls)
    MEASURE_STEPS = 40
    SAFETY = 0.97
    CKPT_COST_S = 3.0       # an asynchronous checkpoint's pause of the loop (about 2 s for small on an H200, run 6)
    RESERVE_S = 10.0        # the last checkpoint (written before the call returns) and the run's closing
    REFINE_STEPS = 200      # the second timing, where it ends within the warm-up
    clock = staticmethod(time.perf_counter)

    def __init__(self, budget_s, start: int, steps: int, ckpt_every: int, record: dict | None, warmup: int = 0):
        """Created when the training call begins (its data are made later): the budget runs from here.
        ``warmup``: the schedule's warm-up steps, whose rates do not depend on where it ends."""
        self.budget, self.start, self.steps, self.ckpt_every, self.warmup = budget_s, start, steps, ckpt_every, warmup
        self.t0 = self.clock()
        self.record = dict(record) if record else None      # run.json's "schedule", once decided
        self.mark = None        # (step, time) the pace is measured from
        self.refine_at = None   # the step of the second timing, where this call decided the horizon

    @property
    def horizon(self) -> int | None:
        """The step the schedule ends at, once decided (or recorded by the run resumed)."""
        return int(self.record["horizon"]) if self.record else None

    def left(self, now: float) -> float:
        return self.budget - (now - self.t0)

    def _fit(self, step: int, now: float, dt: float) -> int:
        n = int(max(self.SAFETY * (self.left(now) - self.RESERVE_S), 0.0) // dt)
        n -= math.ceil((n // self.ckpt_every) * self.CKPT_COST_S / dt)
        return max(step + 1, min(self.steps, step + n))

    def after(self, step_no: int, metrics, checkpoint_step: bool) -> str | None:
        """After step ``step_no`` was dispatched: -> a log line where the horizon was set, refined
        within the warm-up or shortened at a checkpoint (``self.record``), else None."""
        if self.budget is None:
            return None
        if step_no == self.start + self.MEASURE_FROM:
            jax.block_until_ready(metrics)
            self.mark = (step_no, self.clock())
            return None
        if self.mark is None:
            return None
        decide = self.horizon is None and step_no == self.mark[0] + self.MEASURE_STEPS
        # steps 0 .. step_no - 1 have run; the schedule's end changes none of their rates while
        # step_no is at most the warm-up's length
        refine = step_no == self.refine_at and step_no <= self.warmup
        if not decide and not refine and not (checkpoint_step and self.horizon is not None
                                              and step_no >= self.mark[0] + self.MEASURE_STEPS):
            return None
        jax.block_until_ready(metrics)
        now = self.clock()
        # the pace since the last measurement: a slowdown shows at the next checkpoint
        since = self.mark[0]
        dt = (now - self.mark[1]) / (step_no - since)
        self.mark = (step_no, now)
        h = self._fit(step_no, now, dt)
        if decide:
            self.record = {"time_budget_s": self.budget, "horizon": h, "decided_at_step": step_no,
                           "step_time_s": dt, "revisions": []}
            if step_no + self.REFINE_STEPS <= self.warmup:
                self.refine_at = step_no + self.REFINE_STEPS
            return (f"time budget {self.budget:g} s: {step_no - since} steps timed at {dt * 1e3:.1f} ms; the "
                    f"schedule ends at step {h}" + (f" (train.steps {self.steps})" if h < self.steps else "")
                    + f", {self.left(now):.0f} s left")
        # (the warm-up is min(warmup, horizon) steps long: both ends at least the warm-up keep it)
        if refine and min(h, self.horizon) >= self.warmup:
            self.refine_at, old = None, self.horizon
            self.record["horizon"] = h
            self.record["revisions"].append({"step": step_no, "horizon": h, "step_time_s": dt, "within_warmup": True})
            return (f"time budget: {step_no - since} more steps timed at {dt * 1e3:.1f} ms; the schedule ends at step "
                    f"{h} (was {old}; still in the warm-up, so no step ran at rates that depend on it)")
        if refine:
            self.refine_at = None
        if h >= self.horizon or not checkpoint_step:
            return None
        old = self.horizon
        self.record["horizon"] = h
        self.record["revisions"].append({"step": step_no, "horizon": h, "step_time_s": dt})
        return f"time budget: the steps ran at {dt * 1e3:.1f} ms since step {since}; the schedule now ends at step {h} (was {old})"

    def out_of_time(self) -> bool:
        return self.budget is not None and self.left(self.clock()) < self.RESERVE_S


class _LoopTrace:
    """``trace=(first, n)``: steps first+1 .. first+n of the training loop as it runs (the loader's
    batches, its transfers and kernels, the step, the metrics' fetches) under ``jax.profiler``,
    saved into ``<run>/trace/``: ``loop-<first>.trace.json.gz`` (the device's and the runtime's
    events), ``loop-<first>.hlo.txt.gz`` (the compiled step, naming its kernels) and a
    ``profile.json`` index, so that ``python -m bench.profile --from <run>/trace`` summarizes it
    (kernel busy time per step against the device's span: what the step alone does not account
    for)."""

    def __init__(self, trace, out: str, compiled, cfg, batch_size: int):
        self.first, self.n = trace if trace else (None, 0)
        self.out, self.compiled, self.cfg, self.batch_size = os.path.join(out, "trace"), compiled, cfg, batch_size
        self.tmp, self.done = None, False

    def before(self, s: int) -> None:
        if self.first is not None and s == self.first and not self.done:
            import tempfile

            self.tmp = tempfile.mkdtemp(prefix="cogvla-loop-trace-")
            jax.profiler.start_trace(self.tmp)

    def after(self, step_no: int, metrics, log) -> None:
        if self.tmp is None or step_no < self.first + self.n:
            return
        import glob
        import gzip
        import shutil

        from cogvla_jax.lfp import schedule_for
        from runtime.atomic import write_bytes, write_json

        jax.block_until_ready(metrics)
        jax.profiler.stop_trace()
        try:
            path, = glob.glob(os.path.join(self.tmp, "**", "*.trace.json.gz"), recursive=True)
            os.makedirs(self.out, exist_ok=True)
            tag = f"loop-{self.first}"
            shutil.move(path, os.path.join(self.out, f"{tag}.trace.json.gz"))
            write_bytes(os.path.join(self.out, f"{tag}.hlo.txt.gz"), gzip.compress(self.compiled.as_text().encode()))
            pruning = [] if models.is_state_policy(self.cfg) else sorted(
                i for i, k in enumerate(schedule_for(self.cfg)) if k is not None)
            write_json(os.path.join(self.out, "profile.json"), {"runs": [{
                "run": f"training loop, steps {self.first + 1}-{self.first + self.n}", "tag": tag,
                "batch": self.batch_size, "device": jax.devices()[0].device_kind, "trace_calls": self.n,
                "pruning_layers": pruning, "latency_ms_p50": None, "by_phase_ms": None}]})
            log(f"traced steps {self.first + 1}-{self.first + self.n} into {self.out} "
                f"(python -m bench.profile --from {self.out} summarizes them)")
        finally:
            shutil.rmtree(self.tmp, ignore_errors=True)
            self.tmp, self.done = None, True

    def close(self, log) -> None:
        if self.tmp is not None:          # the run stopped inside the window: drop the partial trace
            jax.profiler.stop_trace()
            import shutil

            shutil.rmtree(self.tmp, ignore_errors=True)
            self.tmp = None
            log(f"note: the run stopped before traced step {self.first + self.n}; no trace kept")
        elif self.first is not None and not self.done:
            log(f"note: the run ended before step {self.first + 1}; no trace taken (--trace-steps)")


def train(run: RunConfig, sources, out: str, resume: bool = False, progress: bool = True,
          data_info: dict | None = None, log=print, devices=None, params: dict | None = None,
          trace: tuple[int, int] | None = None) -> dict:
    """Train ``run`` on ``sources`` (an Episodes store or a [(Episodes, weight)] mixture) into ``out``;
    ``devices`` (default: every visible device) is what the mesh spans; ``params`` (Python API only)
    starts a fresh run from these parameters instead of ``train.init`` or a random initialization.

    ``sources`` may also be a function of no arguments that returns ``(sources, data_info)``: it is
    called once the training step has begun compiling in a background thread (for the batch layout
    every source has), so that making the data, expert rollouts for instance, and XLA's compile
    overlap. A batch that does not match that layout is compiled for again, and the log says so.

    ``trace=(first, n)`` traces steps first+1 .. first+n of the loop (``_LoopTrace``)."""
    if trace is not None and not (len(trace) == 2 and all(isinstance(x, int) and not isinstance(x, bool) for x in trace)
                                  and trace[0] >= 0 and trace[1] >= 1):
        raise ConfigError(f"trace must be (first step >= 0, steps >= 1); got {trace!r}")
    t_start = time.perf_counter()
    out = os.path.abspath(out)
    run, run_dict, mesh, start = preflight(run, out, resume, devices)
    tcfg, cfg = run.train, run.model
    platform, kind = jax.devices()[0].platform, jax.devices()[0].device_kind

    tokenizer, tok_path = _tokenizer(cfg, tcfg.init)
    # the optimizer's state tree (the step builds the optimizer again, for the schedule's end)
    optimizer, _ = make_optimizer(tcfg.optim, tcfg.steps)
    # a resumed run's run.json (preflight has read it already, refusing a damaged one): the resumes
    # onto re-rolled demonstrations so far, and the schedule's end a time-budgeted run decided
    previous = ckpt_lib.read_json(os.path.join(out, ckpt_lib.RUN_FILE), "training run") if start else {}
    schedule = previous.get("schedule")
    budget = _TimeBudget(tcfg.time_budget_s, start, tcfg.steps, tcfg.ckpt_every, schedule, tcfg.optim.warmup_steps)
    end = budget.horizon or tcfg.steps
    _, frozen_dtype = precision_dtypes(tcfg, platform)
    # shapes and shardings of the train state, from the config alone (every source of parameters
    # below is checked against the config's tree)
    shapes = Shapes.of(*jax.eval_shape(lambda p: split_params(p, tcfg), models.param_shapes(cfg)), optimizer, mesh,
                       tcfg, frozen_dtype, horizon=tcfg.time_budget_s is not None or schedule is not None)
    make_step = lambda: jit_train_step(make_train_step(cfg, tcfg), shapes.state_sh, shapes.frozen_sh, mesh)  # noqa: E731
    step_fn, background = None, None
    if callable(sources):
        step_fn = make_step()
        spec = _probe_batch(cfg, tcfg, tokenizer, mesh) if start < end else None
        if spec is not None:
            background = _BackgroundCompile(lambda: step_fn.lower(shapes.abstract_state(), shapes.abstract_frozen(), spec),
                                            spec)
        try:
            sources, made_info = sources()
        except BaseException:
            if background is not None:     # the source's error first, once the compile has ended
                background.wait()
            raise
        data_info = data_info if data_info is not None else made_info

    # a resumed run normalizes with the statistics its checkpoints are read with, the ones saved at
    # its start, not with those of data that were rolled out again (see resume_loader)
    saved_stats = stats_lib.load(os.path.join(out, ckpt_lib.STATS_FILE)) if start else None
    loader = Loader(sources, LoaderConfig.for_model(cfg, tcfg.batch_size, augment=tcfg.augment), tokenizer,
                    seed=tcfg.seed, statistics=saved_stats)

    # ---- parameters: trainable (fp32, optimized) and frozen (compute dtype, saved once)
    frozen_dir = os.path.join(out, "frozen")
    if start:
        # resuming: every value comes from the run directory; only shapes are needed here
        params = models.param_shapes(cfg)
    elif params is not None:
        ckpt_lib.check_params(params, cfg, "params")
    else:
        params = _initial_params(cfg, tcfg, log)
    trainable, frozen = split_params(params, tcfg)
    if start and frozen and not os.path.isdir(frozen_dir):
        raise RunDirError(f"--resume: {out} has checkpoints but no frozen/ parameters (an incomplete run directory)")
    del params

    mngr = ckpt_lib.manager(out, tcfg.keep, tcfg.async_checkpoints)
    if start:
        state, loader_state = ckpt_lib.restore_step(mngr, start, shapes.abstract_state(), TrainState)
        state = shapes.with_horizon(state, end)
        resumed_note = resume_loader(loader, loader_state, data_info, start, log)
        if frozen:
            frozen = ckpt_lib.restore_tree(frozen_dir, shapes.abstract_frozen())
        log(f"resumed {out} at step {start}")
    else:
        os.makedirs(out, exist_ok=True)
        stats_lib.save(os.path.join(out, ckpt_lib.STATS_FILE), loader.statistics)
        if tok_path:
            import shutil
            shutil.copy(tok_path, os.path.join(out, "tokenizer.model"))
        state, frozen = shapes.place(trainable, frozen, optimizer, tcfg.seed, end)
        if frozen:
            ckpt_lib.save_tree(frozen_dir, frozen)
    seq_len = models.sequence_length(cfg)
    counts = {"trainable": lora_lib.count(state.trainable["params"]), "lora": lora_lib.count(state.trainable.get("lora", {})),
              "frozen": lora_lib.count(frozen)}
    run_extra = {}
    if start:
        # the resumes onto re-rolled demonstrations so far, this one last
        notes = previous.get("resumed_on_new_rollouts", []) + ([resumed_note] if resumed_note else [])
        run_extra = {"resumed_on_new_rollouts": notes} if notes else {}
    run_json = {**run_extra,
        "config": run_dict, "data": data_info or {"datasets": loader.names}, "lora_scale": tcfg.lora.scale,
        "parameters": counts, "mesh": dict(mesh.shape), "platform": platform,
        "device": kind, "num_devices": int(mesh.devices.size),
        "sequence_length": seq_len}
    write_run_json = lambda: ckpt_lib.write_json_atomic(  # noqa: E731
        os.path.join(out, ckpt_lib.RUN_FILE), {**run_json, **({"schedule": budget.record} if budget.record else {})})
    write_run_json()

    # ---- compile once (AOT), with XLA's own FLOP count
    step_fn = step_fn or make_step()
    batch = mesh_lib.put_batch(next(loader), mesh) if start < end else None
    compiled, compile_note = None, ""
    if background is not None and _same_spec(background.spec, batch):
        compiled, compile_s, waited = background.get()
        compile_note = f" (in the background while the data were made; waited {waited:.1f} s for it)"
    elif background is not None:
        log("note: this run's batches differ from the layout the step was compiled for in the background; "
            "compiling it again for them")
        background.wait()
    if compiled is None:
        t0 = time.perf_counter()
        compiled = step_fn.lower(state, frozen, batch).compile() if batch is not None else None
        compile_s = time.perf_counter() - t0
    xla_flops = None
    if compiled is not None:
        try:
            ca = compiled.cost_analysis()
            ca = ca[0] if isinstance(ca, (list, tuple)) else ca
            xla_flops = float(ca.get("flops", 0.0)) or None
        except Exception:  # noqa: BLE001 - cost analysis is informative only
            xla_flops = None

    flops_sample = metrics_lib.train_flops_per_sample(cfg, tcfg.mode)
    peak = metrics_lib.peak_flops(kind, cfg.dtype == "bfloat16")
    n_dev = mesh.devices.size
    kept = models.kept_fractions(cfg)
    log(f"training {cfg.name} ({tcfg.mode}, {cfg.dtype} compute) on {n_dev} x {kind}, mesh {dict(mesh.shape)}: "
        f"{counts['trainable'] + counts['lora']:,} trainable parameters ({counts['lora']:,} LoRA), "
        f"{counts['frozen']:,} frozen; batch {tcfg.batch_size}, steps {start}->{end}"
        f"{' (at most: train.time_budget_s sets the end)' if tcfg.time_budget_s is not None and budget.record is None else ''}"
        f"; step compiled in {compile_s:.1f} s"
        f"{compile_note}")

    writer = metrics_lib.Writer(out, start, tcfg.tensorboard)
    if writer.tb_note:
        log(writer.tb_note)
    bar = metrics_lib.Progress(end, start, progress)
    pending = None      # (step number, metrics on device) of the step in flight
    last = {"t": time.perf_counter(), "step": start}
    losses = {}         # first and last logged loss

    def flush(pend, final=False):
        step_no, m = pend
        if step_no % tcfg.log_every and not final:
            return
        s = _scalars(jax.device_get(m))
        now = time.perf_counter()
        dt = (now - last["t"]) / max(step_no - last["step"], 1)
        last["t"], last["step"] = now, step_no
        sps = tcfg.batch_size / dt
        rec = {**s, "step_time_s": dt, "samples_per_s": sps, "tokens_per_s": sps * seq_len,
               "mfu": (sps * flops_sample / (peak * n_dev)) if peak else None, **kept}
        writer.write(step_no, rec)
        losses.setdefault("first", s["loss"])
        losses["last"] = s["loss"]
        bar.update(0, loss=s["loss"], sps=round(sps, 1))
        if not math.isfinite(s["loss"]):
            raise FloatingPointError(f"step {step_no}: the loss is {s['loss']} (diverged); the last checkpoint is "
                                     f"step {(ckpt_lib.steps_in(out) or ['none'])[-1]}")

    tracer = _LoopTrace(trace, out, compiled, cfg, tcfg.batch_size)
    stop = _StopRequest()
    interrupted = None      # the step a SIGINT/SIGTERM (or the time budget) stopped the run at (checkpointed)
    try:
        with stop:
            s = start
            while s < end:
                tracer.before(s)
                if batch is None:
                    batch = mesh_lib.put_batch(next(loader), mesh)
                state, m = compiled(state, frozen, batch)
                batch = None
                if pending is not None:
                    flush(pending)
                pending = (s + 1, m)
                bar.update(1)
                tracer.after(s + 1, m, log)
                periodic = (s + 1) % tcfg.ckpt_every == 0
                note = budget.after(s + 1, m, periodic)
                if note:
                    log(note)
                    end = budget.horizon
                    state = shapes.with_horizon(state, end)
                    bar.set_total(end)
                    write_run_json()
                if stop.signal is None and budget.out_of_time():
                    stop.signal = TIME_BUDGET_STOP
                # a stop request is served here, between steps, where the state, the loader's
                # position and the step agree
                if periodic or s + 1 == end or stop.signal:
                    ckpt_lib.save_step(mngr, s + 1, state, loader.get_state(), run_dict)
                s += 1
                if stop.signal:
                    interrupted = s
                    break
        if pending is not None:
            flush(pending, final=True)
    finally:
        tracer.close(log)
        mngr.wait_until_finished()
        mngr.close()
        writer.close()
        bar.close()
    wall = time.perf_counter() - t_start
    if interrupted is not None:
        log(f"stopped by {stop.signal} after step {interrupted} (the schedule ends at {end}): checkpoint "
            f"{interrupted} is saved; --resume continues the run from it")
    summary = {"out": out, "steps": end, "schedule": budget.record, "start": start, "interrupted_at": interrupted,
               "stopped_by": stop.signal if interrupted is not None else None, "final_loss": losses.get("last"),
               "first_loss": losses.get("first"), "compile_s": compile_s, "wall_s": wall,
               "xla_flops_per_step": xla_flops, "model_flops_per_sample": flops_sample, "device": kind,
               "devices": n_dev, "checkpoints": ckpt_lib.steps_in(out)}
    log(f"done: {(interrupted or end) - start} steps in {wall:.1f} s (compile {compile_s:.1f} s); loss "
        f"{summary['first_loss'] if summary['first_loss'] is not None else float('nan'):.4f} -> "
        f"{summary['final_loss'] if summary['final_loss'] is not None else float('nan'):.4f}; checkpoints {summary['checkpoints']}")
    return summary
