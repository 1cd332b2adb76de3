"""The loop bench's verdicts on synthetic sessions (no MuJoCo run): success on the continuous
ground truth, success to the cell kept as success_cell, wrong_done (declared solved, contradicted by
the ground truth), the final true errors per object and their spread in the summary."""

from __future__ import annotations

import pytest

from npmo.policies.problem import Problem
from npmo.runtime import loop_bench
from npmo.runtime.config import RuntimeConfig
from npmo.runtime.loop_bench import format_loop_bench, is_wrong_done, run_scene, summarise
from npmo.runtime.session_log import Outcome, SessionResult
from npmo.runtime.sim_session import SimSessionResult
from npmo.runtime.target_check import TargetCheck, TargetError, Tolerance

TOLERANCE = Tolerance(0.002, 3.0)
SQUARE = tuple((a, b) for a in range(3) for b in range(3))
SCENE = Problem(shapes=[SQUARE, SQUARE], initial=[(10, 10, 0), (30, 30, 0)], target=[(12, 10, 0), (30, 33, 0)])


@pytest.mark.parametrize("outcome, within, wrong", [
    ("solved", True, False), ("solved", False, True), ("not_reached", False, False), ("fault", False, False),
    ("fault", True, False),  # stopped, yet the objects happen to be there: not a wrong DONE
])
def test_wrong_done_is_a_solved_session_the_ground_truth_contradicts(outcome, within, wrong):
    assert is_wrong_done(outcome, within) is wrong


def _sim_result(outcome: Outcome, errors_mm: list[float], at_target: bool = True) -> SimSessionResult:
    session = SessionResult(outcome, f"{outcome.value}: synthetic", 2, [], 0, 0, None, [], 1.0)
    truth = TargetCheck(tuple(TargetError(i, f"object {i}", True, mm * 1e-3, 0.5) for i, mm in enumerate(errors_mm)),
                        TOLERANCE)
    return SimSessionResult(session, at_target, [], 0.1, 3.0, truth, [])


def test_a_scene_declared_solved_with_an_object_off_is_a_wrong_done(monkeypatch, tmp_path):
    monkeypatch.setattr(loop_bench, "scene", lambda objects, seed: SCENE)
    monkeypatch.setattr(loop_bench, "run_sim_session",
                        lambda *a, **k: _sim_result(Outcome.SOLVED, [0.4, 2.3]))
    row = run_scene(2, 7, RuntimeConfig().replace(planner=RuntimeConfig().planner.replace(name="greedy")), str(tmp_path))
    assert row["wrong_done"] is True and row["success"] is False and row["success_cell"] is True
    assert [e["position_error_mm"] for e in row["true_errors"]] == [0.4, 2.3]
    assert [e["within_tolerance"] for e in row["true_errors"]] == [True, False]
    assert row["not_within"] == ["object 1 is 2.3 mm and 0.5 deg off its target (tolerance 2 mm, 3 deg)"]


def _row(objects: int, seed: int, outcome: str, success: bool, success_cell: bool, errors_mm: list[float]) -> dict:
    return {"objects": objects, "seed": seed, "success": success, "success_cell": success_cell,
            "wrong_done": is_wrong_done(outcome, success), "outcome": outcome, "reason": "synthetic",
            "off_target": [], "not_within": [] if success else ["object 1 is off"],
            "true_errors": [{"name": f"object {i}", "position_error_mm": mm, "yaw_error_deg": 1.0, "on_table": True,
                             "within_tolerance": mm <= 2.0} for i, mm in enumerate(errors_mm)],
            "pushes": 3, "mismatches": 0, "recoveries": 0, "grid_solved": True, "grid_steps": 3, "grid_seconds": 0.1,
            "wall_seconds": 1.0, "sim_seconds": 2.0, "record_bytes": 10,
            "cycle_seconds": {k: [0.1] for k in loop_bench.STAGES}}


def test_the_summary_counts_wrong_done_and_success_on_both_criteria():
    rows = [_row(5, 1, "solved", True, True, [0.5, 1.0]),
            _row(5, 2, "solved", False, True, [0.5, 2.3]),  # the silent wrong result
            _row(5, 3, "not_reached", False, True, [0.2, 2.6]),  # stopped and said why: not a wrong done
            _row(5, 4, "fault", False, False, [9.0, 0.1]),
            _row(10, 1, "solved", True, True, [0.1, 0.3])]
    out = summarise(rows, RuntimeConfig(), 10.0, 1)
    assert out["wrong_done"] == {"5": 1, "10": 0} and out["wrong_done_total"] == 1
    assert out["success_rate"] == {"5": 0.25, "10": 1.0}
    assert out["success_rate_cell"] == {"5": 0.75, "10": 1.0}
    assert out["final_position_error_mm"]["5"]["max"] == 9.0 and out["final_position_error_mm"]["5"]["count"] == 8
    assert out["final_yaw_error_deg"]["10"]["p95"] == 1.0
    text = format_loop_bench(out)
    assert "WRONG DONE: 5 objects seed 2" in text and "failed: 5 objects seed 3" in text
    assert "within 2 mm and 3 deg" in text


def test_unknown_errors_are_left_out_of_the_spread():
    rows = [_row(5, 1, "fault", False, False, [1.0])]
    rows[0]["true_errors"].append({"name": "object 1", "position_error_mm": None, "yaw_error_deg": None,
                                   "on_table": False, "within_tolerance": False})
    out = summarise(rows, RuntimeConfig(), 1.0, 1)
    assert out["final_position_error_mm"]["5"] == {"median": 1.0, "p95": 1.0, "max": 1.0, "count": 1}
