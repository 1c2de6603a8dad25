"""The trainer: configs and their errors, a two-step LoRA run (frozen weights untouched, checkpoints
loadable, merged == unmerged, export), the run-directory guard, and the background checks
(train/selfcheck.py): sharded equivalence on 8 CPU devices, overfitting 8 samples, and resuming
after SIGKILL."""

from __future__ import annotations

import json
import os

import jax
import numpy as np
import pytest
from flax import traverse_util

import cli
from cogvla_jax.config import ConfigError
from cogvla_jax.model import CogVLA
from conftest import background_result, make_obs
from train import checkpoint as ck
from train import config as tc
from train import lora as lora_lib
from train import trainer
from train.data.spec import DataError
from train.selfcheck import synthetic_episodes

LORA_RUN = {"train.mode": "lora", "train.lora.rank": "4", "train.steps": "2", "train.batch_size": "4",
            "train.ckpt_every": "1", "train.keep": "2", "train.optim.warmup_steps": "1", "train.augment": "false"}


def _flat(tree):
    return {"/".join(k): np.asarray(v) for k, v in traverse_util.flatten_dict(tree).items()}


# ----------------------------------------------------------------------------- configs

@pytest.mark.parametrize("over, match", [
    ({"train.optim.lrr": "1"}, "unknown config field 'train.optim.lrr'"),
    ({"train.mode": "half"}, "train.mode"),
    ({"train.batch_size": "0"}, "train.batch_size"),
    ({"train.batch_size": "6", "train.optim.accum_steps": "4"}, "train.batch_size"),
    ({"train.optim.lr": "fast"}, "train.optim.lr"),
    ({"train.attention": "flash"}, "config field .train.attention. must be xla or cudnn"),
    ({"train.mesh.data": "-1", "train.mesh.fsdp": "-1"}, "train.mesh"),
    ({"lfp.etaa": "0.3"}, "unknown config field 'lfp.etaa'"),
])
def test_run_config_errors_name_the_field(over, match):
    with pytest.raises(ConfigError, match=match):
        tc.get("tiny", over)


def test_presets_and_roundtrip():
    full = tc.get("openvla-7b")
    assert (full.train.mode, full.train.optim.lr, full.train.optim.warmup_steps, full.train.optim.end_lr) == ("lora", 5e-4, 2000, 1e-8)
    assert (full.train.lora.rank, full.train.lora.alpha) == (32, 16.0)
    tiny = tc.get("tiny-no-lfp", {"train.optim.lr": "3e-4", "lfp.eta": "0.3"})
    assert tiny.train.mode == "full" and tiny.train.optim.lr == 3e-4 and tiny.model.lfp.eta == 0.3
    back = tc.RunConfig.from_dict(json.loads(json.dumps(tiny.to_dict())))
    assert back == tiny
    import configs
    assert set(tc.PRESETS) == set(configs.BASES) | set(configs.STATE_POLICIES), "every base config needs its training preset"
    state = tc.get("state-mlp", {"hidden": "64"})
    assert tc.RunConfig.from_dict(json.loads(json.dumps(state.to_dict()))) == state and state.model.hidden == 64
    small = tc.get("small-alloc2x2")
    assert (small.train.mode, small.train.batch_size, small.train.ema_decay) == ("full", 256, 0.999)
    assert small.model.efa.num_agg_tokens == 128
    with pytest.raises(ConfigError, match="unknown field"):
        tc.RunConfig.from_dict({"model": tiny.to_dict()["model"], "train": {**tiny.to_dict()["train"], "bogus": 1}})


def test_mesh_must_cover_the_devices():
    from train import mesh as mesh_lib

    n = jax.device_count()
    with pytest.raises(ConfigError, match="must equal"):
        mesh_lib.make_mesh(n + 1, 1)
    assert mesh_lib.spec_for((4096, 64), 8, 1) == jax.sharding.PartitionSpec("fsdp")
    assert mesh_lib.spec_for((6, 64), 8, 1) == jax.sharding.PartitionSpec(None, "fsdp")
    assert mesh_lib.spec_for((6, 5), 8, 1) == jax.sharding.PartitionSpec()
    assert mesh_lib.spec_for((4096, 64), 8, 1 << 20) == jax.sharding.PartitionSpec()


def test_lora_targets_and_trainable_modules(tiny):
    _, params, _ = tiny
    targets = {"/".join(p) for p in lora_lib.targets(params)}
    assert "llm/layers_0/self_attn/q_proj/kernel" in targets and "llm/layers_3/mlp/down_proj/kernel" in targets
    assert "dino/blocks_0/attn/qkv/kernel" in targets and "siglip/blocks_1/mlp/fc2/kernel" in targets
    assert not any("router" in t or "film" in t or t.startswith(("projector", "action_head", "gate")) for t in targets)
    train, frozen = lora_lib.partition(params, "lora")
    tr, fr = set(_flat(train)), set(_flat(frozen))
    assert not tr & fr and len(tr | fr) == len(_flat(params))
    for name in ("action_head/fc1/kernel", "proprio_projector/fc1/kernel", "gate/fc1/kernel", "projector_dino/fc1/kernel",
                 "llm/layers_1/router/score/kernel", "llm/layers_1/router/film_gamma/fc1/kernel",
                 "dino/blocks_0/film/scale/kernel", "dino/agg_tokens", "siglip/agg_tokens"):
        assert name in tr, name
    for name in ("llm/embed_tokens/embedding", "llm/layers_0/self_attn/q_proj/kernel", "llm/norm/weight",
                 "dino/patch_embed/proj/kernel", "dino/pos_embed", "dino/blocks_0/ls1/gamma"):
        assert name in fr, name


# ----------------------------------------------------------------------------- a two-step LoRA run

@pytest.fixture(scope="module")
def lora_run(tmp_path_factory, tiny):
    out = str(tmp_path_factory.mktemp("train") / "lora")
    run = tc.get("tiny", LORA_RUN)
    # the session's tiny parameters are init_params(tiny, PRNGKey(0)), what the trainer draws for seed 0
    summary = trainer.train(run, synthetic_episodes("synthetic", 3, 12, 56), out, progress=False, log=lambda m: None,
                            params=tiny[1])
    return run, out, summary


def test_lora_run_trains_and_keeps_frozen_weights(lora_run, tiny):
    run, out, summary = lora_run
    _, params0, _ = tiny
    assert summary["checkpoints"] == [1, 2] and np.isfinite(summary["final_loss"])
    train0, frozen0 = lora_lib.partition(params0, "lora")
    frozen = _flat(ck.restore_tree(os.path.join(out, "frozen")))
    f0 = _flat(frozen0)
    assert frozen.keys() == f0.keys()
    for k in f0:
        np.testing.assert_array_equal(frozen[k], f0[k], err_msg=k)
    trained = ck.restore_tree(os.path.join(out, "checkpoints", "2", "params"))
    t0, t2 = _flat(train0), _flat(trained["params"])
    assert t0.keys() == t2.keys()
    for top in ("action_head", "proprio_projector", "gate", "projector_dino", "projector_siglip", "llm/layers_2/router", "dino/blocks_0/film"):
        moved = max(float(np.abs(t2[k] - t0[k]).max()) for k in t0 if k.startswith(top))
        assert moved > 1e-6, top
    b = [v for k, v in _flat(trained["lora"]).items() if k.endswith("/b")]
    assert b and all(np.abs(x).max() > 0 for x in b)           # B starts at 0 and has moved
    assert all(v.dtype == np.float32 for v in t2.values())
    rows = [json.loads(line) for line in open(os.path.join(out, "metrics.jsonl"))]
    assert [r["step"] for r in rows] == [1, 2]
    for key in ("loss", "grad_norm", "lr", "samples_per_s", "tokens_per_s", "gate/siglip", "gate/dino",
                "lfp/kept_fraction/layer_1", "lfp/keep_score_all/layer_1", "lfp/keep_score_kept/layer_1"):
        assert key in rows[-1], key
    assert len(rows[-1]["l1_per_dim"]) == 7 and rows[0]["lr"] > 0
    assert abs(rows[-1]["gate/siglip"] + rows[-1]["gate/dino"] - 1) < 1e-5
    assert any(n.startswith("events") for n in os.listdir(os.path.join(out, "tb")))
    meta = json.load(open(os.path.join(out, "run.json")))
    assert meta["parameters"]["frozen"] == sum(v.size for v in f0.values())


def test_a_source_made_while_the_step_compiles_trains_the_same_run(lora_run, tiny, tmp_path):
    """``sources`` as a function (cogvla train --in-memory): it is called while the step compiles in
    a background thread, for the batch layout every source has; the run is the eager one's, step
    for step, and an error of the source is the run's error."""
    run, out, summary = lora_run
    logs = []

    def source():
        return synthetic_episodes("synthetic", 3, 12, 56), {"made": "later"}

    lazy = str(tmp_path / "lazy")
    got = trainer.train(run, source, lazy, progress=False, log=logs.append, params=tiny[1])
    assert any("in the background while the data were made" in m for m in logs), logs
    rows = lambda d: [json.loads(line) for line in open(os.path.join(d, "metrics.jsonl"))]  # noqa: E731
    assert [r["loss"] for r in rows(lazy)] == [r["loss"] for r in rows(out)]
    assert got["final_loss"] == summary["final_loss"] and got["checkpoints"] == summary["checkpoints"]
    a, b = (_flat(ck.restore_tree(os.path.join(d, "checkpoints", "2", "params"))) for d in (out, lazy))
    for k in a:
        np.testing.assert_array_equal(a[k], b[k], err_msg=k)
    assert json.load(open(os.path.join(lazy, "run.json")))["data"] == {"made": "later"}

    def broken():
        raise DataError("the experts failed")

    with pytest.raises(DataError, match="the experts failed"):
        trainer.train(run, broken, str(tmp_path / "broken"), progress=False, log=lambda m: None, params=tiny[1])
    # the layout check that decides whether the background compile serves the real batches
    cfg = tc.get("tiny", LORA_RUN)
    from cogvla_jax.tokenizer import load_tokenizer
    from train import mesh as mesh_lib

    mesh = mesh_lib.make_mesh(1, 1, jax.devices()[:1])
    spec = trainer._probe_batch(cfg.model, cfg.train, load_tokenizer("byte"), mesh)
    same = jax.tree_util.tree_map(lambda x: jax.device_put(np.zeros(x.shape, x.dtype), x.sharding), spec)
    assert trainer._same_spec(spec, same)
    other = trainer._probe_batch(cfg.model, tc.get("tiny", {**LORA_RUN, "train.batch_size": "2"}).train,
                                 load_tokenizer("byte"), mesh)
    assert not trainer._same_spec(spec, other)


def test_lora_merge_equals_unmerged_and_export(lora_run, tiny, tmp_path):
    _, out, _ = lora_run
    cfg, params0, apply = tiny
    unmerged, merged = ck.load(out, merge_lora=False), ck.load(out)
    assert unmerged.lora is not None and merged.lora is None and merged.step == 2
    obs = make_obs(cfg, batch=2)
    fwd = jax.jit(lambda v, o: CogVLA(cfg).apply(v, o))
    with_lora = np.asarray(fwd(unmerged.variables(), obs))
    without = np.asarray(apply(unmerged.params, obs))
    np.testing.assert_allclose(np.asarray(apply(merged.params, obs)), with_lora, rtol=1e-5, atol=1e-6)
    assert np.abs(with_lora - without).max() > 1e-6          # the factors do change the output
    exp = str(tmp_path / "exported")
    assert cli.main(["export", "--ckpt", out, "--merge-lora", "--out", exp]) == 0
    ex = ck.load(exp)
    assert ex.source == "params" and ex.lora is None and ex.step == 2 and ex.statistics.keys() == merged.statistics.keys()
    for k, v in _flat(merged.params).items():
        np.testing.assert_array_equal(_flat(ex.params)[k], v, err_msg=k)
    assert cli.main(["export", "--ckpt", out, "--merge-lora", "--out", exp]) == 2       # exists
    kept = str(tmp_path / "kept")
    assert cli.main(["export", "--ckpt", out, "--out", kept]) == 0
    ld = ck.load(kept, merge_lora=False)
    assert ld.lora is not None and ld.lora_scale == pytest.approx(16.0 / 4)
    ck.check_params(ex.params, cfg, "export")
    # shipped in bfloat16: half the bytes on disk, loaded back as the config's float32, within bf16 rounding
    half = str(tmp_path / "half")
    assert cli.main(["export", "--ckpt", out, "--merge-lora", "--dtype", "bfloat16", "--out", half]) == 0
    hb = ck.load(half)
    for k, v in _flat(merged.params).items():
        got = _flat(hb.params)[k]
        assert got.dtype == np.float32, k
        np.testing.assert_allclose(got, v, rtol=2 ** -8, atol=1e-30, err_msg=k)
    size = lambda d: sum(os.path.getsize(os.path.join(r, f)) for r, _, fs in os.walk(os.path.join(d, "params")) for f in fs)  # noqa: E731
    assert size(half) < 0.7 * size(exp)
    np.testing.assert_allclose(np.asarray(apply(hb.params, obs)), np.asarray(apply(merged.params, obs)), rtol=0.05, atol=0.05)


def test_run_dir_guard_and_resume_mismatch(lora_run, capsys):
    _, out, _ = lora_run
    args = ["train", "--config", "tiny", "--in-memory", "spatial", "--out", out] + \
        sum((["--set", f"{k}={v}"] for k, v in LORA_RUN.items()), [])
    assert cli.main(args) == 2
    assert "already holds a training run" in capsys.readouterr().err
    assert cli.main(args + ["--resume", "--set", "train.optim.lr=0.5"]) == 2
    err = capsys.readouterr().err
    assert "differs from the run" in err and "optim.lr" in err
    # resuming a directory that holds no run is an error, not a fresh run from step 0
    missing = os.path.join(os.path.dirname(out), "no-such-run")
    assert cli.main(["train", "--config", "tiny", "--in-memory", "spatial", "--out", missing, "--resume"]) == 2
    assert "holds no training run" in capsys.readouterr().err and not os.path.exists(missing)


def test_damaged_checkpoints_are_one_line_errors(lora_run, tmp_path, capsys):
    """A damaged orbax checkpoint reached `cogvla eval` as ~150 lines of OUT_OF_RANGE / ZSTD /
    DATA_LOSS traceback (issue 26). Each damage below is one CheckpointError line, rc 2, through
    the loader every command uses, and the damaged files are left as they were."""
    import shutil

    _, out, _ = lora_run
    good = str(tmp_path / "good")
    assert cli.main(["export", "--ckpt", out, "--merge-lora", "--out", good]) == 0
    capsys.readouterr()
    arrays = sorted(os.path.join(d, f) for d, _, fs in os.walk(os.path.join(good, "params")) for f in fs
                    if os.sep + "d" + os.sep in os.path.join(d, f) + os.sep and os.path.getsize(os.path.join(d, f)) > 64)
    assert arrays, "no array files found in the exported checkpoint"

    def truncate(p):
        open(p, "r+b").truncate(os.path.getsize(p) // 2)

    def scramble(p):
        n = os.path.getsize(p)
        open(p, "wb").write(np.random.default_rng(0).integers(0, 256, n, dtype=np.uint8).tobytes())

    damages = {
        "truncated array file": lambda d: [truncate(a.replace(good, d)) for a in arrays],
        "deleted array file": lambda d: [os.remove(a.replace(good, d)) for a in arrays],
        "random bytes": lambda d: [scramble(a.replace(good, d)) for a in arrays],
        "truncated manifest": lambda d: truncate(os.path.join(d, "params", "manifest.ocdbt")),
        "missing params/": lambda d: shutil.rmtree(os.path.join(d, "params")),
    }
    for name, damage in damages.items():
        d = str(tmp_path / name.replace(" ", "-").replace("/", ""))
        shutil.copytree(good, d)
        damage(d)
        before = sorted((f, os.path.getsize(os.path.join(r, f))) for r, _, fs in os.walk(d) for f in fs)
        rc = cli.main(["export", "--ckpt", d, "--out", str(tmp_path / "x")])
        err = capsys.readouterr().err
        assert rc == 2, (name, err)
        assert err.startswith("cogvla export: ") and len(err.strip().splitlines()) == 1 and "Traceback" not in err, (name, err)
        assert os.path.basename(d) in err, (name, err)
        assert not (tmp_path / "x").exists(), name
        assert sorted((f, os.path.getsize(os.path.join(r, f))) for r, _, fs in os.walk(d) for f in fs) == before, name


def test_unretrieved_reads_of_a_failed_restore_are_dropped(tmp_path, caplog):
    """A failed restore can leave tensorstore's reads of other arrays as futures whose exceptions
    nobody retrieves; asyncio logs each ("Future exception was never retrieved", 60 lines) when it is
    collected, after the one-line error (CI stop 47). Those that name the damaged checkpoint are
    dropped; one that names any other path is still reported."""
    import asyncio
    import gc
    import logging

    damaged = str(tmp_path / "damaged")
    os.makedirs(damaged)
    with pytest.raises(ck.CheckpointError, match="cannot be restored"):
        ck.restore_tree(damaged)

    def unretrieved(path):
        loop = asyncio.new_event_loop()
        f = loop.create_future()
        f.set_exception(ValueError(f'DATA_LOSS: Error reading "a/.zarray" in OCDBT database at local file "{path}/"'))
        del f
        gc.collect()
        loop.close()

    with caplog.at_level(logging.ERROR, logger="asyncio"):
        unretrieved(damaged)
        assert not [r for r in caplog.records if r.name == "asyncio"], caplog.text
        unretrieved(str(tmp_path / "elsewhere"))
        unretrieved(damaged + "-sibling")
    reported = [r for r in caplog.records if r.name == "asyncio"]
    assert len(reported) == 2, caplog.text
    assert all("Future exception was never retrieved" in r.getMessage() for r in reported), caplog.text


def test_plot_train(lora_run, tmp_path):
    _, out, _ = lora_run
    png = str(tmp_path / "loss.png")
    assert cli.main(["plot-train", out, "--out", png]) == 0
    assert open(png, "rb").read(8) == b"\x89PNG\r\n\x1a\n"
    assert cli.main(["plot-train", str(tmp_path)]) == 2


def test_data_model_mismatch_and_bad_checkpoints(tmp_path, capsys):
    with pytest.raises(DataError, match="action.dim=14"):
        trainer.train(tc.get("tiny-aloha"), synthetic_episodes("synthetic", 1, 12, 28), str(tmp_path / "aloha"),
                      progress=False, log=lambda m: None)
    with pytest.raises(ck.CheckpointError, match="no such directory"):
        ck.load(str(tmp_path / "missing"))
    with pytest.raises(ck.CheckpointError, match="neither"):
        ck.load(str(tmp_path))
    assert cli.main(["train", "--config", "tiny", "--out", str(tmp_path / "x")]) == 2
    assert "exactly one of --data" in capsys.readouterr().err


# ----------------------------------------------------------------------------- background checks

def _check(name):
    r = background_result("train")
    if r is None:
        pytest.skip("the train background check was not started (COGVLA_SKIP_SIM_ROLLOUTS is set)")
    part = r[name]
    assert "error" not in part, part.get("traceback", part.get("error"))
    return part


@pytest.mark.background
def test_sharded_step_matches_one_device():
    r = _check("sharded")
    assert set(r["meshes"]) == {"8x1", "4x2", "1x8"}
    for name, m in r["meshes"].items():
        assert abs(m["loss"] - r["reference_loss"]) <= 1e-5 * abs(r["reference_loss"]), name
        assert m["max_abs_param_diff"] <= 1e-5, (name, m)         # fp32 rounding after a 1e-3 step
        assert m["update_size"] > 1e-4, name                  # the step did move the parameters
    assert r["meshes"]["8x1"]["sharded_leaves"] == 0
    assert r["meshes"]["1x8"]["sharded_leaves"] > 0 and r["meshes"]["4x2"]["sharded_leaves"] > 0
    assert "must be divisible by the data x fsdp devices" in r["batch_error"]


@pytest.mark.background
def test_tiny_overfits_eight_samples():
    r = _check("overfit")
    # the mean of the last 20 steps: one step's loss on 8 samples swings by +-40% this late
    assert r["tail_mean"] * 4 <= r["first"], r["curve"]


@pytest.mark.background
def test_resume_after_sigkill_matches_uninterrupted():
    r = _check("resume")
    assert r["victim_alive_at_kill"], "the run finished before it could be killed"
    assert r["resume_rc"] == 0, r["resume_stderr"]
    start = max(r["killed_checkpoints"])                    # what --resume restored
    assert 4 <= start < 100
    before, after = r["killed_losses"], r["resumed_losses"]
    overlap = [s for s in map(int, before) if s > start]   # steps the killed run computed past its checkpoint
    assert len(overlap) >= 1, (start, sorted(map(int, before)))
    for s in overlap:
        assert after[str(s)] == pytest.approx(before[str(s)], rel=1e-6, abs=1e-7), s
    assert sorted(map(int, after)) == list(range(1, 11)) and r["resumed_checkpoints"][-1] == 10
    # SIGINT (as `timeout -s INT` sends): the step it reached is checkpointed although it is no
    # multiple of ckpt_every (1000 here), rc 130, and resuming gives the uninterrupted run's losses
    assert r["stopped_alive_at_signal"], "the run finished before it could be stopped"
    assert r["stopped_rc"] == 130
    (stopped,) = r["stopped_checkpoints"]
    assert 3 <= stopped < 100 and stopped >= r["stopped_last_logged"]
    assert r["stopped_resume_rc"] == 0, r["stopped_resume_stderr"]
    got = r["stopped_resumed_losses"]
    assert sorted(map(int, got)) == list(range(1, 11))
    for s in range(1, 11):
        assert got[str(s)] == pytest.approx(after[str(s)], rel=1e-6, abs=1e-7), s


def test_checkpoint_policy_preprocesses_like_the_loader(lora_run, tiny):
    """Inference from the run directory alone: the policy's observation equals the training
    loader's batch for the same steps, and its actions come back in the environment's convention."""
    from cogvla_jax.tokenizer import ByteTokenizer
    from eval.policy import CheckpointPolicy, PolicyError
    from train.data.loader import Loader, LoaderConfig

    _, out, _ = lora_run
    cfg = tiny[0]
    src = synthetic_episodes("synthetic", 3, 12, 56)            # the run's training data
    idx = np.array([0, 17])
    batch = Loader(src, LoaderConfig.for_model(cfg, 2, augment=False, shuffle=False), ByteTokenizer()).make_batch(
        np.zeros(2, np.int64), idx, 0)
    frames = np.stack([np.asarray(src.images[c].take(idx)) for c in ("image", "wrist_image")], 1)
    instructions = [src.instruction[e] for e in src.episode_of_step()[idx]]
    pol = CheckpointPolicy.from_dir(out)
    obs = pol.observation(frames, src.state[idx], [s.upper() for s in instructions])   # lowercased like training
    np.testing.assert_array_equal(np.asarray(obs.images), np.asarray(batch.observation.images))
    np.testing.assert_array_equal(np.asarray(obs.prompt_tokens), np.asarray(batch.observation.prompt_tokens))
    np.testing.assert_allclose(np.asarray(obs.proprio), np.asarray(batch.observation.proprio), atol=1e-6)
    chunk = np.asarray(pol(frames, src.state[idx], instructions))
    assert chunk.shape == (2, cfg.action.chunk, 7) and set(np.unique(chunk[..., 6])) <= {-1.0, 1.0}
    with pytest.raises(PolicyError, match="state must be"):
        pol(frames, src.state[idx][:, :7], instructions)


# ----------------------------------------------------------------------------- the weights' moving average

EMA_RUN = {"hidden": "32", "depth": "1", "train.batch_size": "16", "train.tensorboard": "false",
           "train.optim.warmup_steps": "2", "train.ema_decay": "0.6", "train.ckpt_every": "1", "train.keep": "10"}


def test_moving_average_follows_its_formula_resumes_and_exports(tmp_path, capsys):
    """train.ema_decay: every checkpoint keeps the average beside the weights, equal to
    ema_t = r_t ema_(t-1) + (1 - r_t) w_t from the initial weights, r_t = min(decay, (1+t)/(10+t));
    a resumed run continues it exactly; eval/export take it by default and say so; a checkpoint
    without one refuses --weights ema."""
    from cogvla_jax import models
    from conftest import state_store
    from eval.policy import CheckpointPolicy

    src = state_store(4, 16)
    full, part = str(tmp_path / "full"), str(tmp_path / "part")
    trainer.train(tc.get("state-mlp", {**EMA_RUN, "train.steps": "6"}), src, full, progress=False, log=lambda m: None)
    run = tc.get("state-mlp", {**EMA_RUN, "train.steps": "6"})
    ema = _flat(models.init_params(run.model, jax.random.PRNGKey(run.train.seed)))
    for t in range(6):                              # t: optimizer steps taken before this one
        w = _flat(ck.restore_tree(os.path.join(full, "checkpoints", str(t + 1), "params"))["params"])
        r = min(0.6, (1 + t) / (10 + t))
        ema = {k: r * ema[k] + (1 - r) * w[k] for k in w}
        saved = _flat(ck.restore_tree(os.path.join(full, "checkpoints", str(t + 1), "ema"))["params"])
        assert saved.keys() == ema.keys()
        for k in ema:
            np.testing.assert_allclose(saved[k], ema[k], rtol=1e-5, atol=1e-6, err_msg=(t, k))
    assert max(float(np.abs(ema[k] - w[k]).max()) for k in w) > 1e-4       # the average is not the weights
    # stopped at step 3, resumed to 6: the same average as the run that was never stopped
    trainer.train(tc.get("state-mlp", {**EMA_RUN, "train.steps": "3"}), src, part, progress=False, log=lambda m: None)
    trainer.train(tc.get("state-mlp", {**EMA_RUN, "train.steps": "6"}), src, part, resume=True, progress=False,
                  log=lambda m: None)
    a, b = ck.load(full), ck.load(part)
    assert a.weights == b.weights == "ema" and a.step == b.step == 6
    for k, v in _flat(a.params).items():
        np.testing.assert_allclose(_flat(b.params)[k], v, rtol=1e-5, atol=1e-6, err_msg=k)
    raw = ck.load(full, weights="raw")
    assert raw.weights == "raw" and "moving average" not in CheckpointPolicy(raw).name
    assert "moving average" in CheckpointPolicy(a).name and CheckpointPolicy(a).describe()["weights"] == "ema"
    for k, v in _flat(raw.params).items():
        np.testing.assert_array_equal(v, w[k], err_msg=k)
    # export: the average by default, the raw weights on request, and checkpoint.json says which
    for which in ("auto", "raw"):
        out = str(tmp_path / f"export-{which}")
        assert cli.main(["export", "--ckpt", full, "--weights", which, "--out", out]) == 0
        ex = ck.load(out)
        want = a if which == "auto" else raw
        assert ex.weights == want.weights == json.load(open(os.path.join(out, "checkpoint.json")))["weights"]
        for k, v in _flat(want.params).items():
            np.testing.assert_array_equal(_flat(ex.params)[k], v, err_msg=k)
    with pytest.raises(ck.CheckpointError, match="holds one set of weights, the raw weights"):
        ck.load(str(tmp_path / "export-raw"), weights="ema")
    plain = str(tmp_path / "plain")
    trainer.train(tc.get("state-mlp", {**EMA_RUN, "train.steps": "1", "train.ema_decay": "0"}), src, plain,
                  progress=False, log=lambda m: None)
    assert ck.load(plain).weights == "raw" and not os.path.exists(os.path.join(plain, "checkpoints", "1", "ema"))
    with pytest.raises(ck.CheckpointError, match="kept no moving average at step 1"):
        ck.load(plain, weights="ema")
    capsys.readouterr()
    assert cli.main(["eval", "--policy", "expert", "--weights", "ema", "--suites", "spatial", "--out",
                     str(tmp_path / "ev")]) == 2
    assert "--weights: expected auto unless the policy is a checkpoint" in capsys.readouterr().err
    with pytest.raises(ConfigError, match=r"train.ema_decay. must be a number in \[0, 1\)"):
        tc.get("state-mlp", {"train.ema_decay": "1"})


def test_offline_demo_loss_is_the_training_loss_per_chunk_start(lora_run):
    """eval.offline.demo_loss: the mean over every chunk start the trainer samples equals the
    training loss function on those samples, and per-task means weight by steps."""
    from cogvla_jax.tokenizer import load_tokenizer
    from eval.offline import OfflineError, demo_loss, parse_states
    from train.data.loader import Loader, LoaderConfig
    from train.step import make_loss

    run, out, _ = lora_run
    ld = ck.load(out)
    store = synthetic_episodes("synthetic", 3, 12, 56)
    task_of_episode = np.array([0, 1, 1])
    r = demo_loss(ld, store, task_of_episode, batch_size=4)
    loader = Loader(store, LoaderConfig.for_model(ld.config, 4, augment=False, shuffle=False), load_tokenizer("byte"),
                    statistics=ld.statistics)
    starts = np.asarray(loader.starts[0])
    assert r["steps"] == len(starts) and r["episodes"] == 3
    b = loader.make_batch(np.zeros(len(starts), np.int64), starts, 0)
    loss, _ = make_loss(ld.config, 1.0)({"params": ld.params}, {}, b.observation, b.actions.values)
    assert r["l1"] == pytest.approx(float(loss), rel=2e-4)
    ep = store.episode_of_step()[starts]
    n1 = int((ep > 0).sum())
    assert r["tasks"][1]["steps"] == n1 and r["tasks"][0]["steps"] == len(starts) - n1
    assert (r["tasks"][0]["l1"] * (len(starts) - n1) + r["tasks"][1]["l1"] * n1) / len(starts) == pytest.approx(r["l1"], rel=1e-5)
    assert parse_states("50:60", 100) == (50, 60)
    for bad in ("5", "a:b", "60:50", "0:101"):
        with pytest.raises(OfflineError, match="--states"):
            parse_states(bad, 100)


# ----------------------------------------------------------------------------- train.time_budget_s

def test_schedule_with_a_traced_end_is_optaxs_warmup_cosine():
    """optim.schedule is optax's join of a linear warm-up and a cosine decay, value for value, with
    the end an int (fixed when compiled) or a traced int32 (a time-budgeted run's horizon)."""
    import jax.numpy as jnp
    import optax

    from train.config import OptimConfig
    from train.optim import schedule

    def optax_schedule(o, total):
        decay = o.decay_steps or total
        warm = min(o.warmup_steps, decay)
        cos = optax.cosine_decay_schedule(o.lr, max(decay - warm, 1), alpha=o.end_lr / o.lr)
        return cos if warm == 0 else optax.join_schedules(
            [optax.linear_schedule(o.lr / warm, o.lr, max(warm - 1, 1)), cos], [warm])

    for warm, total, decay in ((500, 8100, None), (0, 100, None), (1, 10, None), (2000, 1500, None), (50, 300, 200)):
        o = OptimConfig(lr=5e-4, warmup_steps=warm, decay_steps=decay)
        counts = jnp.arange(0, total + 20, max(1, total // 97))
        want = np.asarray(jax.vmap(optax_schedule(o, total))(counts))
        traced = jax.jit(lambda c, h: jax.vmap(schedule(o, h))(c))(counts, jnp.int32(total))
        # XLA folds a compiled-in end differently from a traced one: equal to float32 rounding of lr
        for got in (jax.vmap(schedule(o, total))(counts), traced):
            np.testing.assert_allclose(np.asarray(got), want, rtol=1e-6, atol=1e-7 * o.lr, err_msg=(warm, total))
    with pytest.raises(ConfigError, match="train.optim.decay_steps' must be None with train.time_budget_s"):
        tc.get("state-mlp", {"train.time_budget_s": "60", "train.optim.decay_steps": "100"})
    with pytest.raises(ConfigError, match="train.time_budget_s' must be None or a positive number"):
        tc.get("state-mlp", {"train.time_budget_s": "-1"})


class _Clock:
    """A clock for trainer._TimeBudget that moves ``tick`` seconds each time it is read (the budget
    reads it once per step, and once at each measurement)."""

    def __init__(self, tick):
        self.t, self.tick = 0.0, tick

    def __call__(self):
        self.t += self.tick
        return self.t


BUDGET_RUN = {"hidden": "32", "depth": "1", "train.batch_size": "16", "train.tensorboard": "false",
              "train.optim.warmup_steps": "60", "train.steps": "400", "train.ckpt_every": "1000", "train.keep": "2",
              "train.time_budget_s": "20"}


def test_a_time_budget_ends_the_schedule_where_the_time_is_up(tmp_path, monkeypatch):
    """train.time_budget_s: the step is timed early in the warm-up and the run's last step, where the
    cosine ends, set to what fits; the run is then the one told that many steps from its start; a
    slower pace shortens it at a checkpoint; a resumed run keeps the end its run.json records."""
    from conftest import state_store

    src = state_store(4, 16)
    quiet = dict(progress=False, log=lambda m: None)
    B = trainer._TimeBudget
    monkeypatch.setattr(B, "clock", _Clock(0.1))
    a = str(tmp_path / "a")
    logs = []
    got = trainer.train(tc.get("state-mlp", BUDGET_RUN), src, a, progress=False, log=logs.append)
    sched = json.load(open(os.path.join(a, "run.json")))["schedule"]
    # decided at step 43 (3 + 40 timed steps), the clock read once per step and once at each end of
    # the timing: 41 reads (4.1 s) over 40 steps, 4.4 s since the budget began; 0.97 * (20 - 4.4 -
    # 10 s reserved) / 0.1025 s -> 52 steps more
    h, H = B.MEASURE_FROM + B.MEASURE_STEPS, 95
    assert sched["decided_at_step"] == h and sched["horizon"] == H and sched["revisions"] == []
    assert abs(sched["step_time_s"] - 0.1025) < 1e-9 and got["steps"] == H == got["checkpoints"][-1]
    assert any(f"the schedule ends at step {H} (train.steps 400)" in m for m in logs), logs
    rows = [json.loads(line) for line in open(os.path.join(a, "metrics.jsonl"))]
    # the same run, told its length: the same, step for step (to float32 rounding of the rates)
    b = str(tmp_path / "b")
    trainer.train(tc.get("state-mlp", {**BUDGET_RUN, "train.time_budget_s": "none", "train.steps": str(H)}), src, b,
                  **quiet)
    fixed = [json.loads(line) for line in open(os.path.join(b, "metrics.jsonl"))]
    for key in ("loss", "lr"):
        np.testing.assert_allclose([r[key] for r in rows], [r[key] for r in fixed], rtol=1e-5, atol=1e-12, err_msg=key)
    assert rows[-1]["lr"] < 0.01 * rows[h]["lr"]        # the last step ran at the end of the cosine
    # the pace halves after the decision: the first checkpoint after it shortens the schedule, and
    # the run ends within its budget
    clock = _Clock(0.1)
    monkeypatch.setattr(B, "clock", clock)
    slow = trainer._TimeBudget.after

    def after(self, step_no, metrics, checkpoint_step):
        if step_no > h:
            clock.tick = 0.2
        return slow(self, step_no, metrics, checkpoint_step)

    monkeypatch.setattr(B, "after", after)
    monkeypatch.setattr(B, "CKPT_COST_S", 0.0)          # (3 s would be 30 of these 0.1 s steps)
    c = str(tmp_path / "c")
    got = trainer.train(tc.get("state-mlp", {**BUDGET_RUN, "train.ckpt_every": "10", "train.time_budget_s": "40"}),
                        src, c, **quiet)
    sched = json.load(open(os.path.join(c, "run.json")))["schedule"]
    # decided at 43 for 0.1 s a step: 43 + 0.97 * (40 - 4.4 - 10) / 0.1025 = 285; the first checkpoint
    # 40 steps on (90) times 0.2 s a step since 43 and moves the end earlier, the later ones again
    assert sched["decided_at_step"] == h and sched["revisions"][0]["step"] == 90
    ends = [285] + [r["horizon"] for r in sched["revisions"]]
    assert ends == sorted(ends, reverse=True) and ends[1] < 200 and got["steps"] == sched["horizon"] == ends[-1]
    assert all(r["step"] % 10 == 0 and abs(r["step_time_s"] - 0.2) < 0.01 for r in sched["revisions"])
    assert got["interrupted_at"] in (None, got["checkpoints"][-1]) and clock.t <= 40
    monkeypatch.setattr(B, "after", slow)
    monkeypatch.undo()
    # stopped where the time is up (at step 70 here), resumed: the end is the recorded one and the
    # weights those of the run never stopped
    monkeypatch.setattr(B, "clock", _Clock(0.1))
    d = str(tmp_path / "d")
    stop_at = {"n": 0}

    in_time = B.out_of_time

    def out_of_time(self):                  # the clock is read as before
        stop_at["n"] += 1
        return in_time(self) or stop_at["n"] == 70
    monkeypatch.setattr(B, "out_of_time", out_of_time)
    got = trainer.train(tc.get("state-mlp", BUDGET_RUN), src, d, **quiet)
    assert got["interrupted_at"] == 70 and got["checkpoints"][-1] == 70 and got["stopped_by"] == trainer.TIME_BUDGET_STOP == "the time budget"
    monkeypatch.setattr(B, "clock", _Clock(0.01))          # a resume with time to spare does not lengthen it
    got = trainer.train(tc.get("state-mlp", BUDGET_RUN), src, d, resume=True, **quiet)
    assert got["steps"] == H and got["checkpoints"][-1] == H
    x, y = (_flat(ck.restore_tree(os.path.join(r, "checkpoints", str(H), "params"))) for r in (a, d))
    for k in x:
        np.testing.assert_array_equal(x[k], y[k], err_msg=k)


def test_a_time_budget_retimes_the_pace_within_the_warmup(tmp_path, monkeypatch):
    """The first 40 timed steps run slower than the rest (run 8: 118 ms against a median of 106):
    where the warm-up is long enough, a second timing REFINE_STEPS later sets the end anew, here
    later, and the run is still the one told that length from its start (no step ran at a rate
    that depended on the first end), and it ends within its budget."""
    from conftest import state_store

    B = trainer._TimeBudget
    clock = _Clock(0.15)
    monkeypatch.setattr(B, "clock", clock)
    first = B.after
    h = B.MEASURE_FROM + B.MEASURE_STEPS

    def after(self, step_no, metrics, checkpoint_step):
        if step_no > h:
            clock.tick = 0.1
        return first(self, step_no, metrics, checkpoint_step)

    monkeypatch.setattr(B, "after", after)
    over = {**BUDGET_RUN, "train.optim.warmup_steps": "300", "train.steps": "2000", "train.time_budget_s": "60"}
    a, logs = str(tmp_path / "a"), []
    got = trainer.train(tc.get("state-mlp", over), state_store(4, 16), a, progress=False, log=logs.append)
    sched = json.load(open(os.path.join(a, "run.json")))["schedule"]
    assert sched["decided_at_step"] == h and len(sched["revisions"]) == 1, sched
    rev = sched["revisions"][0]
    assert rev["step"] == h + B.REFINE_STEPS and rev["within_warmup"] and abs(rev["step_time_s"] - 0.1) < 1e-3
    assert got["steps"] == sched["horizon"] == rev["horizon"]
    assert any("still in the warm-up" in m for m in logs), logs
    assert clock.t <= 60 and got["interrupted_at"] is None
    first_end = [m for m in logs if m.startswith("time budget 60 s")][0]
    assert int(first_end.split("ends at step ")[1].split(" ")[0]) < rev["horizon"]      # lengthened
    rows = [json.loads(line) for line in open(os.path.join(a, "metrics.jsonl"))]
    monkeypatch.undo()
    b = str(tmp_path / "b")
    trainer.train(tc.get("state-mlp", {**over, "train.time_budget_s": "none", "train.steps": str(rev["horizon"])}),
                  state_store(4, 16), b, progress=False, log=lambda m: None)
    fixed = [json.loads(line) for line in open(os.path.join(b, "metrics.jsonl"))]
    np.testing.assert_allclose([r["lr"] for r in rows], [r["lr"] for r in fixed], rtol=1e-5, atol=1e-12)


def test_trace_steps_saves_a_trace_that_bench_profile_reads(tmp_path, capsys):
    """--trace-steps FIRST:N: the loop's steps FIRST+1..FIRST+N under jax.profiler, saved with the
    compiled step's HLO and an index that ``bench.profile --from`` summarizes; a window the run
    never reaches is said, not silently skipped."""
    from bench import profile as prof
    from conftest import state_store
    from train.cli import parse_trace_steps

    run = tc.get("state-mlp", {"hidden": "32", "depth": "1", "train.batch_size": "16", "train.tensorboard": "false",
                               "train.steps": "6", "train.ckpt_every": "100"})
    out, logs = str(tmp_path / "t"), []
    trainer.train(run, state_store(4, 16), out, progress=False, log=logs.append, trace=(2, 2))
    assert any("traced steps 3-4 into" in m for m in logs), logs
    assert sorted(os.listdir(os.path.join(out, "trace"))) == ["loop-2.hlo.txt.gz", "loop-2.trace.json.gz", "profile.json"]
    capsys.readouterr()
    assert prof.main(["--from", os.path.join(out, "trace")]) == 0
    assert "PjitFunction" in capsys.readouterr().out          # the runtime's events of the traced steps
    logs.clear()
    trainer.train(run, state_store(4, 16), str(tmp_path / "u"), progress=False, log=logs.append, trace=(10, 2))
    assert any("the run ended before step 11; no trace taken" in m for m in logs), logs
    assert parse_trace_steps("1000:5") == (1000, 5) and parse_trace_steps(None) is None
    for bad in ("1000", "a:5", "10:0", "-1:2"):
        with pytest.raises(ConfigError, match="--trace-steps must be FIRST:N"):
            parse_trace_steps(bad)
