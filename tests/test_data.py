"""Data: RLDS reading (OpenVLA's exact spec, built here from numpy), statistics, normalization,
chunking, mixtures, resumable order, errors; and the demos writer end to end (train/data/selfcheck.py
in a subprocess, started by conftest alongside the other tests)."""

from __future__ import annotations

import json
import os
import shutil

import numpy as np
import pytest

tf = pytest.importorskip("tensorflow", reason="the data tests need the 'data' extra (tensorflow-cpu, tensorflow-datasets)")
tfds = pytest.importorskip("tensorflow_datasets")

from cogvla_jax.tokenizer import ByteTokenizer, tokenize_instructions  # noqa: E402
from cogvla_jax.types import check_observation  # noqa: E402
from train.data import memory, rlds  # noqa: E402
from train.data import stats as stats_lib  # noqa: E402
from train.data.loader import Loader, LoaderConfig, open_mixture, parse_mixture  # noqa: E402
from train.data.spec import DataError  # noqa: E402
from train.data.transforms import chunk_starts, standardize  # noqa: E402

RES = 24
LENGTHS = (12, 9, 5)            # the last is shorter than a K=8 chunk
INSTR = ("Put both the alphabet soup and the tomato sauce in the basket", "turn on the stove", "open the drawer")


# ------------------------------------------------------------------ an OpenVLA-format dataset from numpy

def _openvla_features(state_dim=8, with_joint_state=True):
    """OpenVLA's LIBERO RLDS builder's features (modified_libero_rlds), written out here independently."""
    F = tfds.features
    obs = {"image": F.Image(shape=(RES, RES, 3), dtype=np.uint8, encoding_format="jpeg"),
           "wrist_image": F.Image(shape=(RES, RES, 3), dtype=np.uint8, encoding_format="jpeg"),
           "state": F.Tensor(shape=(state_dim,), dtype=np.float32)}
    if with_joint_state:
        obs["joint_state"] = F.Tensor(shape=(7,), dtype=np.float32)
    return F.FeaturesDict({
        "steps": F.Dataset({"observation": F.FeaturesDict(obs), "action": F.Tensor(shape=(7,), dtype=np.float32),
                            "discount": F.Scalar(dtype=np.float32), "reward": F.Scalar(dtype=np.float32),
                            "is_first": F.Scalar(dtype=np.bool_), "is_last": F.Scalar(dtype=np.bool_),
                            "is_terminal": F.Scalar(dtype=np.bool_), "language_instruction": F.Text()}),
        "episode_metadata": F.FeaturesDict({"file_path": F.Text()})})


def _raw_episodes(seed=0, state_dim=8):
    rng = np.random.default_rng(seed)
    eps = []
    for e, L in enumerate(LENGTHS):
        a = rng.uniform(-0.9, 0.9, (L, 7)).astype(np.float32)
        a[:, 2] = 0.25                                    # a constant dimension: min == max -> 0
        a[:, 6] = np.where(rng.random(L) < 0.5, -1.0, 1.0)
        yy, xx = np.mgrid[:RES, :RES]
        img = np.stack([xx * 8 + 20 * e, yy * 8, np.full_like(xx, 128)], -1).astype(np.uint8)   # smooth: JPEG-friendly
        eps.append({"action": a, "state": rng.normal(size=(L, state_dim)).astype(np.float32),
                    "joint_state": rng.normal(size=(L, 7)).astype(np.float32),
                    "image": np.repeat(img[None], L, 0), "wrist_image": np.repeat(255 - img[None], L, 0),
                    "instruction": INSTR[e], "file_path": f"/libero/demo_{e}.hdf5"})
    return eps


def _build(data_dir, dirname, builder_name, eps, features):
    class OpenVLALikeBuilder(tfds.core.GeneratorBasedBuilder, skip_registration=True):
        name = builder_name
        VERSION = tfds.core.Version("1.0.0")

        def _info(self):
            return tfds.core.DatasetInfo(builder=self, features=features)

        def _split_generators(self, dl_manager):
            return {"train": self._generate_examples()}

        def _generate_examples(self):
            for e, ep in enumerate(eps):
                L = len(ep["action"])
                obs_keys = [k for k in ("image", "wrist_image", "state", "joint_state")
                            if k in features["steps"].feature["observation"]]
                steps = [{"observation": {k: ep[k][i] for k in obs_keys}, "action": ep["action"][i],
                          "discount": 1.0, "reward": float(i == L - 1), "is_first": i == 0, "is_last": i == L - 1,
                          "is_terminal": i == L - 1, "language_instruction": ep["instruction"]} for i in range(L)]
                yield f"ep{e}", {"steps": steps, "episode_metadata": {"file_path": ep["file_path"]}}

    tmp = os.path.join(data_dir, ".build-" + dirname)
    OpenVLALikeBuilder(data_dir=tmp).download_and_prepare(download_config=tfds.download.DownloadConfig(try_download_gcs=False))
    os.rename(os.path.join(tmp, builder_name), os.path.join(data_dir, dirname))
    shutil.rmtree(tmp)
    return os.path.join(data_dir, dirname)


@pytest.fixture(scope="module")
def openvla_dir(tmp_path_factory):
    """data_dir/libero_10_no_noops/1.0.0/liber_o10-train.tfrecord-*, as OpenVLA's builder names it."""
    d = str(tmp_path_factory.mktemp("rlds"))
    _build(d, "libero_10_no_noops", "liber_o10", _raw_episodes(), _openvla_features())
    return d


def _reference(eps, K):
    """numpy reference of OpenVLA's transforms: standardized, BOUNDS_Q99-normalized chunks and proprio."""
    a = np.concatenate([e["action"] for e in eps]).copy()
    a[:, 6] = 1 - np.clip(a[:, 6], 0, 1)
    p = np.concatenate([e["state"] for e in eps])

    def norm(x, mask):
        q01, q99 = np.quantile(x, 0.01, axis=0), np.quantile(x, 0.99, axis=0)
        y = np.clip(2 * (x - q01) / (q99 - q01 + 1e-8) - 1, -1, 1)
        y = np.where(mask, y, x)
        return np.where(x.min(0) == x.max(0), 0.0, y)

    an = norm(a, np.array([True] * 6 + [False]))
    pn = norm(p, np.ones(8, bool))
    starts, f = [], 0
    for e in eps:
        starts += [f + t for t in range(len(e["action"]) - K + 1)]
        f += len(e["action"])
    return an, pn, starts


# ------------------------------------------------------------------ tests

def test_openvla_dataset_loads_by_directory_despite_its_builder_name(openvla_dir):
    shards = os.listdir(os.path.join(openvla_dir, "libero_10_no_noops", "1.0.0"))
    assert any(s.startswith("liber_o10-train.tfrecord") for s in shards)
    ep = rlds.open_dataset("libero_10_no_noops", data_dir=openvla_dir)
    assert ep.name == "libero_10_no_noops"                     # the statistics key OpenVLA uses
    raw = _raw_episodes()
    order = [ep.file_path.index(r["file_path"]) for r in raw]  # TFDS stores episodes in its own order
    assert sorted(order) == [0, 1, 2] and [int(ep.lengths[o]) for o in order] == list(LENGTHS)
    for r, o in zip(raw, order):
        s = int(ep.starts[o])
        np.testing.assert_array_equal(ep.action[s:s + len(r["action"])], r["action"])
        np.testing.assert_array_equal(ep.state[s:s + len(r["action"])], r["state"])
        img = ep.images["image"].take(np.arange(s, s + 2))
        assert np.abs(img.astype(int) - r["image"][:2]).mean() < 4          # JPEG
        assert ep.instruction[o] == r["instruction"]
    # the same dataset by its directory and by its version directory
    assert rlds.open_dataset(os.path.join(openvla_dir, "libero_10_no_noops", "1.0.0")).num_steps == sum(LENGTHS)


def test_data_inspect_reads_the_openvla_dataset(openvla_dir, capsys):
    import cli
    assert cli.main(["data", "inspect", "libero_10_no_noops", "--data-dir", openvla_dir, "--json"]) == 0
    r = json.loads(capsys.readouterr().out)
    assert (r["name"], r["builder"], r["episodes"], r["steps"]) == ("libero_10_no_noops", "liber_o10", 3, sum(LENGTHS))
    assert r["spec"]["steps/observation/image"] == {"shape": [RES, RES, 3], "dtype": "uint8", "feature": "Image"}
    assert r["statistics"]["libero_10_no_noops"]["num_transitions"] == sum(LENGTHS)
    assert cli.main(["data", "inspect", "nope", "--data-dir", openvla_dir]) == 2
    assert "dataset 'nope' not found" in capsys.readouterr().err


def test_data_inspect_names_a_damaged_dataset_info(openvla_dir, tmp_path, capsys):
    """A malformed dataset_info.json was a protobuf ParseError traceback (issue 26); the file the
    user had is left as it was."""
    import shutil

    import cli
    copy = tmp_path / "libero_10_no_noops"
    shutil.copytree(os.path.join(openvla_dir, "libero_10_no_noops"), copy)
    info = copy / "1.0.0" / "dataset_info.json"
    for damaged in ('{"name": "liber_o10", "splits": [', "", '{"name": 3}'):
        info.write_text(damaged)
        assert cli.main(["data", "inspect", str(copy)]) == 2, damaged
        err = capsys.readouterr().err
        assert err.startswith("cogvla data inspect: dataset ") and "dataset_info.json" in err, err
        assert len(err.strip().splitlines()) == 1 and "Traceback" not in err, err
        assert info.read_text() == damaged


def test_train_records_where_dataset_names_resolved(openvla_dir):
    """run.json's data description holds --data-dir, so a run named by dataset can be reproduced
    from its directory alone (issue 26)."""
    import argparse

    import configs
    from train.cli import train_sources
    args = argparse.Namespace(data="libero_10_no_noops", data_dir=openvla_dir, in_memory=None)
    _, info = train_sources(args, configs.get("tiny"))
    assert info["data_dir"] == os.path.abspath(openvla_dir)
    assert [d["name"] for d in info["data"]] == ["libero_10_no_noops"] and info["data"][0]["episodes"] == 3


def _loader(sources, K=8, B=4, **kw):
    cfg = LoaderConfig(batch_size=B, chunk=K, image_size=RES, max_prompt_tokens=128,
                       **{"augment": False, "shuffle": False, **kw})
    return Loader(sources, cfg, ByteTokenizer(), seed=0)


def _ordered_raw(ep):
    """The raw episodes in the order the dataset stores them."""
    raw = {r["file_path"]: r for r in _raw_episodes()}
    return [raw[fp] for fp in ep.file_path]


def test_normalized_actions_and_proprio_match_a_numpy_reference(openvla_dir):
    ep = rlds.open_dataset("libero_10_no_noops", data_dir=openvla_dir)
    K = 4
    an, pn, starts = _reference(_ordered_raw(ep), K)
    ld = _loader(ep, K=K, B=len(starts))
    b = next(ld)
    got_a, got_p = np.asarray(b.actions.values), np.asarray(b.observation.proprio)
    ref_a = np.stack([an[s:s + K] for s in starts])
    np.testing.assert_allclose(got_a, ref_a, atol=1e-6, rtol=0)
    np.testing.assert_allclose(got_p, pn[starts], atol=1e-6, rtol=0)
    assert (got_a[..., 2] == 0).all()                         # min == max maps to 0
    assert set(np.unique(got_a[..., 6])) <= {0.0, 1.0}        # the gripper is standardized, not normalized
    assert np.abs(got_a).max() <= 1 and np.abs(got_p).max() <= 1


def test_gripper_round_trip_to_the_environment_command():
    from train.data.transforms import gripper_to_env
    raw = np.array([-1.0, 1.0, -1.0, 1.0], np.float32)                  # env: -1 open, +1 close
    std, _ = standardize(np.pad(raw[:, None], ((0, 0), (6, 0))), np.zeros((4, 8), np.float32))
    np.testing.assert_array_equal(std[:, 6], [1, 0, 1, 0])              # 1 open, 0 closed
    np.testing.assert_array_equal(gripper_to_env(np.array([1.0, 0.0, 0.7, 0.2])), [-1, 1, -1, 1])


def test_chunks_stay_inside_their_trajectory():
    lengths = np.array([12, 9, 5, 8])
    st = chunk_starts(lengths, 8)
    first = np.concatenate([[0], np.cumsum(lengths)[:-1]])
    # OpenVLA: L - K + 1 starts per trajectory; the last K-1 are dropped; a 5-step one gives none
    assert st.tolist() == [*range(0, 5), *range(12, 14), 26]
    ep_of = np.repeat(np.arange(4), lengths)
    for s in st:
        assert ep_of[s] == ep_of[s + 7]
    assert chunk_starts(np.array([3]), 8).size == 0


def test_chunks_that_saw_a_dart_kick_are_dropped():
    """Kicks (DART noise on one step) at raw steps 3 and 11 of a 16-step episode whose step 6 was
    a dropped no-op: a chunk of K=4 kept steps is clean only where no kick falls in its first K-1
    raw steps (a kick at its last step changes only later labels)."""
    from train.data.transforms import clean_chunk_starts

    raw_kicks = np.zeros(16, bool)
    raw_kicks[[3, 11]] = True
    kept = np.array([i for i in range(16) if i != 6])                  # 15 kept steps
    kick_count = np.concatenate([[0], np.cumsum(raw_kicks)])[kept]
    st = clean_chunk_starts(chunk_starts(np.array([15]), 4), kick_count, 4)
    want = [p for p in range(15 - 4 + 1) if not raw_kicks[kept[p]:kept[p + 3]].any()]
    assert st.tolist() == want == [0, 4, 5, 6, 7, 11]
    assert clean_chunk_starts(chunk_starts(np.array([15]), 4), np.zeros(15, int), 4).tolist() == list(range(12))


def test_chunk_boundaries_through_the_loader():
    L = (10, 8)
    N = sum(L)
    act = np.zeros((N, 7), np.float32)
    act[:, 0] = np.arange(N)                                  # the flat step index, to read back
    act[:, 6] = -1
    img = np.zeros((N, RES, RES, 3), np.uint8)
    src = memory.from_arrays("steps", L, act, np.zeros((N, 8)), np.zeros((N, 7)), ["a", "b"], ["x", "y"], img, img)
    ld = _loader(src, K=8, B=4)
    q01, q99 = np.quantile(act[:, 0], [0.01, 0.99])
    seen = []
    for _ in range(2):
        a = np.asarray(next(ld).actions.values)[..., 0]
        idx = np.rint(((a + 1) / 2) * (q99 - q01 + 1e-8) + q01)   # unnormalize the step index
        seen += [tuple(r) for r in idx.astype(int)]
    starts = [0, 1, 2, 10]                                     # 10 - 8 + 1 = 3 starts, then 8 - 8 + 1 = 1
    assert seen[:4] == [tuple(range(s, s + 8)) for s in starts]
    assert seen[4:] == seen[:4]                                # the next epoch, in order (shuffle off)


def test_statistics_have_openvla_layout_and_round_trip(openvla_dir, tmp_path):
    ep = rlds.open_dataset("libero_10_no_noops", data_dir=openvla_dir)
    st = ep.statistics
    assert set(st) == {"action", "proprio", "num_transitions", "num_trajectories"}
    assert set(st["action"]) == {"mean", "std", "max", "min", "q01", "q99", "mask"}
    assert st["action"]["mask"] == [True] * 6 + [False] and len(st["proprio"]["q99"]) == 8
    assert (st["num_transitions"], st["num_trajectories"]) == (sum(LENGTHS), 3)
    # cached beside the data, and used on the next open
    cached = os.path.join(openvla_dir, "libero_10_no_noops", "1.0.0", "dataset_statistics.json")
    assert json.load(open(cached))["libero_10_no_noops"] == st
    p = str(tmp_path / "dataset_statistics.json")
    stats_lib.save(p, {"libero_10_no_noops": st})
    assert stats_lib.load(p) == {"libero_10_no_noops": st}
    # a loader given the file's statistics normalizes exactly as with its own
    b1 = next(_loader(ep))
    b2 = next(Loader(ep, _loader(ep).config, ByteTokenizer(), statistics=stats_lib.load(p)))
    np.testing.assert_array_equal(b1.actions.values, b2.actions.values)
    # the inverse (OpenVLA-OFT's) recovers the standardized actions inside [q01, q99]
    a_std, _ = standardize(ep.action, ep.state)
    arr = stats_lib.arrays(st, "action")
    y = stats_lib.normalize(a_std, arr["q01"], arr["q99"], arr["mask"], arr["min"], arr["max"])
    back = stats_lib.unnormalize(y, arr["q01"], arr["q99"], arr["mask"])
    inside = (a_std >= arr["q01"]) & (a_std <= arr["q99"]) & (arr["min"] != arr["max"])
    np.testing.assert_allclose(back[inside], a_std[inside], atol=1e-5)
    np.testing.assert_array_equal(back[:, 6], a_std[:, 6])


def test_statistics_file_with_wrong_keys_is_rejected(tmp_path, openvla_dir):
    ep = rlds.open_dataset("libero_10_no_noops", data_dir=openvla_dir)
    st = json.loads(json.dumps(ep.statistics))
    del st["action"]["q99"]
    p = tmp_path / "bad.json"
    p.write_text(json.dumps({"libero_10_no_noops": st}))
    with pytest.raises(DataError, match=r"bad.json.*'action' is missing key\(s\) \['q99'\]"):
        stats_lib.load(str(p))
    st = json.loads(json.dumps(ep.statistics))
    st["proprio"]["q01"] = st["proprio"]["q01"][:7]
    p.write_text(json.dumps({"libero_10_no_noops": st}))
    with pytest.raises(DataError, match="'proprio' entries must be lists of 8"):
        stats_lib.load(str(p))
    with pytest.raises(DataError, match=r"no entry for dataset\(s\) \['libero_10_no_noops'\]"):
        Loader(ep, _loader(ep).config, ByteTokenizer(), statistics={"libero_goal_no_noops": ep.statistics})


def test_batches_are_what_the_model_takes_and_instructions_are_lowercased(openvla_dir, tiny):
    cfg, params, apply = tiny
    ep = rlds.open_dataset("libero_10_no_noops", data_dir=openvla_dir)
    ld = Loader(ep, LoaderConfig.for_model(cfg, batch_size=2, augment=True), ByteTokenizer(), seed=3)
    b = next(ld)
    check_observation(b.observation, cfg)
    assert b.observation.images.shape == (2, cfg.num_images, cfg.image_size, cfg.image_size, 3)
    assert b.actions.values.shape == (2, cfg.action.chunk, cfg.action.dim)
    e = int(np.flatnonzero(ep.lengths == LENGTHS[0])[0])      # the long episode, with a capitalized instruction
    tok, _ = tokenize_instructions(ByteTokenizer(), [INSTR[0].lower()], cfg.llm.max_prompt_tokens)
    rows = [i for i in range(2) if ld._ep_of_step[0][ld.starts[0][ld._perm(0, 0)[i]]] == e]
    for i in rows:
        np.testing.assert_array_equal(np.asarray(b.observation.prompt_tokens[i]), tok[0])
    out = apply(params, b.observation)
    assert np.isfinite(np.asarray(out.values if hasattr(out, "values") else out)).all()


def test_order_is_deterministic_and_resumes_from_saved_state(openvla_dir, tmp_path):
    import orbax.checkpoint as ocp
    ep = rlds.open_dataset("libero_10_no_noops", data_dir=openvla_dir)
    kw = dict(shuffle=True, augment=True)
    a, b = _loader(ep, B=3, **kw), _loader(ep, B=3, **kw)
    for _ in range(2):
        x, y = next(a), next(b)
        np.testing.assert_array_equal(x.observation.images, y.observation.images)   # augmentation under a seed
        np.testing.assert_array_equal(x.actions.values, y.actions.values)
    ckpt = ocp.StandardCheckpointer()
    ckpt.save(str(tmp_path / "loader"), a.get_state())
    ckpt.wait_until_finished()
    want = [next(a) for _ in range(3)]
    c = _loader(ep, B=3, **kw)
    c.set_state(ckpt.restore(str(tmp_path / "loader")))
    for w in want:
        g = next(c)
        np.testing.assert_array_equal(g.observation.images, w.observation.images)
        np.testing.assert_array_equal(g.actions.values, w.actions.values)
    other = Loader(ep, a.config, ByteTokenizer(), seed=1)
    assert any(not np.array_equal(next(other).observation.images, w.observation.images) for w in want)
    with pytest.raises(DataError, match="another mixture"):
        _loader(ep, K=4, B=3, **kw).set_state(a.get_state())


def _rollout(lengths, seed=0):
    """An in-memory store as ``--in-memory`` builds one: episodes of these lengths, under one name."""
    rng = np.random.default_rng(seed)
    N = int(sum(lengths))
    img = rng.integers(0, 255, size=(N, RES, RES, 3), dtype=np.uint8)
    return memory.from_arrays("cogvla_spatial", lengths, rng.normal(size=(N, 7)), rng.normal(size=(N, 8)),
                              np.zeros((N, 7)), ["pick"] * len(lengths), [f"e{i}" for i in range(len(lengths))], img, img)


def test_resume_on_rerolled_in_memory_demonstrations():
    """On a GPU, --resume rolls the in-memory demonstrations out again, and Warp's physics can end an
    episode a step earlier than the first rollout did (an H100 run of 2026-12-23 stopped there): the
    run goes on from its step with a fresh order and says so; data on disk that changed stay an error."""
    from train.trainer import resume_loader

    first = _loader(_rollout([12, 14, 16]), K=4, B=3, shuffle=True)
    for _ in range(5):
        next(first)
    saved = first.get_state()
    same = _loader(_rollout([12, 14, 16]), K=4, B=3, shuffle=True)
    logs = []
    assert resume_loader(same, saved, {"in_memory": {"suite": "spatial"}}, 5, logs.append) is None and not logs
    np.testing.assert_array_equal(next(same).actions.values, next(first).actions.values)
    again = _loader(_rollout([12, 13, 16]), K=4, B=3, shuffle=True)
    note = resume_loader(again, saved, {"in_memory": {"suite": "spatial"}}, 5, logs.append)
    assert note == {"step": 5, "episodes": 3, "steps": 41}
    assert len(logs) == 1 and "rolled out again" in logs[0] and "from step 5" in logs[0], logs
    assert again.step == 5 and not again.cursor.any()
    assert np.isfinite(next(again).actions.values).all()
    with pytest.raises(DataError, match="another mixture"):
        resume_loader(_loader(_rollout([12, 13, 16]), K=4, B=3), saved, {"data": "/some/rlds"}, 5, logs.append)
    with pytest.raises(ValueError, match="other_data"):
        again.set_state(saved, other_data="ignore")


def test_mixture_weights_and_per_dataset_statistics(openvla_dir):
    ep = rlds.open_dataset("libero_10_no_noops", data_dir=openvla_dir)
    N = 40
    rng = np.random.default_rng(1)
    act = rng.uniform(-5, 5, (N, 7)).astype(np.float32)       # other ranges than the disk dataset
    img = np.zeros((N, 16, 16, 3), np.uint8)                   # other image size: resized per dataset
    mem = memory.from_arrays("wide", [20, 20], act, rng.normal(size=(N, 8)) * 3, np.zeros((N, 7)), ["x", "y"],
                             ["m0", "m1"], img, img)
    ld = _loader([(ep, 1.0), (mem, 3.0)], K=8, B=16)
    ids = []
    for _ in range(8):
        b = next(ld)
        ids += np.asarray(b.dataset_id).tolist()
        a = np.asarray(b.actions.values)
        assert b.observation.images.shape[2:4] == (RES, RES)
        assert np.abs(a).max() <= 1
    frac = np.mean(np.asarray(ids) == 1)
    assert 0.6 < frac < 0.9, frac                              # weight 3 of 4
    assert ld.names == ["libero_10_no_noops", "wide"]
    with pytest.raises(DataError, match=r"dataset 'nope' not found .*libero_10_no_noops"):
        open_mixture("nope:1.0", openvla_dir)
    assert parse_mixture("a:1,b:0.5,c") == [("a", 1.0), ("b", 0.5), ("c", 1.0)]
    with pytest.raises(DataError, match="weight"):
        _loader([(ep, 0.0)])


def test_corrupted_and_truncated_shards_are_named(openvla_dir, tmp_path):
    src = os.path.join(openvla_dir, "libero_10_no_noops")
    for mode in ("truncate", "flip"):
        d = str(tmp_path / mode / "libero_10_no_noops")
        shutil.copytree(src, d)
        shard = [f for f in os.listdir(os.path.join(d, "1.0.0")) if ".tfrecord" in f][0]
        path = os.path.join(d, "1.0.0", shard)
        data = bytearray(open(path, "rb").read())
        data = data[: len(data) // 2] if mode == "truncate" else data[:100] + bytes(b ^ 0xFF for b in data[100:140]) + data[140:]
        open(path, "wb").write(bytes(data))
        with pytest.raises(DataError, match=rf"shard .*{shard}.*(truncated or corrupted|holds)"):
            rlds.open_dataset(d)


def test_spec_errors_name_the_key(tmp_path):
    d = str(tmp_path)
    _build(d, "nojoint", "nojoint", _raw_episodes(), _openvla_features(with_joint_state=False))
    with pytest.raises(DataError, match="dataset 'nojoint'.*missing key 'steps/observation/joint_state'"):
        rlds.open_dataset(os.path.join(d, "nojoint"))
    _build(d, "badstate", "badstate", _raw_episodes(state_dim=7), _openvla_features(state_dim=7))
    with pytest.raises(DataError, match=r"'steps/observation/state' must be float32 \(8,\); got float32 \(7,\)"):
        rlds.open_dataset(os.path.join(d, "badstate"))
    with pytest.raises(DataError, match="no dataset_info.json"):
        rlds.open_dataset(d)
    short = memory.from_arrays("short", [3, 4], np.zeros((7, 7)), np.zeros((7, 8)), np.zeros((7, 7)), ["a", "b"],
                               ["p", "q"], np.zeros((7, 8, 8, 3), np.uint8), np.zeros((7, 8, 8, 3), np.uint8))
    with pytest.raises(DataError, match="no episode has 8 steps"):
        _loader(short)
    with pytest.raises(DataError, match=r"'action' has shape \(7, 6\)"):
        memory.from_arrays("bad", [3, 4], np.zeros((7, 6)), np.zeros((7, 8)), np.zeros((7, 7)), ["a", "b"],
                           ["p", "q"], np.zeros((7, 8, 8, 3), np.uint8), np.zeros((7, 8, 8, 3), np.uint8))
    with pytest.raises(DataError, match="empty dataset"):
        stats_lib.compute(np.zeros((0, 7)), np.zeros((0, 8)), 0)


NO_TF = """
import sys
sys.modules["tensorflow"] = None          # import tensorflow now raises ImportError
sys.modules["tensorflow_datasets"] = None
import numpy as np
from cogvla_jax.tokenizer import ByteTokenizer
from train.data import memory
from train.data.loader import Loader, LoaderConfig
N = 12
img = np.random.default_rng(0).integers(0, 255, (N, 16, 16, 3), dtype=np.uint8)
src = memory.from_arrays("m", [6, 6], np.random.default_rng(1).normal(size=(N, 7)), np.zeros((N, 8)),
                         np.zeros((N, 7)), ["a", "b"], ["x", "y"], img, img)
b = next(Loader(src, LoaderConfig(batch_size=2, chunk=4, image_size=16, max_prompt_tokens=64), ByteTokenizer()))
print("shapes", b.observation.images.shape, b.actions.values.shape)
"""


def test_every_task_instruction_fits_the_tiny_prompt_bucket():
    import configs
    from envs import tasks
    texts = [r["instruction"].lower() for r in tasks.task_table()]
    tok, mask = tokenize_instructions(ByteTokenizer(), texts, configs.get("tiny").llm.max_prompt_tokens)
    assert mask.any(1).all() and len(texts) == 40


def test_the_memory_source_and_loader_need_no_tensorflow():
    import subprocess
    import sys
    r = subprocess.run([sys.executable, "-c", NO_TF], capture_output=True, text=True, timeout=600,
                       env=dict(os.environ, JAX_PLATFORMS="cpu"),
                       cwd=os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
    assert r.returncode == 0, r.stderr[-3000:]
    assert "shapes (2, 2, 16, 16, 3) (2, 4, 7)" in r.stdout


# ------------------------------------------------------------------ the writer, end to end (subprocess)

@pytest.fixture(scope="module")
def demos_report():
    from conftest import background_result
    r = background_result("data")
    if r is None:
        pytest.skip("COGVLA_SKIP_SIM_ROLLOUTS is set: the demos check was not started")
    assert "error" not in r, r.get("traceback", r)
    return r


@pytest.mark.background
def test_demos_cli_writes_a_dataset_that_reads_back(demos_report):
    r = demos_report
    assert r["rc"] == 0 and r["rc_exists"] == 2 and r["rc_inspect"] == 0
    assert {"dataset_info.json", "features.json", "dataset_statistics.json", "summary.json"} <= set(r["files"])
    assert any(f.startswith("cogvla_spatial-train.tfrecord") for f in r["files"])
    assert r["leftovers"] == []                               # the temporary build directory is gone
    s = r["summary"]
    assert s["episodes_attempted"] == r["episodes"] and s["episodes_kept"] >= 1
    assert s["tasks"][0]["succeeded"] == s["episodes_kept"] and s["steps"] == sum(r["disk"]["lengths"])
    assert all(fp.startswith("cogvla/spatial/task00/train") for fp in r["disk"]["file_path"])
    assert r["summary"]["split"] == "train"
    assert "steps/observation/joint_state" in r["stdout"] and "action mask" in r["stdout"]


@pytest.mark.background
def test_demos_are_deterministic_and_memory_matches_disk(demos_report):
    r = demos_report
    assert r["deterministic"]
    assert sorted(r["memory"]["file_path"]) == sorted(r["disk"]["file_path"])
    ag = r["agreement"]
    assert ag["samples"] >= 8 and ag["tokens_equal"] and ag["mask_equal"]
    assert ag["actions"] <= 1e-6 and ag["proprio"] <= 1e-6
    assert ag["image_std"] > 5                                 # real frames, not blank
    assert ag["image_mean_abs"] < 8.0                          # JPEG is the only difference (4.2 at 32x32)
