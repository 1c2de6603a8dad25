"""``cogvla eval``: argument and checkpoint errors before anything compiles (here), and the closed-loop
runs of eval/selfcheck.py (in the background: the expert, the random policy, determinism under a
seed, a tiny checkpoint from the trainer) with their report files."""

from __future__ import annotations

import json
import os

import numpy as np
import pytest

from cli import main as cli
from eval.evaluate import EvalConfig, EvalError, preflight
from eval.report import PUBLISHED, markdown, wilson


# ----------------------------------------------------------------------------- no compilation

def test_wilson_interval():
    lo, hi = wilson(0, 10)
    assert lo == 0.0 and abs(hi - 0.2775) < 1e-3
    lo, hi = wilson(5, 10)
    assert abs(lo - 0.2366) < 1e-3 and abs(hi - 0.7634) < 1e-3
    lo, hi = wilson(50, 50)
    assert hi == 1.0 and abs(lo - 0.9287) < 1e-3


@pytest.fixture
def no_build(monkeypatch):
    """Fail loudly if an error path builds an environment or loads arrays (it must fail before)."""
    import envs.env
    import train.checkpoint

    def refuse(*a, **k):
        raise AssertionError("built or loaded before the argument checks")

    monkeypatch.setattr(envs.env, "make_env", refuse)
    monkeypatch.setattr(train.checkpoint, "load", refuse)


def _params_dir(tmp_path, config: str) -> str:
    """A parameter checkpoint directory with only its JSON (enough for the config checks)."""
    import configs
    from cogvla_jax.config import to_dict

    d = tmp_path / config
    d.mkdir()
    (d / "checkpoint.json").write_text(json.dumps({"format": "cogvla-params", "version": 1,
                                                   "model": to_dict(configs.get(config))}))
    return str(d)


@pytest.mark.parametrize("args,needle", [
    (["--policy", "expert", "--suites", "spatial,kitchen"], "--suites: expected names from"),
    (["--policy", "expert", "--episodes-per-task", "51"], "--episodes-per-task: expected 1..50"),
    (["--policy", "expert", "--replan", "2"], "--replan: expected 1..1"),
    (["--policy", "random", "--tasks", "0,12"], "--tasks expects indices in 0..9"),
    (["--policy", "random", "--nenv", "many"], "--nenv expects an int or 'auto'"),
    (["--policy", "expert", "--split", "train", "--episodes-per-task", "101"], "expected 1..100 (train initial states"),
    (["--ckpt", "/nonexistent/run"], "no such directory"),
])
def test_cli_errors_before_compiling(no_build, capsys, tmp_path, args, needle):
    assert cli(["eval", *args, "--out", str(tmp_path / "ev")]) == 2
    assert needle in capsys.readouterr().err


def test_checkpoint_with_other_action_space_is_refused(no_build, capsys, tmp_path):
    ckpt = _params_dir(tmp_path, "tiny-aloha")
    assert cli(["eval", "--ckpt", ckpt, "--suites", "spatial", "--out", str(tmp_path / "ev")]) == 2
    err = capsys.readouterr().err
    assert "predicts 14-D actions" in err and "action.dim=7" in err
    with pytest.raises(EvalError, match="takes 3 images"):
        preflight(EvalConfig(ckpt=_params_dir(tmp_path, "tiny-3img"), suites=("spatial",), out=str(tmp_path / "e")))
    with pytest.raises(EvalError, match="holds neither run.json"):
        preflight(EvalConfig(ckpt=str(tmp_path), out=str(tmp_path / "e")))


def test_existing_report_is_kept(no_build, tmp_path):
    out = tmp_path / "ev"
    out.mkdir()
    (out / "results.json").write_text("{}")
    with pytest.raises(EvalError, match="--overwrite"):
        preflight(EvalConfig(policy="expert", out=str(out)))
    assert preflight(EvalConfig(policy="expert", out=str(out), overwrite=True)) is None


# ----------------------------------------------------------------------------- closed loop (background)

def _files_parse(res: dict) -> None:
    from PIL import Image

    root = os.path.dirname(res["files"]["json"])
    with open(res["files"]["json"]) as f:
        on_disk = json.load(f)
    assert on_disk["success_rate"] == res["success_rate"] and on_disk["per_episode"] == res["per_episode"]
    md = open(res["files"]["md"]).read()
    assert "| Method | Spatial | Object | Goal | Long | Average |" in md and "(this run)" in md
    assert all(label in md for label in PUBLISHED)
    assert open(res["files"]["plot"], "rb").read(8) == b"\x89PNG\r\n\x1a\n"
    for v in res["videos"]:
        with Image.open(os.path.join(root, v)) as im:
            assert im.format == "GIF" and im.n_frames >= 2 and im.size[0] >= 2 * 128   # upscaled to >= 128 a camera
    assert not [n for n in os.listdir(root) if n.startswith(".tmp-")], "a temporary file was left behind"


pytestmark_bg = pytest.mark.background


@pytestmark_bg
def test_expert_policy_reaches_expert_success(eval_report):
    res = eval_report["suites"]["spatial"]["report"]
    assert res["policy"]["name"] == "expert" and res["episodes"] == 2
    assert res["success_rate"] == 1.0, res["per_episode"]
    assert res["suites"]["spatial"]["tasks"][0]["instruction"].startswith("pick up the black bowl")
    assert len(res["videos"]) == 2
    _files_parse(res)


@pytestmark_bg
@pytest.mark.parametrize("split, says", [("train", "a memorization check"), ("val", "for choosing among a run's")])
def test_other_splits_start_elsewhere_and_say_they_are_no_score(eval_report, split, says):
    """--split train / val: the expert's episodes from the training (or validation) stream's first
    initial state, not the held-out one (the final states differ), recorded in the protocol, and
    the report says it is no score."""
    res, held_out = eval_report[f"expert_{split}_split"], eval_report["suites"]["spatial"]["report"]
    assert res["protocol"]["split"] == split and held_out["protocol"]["split"] == "eval"
    assert res["success_rate"] == 1.0, res["per_episode"]
    a, b = ([e["final_state"] for e in r["per_episode"]] for r in (res, held_out))
    assert [e["init"] for e in res["per_episode"]] == [e["init"] for e in held_out["per_episode"]] == [0, 0]
    assert all(np.abs(np.subtract(x, y)).max() > 1e-3 for x, y in zip(a, b))
    with open(res["files"]["md"]) as f:
        text = f.read()
    assert "**Not a score.**" in text and says in text


def _shape_diff(a, b, path="") -> list[str]:
    """Where two reports' structures differ: keys and value types, lists compared by their first
    entry (their lengths follow the episodes, not the backend); a null matches a number (a mean
    over no successes is null)."""
    if isinstance(a, dict) and isinstance(b, dict):
        out = [f"{path}/{k}: only in one" for k in set(a) ^ set(b)]
        return out + [d for k in set(a) & set(b) for d in _shape_diff(a[k], b[k], f"{path}/{k}")]
    if isinstance(a, list) and isinstance(b, list):
        return _shape_diff(a[0], b[0], path + "[0]") if a and b else []
    kind = lambda x: "number" if isinstance(x, (int, float)) and not isinstance(x, bool) else type(x).__name__  # noqa: E731
    if a is None or b is None:
        return [] if kind(a if b is None else b) in ("number", "NoneType") else [f"{path}: {a!r} vs {b!r}"]
    return [] if kind(a) == kind(b) else [f"{path}: {kind(a)} vs {kind(b)}"]


@pytestmark_bg
@pytest.mark.parametrize("backend", ["warp", "jax"])
def test_expert_report_has_one_format_on_every_backend(eval_report, backend):
    """cogvla eval --policy expert under MJX-Warp and MJX-JAX writes the report C MuJoCo's run writes."""
    a, b = eval_report["suites"]["spatial"]["report"], eval_report[f"expert_{backend}"]
    assert a["physics"] == "mujoco" and b["physics"] == backend
    skip = ("check_wall_s", "videos", "files", "command")
    assert not _shape_diff({k: v for k, v in a.items() if k not in skip}, {k: v for k, v in b.items() if k not in skip})
    assert set(b["files"]) == set(a["files"]) and b["videos"] == []
    _files_parse(b)


@pytestmark_bg
def test_random_policy_gets_nothing(eval_report):
    res = eval_report["random"]
    assert res["success_rate"] == 0.0
    assert all(e["length"] == 220 for e in res["per_episode"]), "random episodes must run to the max steps"
    assert res["protocol"]["libero_max_steps"] and res["protocol"]["replan"] == 8
    assert res["wall_s"]["sim"] > 0 and res["wall_s"]["render"] == 0.0     # a blind policy renders no frames
    assert res["videos"] == []
    _files_parse(res)


@pytestmark_bg
def test_same_seed_same_results(eval_report):
    a, b, c = eval_report["random_again"], eval_report["random_again2"], eval_report["random_seed1"]
    assert a["per_episode"] == b["per_episode"] and a["suites"] == b["suites"]
    fa, fc = np.asarray([e["final_state"] for e in a["per_episode"]]), np.asarray([e["final_state"] for e in c["per_episode"]])
    assert np.abs(fa - fc).max() > 1e-3, "another seed gave the same trajectories"
    assert markdown(a).split("## Time")[0] == markdown(b).split("## Time")[0]


@pytestmark_bg
def test_trained_tiny_checkpoint_evaluates(eval_report):
    res = eval_report["checkpoint"]
    pol = res["policy"]
    assert pol["config"] == "tiny" and pol["step"] == 2 and pol["source"] == "run"
    assert res["resolution"] == 28 and res["episodes"] == 2
    assert res["wall_s"]["render"] > 0 and res["policy_latency"]["queries"] >= 3
    assert all(np.isfinite(e["final_state"]).all() for e in res["per_episode"])
    _files_parse(res)


@pytestmark_bg
def test_a_served_checkpoint_evaluates_like_the_checkpoint_itself(eval_report):
    """cogvla eval --server against the tiny checkpoint behind eval/serve.py's server: the same
    episodes as the in-process evaluation, and the remote policy named in the report."""
    a, b = eval_report["checkpoint"], eval_report["served"]
    assert b["policy"]["server"].startswith("ws://127.0.0.1:") and b["policy"]["chunk"] == a["policy"]["chunk"]
    assert b["policy"]["server_metadata"]["policy"]["config"] == "tiny"
    assert b["resolution"] == a["resolution"] and b["episodes"] == a["episodes"]
    assert [e["length"] for e in b["per_episode"]] == [e["length"] for e in a["per_episode"]]
    fa = np.asarray([e["final_state"] for e in a["per_episode"]])
    fb = np.asarray([e["final_state"] for e in b["per_episode"]])
    np.testing.assert_allclose(fb, fa, atol=1e-3)   # 6e-5 measured: the server batches and pads


@pytestmark_bg
def test_converted_oft_checkpoint_evaluates(eval_report):
    """A checkpoint that cogvla convert made from OFT's PyTorch layout (the parity check's) runs
    through cogvla eval like any other."""
    res = eval_report.get("converted")
    if res is None:
        pytest.skip("the parity check (tests/test_convert.py) was not selected, so there is no converted checkpoint")
    assert "error" not in res, res.get("error")
    pol = res["policy"]
    assert pol["config"] == "tiny-dense" and pol["source"] == "params"
    assert res["episodes"] == 2 and 0.0 <= res["success_rate"] <= 1.0
    assert res["policy_latency"]["queries"] >= 3
    assert all(np.isfinite(e["final_state"]).all() for e in res["per_episode"])
    _files_parse(res)


@pytestmark_bg
def test_grid_evaluates_finished_variants_then_skips_them(eval_report):
    g = eval_report["grid"]
    assert any("base (tiny), seed 0: evaluating" in m for m in g["logs"])
    assert any("done already" in m and "skipped" in m for m in g["logs"])
    row = g["first"]["rows"][0]
    assert row["variant"] == "base" and row["config"] == "tiny" and row["episodes"] == 2 and row["seeds"] == [0]
    assert row["flops_per_sample"] > 0 and 0 < row["mean_kept_fraction"] <= 1
    assert row["paper_spatial"] == 98.6 and row["seed_spread"] == 0.0
    assert g["again"]["rows"] == g["first"]["rows"] and g["cells"] == ["base-seed0.json"]
    assert {"grid.json", "grid.md", "grid.png", "base", "cells"} <= set(g["files"])
    assert "results.json" in g["eval_files"]


def test_grid_variant_names():
    from eval.grid import config_name

    assert config_name("tiny", "2x4") == "tiny-alloc2x4"
    assert config_name("openvla-7b", "no-tg") == "openvla-7b-untargeted-pruning"
    assert config_name("tiny", "no-catten") == "tiny-causal" and config_name("tiny", "base") == "tiny"
    assert config_name("tiny", "no-stage1") == "tiny-no-stage1"
    with pytest.raises(ValueError, match="unknown variant 'fast'"):
        config_name("tiny", "fast")
