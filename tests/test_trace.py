"""eval.trace: one episode of a policy and of the expert from the same state, reduced to the stages of
a pick-and-place (docs/eval.md, *What the vision rung found*)."""

from __future__ import annotations

import numpy as np
import pytest

from eval.trace import LIFT, main, run_one, summarize

BOWL, PLATE = "akita_black_bowl_1", "plate_1"


def _row(t, hand, bowl, grip, lift=0.0, fingers=0.08):
    chunk = [[0.0, 0.0, lift, 0.0, 0.0, 0.0, grip]] * 8
    return {"q": t // 8, "t": t, "hand": list(hand), "fingers": fingers, "solved": False, "chunk": chunk,
            "bodies": {BOWL: list(bowl), PLATE: [0.0, -0.2, 0.9]}}


def test_summary_names_the_stage_a_failed_pick_stops_at():
    """A grasp, a weak lift, then an open with the bowl barely up: each stage where it happened."""
    z0 = 1.10
    rows = [_row(0, (0, 0.2, 1.2), (0, 0.3, z0), -1.0),
            _row(8, (0, 0.25, 1.14), (0, 0.3, z0), 1.0, lift=0.05, fingers=0.011),
            _row(16, (0, 0.25, 1.16), (0, 0.3, z0 + LIFT + 0.01), 1.0, lift=0.02, fingers=0.011),
            _row(24, (0, 0.25, 1.16), (0, 0.3, z0 + LIFT + 0.01), -1.0),
            {"q": 4, "t": 220, "final": True, "success": False}]
    s = summarize(rows, BOWL, PLATE)
    assert (s["gripper_closed_at_t"], s["lifted_at_t"], s["opened_after_lift_at_t"]) == (8, 16, 24)
    assert s["max_lift_command_while_held"] == 0.05           # queried while held and not yet lifted
    assert s["object_rise_at_open_m"] == pytest.approx(LIFT + 0.01, abs=1e-4) and not s["success"]
    assert s["closest_object_to_target_xy_m"] == pytest.approx(np.hypot(0, 0.5), abs=1e-4)
    never = summarize(rows[:1] + rows[-1:], BOWL, PLATE)
    assert never["gripper_closed_at_t"] is None and never["lifted_at_t"] is None and never["max_lift_command_while_held"] == 0.0


def test_expert_trace_of_the_drawer_pick():
    """The expert on the drawer pick (spatial 4), C MuJoCo: it closes, lifts at full speed, carries the
    bowl onto the plate and opens there."""
    from envs.env import make_env
    from eval.policy import ExpertPolicy

    env = make_env("spatial", physics="mujoco", resolution=32)
    steps: list = []
    rows = run_one(env, ExpertPolicy(env), 4, 0, [BOWL, PLATE, "wooden_cabinet_1/top_drawer"], steps=steps)
    s = summarize(rows, BOWL, PLATE)
    assert s["success"] and s["steps"] < env.max_steps
    assert s["gripper_closed_at_t"] < s["lifted_at_t"] < s["opened_after_lift_at_t"]
    assert s["max_lift_command_while_held"] >= 0.45 and s["max_object_rise_m"] > 0.05
    assert s["final_object_to_target_xy_m"] < 0.03
    # every step, from the State each query saw to the one that solved it; the free bodies only
    assert [x["t"] for x in steps] == list(range(s["steps"] + 1))
    assert set(steps[0]["bodies"]) == {BOWL, PLATE}          # the drawer slides: no free joint
    # a query row's xpos is the kinematics MuJoCo computed before the last substep integrated, up
    # to a few mm behind the qpos the step rows read while the bowl rises; a row off by one step
    # would be off by centimetres there, so each query's row must be the nearest of its neighbours
    pos = np.array([x["bodies"][BOWL]["pos"] for x in steps])
    for r in rows[:-1]:
        d = np.linalg.norm(pos - np.asarray(r["bodies"][BOWL]), axis=1)
        near = d[max(r["t"] - 1, 0):r["t"] + 2]
        assert d[r["t"]] < 5e-3 and (d[r["t"]] == near.min() or d[r["t"]] < 1e-3)
        assert abs(steps[r["t"]]["fingers"] - r["fingers"]) < 2e-4
    assert steps[0]["bodies"][BOWL]["tilt_deg"] < 5.0
    assert steps[-1]["bodies"][BOWL]["pos"][2] < max(x["bodies"][BOWL]["pos"][2] for x in steps) - 0.1


@pytest.mark.parametrize("args, needle", [
    (["--suite", "nope", "--task", "0"], "--suite: expected one of"),
    (["--suite", "spatial", "--task", "10"], "--task: expected a task index in [0, 10)"),
    (["--suite", "spatial", "--task", "0", "--init", "50"], "--init: expected an evaluation initial state in [0, 50)"),
])
def test_bad_arguments_are_one_line(args, needle, capsys, tmp_path):
    assert main(["--ckpt", str(tmp_path), *args]) == 2
    err = capsys.readouterr().err
    assert needle in err and len(err.strip().splitlines()) == 1
