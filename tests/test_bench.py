"""bench/model.py runs end to end on tiny and writes the fields the performance issue asks for
(timings are not asserted: speed targets live in the benchmark's output, not in unit tests)."""

from __future__ import annotations

import json
import os

import jax
import jax.numpy as jnp
import pytest

from bench import model as bench_model


def test_model_benchmark_rows(tmp_path, capsys):
    out = tmp_path / "model.json"
    # no time budget: on a loaded machine the default 540 s once skipped the only row (issue 26);
    # the budget's own logic is test_budget_skips_what_would_start_late's, with deadlines already past
    assert bench_model.main(["--variants", "tiny", "--batches", "2", "--iters", "2", "--train-batch", "2",
                             "--train-iters", "1", "--budget-s", "1e9", "--out", str(out)]) == 0
    res = json.loads(out.read_text())
    rows = res["rows"]
    assert [(r["variant"], r["batch"]) for r in rows] == [("tiny", 2)]
    for r in rows:
        assert {"variant", "batch", "latency_ms_p50", "flops_per_chunk", "train_samples_per_s", "device"} <= set(r)
        assert r["latency_ms_p50"] > 0 and r["flops_per_chunk"] > 0 and r["train_samples_per_s"] > 0
        assert r["train_loss_finite"] and r["actions_per_s"] > 0 and r["program_memory_gb"] > 0
        assert r["train_mode"] == "lora" and r["train_devices"] == 1 and r["train_mesh"] == {"data": 1, "fsdp": 1}
    # per chunk: the batch's FLOPs / batch
    assert rows[0]["flops_per_chunk"] == rows[0]["xla_flops_per_call"] / 2
    assert "latency_ms_p50" in capsys.readouterr().out


def test_budget_skips_what_would_start_late(tmp_path):
    out = tmp_path / "model.json"
    assert bench_model.main(["--variants", "tiny", "--batches", "1", "--iters", "1", "--budget-s", "0",
                             "--out", str(out)]) == 0
    assert json.loads(out.read_text())["rows"] == [{"variant": "tiny", "skipped": "time budget", "device": bench_model._device_name()}]
    # a training-only variant started before its deadline and past it once its parameters are drawn:
    # the row says the step was skipped
    import time

    import configs

    row, = bench_model.variant_rows("tiny", configs.get("tiny"), [], 1, 2, 1, {}, {}, time.perf_counter(), print)
    assert row["train_skipped"] == "time budget" and "train_step_ms" not in row


def test_flop_count_fills_saved_rows_and_counts_alone(tmp_path, capsys):
    import configs
    from runtime.atomic import write_json

    per_call = bench_model.count_flops(configs.get("tiny"), 2)
    assert per_call > 0 and bench_model.count_flops(configs.get("tiny"), 1) == pytest.approx(per_call / 2, rel=1e-3)
    path = tmp_path / "saved.json"
    write_json(str(path), {"device": "x", "rows": [{"variant": "tiny", "batch": 2, "latency_ms_p50": 4.0},
                                                   {"variant": "tiny", "skipped": "time budget"}]})
    assert bench_model.main(["--fill-flops", str(path)]) == 0
    rows = json.loads(path.read_text())["rows"]
    assert rows[0]["flops_per_chunk"] == per_call / 2 and rows[0]["tflops_achieved"] == round(per_call / 4e-3 / 1e12, 2)
    assert "flops_per_chunk" not in rows[1]
    capsys.readouterr()
    assert bench_model.main(["--count-only", "--variants", "tiny,tiny-dense"]) == 0
    assert "tiny-dense:" in capsys.readouterr().out
    write_json(str(path), {"device": "x"})
    with pytest.raises(SystemExit):
        bench_model.main(["--fill-flops", str(path)])


def test_merge_joins_one_cards_runs_and_keeps_each_runs_provenance(tmp_path, capsys):
    from runtime.atomic import write_json

    a, b, out = tmp_path / "a.json", tmp_path / "b.json", tmp_path / "merged.json"
    write_json(str(a), {"device": "GPU X", "source_sha1": "s1", "overrides": {}, "rows": [
        {"variant": "tiny", "batch": 2, "latency_ms_p50": 4.0}, {"variant": "tiny-dense", "skipped": "time budget"}]})
    write_json(str(b), {"device": "GPU X", "source_sha1": "s2", "overrides": {"remat": "true"}, "rows": [
        {"variant": "tiny-dense", "batch": 2, "latency_ms_p50": 5.0}]})
    assert bench_model.main(["--merge", str(a), str(b), "--out", str(out)]) == 0
    res = json.loads(out.read_text())
    assert [(p["file"], p["source_sha1"]) for p in res["parts"]] == [("a.json", "s1"), ("b.json", "s2")]
    assert [(r["variant"], r["part"]) for r in res["rows"]] == [("tiny", 0), ("tiny-dense", 1)]   # the skip is gone
    assert res["device"] == "GPU X"
    assert bench_model.main(["--fill-flops", str(out)]) == 0                 # each row counted with its run's overrides
    assert all(r["flops_per_chunk"] > 0 for r in json.loads(out.read_text())["rows"])
    write_json(str(b), {"device": "GPU Y", "rows": []})
    with pytest.raises(SystemExit):
        bench_model.main(["--merge", str(a), str(b), "--out", str(out)])
    assert "different devices" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        bench_model.main(["--merge", str(a)])                                  # no --out


def test_train_plan_sizes_the_step_without_device_arrays(capsys):
    import configs
    from cogvla_jax.model import param_shapes
    from train.lora import partition

    assert bench_model.main(["--train-plan", "--variants", "tiny", "--train-batch", "2", "--json"]) == 0
    plain = json.loads(capsys.readouterr().out.strip())
    assert plain["planned_for"] == "gpu" and plain["dtype"] == "bfloat16" and plain["train_mode"] == "lora"
    assert plain["argument_bytes"] > 0 and plain["total_bytes"] >= plain["argument_bytes"] and plain["dot_generals"] > 0
    remat = bench_model.train_plan("tiny", 2, {"remat": "true"}, compile_=False)        # lowered only
    assert remat["train_remat"] and not plain["train_remat"] and "total_bytes" not in remat
    assert remat["dot_generals"] > plain["dot_generals"]            # the recomputed forward is in the module
    trained, _ = partition(param_shapes(configs.get("tiny")), "lora")
    n_trained = sum(x.size for x in jax.tree_util.tree_leaves(trained))
    assert plain["trainable_params"] > n_trained                     # the trained modules plus the LoRA factors
    with pytest.raises(SystemExit):
        bench_model.main(["--train-plan", "--variants", "tiny", "--train-batch", "0"])


def test_compile_cache_stores_a_compiled_program_and_a_second_compile_finds_it(tmp_path):
    from jax._src import compilation_cache

    from runtime.compile_cache import use_compile_cache

    before = (jax.config.jax_compilation_cache_dir, jax.config.jax_persistent_cache_min_compile_time_secs)
    try:
        jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
        use_compile_cache(str(tmp_path / "cache"))
        assert jax.config.jax_compilation_cache_dir == str(tmp_path / "cache")
        x = jnp.arange(12.0).reshape(3, 4)
        jax.jit(lambda a: jnp.sin(a) @ a.T + 41.5).lower(x).compile()
        entries = [f for f in os.listdir(tmp_path / "cache") if f.startswith("jit_")]
        assert entries, os.listdir(tmp_path / "cache")
        # the same program from a new function object: read from the cache, not compiled
        hits = []
        listener = lambda event, **kw: hits.append(event) if event == "/jax/compilation_cache/cache_hits" else None
        jax.monitoring.register_event_listener(listener)
        try:
            jax.jit(lambda b: jnp.sin(b) @ b.T + 41.5).lower(x).compile()
        finally:
            jax.monitoring.unregister_event_listener(listener)
        assert len(hits) == 1
    finally:
        jax.config.update("jax_compilation_cache_dir", before[0])
        jax.config.update("jax_persistent_cache_min_compile_time_secs", before[1])
        compilation_cache.reset_cache()


# ---- bench.learn: the learning results assembled from device calls' folders

def _learn_folders(tmp_path, suite="spatial", successes=(45, 40)):
    import json as _json
    tr, ev = tmp_path / "train", tmp_path / "eval"
    tr.mkdir()
    ev.mkdir()
    (tr / "run.json").write_text(_json.dumps({
        "config": {"model": {"name": "small"}, "train": {"steps": 10000, "batch_size": 64, "optim": {"lr": 3e-4}}},
        "data": {"in_memory": {"suite": suite, "split": "train", "episodes_per_task": 50}},
        "parameters": {"trainable": 11_580_000}, "device": "NVIDIA H100 80GB HBM3"}))
    (tr / "metrics.jsonl").write_text("".join(_json.dumps({"step": 100 * (i + 1), "loss": 0.5 / (i + 1), "step_time_s": 0.03,
                                                           "samples_per_s": 2000.0}) + "\n" for i in range(20)))
    (tr / "output_tail.txt").write_text("gpu stack: 3.17.0\ntrain rc=130 total 512.5 s (expert rollouts + rendering + training)\n")
    tasks = [{"index": i, "instruction": f"task {i}", "success_rate": k / 50, "ci95": [0.0, 1.0], "successes": k,
              "episodes": 50, "mean_length": 100.0, "diverged": 0} for i, k in enumerate(successes)]
    n = sum(successes)
    (ev / "eval.json").write_text(_json.dumps({
        "device": "NVIDIA H100 80GB HBM3", "physics": "warp", "resolution": 128, "wall_s": {"total": 90.0},
        "policy": {"name": "small (run, step 8500)", "step": 8500},
        "protocol": {"episodes_per_task": 50, "init_ids": list(range(50))},
        "suites": {suite: {"success_rate": n / 100, "ci95": [0.8, 0.9], "successes": n, "episodes": 100, "tasks": tasks}}}))
    return str(tr), str(ev)


def test_learn_assembles_a_suite_and_keeps_the_others(tmp_path):
    from bench import learn

    tr, ev = _learn_folders(tmp_path)
    res = learn.assemble("spatial", [tr], ev, "tools/gpu_learn.sh train ...", "abc1234")
    assert res["success_rate"] == 0.85 and res["successes"] == 85 and res["target"] == 0.90 and not res["met"]
    assert res["train"]["wall_s"] == 512.5 and res["train"]["within_budget"]
    assert res["train"]["steps_done"] == 8500 and res["recipe"]["batch_size"] == 64
    assert [t["successes"] for t in res["tasks"]] == [45, 40]
    assert res["eval"]["init_ids"] == list(range(50))
    out = tmp_path / "learn.json"
    out.write_text('{"bench": "learn", "card": "NVIDIA H100 80GB HBM3", "suites": {"object": {"suite": "object"}}}')
    doc = learn.merge(str(out), res)
    assert sorted(doc["suites"]) == ["object", "spatial"] and "history" not in doc
    # a later run of the suite replaces it; the earlier one stays on record
    out.write_text(json.dumps(doc))
    later = {**res, "success_rate": 0.9, "commit": "def5678"}
    doc2 = learn.merge(str(out), later)
    assert doc2["suites"]["spatial"]["commit"] == "def5678" and [h["commit"] for h in doc2["history"]] == ["abc1234"]
    rc = learn.main(["--suite", "spatial", "--train", tr, "--eval", ev, "--commit", "abc1234", "--out", str(tmp_path / "l2.json")])
    assert rc == 0 and "85.0% [80.0, 90.0] (85/100)" in learn.table(json.load(open(tmp_path / "l2.json")))


def test_learn_names_what_is_missing(tmp_path, capsys):
    from bench import learn

    tr, ev = _learn_folders(tmp_path)
    os.remove(os.path.join(tr, "metrics.jsonl"))
    assert learn.main(["--suite", "spatial", "--train", tr, "--eval", ev, "--commit", "c", "--out", str(tmp_path / "x.json")]) == 2
    assert "metrics.jsonl is missing" in capsys.readouterr().err
    with pytest.raises(learn.LearnInputError, match="no suite 'goal'"):
        (tmp_path / "b").mkdir()
        _tr, _ev = _learn_folders(tmp_path / "b")
        learn.assemble("goal", [_tr], _ev, "", "c")
    with pytest.raises(learn.LearnInputError, match="--suite must be one of"):
        learn.assemble("kitchen", [tr], ev, "", "c")
    assert not (tmp_path / "x.json").exists()


def test_learn_records_the_validation_choice(tmp_path):
    """--val: the checkpoints scored on the validation split, the one the eval scored, and whether it
    is the best of them; a report of another split is refused by name."""
    from bench import learn

    tr, ev = _learn_folders(tmp_path)            # the eval scored step 8500 (weights unnamed: auto)
    val = tmp_path / "val"
    val.mkdir()

    def report(name, step, weights, k, split="val"):
        (val / name).write_text(json.dumps({
            "policy": {"step": step, "weights": weights}, "protocol": {"split": split, "episodes_per_task": 20},
            "suites": {"spatial": {"success_rate": k / 200, "ci95": [0.0, 1.0], "successes": k, "episodes": 200}}}))

    report("val-4000-ema.json", 4000, "ema", 150)
    report("val-8500.json", 8500, None, 160)
    sel = learn.assemble("spatial", [tr], ev, "", "c", str(val))["selection"]
    assert sel["chosen"] == {"step": 8500, "weights": "auto"} and [c["step"] for c in sel["candidates"]] == [4000, 8500]
    assert sel["candidates"][1]["weights"] == "auto" and sel["candidates"][0]["episodes_per_task"] == 20
    assert sel["chosen_is_best_on_val"]
    report("val-9000-raw.json", 9000, "raw", 199)       # a better one on val than the one scored
    assert not learn.assemble("spatial", [tr], ev, "", "c", str(val))["selection"]["chosen_is_best_on_val"]
    report("val-9000-raw.json", 9000, "raw", 100, split="eval")
    with pytest.raises(learn.LearnInputError, match="val-9000-raw.json is not a validation-split report"):
        learn.assemble("spatial", [tr], ev, "", "c", str(val))


def test_loader_benchmark_times_the_loader_apart_from_the_step(tmp_path, capsys):
    """bench/loader.py on a small store and the tiny config: the three loader times and the loop
    around a stand-in step, in the table and the JSON (no timing asserted beyond being measured)."""
    from bench import loader as bench_loader

    out = tmp_path / "loader.json"
    assert bench_loader.main(["--config", "tiny", "--batch", "4", "--episodes", "3", "--length", "20", "--iters", "2",
                              "--warmup", "1", "--step-ms", "5", "--out", str(out)]) == 0
    r = json.loads(out.read_text())
    assert r["bench"] == "loader" and r["config"] == "tiny" and r["batch"] == 4 and r["platform"] == "cpu"
    for k in ("host_ms", "blocked_ms", "transform_ms", "alone_ms", "inline_ms"):
        assert r[k] > 0, k
    assert r["blocked_ms"] >= r["host_ms"] and len(r["samples"]["host_ms"]) == 2 and r["matmuls"] >= 1
    shown = capsys.readouterr().out
    assert "| host ms | blocked ms | transform ms |" in shown and "| alone | loader inline |" in shown
    with pytest.raises(SystemExit):
        bench_loader.main(["--batch", "0"])
    assert "--batch must be a positive int; got 0" in capsys.readouterr().err
