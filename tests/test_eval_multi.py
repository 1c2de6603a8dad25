"""Evaluation over several devices (eval/multi.py): the shard plan, the merged report, and the
orchestration (one process per GPU through CUDA_VISIBLE_DEVICES), here with a stand-in worker; the
real run over two GPUs is marked gpu."""

from __future__ import annotations

import dataclasses
import json
import os
import stat
import sys

import pytest

from envs import tasks as tasks_lib
from eval.evaluate import EvalConfig, EvalError
from eval.multi import evaluate_sharded, merge, plan

ALL = EvalConfig(policy="random")


def _units(shards):
    return [(s, t) for sh in shards for s, ts in sh.items() for t in ts]


@pytest.mark.parametrize("n", [1, 2, 3, 4, 8, 40, 100])
def test_plan_covers_every_task_once_in_order_and_balances_cost(n):
    shards = plan(ALL, n)
    assert 1 <= len(shards) <= min(n, 40)
    assert _units(shards) == [(s, t) for s in tasks_lib.SUITES for t in range(10)]
    cost = [sum(tasks_lib.MAX_STEPS[s] * len(ts) for s, ts in sh.items()) for sh in shards]
    # contiguous cuts at multiples of total / n: each shard within one task's cost of the even share
    assert max(cost) <= sum(cost) / len(shards) + max(tasks_lib.MAX_STEPS.values())
    if n == 4:   # 13,200 step-episodes per task set: cuts near 3,300, 6,600 and 9,900
        assert [list(sh) for sh in shards] == [["spatial", "object"], ["object", "goal"], ["goal", "long"], ["long"]]


def test_plan_follows_the_selected_suites_and_tasks():
    cfg = EvalConfig(policy="random", suites=("long", "spatial"), tasks={"long": [2, 5], "spatial": [0]})
    assert plan(cfg, 1) == [{"long": [2, 5], "spatial": [0]}]
    assert _units(plan(cfg, 3)) == [("long", 2), ("long", 5), ("spatial", 0)]
    with pytest.raises(EvalError, match="--devices"):
        plan(cfg, 0)


def _part(suite, tasks, inits, success, device="NVIDIA H100 80GB HBM3", videos=()):
    per = [{"suite": suite, "task": t, "init": i, "success": success(t, i), "length": 10 + t, "diverged": False,
            "final_state": [0.0] * 8} for t in tasks for i in inits]
    return {"policy": {"name": "random", "chunk": 8}, "device": device, "platform": "gpu", "physics": "warp",
            "render": "warp", "resolution": 128, "episodes": len(per),
            "protocol": {"seed": 0, "episodes_per_task": len(inits), "init_ids": list(inits), "tasks": {suite: list(tasks)},
                         "wait_steps": 10, "replan": 8, "max_steps": {suite: 220}, "libero_max_steps": True},
            "policy_latency": {"queries": 5, "batch": 4, "first_ms": 900.0, "median_ms": 3.0 + len(tasks), "p90_ms": 4.0,
                               "median_ms_per_episode": 0.5},
            "wall_s": {"sim": 1.0, "render": 0.5, "policy": 0.25, "videos": 0.0, "setup": 2.0, "total": 4.0},
            "videos": list(videos), "per_episode": per}


def test_merge_recomputes_rates_over_all_shards():
    cfg = EvalConfig(policy="random", suites=("spatial",), tasks=(0, 1, 2), episodes_per_task=2)
    ok = lambda t, i: t == 1 or i == 3
    parts = [_part("spatial", [2], [3, 0], ok, videos=["videos/spatial_task02.gif"]), _part("spatial", [0, 1], [3, 0], ok)]
    res = merge(parts, cfg, command="cogvla eval --devices 2", wall_total=7.5, devices=["0", "1"])
    assert [(e["task"], e["init"]) for e in res["per_episode"]] == [(0, 3), (0, 0), (1, 3), (1, 0), (2, 3), (2, 0)]
    assert res["episodes"] == 6 and res["successes"] == 4 and res["success_rate"] == pytest.approx(4 / 6)
    sp = res["suites"]["spatial"]
    assert [t["successes"] for t in sp["tasks"]] == [1, 2, 1] and sp["episodes"] == 6
    assert sp["tasks"][1]["instruction"] == tasks_lib.suite_tasks("spatial")[1].instruction
    assert res["wall_s"]["total"] == 7.5 and res["wall_s"]["sim"] == 2.0
    from eval.report import markdown

    assert "summed over the 2 shards" in markdown(res)
    assert res["policy_latency"]["queries"] == 10 and res["policy_latency"]["median_ms"] == 5.0
    assert res["videos"] == ["shard0/videos/spatial_task02.gif"] and res["device"].startswith("2 x ")
    assert [s["device"] for s in res["shards"]] == ["0", "1"]


FAKE_WORKER = r'''
import json, os, sys
sys.path.insert(0, {root!r})
from tests.test_eval_multi import _part
spec = json.load(open(sys.argv[-1]))
c = spec["config"]
if os.environ.get("FAIL_SHARD") and c["out"].endswith(os.environ["FAIL_SHARD"]):
    sys.exit(3)
os.makedirs(c["out"], exist_ok=True)
parts = [_part(s, ts, list(range(c["episodes_per_task"])), lambda t, i: True, device="gpu" + os.environ["CUDA_VISIBLE_DEVICES"])
         for s, ts in c["tasks"].items()]
res = parts[0]
for p in parts[1:]:
    res["per_episode"] += p["per_episode"]
res["protocol"]["tasks"] = c["tasks"]
json.dump(res, open(os.path.join(c["out"], "results.json"), "w"))
'''


def test_shards_run_one_process_per_visible_gpu_and_merge(tmp_path, monkeypatch):
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    worker = tmp_path / "worker.py"
    worker.write_text(FAKE_WORKER.format(root=root))
    fake_python = tmp_path / "python"
    fake_python.write_text(f"#!/bin/sh\nexec {sys.executable} {worker} \"$@\"\n")
    fake_python.chmod(fake_python.stat().st_mode | stat.S_IEXEC)
    monkeypatch.setenv("CUDA_VISIBLE_DEVICES", "3,5")
    cfg = EvalConfig(policy="random", suites=("spatial", "goal"), tasks=(0, 1), episodes_per_task=2,
                     out=str(tmp_path / "out"), videos=False)
    res = evaluate_sharded(cfg, 2, python=str(fake_python))
    assert [s["device"] for s in res["shards"]] == ["3", "5"]
    assert [s["tasks"] for s in res["shards"]] == [{"spatial": [0, 1]}, {"goal": [0, 1]}]
    assert res["episodes"] == 8 and res["success_rate"] == 1.0
    assert os.path.exists(res["files"]["md"]) and json.load(open(res["files"]["json"]))["episodes"] == 8
    # each shard's spec is the config a single process would take, restricted to its tasks
    spec = json.load(open(tmp_path / "out" / "shard1.json"))["config"]
    assert EvalConfig(**{**spec, "suites": tuple(spec["suites"])}) == dataclasses.replace(
        cfg, suites=("goal",), tasks={"goal": [0, 1]}, out=str(tmp_path / "out" / "shard1"))
    with pytest.raises(EvalError, match="only 2 GPU"):
        evaluate_sharded(dataclasses.replace(cfg, overwrite=True), 3, python=str(fake_python))
    monkeypatch.setenv("FAIL_SHARD", "shard1")
    with pytest.raises(EvalError, match=r"shard 1 \(exit 3; log .*shard1.log\)"):
        evaluate_sharded(dataclasses.replace(cfg, overwrite=True, out=str(tmp_path / "out2")), 2, python=str(fake_python))


@pytest.mark.gpu
def test_expert_over_two_gpus_matches_one_process(tmp_path):
    from eval.evaluate import evaluate
    from eval.multi import gpu_ids

    if len(gpu_ids() or []) < 2:
        pytest.skip("needs two GPUs")
    cfg = EvalConfig(policy="expert", suites=("spatial", "object"), tasks=(0, 1), episodes_per_task=2, videos=False,
                     out=str(tmp_path / "one"))
    one = evaluate(cfg)
    two = evaluate_sharded(dataclasses.replace(cfg, out=str(tmp_path / "two")), 2)
    key = lambda r: [(e["suite"], e["task"], e["init"], e["success"], e["length"]) for e in r["per_episode"]]
    assert key(two) == key(one)
