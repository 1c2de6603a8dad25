"""Closed-loop MJX checks: every suite builds, compiles and steps; a sample of expert rollouts per
suite succeeds; divergence is contained; both cameras render upright, non-blank frames.

The work runs in the subprocess conftest.py starts after collection (eval/selfcheck.py: the expert
goes through the evaluation loop, ``cogvla eval``'s own); these tests wait for its JSON and check
it. All 40 tasks x 50 states run on the GPU (README).
"""

from __future__ import annotations

import os

import pytest

from conftest import JOBS, background_result

pytestmark = pytest.mark.background

SUITES = ("spatial", "object", "goal", "long")


@pytest.fixture(scope="module")
def report():
    r = background_result("eval")
    if r is None:
        pytest.skip("COGVLA_SKIP_SIM_ROLLOUTS is set: the MJX rollout checks were not started")
    return r


@pytest.mark.parametrize("suite", SUITES)
def test_suite_builds_steps_and_expert_sample_succeeds(report, suite):
    r = report["suites"][suite]
    assert r["proprio_shape"] == [2, 8]
    assert r["success_at_reset"] == [False, False], "a task is already solved in its initial state"
    assert r["diverged"] == [False, False]
    assert r["solved"] == [True, True], f"{suite}: expert failed on its sample tasks (steps {r['steps']})"
    assert all(0 < n < r["report"]["protocol"]["max_steps"][suite] for n in r["steps"]), r["steps"]


def test_jitted_expert_rollout_agrees(report):
    """`cogvla experts` rolls the expert out in one jitted scan: it must solve what the loop solved."""
    r = report["suites"]["spatial"]["jitted_rollout"]
    assert r["solved"] == report["suites"]["spatial"]["solved"] == [True, True]
    assert r["diverged"] == [False, False] and r["steps"] == [220, 220]


def test_divergence_is_contained(report):
    r = report["divergence"]
    assert r["diverged"] == [True, False]
    assert r["finite"] and r["env0_frozen"] and r["env1_moved"]
    assert r["success"][0] is False


def test_render_two_cameras_upright_and_distinct(report):
    r = report["render"]
    assert r["shape"] == [2, 2, 64, 64, 3] and r["dtype"] == "uint8"
    assert min(min(s) for s in r["std"]) > 5.0, f"a blank frame: per-image std {r['std']}"
    assert r["tasks_differ"] > 1.0, "two tasks with different objects rendered the same pixels"
    assert r["cameras_differ"] > 5.0
    assert r["agentview_bottom_minus_top"] > 0.0, "agentview looks upside down (table should fill the bottom)"


def test_selfcheck_json_is_complete(report):
    assert set(report["suites"]) == set(SUITES)
    assert os.path.exists(JOBS["eval"]["out"])
