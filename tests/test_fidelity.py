"""bench.fidelity: our cameras against real LIBERO's (docs/fidelity.md). Needs the libero extra."""

from __future__ import annotations

import numpy as np
import pytest

from eval.libero import missing_libero

MISSING = missing_libero()


@pytest.mark.skipif(MISSING is not None, reason=f"real LIBERO checks skipped: {MISSING}")
def test_spatial_agentview_matches_libero_within_5_cm_and_2_degrees():
    from bench.fidelity import libero, ours

    a, b = ours("spatial"), libero("spatial")
    assert np.linalg.norm(np.subtract(a["agentview_from_base_m"], b["agentview_from_base_m"])) < 0.05
    assert abs(a["agentview_pitch_deg"] - b["agentview_pitch_deg"]) < 2.0
    assert a["agentview_yaw_deg"] == b["agentview_yaw_deg"] and a["agentview_fovy_deg"] == b["agentview_fovy_deg"]
    assert a["wrist_fovy_deg"] == b["wrist_fovy_deg"]


def test_bad_suites_are_one_line(capsys):
    from bench.fidelity import main

    assert main(["--suites", "kitchen"]) == 2
    err = capsys.readouterr().err
    assert "--suites expects some of" in err and len(err.strip().splitlines()) == 1


@pytest.mark.skipif(MISSING is not None, reason=f"real LIBERO checks skipped: {MISSING}")
def test_every_instruction_and_max_steps_is_libero_s_and_the_goals_of_spatial_and_object():
    """LIBERO's BDDL files against our 40 tasks (docs/fidelity.md): the instructions and the max
    steps agree everywhere; the goal predicates on spatial and object (goal 3 adds an Open, four
    long tasks name their mugs and book differently: the table lists them)."""
    from bench.fidelity import tasks

    t = tasks(["spatial", "object", "goal", "long"])
    assert all(r["instruction"] and r["max_steps"] for s in t.values() for r in s)
    assert all(r["goals"] for s in ("spatial", "object") for r in t[s])
    assert [r["task"] for r in t["goal"] if not r["goals"]] == [3]


@pytest.mark.skipif(MISSING is not None, reason=f"real LIBERO checks skipped: {MISSING}")
def test_layout_offsets_of_spatial_0_name_every_object_in_both_scenes():
    from bench import fidelity

    r = fidelity.layouts(["spatial"], n=2, tasks_of={"spatial": [0]})["spatial"]
    assert [x["task"] for x in r] == [0]
    objs = r[0]["objects"]
    # every movable object of ours is found in LIBERO's scene, under LIBERO's name where it differs
    assert {"akita_black_bowl_1", "plate_1", "cookie_box_1", "ramekin_1"} <= set(objs) and all(objs.values()), objs
    offsets = [v["offset_cm"] for v in objs.values()]
    assert r[0]["max_offset_cm"] == max(offsets) and r[0]["mean_offset_cm"] == pytest.approx(np.mean(offsets), abs=0.05)
    # both sides perturb one fixed layout by a few cm: their spreads are small, and on a table about
    # a metre across no offset can reach a metre (our spatial layouts are not LIBERO's: docs/fidelity.md)
    for v in objs.values():
        assert len(v["spread_cm"]) == 2 and 0 < min(v["spread_cm"]) and max(v["spread_cm"]) < 5
        assert 0 <= v["offset_cm"] < 100
