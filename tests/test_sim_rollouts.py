"""Closed-loop checks: every suite builds, compiles and steps; a sample of expert rollouts per
suite succeeds, and the expert solves every one of the 40 tasks from its first initial states;
C MuJoCo and MJX-JAX agree on the same actions; divergence is contained; both cameras render
upright, non-blank frames.

The work runs in the subprocess conftest.py starts after collection (eval/selfcheck.py: the expert
goes through the evaluation loop, ``cogvla eval``'s own); these tests wait for its JSON and check
it. All 40 tasks x 50 states run on the GPU (README).
"""

from __future__ import annotations

import os

import pytest

from conftest import JOBS

pytestmark = pytest.mark.background

SUITES = ("spatial", "object", "goal", "long")


@pytest.mark.parametrize("suite", SUITES)
def test_suite_builds_steps_and_expert_sample_succeeds(eval_report, suite):
    r = eval_report["suites"][suite]
    assert r["proprio_shape"] == [2, 8]
    assert r["success_at_reset"] == [False, False], "a task is already solved in its initial state"
    assert r["diverged"] == [False, False]
    assert r["solved"] == [True, True], f"{suite}: expert failed on its sample tasks (steps {r['steps']})"
    assert all(0 < n < r["report"]["protocol"]["max_steps"][suite] for n in r["steps"]), r["steps"]


def test_jitted_expert_rollout_agrees(eval_report):
    """`cogvla experts` rolls the expert out in one jitted scan: it must solve what the loop solved."""
    r = eval_report["suites"]["spatial"]["jitted_rollout"]
    assert r["solved"] == eval_report["suites"]["spatial"]["solved"] == [True, True]
    assert r["diverged"] == [False, False] and r["steps"] == [220, 220]


def test_expert_solves_every_task_sample(eval_report):
    """All 40 tasks, initial states 0..EXPERT_STATES-1, under the CPU's physics (C MuJoCo).
    The full table (50 states) is bench/results/experts-cpu-mujoco-*.json."""
    r = eval_report["experts"]
    assert set(r) == set(SUITES)
    for suite, s in r.items():
        assert s["physics"] == "mujoco"
        assert s["success"] == 1.0, f"{suite}: the expert failed (task: initial states) {s['failed']}"
        # no expert sits still longer than a gripper wait (8 steps): a longer wait ends on the
        # servos' lag, which no policy observes, and learned policies stalled there (spatial 7:
        # 30 still steps at the hover before the fix, and 0/50 for every camera policy)
        assert max(s["longest_still"]) <= 9, f"{suite}: longest still run per task {s['longest_still']}"


# The same expert actions replayed open loop for 50 control steps (reach, descend, grasp, lift)
# from the same initial states, C MuJoCo against each MJX backend. Measured on this project's CPU
# machine (docs/envs.md, Physics backends): against MJX-Warp the end-effectors stay within 2.1e-5 m
# and the objects within 4.8e-5 m (8 tasks, 4 suites); against MJX-JAX, whose implicitfast step
# differs, within 0.014 m and 0.028 m. The bounds: Warp 1 mm (about 20x the worst measured); JAX
# 3 cm and 5 cm, which only says that the trajectories are the same motion.
TOLERANCE_M = {"warp": (1e-3, 1e-3), "jax": (0.03, 0.05)}


@pytest.mark.parametrize("reference", ["warp", "jax"])
def test_mujoco_and_mjx_agree_on_the_same_actions(eval_report, reference):
    r = eval_report["equivalence"][reference]
    eef_tol, obj_tol = TOLERANCE_M[reference]
    assert r["backends"] == ["mujoco", reference] and r["steps"] == 50 and not r["diverged"]
    assert r["eef_travel_m"] > 0.05 and r["max_object_moved_m"] > 0.05, \
        "the replayed actions hardly moved the arm or an object: the comparison would prove little"
    assert r["max_eef_dev_m"] < eef_tol, r["eef_dev_m"]
    assert r["max_object_dev_m"] < obj_tol, r["object_dev_m"]


def test_divergence_is_contained(eval_report):
    r = eval_report["divergence"]
    assert r["diverged"] == [True, False]
    assert r["finite"] and r["env0_frozen"] and r["env1_moved"]
    assert r["success"][0] is False


def test_render_two_cameras_upright_and_distinct(eval_report):
    r = eval_report["render"]
    assert r["shape"] == [2, 2, 64, 64, 3] and r["dtype"] == "uint8"
    assert min(min(s) for s in r["std"]) > 5.0, f"a blank frame: per-image std {r['std']}"
    assert r["tasks_differ"] > 1.0, "two tasks with different objects rendered the same pixels"
    assert r["cameras_differ"] > 5.0
    assert r["agentview_bottom_minus_top"] > 0.0, "agentview looks upside down (table should fill the bottom)"


def test_selfcheck_json_is_complete(eval_report):
    assert set(eval_report["suites"]) == set(SUITES)
    assert os.path.exists(JOBS["eval"]["out"])
