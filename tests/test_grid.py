"""``cogvla grid`` (eval/grid.py, issue 25): cells of a variant and a seed, each written to its own file
as it finishes; rows pooled over seeds with Wilson intervals, the seed spread and the paper's number;
the named preset; and, end to end on the CPU, a grid of two tiny variants interrupted after its first
cell and resumed without redoing it."""

from __future__ import annotations

import json
import os

import pytest


def _cell(v, seed, k, n=50, flops=1e9, device="cpu-test", config=None):
    return {"variant": v, "config": config or f"small-{v}", "seed": seed, "successes": k, "episodes": n,
            "flops_per_sample": flops, "device": device, "train_s": 100.0, "eval_s": 20.0,
            "latency_ms_p50": {"1": 2.0 + seed, "32": 10.0 + seed}}


def test_rows_pool_seeds_and_set_the_paper_beside_them():
    from eval import grid
    from eval.report import wilson

    cells = [_cell("base", 0, 45), _cell("base", 1, 40), _cell("no-stage1", 0, 10), _cell("no-stage1", 1, 30),
             _cell("8x1", 0, 47), _cell("8x1", 1, 49), _cell("no-agg", 0, 20)]
    rows = grid.pool(cells, ("base", "no-stage1", "8x1", "no-agg"))
    base, s1, a81, agg = rows
    assert (base["successes"], base["episodes"], base["seeds"]) == (85, 100, [0, 1])
    assert base["ci95"] == list(wilson(85, 100)) and base["per_seed"] == [0.9, 0.8]
    assert s1["seed_spread"] == pytest.approx(0.4) and s1["cell_s"] == [120.0, 120.0]
    assert s1["latency_ms_p50"] == {"1": 2.5, "32": 10.5} and agg["latency_ms_p50"] == {"1": 2.0, "32": 10.0}
    assert (base["paper_spatial"], s1["paper_spatial"], a81["paper_spatial"], agg["paper_spatial"]) == (98.6, 91.2, 92.0, None)
    ag = {a["variant"]: a for a in grid.agreement(rows)["rows"]}
    assert set(ag) == {"no-stage1", "8x1"}                       # no-agg: the paper has no number
    assert ag["no-stage1"]["same_sign"] and ag["no-stage1"]["intervals_apart"]        # 40% against 85%
    assert not ag["8x1"]["same_sign"] and ag["8x1"]["paper_delta"] == pytest.approx(-0.066)
    md = grid.markdown({"command": "cogvla grid", "base": "small", "steps": 10, "seeds": [0, 1], "device": "cpu-test",
                        "rows": rows, "agreement": grid.agreement(rows)})
    assert "| no-stage1 | small-no-stage1 | 1.000 G | b1: 2.50, b32: 10.50 |" in md and "| 98.6 |" in md and "20.0, 60.0 (40.0)" in md
    assert "- 8x1: paper -6.6 points, ours +11.0: disagrees in sign" in md
    two = grid.markdown({"command": "c", "base": "small", "steps": 10, "seeds": [0], "device": "several",
                         "devices": ["A", "B"], "rows": rows, "agreement": None})
    assert "The cells ran on 2 devices (A, B)" in two
    assert grid.agreement([r for r in rows if r["variant"] != "base"]) is None


def test_a_damaged_cell_file_is_named(tmp_path):
    from eval import grid

    p = tmp_path / "base-seed0.json"
    p.write_text("{")
    with pytest.raises(ValueError, match="base-seed0.json: unreadable"):
        grid.read_cell(str(p))
    p.write_text(json.dumps({"variant": "base", "seed": 0}))
    with pytest.raises(ValueError, match="field 'successes' is missing"):
        grid.read_cell(str(p))


def test_the_preset_fixes_its_grid_and_refuses_flags_that_change_it():
    import argparse

    from eval import cli as eval_cli
    from eval.grid import PRESETS, config_name
    from runtime.console import UsageError

    pg = argparse.ArgumentParser()
    eval_cli.add_grid(pg.add_subparsers())
    args = pg.parse_args(["grid", "--preset", "paper-small"])
    eval_cli.grid_preset(args)
    assert (args.base, args.seeds, args.steps, args.in_memory, args.episodes_per_task, args.resolution) == \
        ("small", (0, 1), 3500, "spatial", 50, 128)
    assert args.eval_episodes_per_task == 50 and args.eval_suites == "spatial"
    # every variant of the preset names a config, and every one the paper scores carries its number
    assert all(config_name("small", v) for v in PRESETS["paper-small"]["variants"])
    args = pg.parse_args(["grid", "--preset", "paper-small", "--seeds", "0,1", "--base", "small"])
    eval_cli.grid_preset(args)                                   # the same values: accepted
    for extra, needle in ((["--steps", "100"], "--steps 100: the preset paper-small fixes it at 3500"),
                          (["--eval-episodes-per-task", "5"], "--eval-episodes-per-task 5"),
                          (["--data", "x"], "--data: the preset paper-small trains on --in-memory spatial")):
        with pytest.raises(UsageError, match=needle):
            eval_cli.grid_preset(pg.parse_args(["grid", "--preset", "paper-small", *extra]))
    with pytest.raises(UsageError, match="--preset: expected one of paper-small"):
        eval_cli.grid_preset(pg.parse_args(["grid", "--preset", "nope"]))
    with pytest.raises(UsageError, match="--seeds: expected comma-separated ints"):
        eval_cli.grid_preset(pg.parse_args(["grid", "--seeds", "0,a"]))
    args = pg.parse_args(["grid", "--seed", "3"])
    eval_cli.grid_preset(args)
    assert args.seeds == (3,) and args.base == "tiny" and args.steps == 2000


@pytest.mark.slow
def test_a_two_variant_grid_resumes_after_its_first_cell(tmp_path, monkeypatch, capsys):
    """Two tiny variants, 2 steps each, one episode: the run is cut during the second cell's
    evaluation; the rerun skips the first cell by its file and evaluates the second without training
    it again (no demonstrations are rolled out), then writes the report."""
    from cli import main

    out = tmp_path / "grid"
    argv = ["grid", "--base", "tiny", "--variants", "base,no-gate", "--in-memory", "spatial", "--tasks", "0",
            "--episodes-per-task", "1", "--resolution", "28", "--steps", "2", "--batch-size", "2",
            "--set", "image_size=28", "--set", "train.tensorboard=false", "--eval-tasks", "0",
            "--eval-episodes-per-task", "1", "--eval-max-steps", "16", "--out", str(out), "--quiet"]
    import eval.evaluate as ev

    real, calls = ev.evaluate, []

    def cut(cfg, **kw):
        calls.append(cfg.out)
        if len(calls) == 2:
            raise KeyboardInterrupt("cut during the second cell")
        return real(cfg, **kw)

    monkeypatch.setattr(ev, "evaluate", cut)
    with pytest.raises(KeyboardInterrupt):
        main(argv)
    assert sorted(os.listdir(out / "cells")) == ["base-seed0.json"] and not (out / "grid.json").exists()
    monkeypatch.setattr(ev, "evaluate", real)

    def no_rollouts(*a, **k):
        raise AssertionError("the rerun rolled out demonstrations although both cells had trained")

    monkeypatch.setattr("eval.cli.train_sources", no_rollouts)
    capsys.readouterr()
    assert main(argv) == 0
    err = capsys.readouterr().err
    assert "base (tiny), seed 0: done already" in err and "no-gate (tiny-no-gate), seed 0: evaluating" in err
    assert "no-gate (tiny-no-gate), seed 0: training" not in err
    g = json.loads((out / "grid.json").read_text())
    assert [r["variant"] for r in g["rows"]] == ["base", "no-gate"] and all(r["episodes"] == 1 for r in g["rows"])
    assert sorted(os.listdir(out / "cells")) == ["base-seed0.json", "no-gate-seed0.json"]
    assert all(set(r["latency_ms_p50"]) == {"1", "32"} and min(r["latency_ms_p50"].values()) > 0 for r in g["rows"])
    assert (out / "grid.md").is_file() and (out / "grid.png").is_file() and g["agreement"]["rows"][0]["variant"] == "no-gate"
    # a cell file from another grid (other steps) is refused by name, not silently pooled
    cell = json.loads((out / "cells" / "base-seed0.json").read_text())
    (out / "cells" / "base-seed0.json").write_text(json.dumps({**cell, "steps": 3}))
    assert main(argv) == 2 and "base-seed0.json: it holds tiny trained 3 steps" in capsys.readouterr().err
