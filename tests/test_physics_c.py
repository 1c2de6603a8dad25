"""C MuJoCo physics (``physics="mujoco"``, envs/physics_c.py) under the jitted Env API.

Here: the state vectors, purity (the same batch gives the same bits whatever the thread count),
one definition of a step (the callback equals plain ``mj_step`` on an ``MjData``), batch 1,
divergence (NaN and MuJoCo's own blow-up checks), warnings, ``auto`` and bad thread counts. The
equivalence with MJX-JAX and the experts' sample run in the background check (eval/selfcheck.py,
tests/test_eval.py); the 40-task expert table is bench/results/experts-cpu-mujoco-*.json.
"""

from __future__ import annotations

import os

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

from envs import physics_c, selfcheck
from envs.env import make_env, resolve_physics


@pytest.fixture(scope="module")
def env():
    return make_env("spatial", physics="mujoco", resolution=32)


def _state(env, n=4, seed=0):
    tids = np.arange(n, dtype=np.int32) % len(env.tasks)
    st = env.reset(jax.random.PRNGKey(seed), tids, np.arange(n, dtype=np.int32))
    # some motion and a non-trivial warm start, so that every input matters
    return env.step(st, jnp.tile(jnp.asarray([[0.4, -0.3, 0.2, 0.1, 0.0, -0.1, 1.0]], jnp.float32), (n, 1)))


def _host_args(env, st):
    return [np.asarray(getattr(st.data, n)) for n in env.host.inputs]


def test_auto_is_mujoco_on_cpu():
    assert jax.default_backend() == "cpu"
    assert resolve_physics("auto") == "mujoco"
    assert make_env("spatial", resolution=32).physics == "mujoco"


def test_state_vectors_follow_mujoco_order(env):
    """pack() lays fields out as mj_getState does, for random values of every field."""
    h, m = env.host, env.host.model
    rng = np.random.default_rng(0)
    fields = {n: rng.normal(size=(3, *h.layout[n][0])).astype(h.layout[n][1]) for n in h.inputs}
    full, warm, user = h.pack(fields)
    d = mujoco.MjData(m)
    for b in range(3):
        d.time = float(fields["time"][b])
        for n in h.inputs:
            if n != "time":
                getattr(d, n)[...] = fields[n][b].reshape(getattr(d, n).shape)
        for spec, got in ((mujoco.mjtState.mjSTATE_FULLPHYSICS, full[b]), (mujoco.mjtState.mjSTATE_USER, user[b]),
                          (mujoco.mjtState.mjSTATE_WARMSTART, warm[b])):
            want = np.zeros(mujoco.mj_stateSize(m, spec))
            mujoco.mj_getState(m, d, want, spec)
            np.testing.assert_array_equal(got, want, err_msg=str(spec))


def test_step_is_plain_mj_step(env):
    """Host.step equals substeps of mj_step on an MjData holding the same state, field by field
    (float32 rounding once, at the end)."""
    st = _state(env)
    h, m = env.host, env.host.model
    out = dict(zip(h.outputs, h.run_host(_host_args(env, st), env.cfg.substeps)))
    assert set(h.outputs) >= {"qpos", "qvel", "qacc_warmstart", "xpos", "xmat", "site_xpos", "site_xmat",
                              "xanchor", "xaxis", "sensordata", "time"}
    d = mujoco.MjData(m)
    for b in range(st.data.qpos.shape[0]):
        d.time = float(st.data.time[b])
        for n in h.inputs:
            if n != "time":
                getattr(d, n)[...] = np.asarray(getattr(st.data, n))[b].reshape(getattr(d, n).shape)
        for _ in range(env.cfg.substeps):
            mujoco.mj_step(m, d)
        for n in h.outputs:
            want = np.float32(d.time) if n == "time" else np.asarray(getattr(d, n)).reshape(h.layout[n][0])
            np.testing.assert_array_equal(out[n][b], np.asarray(want, h.layout[n][1]), err_msg=n)


def test_pure_and_independent_of_threads(env):
    """The same inputs give the same bits: twice, with 1, 2 or 3 threads, and one row alone."""
    st = _state(env, n=5)
    args = _host_args(env, st)
    ref = env.host.run_host(args, env.cfg.substeps)
    for threads in (1, 2, 3):
        h = physics_c.Host(env.model, env.cfg.substeps, threads=threads)
        for got in (h.run_host(args, env.cfg.substeps), h.run_host(args, env.cfg.substeps)):
            for n, a, b in zip(h.outputs, ref, got):
                np.testing.assert_array_equal(a, b, err_msg=f"{n} with {threads} threads")
    one = env.host.run_host([a[3:4] for a in args], env.cfg.substeps)
    for n, a, b in zip(env.host.outputs, ref, one):
        np.testing.assert_array_equal(a[3:4], b, err_msg=f"{n}: row 3 alone")


def test_batch_one_steps_and_the_expert_runs(env):
    """Batch 1 (the callback's own thread once crashed MuJoCo there) through the jitted step."""
    st = env.reset(jax.random.PRNGKey(0), np.array([0]), np.array([0]))
    q0 = np.asarray(st.data.qpos)
    a, st = env.expert_action(st)
    st = env.step(st, a)
    assert np.isfinite(np.asarray(st.data.qpos)).all() and not np.array_equal(q0, np.asarray(st.data.qpos))
    assert int(st.t[0]) == 1 and not bool(st.diverged[0])


@pytest.mark.parametrize("value", [float("nan"), 1e12], ids=["nan", "blowup"])
def test_divergence_is_contained(env, value, tmp_path, monkeypatch):
    """NaN velocities, and a finite blow-up that MuJoCo's own check catches (it would auto-reset
    the data to qpos0): env 0 is marked diverged and frozen, env 1 steps on. MuJoCo's warning
    leaves no MUJOCO_LOG.TXT behind."""
    monkeypatch.chdir(tmp_path)
    r = selfcheck.check_divergence("spatial", env=env, value=value)
    assert os.listdir(tmp_path) == []
    assert r["diverged"] == [True, False], r
    assert r["finite"] and r["env0_frozen"] and r["env1_moved"], r
    assert r["success"][0] is False


def test_other_warnings_are_errors(env):
    n = mujoco.mjtWarning.mjNWARNING
    bad = [0] * n
    bad[int(mujoco.mjtWarning.mjWARN_BADQACC)] = 1
    env.host._warned(bad, 0)                    # a blow-up: marked diverged by the caller, no error
    full = [0] * n
    full[int(mujoco.mjtWarning.mjWARN_CONTACTFULL)] = 2
    with pytest.raises(RuntimeError, match="mjWARN_CONTACTFULL.*environment 7"):
        env.host._warned(full, 7)


def test_bad_thread_count(monkeypatch, env):
    monkeypatch.setenv(physics_c.THREADS_ENV, "two")
    with pytest.raises(ValueError, match="COGVLA_MUJOCO_THREADS: expected a positive int, got 'two'"):
        physics_c.default_threads()
    monkeypatch.setenv(physics_c.THREADS_ENV, "3")
    assert physics_c.default_threads() == 3
    with pytest.raises(ValueError, match="threads: expected a positive int"):
        physics_c.Host(env.model, 10, threads=0)
    with pytest.raises(ValueError, match="substeps: expected a positive int"):
        physics_c.Host(env.model, 0)


def test_step_compiles_once(env):
    """One compilation of the control step serves every call of a batch size."""
    st = _state(env, n=3)
    step = jax.jit(env._step_impl)
    a = jnp.zeros((3, 7), jnp.float32)
    for _ in range(3):
        st = step(st, a)
    assert step._cache_size() == 1


def test_cogvla_experts_on_mujoco_writes_its_table(tmp_path, capsys):
    """`cogvla experts --physics mujoco --out F`: the expert's table with its provenance."""
    import json

    import cli

    out = tmp_path / "experts.json"
    assert cli.main(["experts", "--suite", "spatial", "--tasks", "0", "--episodes-per-task", "1",
                     "--physics", "mujoco", "--out", str(out)]) == 0
    r = json.loads(out.read_text())
    assert r["command"] == ("cogvla experts --suite spatial --tasks 0 --episodes-per-task 1 --physics mujoco "
                            f"--out {out}")
    (s,) = r["suites"]
    assert s["physics"] == "mujoco" and s["host_threads"] >= 1 and s["success"] == 1.0
    assert "spatial: 1.000 over 1 episodes (mujoco" in capsys.readouterr().out
