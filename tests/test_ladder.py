"""The diagnostic ladder (eval/ladder.py): the replay rung end to end on a few CPU episodes, and
the replay policy's indexing, hold and errors."""

from __future__ import annotations

import json
import types

import jax.numpy as jnp
import numpy as np
import pytest

from eval.policy import PolicyError, PolicyInput, ReplayPolicy


def _inp(t):
    return PolicyInput(frames=None, state=jnp.zeros((len(t), 8)), instructions=[""] * len(t),
                       task_ids=np.zeros(len(t), np.int32), env_state=types.SimpleNamespace(t=np.asarray(t)))


def test_replay_policy_indexes_by_step_and_holds_after_the_end():
    a = np.arange(10 * 7, dtype=np.float32).reshape(10, 7)
    b = -np.ones((3, 7), np.float32)
    pol = ReplayPolicy({(0, 5): a, (2, 1): b}, chunk=4)
    pol.reset(task_ids=np.array([2, 0]), init_ids=np.array([1, 5]), seed=0)
    c = np.asarray(pol.act(_inp([0, 4])))
    assert c.shape == (2, 4, 7)
    np.testing.assert_array_equal(c[1], a[4:8])
    np.testing.assert_array_equal(c[0, :3], b)
    np.testing.assert_array_equal(c[0, 3], [0, 0, 0, 0, 0, 0, -1])   # past the end: still arm, last gripper
    late = np.asarray(pol.act(_inp([50, 50])))
    assert (late[:, :, :6] == 0).all() and (late[0, :, 6] == -1).all() and (late[1, :, 6] == a[-1, 6]).all()


def test_replay_policy_errors():
    with pytest.raises(PolicyError, match="no recorded episodes"):
        ReplayPolicy({})
    with pytest.raises(PolicyError, match=r"\(0, 1\): expected \(L>0, 7\) actions"):
        ReplayPolicy({(0, 1): np.zeros((3, 6))})
    pol = ReplayPolicy({(0, 1): np.zeros((3, 7))})
    with pytest.raises(PolicyError, match="before reset"):
        pol.act(_inp([0]))
    with pytest.raises(PolicyError, match=r"no recorded episode for \(task, init\) \[\(1, 1\)\]"):
        pol.reset(task_ids=np.array([0, 1]), init_ids=np.array([1, 1]), seed=0)


def test_replay_rung_cli(tmp_path, capsys):
    """`cogvla ladder replay`: the demonstrations of two spatial tasks (the drawer pick among them),
    from training states, replayed through the evaluation loop, all succeed."""
    from cogvla_jax import cli

    out = tmp_path / "replay.json"
    rc = cli.main(["ladder", "replay", "--suite", "spatial", "--tasks", "0,4", "--episodes-per-task", "2",
                   "--out", str(out)])
    r = json.loads(out.read_text())
    assert rc == 0, r
    assert r["rung"] == "replay" and r["split"] == "train" and r["physics"] == "mujoco"
    assert r["episodes"] == r["expert"]["successes"] == 4 and r["success_rate"] == 1.0 and r["met"]
    assert [t["index"] for t in r["tasks"]] == [0, 4]
    assert "replay: 4/4 succeed" in capsys.readouterr().out
    assert cli.main(["ladder", "state", "--suite", "spatial"]) == 2
