"""The diagnostic ladder (eval/ladder.py): the replay rung end to end on a few CPU episodes, and
the replay policy's indexing, hold and errors; the state rung's policy (state-mlp): its training
step, its checkpoint served through CheckpointPolicy with the loader's normalization, and the
privileged state the evaluation loop gives it against the one its demonstrations recorded."""

from __future__ import annotations

import json
import os
import types

import jax.numpy as jnp
import numpy as np
import pytest

from conftest import state_store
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
    import cli

    out = tmp_path / "replay.json"
    rc = cli.main(["ladder", "replay", "--suite", "spatial", "--tasks", "0,4", "--episodes-per-task", "2",
                   "--out", str(out)])
    r = json.loads(out.read_text())
    assert rc == 0, r
    assert r["rung"] == "replay" and r["split"] == "train" and r["physics"] == "mujoco"
    assert r["episodes"] == r["expert"]["successes"] == 4 and r["success_rate"] == 1.0 and r["met"]
    assert [t["index"] for t in r["tasks"]] == [0, 4]
    assert "replay: 4/4 succeed" in capsys.readouterr().out
    assert cli.main(["ladder", "vision", "--suite", "spatial"]) == 2
    assert "the rungs are 'replay' and 'state'" in capsys.readouterr().err


# ----------------------------------------------------------------------------- the state rung

def test_state_rung_cli_on_chosen_tasks(tmp_path, capsys):
    """`cogvla ladder state --tasks`: demonstrations, training and scoring of those tasks only,
    end to end through the CLI (a 3-step, 32-wide MLP: the plumbing, not the rate)."""
    import cli

    out, run = tmp_path / "state.json", tmp_path / "run"
    rc = cli.main(["ladder", "state", "--suite", "spatial", "--tasks", "2", "--episodes-per-task", "1",
                   "--eval-episodes-per-task", "1", "--steps", "3", "--set", "hidden=32", "--set", "depth=1",
                   "--set", "train.batch_size=8", "--set", "train.tensorboard=false", "--run-dir", str(run),
                   "--out", str(out)])
    r = json.loads(out.read_text())
    assert rc == (0 if r["met"] else 1), r           # the exit code says whether the rung met its target
    assert r["task_ids"] == [2] and [t["index"] for t in r["tasks"]] == [2], r["tasks"]
    assert r["episodes"] == 1 and r["demonstrations"]["episodes"] == 1 and r["step"] == 3
    assert json.loads((run / "run.json").read_text())["data"]["in_memory"]["tasks"] == [2]
    capsys.readouterr()
    assert cli.main(["ladder", "state", "--suite", "spatial", "--seed", "1", "--run-dir", str(tmp_path / "r2")]) == 2
    assert "no --seed" in capsys.readouterr().err


def test_state_policy_trains_and_serves_with_the_loaders_normalization(tmp_path):
    from cogvla_jax.tokenizer import load_tokenizer
    from eval.policy import CheckpointPolicy
    from train import config as train_config
    from train.checkpoint import load
    from train.data.loader import Loader, LoaderConfig
    from train.trainer import train

    src = state_store()
    run = train_config.get("state-mlp", {"hidden": "64", "depth": "2", "train.steps": "150", "train.batch_size": "32",
                                         "train.tensorboard": "false", "train.optim.warmup_steps": "10"})
    assert run.train.augment is False and run.train.mode == "full"
    s = train(run, src, str(tmp_path / "run"), progress=False, log=lambda m: None)
    assert s["final_loss"] < 0.7 * s["first_loss"], s
    ld = load(str(tmp_path / "run"))
    assert ld.config.family == "state-mlp" and "privileged" in ld.statistics["synthetic_state"]
    pol = CheckpointPolicy(ld)
    assert (pol.needs_frames, pol.needs_privileged, pol.chunk) == (False, True, 8)
    # the policy's preprocessing of raw (privileged, state, instruction) is the loader's, exactly
    loader = Loader(src, LoaderConfig.for_model(ld.config, 6, shuffle=False), load_tokenizer("byte"))
    idx = np.array([0, 5, 30, 61, 100, 150])
    batch = loader.make_batch(np.zeros(6, np.int64), idx, 0)
    eps = src.episode_of_step()[idx]
    obs = pol.state_observation(src.privileged[idx], src.state[idx], [src.instruction[e] for e in eps])
    for f in ("state", "proprio", "prompt_tokens", "prompt_mask"):
        np.testing.assert_allclose(np.asarray(getattr(obs, f)), np.asarray(getattr(batch.observation, f)), atol=1e-6)
    inp = PolicyInput(frames=None, state=jnp.asarray(src.state[idx]), instructions=[src.instruction[e] for e in eps],
                      task_ids=np.zeros(6, np.int32), env_state=None, privileged=jnp.asarray(src.privileged[idx]))
    chunk = np.asarray(pol.act(inp))
    assert chunk.shape == (6, 8, 7) and set(np.unique(chunk[..., 6])) <= {-1.0, 1.0}
    with pytest.raises(PolicyError, match="needs PolicyInput.privileged"):
        pol.act(dataclasses_replace(inp, privileged=None))
    with pytest.raises(PolicyError, match="is a state policy"):
        pol.observation(np.zeros((1, 2, 8, 8, 3), np.uint8), np.zeros((1, 8)), ["x"])


def test_state_noise_perturbs_training_batches_only_where_the_state_varies():
    """state_noise: the loader adds noise to the normalized state's varying entries and the
    proprio, the same for the same (seed, step), other for another step; the padded entries and
    the actions, tokens and the policy's preprocessing (no noise at serving) stay as they were."""
    import dataclasses

    import configs
    from cogvla_jax.config import ConfigError
    from cogvla_jax.tokenizer import load_tokenizer
    from train.data.loader import Loader, LoaderConfig
    from train.data.spec import DataError

    src = state_store()
    cfg = configs.get_model("state-mlp")
    idx, zeros = np.array([0, 5, 30, 61]), np.zeros(4, np.int64)
    plain = Loader(src, LoaderConfig.for_model(cfg, 4, shuffle=False), load_tokenizer("byte")).make_batch(zeros, idx, 3)
    noisy_ld = Loader(src, LoaderConfig.for_model(dataclasses.replace(cfg, state_noise=0.1), 4, shuffle=False),
                      load_tokenizer("byte"))
    a, b, c = (noisy_ld.make_batch(zeros, idx, st) for st in (3, 3, 4))
    d = np.asarray(a.observation.state) - np.asarray(plain.observation.state)
    assert 0.05 < d[:, :40].std() < 0.15 and not d[:, 40:].any()      # entries 40.. are constant in state_store
    assert np.abs(np.asarray(a.observation.proprio) - np.asarray(plain.observation.proprio)).max() > 0.01
    np.testing.assert_array_equal(np.asarray(a.observation.state), np.asarray(b.observation.state))
    assert not np.allclose(np.asarray(a.observation.state), np.asarray(c.observation.state))
    np.testing.assert_array_equal(np.asarray(a.actions.values), np.asarray(plain.actions.values))
    np.testing.assert_array_equal(np.asarray(a.observation.prompt_tokens), np.asarray(plain.observation.prompt_tokens))
    with pytest.raises(ConfigError, match="state_noise"):
        dataclasses.replace(cfg, state_noise=-0.1)
    with pytest.raises(DataError, match="state_noise"):
        LoaderConfig(batch_size=2, chunk=8, image_size=8, state_noise=0.1)


def dataclasses_replace(obj, **kw):
    import dataclasses
    return dataclasses.replace(obj, **kw)


def test_state_policy_data_errors():
    from cogvla_jax import models
    from cogvla_jax.tokenizer import load_tokenizer
    from train.data.loader import Loader, LoaderConfig
    from train.data.spec import DataError
    from train.selfcheck import synthetic_episodes

    import configs
    from cogvla_jax.config import ConfigError

    cfg = configs.get_model("state-mlp")
    with pytest.raises(ConfigError, match="'state-mlp' is a state policy, not a CogVLA config"):
        configs.get("state-mlp")
    with pytest.raises(DataError, match="holds no privileged simulator state"):
        Loader(synthetic_episodes("plain", 2, 12, 8), LoaderConfig.for_model(cfg, 4), load_tokenizer("byte"))
    src = state_store(2, 12)
    src.images = {}
    with pytest.raises(DataError, match="holds no camera frames"):
        Loader(src, LoaderConfig(batch_size=4, chunk=8, image_size=8, max_prompt_tokens=160), load_tokenizer("byte"))
    assert models.num_images(cfg) == 0 and models.kept_fractions(cfg) == {}
    from envs.env import PRIVILEGED_DIM
    assert cfg.state_dim == PRIVILEGED_DIM        # the model's input width is the environment's feature width
    assert isinstance(models.config_from_dict(__import__("dataclasses").asdict(cfg)), type(cfg))


def test_eval_loop_gives_the_state_policy_the_privileged_state_its_demonstrations_recorded():
    """Spatial task 0, training state 0: the privileged state of the first query of the evaluation
    loop (after its wait steps) is the demonstration's first recorded one (after the recorder's)."""
    from envs.demos import collect_demos
    from envs.env import PRIVILEGED_DIM, make_env
    from eval.rollout import run_batch

    env = make_env("spatial", resolution=32)
    demos = collect_demos(env, [0], [0], split="train", progress=False, render=False)
    assert demos.privileged.shape == (int(demos.lengths.sum()), PRIVILEGED_DIM)
    assert np.abs(demos.action[0, :6]).sum() > 1e-4          # the first step was kept (not a no-op)
    seen = []

    class Recording(ReplayPolicy):
        needs_privileged = True

        def act(self, inp):
            seen.append(np.asarray(inp.privileged))
            return super().act(inp)

    pol = Recording(demos.episode_actions(), chunk=8)
    out = run_batch(env, pol, np.array([0]), np.array([0]), replan=8, max_steps=16, split="train")
    assert len(seen) == 2 and seen[0].shape == (1, PRIVILEGED_DIM)
    np.testing.assert_allclose(seen[0][0], demos.privileged[0], atol=1e-5)
    assert np.isfinite(out["final_state"]).all()
    # DART noise: the same start, another path (the labels stay the expert's own actions)
    noisy = collect_demos(env, [0], [0], split="train", progress=False, render=False, noise=0.05)
    assert noisy.num_episodes == 1 and noisy.summary["noise"] == 0.05 and demos.summary["noise"] == 0.0
    np.testing.assert_allclose(noisy.privileged[0], demos.privileged[0], atol=1e-5)
    n = min(len(noisy.privileged), len(demos.privileged), 40)
    assert np.abs(noisy.privileged[1:n, :3] - demos.privileged[1:n, :3]).max() > 1e-3
    with pytest.raises(ValueError, match="noise: expected a standard deviation in"):
        collect_demos(env, [0], [0], progress=False, render=False, noise=-0.1)
    assert noisy.kick_count is None                      # noise on every step: no chunk is clean, none dropped
    # kicks: the noise on every 8th step only, counted before each kept step
    kicks = collect_demos(env, [0], [0], split="train", progress=False, render=False, noise=0.5, noise_every=8)
    kc = kicks.kick_count
    assert kc is not None and kc.shape == (len(kicks.action),) and kc[0] == 0 and (np.diff(kc) >= 0).all()
    assert kicks.summary["noise_every"] == 8 and abs(int(kc[-1]) - len(kc) / 8) <= 2, (kc[-1], len(kc))
    from train.data import memory
    from train.data.transforms import chunk_starts, clean_chunk_starts

    ep = memory.from_demos(kicks, device=False)
    kept = clean_chunk_starts(chunk_starts(ep.lengths, 8), ep.kick_count, 8)
    assert 0 < len(kept) < len(chunk_starts(ep.lengths, 8))    # about 1 in 8 chunk starts is clean
    with pytest.raises(ValueError, match="noise_every: expected an int >= 1"):
        collect_demos(env, [0], [0], progress=False, render=False, noise=0.1, noise_every=0)


def test_experts_tilt_the_hand_no_faster_than_their_rate_limit():
    """The home pose leans 0.08 rad; the drawer pick's expert (little yaw to turn) used to take that
    out in a step or two with pitch actions of -0.14, outside the q01..q99 range of the suite's
    actions and so out of reach of any policy trained under BOUNDS_Q99. Every pick-and-place step
    (all of spatial's) now tilts the hand by at most MAX_TILT_RATE (the actions are rad / 0.5), and
    both experts still succeed."""
    from envs.demos import collect_demos
    from envs.env import make_env
    from envs.experts import ARM_STEP_MAX, MAX_TILT_RATE

    env = make_env("spatial", resolution=32)
    demos = collect_demos(env, [0, 4], [0, 0], split="train", progress=False, render=False)
    assert demos.num_episodes == 2
    tilt = np.linalg.norm(demos.action[:, 3:5], axis=-1)
    assert tilt.max() <= MAX_TILT_RATE / 0.5 + 1e-5, tilt.max()
    assert np.abs(demos.action[:, 5]).max() > 0.05             # the yaw is not limited by it
    # ARM_STEP_MAX, the scale of DART's noise, is the experts' own largest step in each dimension
    peak = np.abs(demos.action[:, :6]).max(0)
    assert (peak <= np.asarray(ARM_STEP_MAX) + 1e-5).all(), (peak, ARM_STEP_MAX)
    for dims in (slice(0, 3), slice(3, 5)):       # and they take it: translation and tilt reach their bound
        assert peak[dims].max() >= 0.9 * np.asarray(ARM_STEP_MAX)[dims].max(), (peak, ARM_STEP_MAX)


def test_dart_noise_is_a_share_of_the_experts_step_in_each_dimension():
    """--demo-noise 0.2 perturbs each arm dimension by 0.2 of the experts' largest step in it: an
    isotropic std would tilt the hand 25 times faster than a pick-and-place expert does."""
    import jax

    from envs.demos import dart_noise
    from envs.experts import ARM_STEP_MAX

    eps = np.asarray(dart_noise(jax.random.PRNGKey(0), 0.2, 20000))
    np.testing.assert_allclose(eps.std(0), 0.2 * np.asarray(ARM_STEP_MAX), rtol=0.03)
    assert np.abs(eps.mean(0)).max() < 0.01 and not np.asarray(dart_noise(jax.random.PRNGKey(0), 0.0, 4)).any()


def test_one_model_for_several_suites_trains_and_evaluates_each_with_its_own_statistics(tmp_path, capsys):
    """cogvla train --in-memory spatial,object: an equal mixture with one set of statistics per
    suite; cogvla eval unnormalizes each suite with its own (state-mlp: no rendering, fast)."""
    import json

    import cli
    from eval.evaluate import EvalConfig, EvalError, checkpoint_policies
    from train.checkpoint import load

    run = str(tmp_path / "run")
    args = ["train", "--config", "state-mlp", "--in-memory", "spatial,object", "--tasks", "0", "--episodes-per-task", "1",
            "--steps", "2", "--batch-size", "8", "--set", "hidden=32", "--set", "depth=1", "--set", "train.tensorboard=false",
            "--out", run, "--quiet"]
    assert cli.main(args) == 0
    mem = json.load(open(os.path.join(run, "run.json")))["data"]["in_memory"]
    assert mem["suites"] == ["spatial", "object"] and mem["datasets"] == ["cogvla_spatial", "cogvla_object"]
    ld = load(run)
    assert sorted(ld.statistics) == ["cogvla_object", "cogvla_spatial"]
    pols = checkpoint_policies(ld, EvalConfig(ckpt=run, suites=("spatial", "object")))
    assert {s: p.dataset for s, p in pols.items()} == {"spatial": "cogvla_spatial", "object": "cogvla_object"}
    with pytest.raises(EvalError, match="none named 'cogvla_goal'"):
        checkpoint_policies(ld, EvalConfig(ckpt=run, suites=("goal",)))
    capsys.readouterr()
    assert cli.main(["eval", "--ckpt", run, "--suites", "spatial,object", "--tasks", "0", "--episodes-per-task", "1",
                     "--max-steps", "16", "--no-videos", "--out", str(tmp_path / "eval"), "--quiet", "--json"]) == 0
    res = json.loads(capsys.readouterr().out)
    assert sorted(res["suites"]) == ["object", "spatial"] and res["episodes"] == 2
    capsys.readouterr()
    assert cli.main(["train", "--config", "state-mlp", "--in-memory", "spatial,kitchen", "--out", str(tmp_path / "x")]) == 2
    assert "--in-memory expects a suite, a comma-separated list of distinct suites or 'all'" in capsys.readouterr().err
