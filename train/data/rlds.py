"""RLDS episodes as TFDS datasets (TFRecord): the writer for expert demonstrations, and a reader
for any dataset in OpenVLA's LIBERO feature spec (``spec.py``), ours or OpenVLA's, unchanged.

Layout: ``<dataset dir>/<version>/{dataset_info.json, features.json, <builder>-train.tfrecord-*}``.
The builder name inside may differ from the directory (OpenVLA's ``libero_10_no_noops`` holds
``liber_o10-train.tfrecord-*``): the reader loads by directory and names the dataset after it,
which is also the key of OpenVLA's statistics files.

The reader checks the feature spec, then reads shard by shard (so a corrupt or truncated file is
named) and keeps images JPEG-encoded in memory; ``episodes.JpegImages`` decodes the ones a batch
uses. Needs tensorflow and tensorflow-datasets (the ``data`` extra).
"""

from __future__ import annotations

import hashlib
import os
import re
import shutil
import sys
import time

import numpy as np

from cogvla_jax.errors import one_line
from train.data import stats as stats_lib
from train.data.episodes import Episodes, JpegImages
from train.data.spec import CAMERAS, EPISODE_SPEC, STEP_SPEC, VERSION, DataError, describe, shape_matches
from train.data.transforms import statistics

NAME_RE = re.compile(r"^[a-z][a-z0-9_]*$")


def _tf():
    try:
        if "tensorflow" not in sys.modules:
            # TensorFlow's C++ log lines (a warning and a 10-line source trace for every truncated
            # shard, oneDNN notes at import) would surround the one-line DataError of a damaged
            # dataset. JAX's import sets TF_CPP_MIN_LOG_LEVEL=1 (setdefault), so "1" is raised to 2
            # here; oneDNN only changes float kernels, which the data path (JPEG, parsing) does not run.
            if os.environ.get("TF_CPP_MIN_LOG_LEVEL", "1") == "1":
                os.environ["TF_CPP_MIN_LOG_LEVEL"] = "2"
            os.environ.setdefault("TF_ENABLE_ONEDNN_OPTS", "0")
        import tensorflow as tf
        import tensorflow_datasets as tfds
    except ImportError as e:
        raise DataError("reading or writing RLDS (TFDS) datasets needs tensorflow-cpu and tensorflow-datasets: "
                        "pip install -e '.[data]' (the in-memory source, train.data.memory, needs neither); "
                        f"import failed: {e}") from None
    tf.config.set_visible_devices([], "GPU")   # TensorFlow must not take the accelerator from JAX
    return tf, tfds


# ----------------------------------------------------------------------------------- writer

def _features(res: int):
    _, tfds = _tf()
    F = tfds.features
    img = lambda doc: F.Image(shape=(res, res, 3), dtype=np.uint8, encoding_format="jpeg", doc=doc)  # noqa: E731
    return F.FeaturesDict({
        "steps": F.Dataset({
            "observation": F.FeaturesDict({
                "image": img("Main camera (agentview) RGB, upright."),
                "wrist_image": img("Wrist camera RGB, upright."),
                "state": F.Tensor(shape=(8,), dtype=np.float32,
                                  doc="EEF position (3), EEF axis-angle (3), finger joints (2)."),
                "joint_state": F.Tensor(shape=(7,), dtype=np.float32, doc="Arm joint positions."),
            }),
            "action": F.Tensor(shape=(7,), dtype=np.float32,
                               doc="EEF delta position (3), delta axis-angle (3), gripper (-1 open, +1 close)."),
            "discount": F.Scalar(dtype=np.float32),
            "reward": F.Scalar(dtype=np.float32),
            "is_first": F.Scalar(dtype=np.bool_),
            "is_last": F.Scalar(dtype=np.bool_),
            "is_terminal": F.Scalar(dtype=np.bool_),
            "language_instruction": F.Text(),
        }),
        "episode_metadata": F.FeaturesDict({"file_path": F.Text()}),
    })


def episode_examples(demos):
    """(key, RLDS example) per episode of ``envs.demos.Demos``."""
    first = np.concatenate([[0], np.cumsum(demos.lengths)[:-1]])
    for e, (f, L) in enumerate(zip(first, demos.lengths)):
        steps = []
        for i in range(int(L)):
            t = int(f) + i
            last = i == L - 1
            steps.append({"observation": {"image": demos.frames[t, 0], "wrist_image": demos.frames[t, 1],
                                          "state": demos.state[t], "joint_state": demos.joint_state[t]},
                          "action": demos.action[t], "discount": 1.0, "reward": float(last),
                          "is_first": i == 0, "is_last": last, "is_terminal": last,
                          "language_instruction": demos.instruction[e]})
        yield f"t{int(demos.task_id[e]):02d}_i{int(demos.init_id[e]):02d}", \
            {"steps": steps, "episode_metadata": {"file_path": demos.file_path(e)}}


def write_demos(demos, out_dir: str, name: str | None = None, overwrite: bool = False) -> str:
    """Write ``demos`` as ``out_dir/1.0.0/`` (TFRecord shards, dataset_info.json, statistics,
    summary.json). Builds in a temporary directory beside ``out_dir`` and renames it into place."""
    _, tfds = _tf()
    out_dir = os.path.abspath(out_dir)
    name = name or f"cogvla_{demos.suite}"
    if not NAME_RE.match(name):
        raise DataError(f"dataset name {name!r}: expected lowercase letters, digits and '_' (a TFDS builder name)")
    if os.path.exists(out_dir) and not overwrite:
        raise DataError(f"output directory {out_dir} exists; pass --overwrite to replace it")
    if demos.num_episodes == 0:
        raise DataError(f"no successful expert episodes to write for suite {demos.suite!r} (an empty dataset)")
    if demos.frames is None:
        raise DataError("demos: these were collected with render=False and hold no frames; collect them with "
                        "render=True to write a dataset")
    res = int(demos.frames.shape[2])
    features = _features(res)
    examples = list(episode_examples(demos))

    builder_name = name

    class DemosBuilder(tfds.core.GeneratorBasedBuilder, skip_registration=True):
        name = builder_name
        VERSION = tfds.core.Version(VERSION)

        def _info(self):
            return tfds.core.DatasetInfo(builder=self, features=features,
                                         description=f"cogvla-jax scripted-expert demonstrations, suite {demos.suite}, "
                                                     f"OpenVLA LIBERO RLDS spec (no-ops removed).")

        def _split_generators(self, dl_manager):
            return {"train": iter(examples)}

        def _generate_examples(self):  # not used: _split_generators yields the examples
            raise NotImplementedError

    parent = os.path.dirname(out_dir)
    os.makedirs(parent, exist_ok=True)
    staging = os.path.join(parent, f".{os.path.basename(out_dir)}.tmp-{os.getpid()}-{time.time_ns()}")
    try:
        b = DemosBuilder(data_dir=staging)
        b.download_and_prepare(download_config=tfds.download.DownloadConfig(try_download_gcs=False))
        built = os.path.join(staging, name)
        vdir = os.path.join(built, VERSION)
        entry = statistics(demos.action, demos.state, demos.num_episodes)
        stats_lib.save(os.path.join(vdir, stats_lib.FILENAME), {os.path.basename(out_dir): entry})
        stats_lib.write_json_atomic(os.path.join(vdir, "summary.json"), demos.summary)
        if os.path.exists(out_dir):
            old = os.path.join(staging, "old")
            os.rename(out_dir, old)
        os.rename(built, out_dir)
    finally:
        shutil.rmtree(staging, ignore_errors=True)
    return os.path.join(out_dir, VERSION)


# ----------------------------------------------------------------------------------- reader

def resolve(path: str, data_dir: str | None = None) -> tuple[str, str]:
    """A dataset directory, a version directory or a name under ``data_dir`` -> (version dir, name)."""
    cand = path if os.path.isdir(path) or data_dir is None else os.path.join(data_dir, path)
    cand = os.path.abspath(cand)
    if os.path.isfile(cand):
        raise DataError(f"dataset {path!r}: {cand} is a file; expected a TFDS directory <name>/<version>/dataset_info.json")
    if not os.path.isdir(cand):
        where = f" in data_dir {data_dir}" if data_dir else ""
        known = list_datasets(data_dir) if data_dir and os.path.isdir(data_dir) else []
        raise DataError(f"dataset {path!r} not found{where}" + (f"; datasets there: {known}" if known else
                        "; expected a TFDS directory <name>/<version>/dataset_info.json"))
    if os.path.isfile(os.path.join(cand, "dataset_info.json")):
        return cand, os.path.basename(os.path.dirname(cand))
    versions = sorted((v for v in os.listdir(cand) if os.path.isfile(os.path.join(cand, v, "dataset_info.json"))),
                      key=lambda v: [int(x) if x.isdigit() else x for x in v.split(".")])
    if not versions:
        raise DataError(f"dataset directory {cand}: no dataset_info.json in it or in a version subdirectory "
                        f"(expected {cand}/1.0.0/dataset_info.json)")
    return os.path.join(cand, versions[-1]), os.path.basename(cand)


def list_datasets(data_dir: str) -> list[str]:
    out = []
    for n in sorted(os.listdir(data_dir)):
        try:
            resolve(os.path.join(data_dir, n))
            out.append(n)
        except DataError:
            pass
    return out


def _flat_features(features, prefix=""):
    """{'steps/observation/image': feature, ...} for a TFDS FeaturesDict (Dataset features descend)."""
    _, tfds = _tf()
    out = {}
    inner = getattr(features, "feature", None) if isinstance(features, tfds.features.Dataset) else None
    items = (inner if inner is not None else features)
    for k, f in items.items():
        key = f"{prefix}{k}"
        if isinstance(f, (tfds.features.FeaturesDict, tfds.features.Dataset)):
            out.update(_flat_features(f, key + "/"))
        else:
            out[key] = f
    return out


def check_spec(features, where: str) -> tuple[int, int, int]:
    """Raise DataError naming the key unless ``features`` has OpenVLA's LIBERO spec; -> image shape."""
    _, tfds = _tf()
    flat = _flat_features(features)
    want = {f"steps/{k}": v for k, v in STEP_SPEC.items()} | EPISODE_SPEC
    img_shape = None
    for key, (shape, dtype) in want.items():
        if key not in flat:
            raise DataError(f"{where}: missing key '{key}' (OpenVLA's LIBERO RLDS spec has {sorted(want)})")
        f = flat[key]
        if dtype is np.object_:
            if not isinstance(f, tfds.features.Text):
                raise DataError(f"{where}: key '{key}' must be text (tfds.features.Text); got {type(f).__name__}")
            continue
        got_shape = tuple(f.shape)
        if not shape_matches(got_shape, shape) or np.dtype(f.np_dtype) != np.dtype(dtype):
            raise DataError(f"{where}: key '{key}' must be {np.dtype(dtype).name} {describe(shape)}; "
                            f"got {np.dtype(f.np_dtype).name} {got_shape}")
        if key.endswith("image"):
            if img_shape is not None and got_shape != img_shape:
                raise DataError(f"{where}: 'image' and 'wrist_image' differ in shape: {img_shape} vs {got_shape}")
            img_shape = got_shape
    return img_shape


METADATA = ("dataset_info.json", "features.json")     # what tfds.builder_from_directory reads


def _builder(tfds, vdir: str, name: str):
    """The dataset's TFDS builder; a missing or damaged metadata file is one DataError naming it."""
    import json

    for f in METADATA:         # first as JSON, so that the error names the file that is damaged
        p = os.path.join(vdir, f)
        if not os.path.isfile(p):
            raise DataError(f"dataset {name!r}: {p} is missing (a TFDS dataset directory holds {' and '.join(METADATA)})")
        try:
            with open(p) as fh:
                obj = json.load(fh)
        except ValueError as e:       # JSONDecodeError, UnicodeDecodeError
            raise DataError(f"dataset {name!r}: {p} is not valid JSON ({one_line(e)})") from None
        if not isinstance(obj, dict):
            raise DataError(f"dataset {name!r}: {p} holds a JSON {type(obj).__name__}; expected an object")
    try:
        return tfds.builder_from_directory(vdir)
    except Exception as e:  # noqa: BLE001 - tfds raises many types (protobuf ParseError, KeyError, ...)
        raise DataError(f"dataset {name!r}: cannot read {vdir}/dataset_info.json or features.json: {one_line(e)}") from None


def open_dataset(path: str, data_dir: str | None = None, split: str = "train") -> Episodes:
    """Read every episode of one RLDS dataset into an ``Episodes`` store (images stay JPEG)."""
    tf, tfds = _tf()
    vdir, name = resolve(path, data_dir)
    info = _builder(tfds, vdir, name).info
    img_shape = check_spec(info.features, f"dataset {name!r} ({vdir}/features.json)")
    if split not in info.splits:
        raise DataError(f"dataset {name!r} ({vdir}): no split {split!r}; it has {list(info.splits)}")
    si = info.splits[split]
    skip = tfds.decode.SkipDecoding()
    decoders = {"steps": {"observation": {"image": skip, "wrist_image": skip}}}
    files = [os.path.join(vdir, os.path.basename(str(f))) for f in si.filepaths]
    lengths_expected = list(si.shard_lengths)
    cols = {k: [] for k in ("action", "state", "joint_state")}
    imgs = {k: [] for k in CAMERAS}
    lengths, instr, paths = [], [], []
    for shard, n_expected in zip(files, lengths_expected):
        if not os.path.isfile(shard):
            raise DataError(f"dataset {name!r}: shard {shard} is listed in dataset_info.json but missing")
        ds = tf.data.TFRecordDataset(shard).map(lambda x: info.features.deserialize_example(x, decoders=decoders))
        n = 0
        try:
            for ep in ds:
                steps = ep["steps"].batch(1 << 30).get_single_element()
                _append_episode(steps, ep, cols, imgs, lengths, instr, paths, name, shard)
                n += 1
        except (tf.errors.DataLossError, tf.errors.InvalidArgumentError) as e:
            raise DataError(f"dataset {name!r}: shard {shard} is truncated or corrupted (after {n} episodes): "
                            f"{one_line(e)}") from None
        if n != n_expected:
            raise DataError(f"dataset {name!r}: shard {shard} holds {n} episodes, but dataset_info.json says "
                            f"{n_expected} (a truncated shard?)")
    if not lengths or sum(lengths) == 0:
        raise DataError(f"dataset {name!r} ({vdir}): no episodes with steps (an empty dataset)")
    where = vdir
    ep = Episodes(name=name, lengths=np.asarray(lengths), action=np.concatenate(cols["action"]),
                  state=np.concatenate(cols["state"]), joint_state=np.concatenate(cols["joint_state"]),
                  instruction=instr, file_path=paths,
                  images={k: JpegImages(sum(imgs[k], []), img_shape, f"dataset {name!r} observation/{k}")
                          for k in CAMERAS}, where=where)
    ep.statistics = cached_statistics(ep, vdir)
    return ep


def _append_episode(steps, ep, cols, imgs, lengths, instr, paths, name, shard):
    L = int(steps["action"].shape[0])
    obs = steps["observation"]
    for k, src in (("action", steps["action"]), ("state", obs["state"]), ("joint_state", obs["joint_state"])):
        cols[k].append(src.numpy().astype(np.float32))
    for k in CAMERAS:
        imgs[k].append(list(obs[k].numpy()))
    texts = {t.decode() for t in steps["language_instruction"].numpy()} if L else {""}
    if len(texts) > 1:
        raise DataError(f"dataset {name!r}: an episode in {shard} changes its language_instruction mid-episode: "
                        f"{sorted(texts)}")
    instr.append(texts.pop())
    lengths.append(L)
    paths.append(ep["episode_metadata"]["file_path"].numpy().decode())


def cached_statistics(ep: Episodes, vdir: str) -> dict:
    """The dataset's statistics entry: read from ``dataset_statistics.json`` beside the data when it
    matches, else computed and cached there (or under ~/.cache/cogvla when the data is read-only)."""
    fp = os.path.join(vdir, stats_lib.FILENAME)
    key = hashlib.sha1(repr((vdir, ep.num_steps, ep.num_episodes)).encode()).hexdigest()[:12]
    cache = os.path.join(os.path.expanduser("~/.cache/cogvla/stats"), f"{ep.name}-{key}.json")
    for f in (fp, cache):
        if os.path.isfile(f):
            obj = stats_lib.load(f)
            if ep.name in obj:
                stats_lib.check_matches(obj[ep.name], ep.name, ep.num_steps, ep.num_episodes, f)
                return obj[ep.name]
    entry = ep.get_statistics()
    target = fp if os.access(vdir, os.W_OK) else cache
    stats_lib.save(target, {ep.name: entry})
    return entry


def inspect(path: str, data_dir: str | None = None) -> dict:
    """Spec, counts and statistics of an RLDS dataset (for ``cogvla data inspect``)."""
    tf, tfds = _tf()
    vdir, name = resolve(path, data_dir)
    builder = _builder(tfds, vdir, name)        # a damaged dataset_info.json: one DataError line, rc 2
    flat = _flat_features(builder.info.features)
    spec = {k: {"shape": list(f.shape), "dtype": "text" if isinstance(f, tfds.features.Text) else np.dtype(f.np_dtype).name,
                "feature": type(f).__name__} for k, f in flat.items()}
    ep = open_dataset(vdir)
    per_instr = {}
    for ins, L in zip(ep.instruction, ep.lengths):
        d = per_instr.setdefault(ins, {"episodes": 0, "steps": 0})
        d["episodes"] += 1
        d["steps"] += int(L)
    return {"name": name, "builder": builder.info.name, "version_dir": vdir,
            "shards": [os.path.basename(str(f)) for f in builder.info.splits["train"].filepaths],
            "spec": spec, "episodes": ep.num_episodes, "steps": ep.num_steps,
            "episode_length": {"min": int(ep.lengths.min()), "mean": float(ep.lengths.mean()),
                               "max": int(ep.lengths.max())},
            "instructions": per_instr, "statistics": {name: ep.statistics}}
