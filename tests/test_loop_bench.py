"""The loop bench's verdicts on synthetic sessions (no MuJoCo run): success on the continuous
ground truth, success to the cell kept as success_cell, wrong_done (declared solved, contradicted by
the ground truth), the final true errors per object and their spread in the summary."""

from __future__ import annotations

import pytest

from npmo.policies.problem import Problem
from npmo.runtime import loop_bench
from npmo.runtime.config import RuntimeConfig
from npmo.runtime.loop_bench import (failure_class, format_loop_bench, is_wrong_done, planner_wait_seconds, run_scene,
                                     summarise, wilson_interval)
from npmo.runtime.session_log import CycleRecord, Outcome, SessionResult
from npmo.runtime.states import Failure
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


def _sim_result(outcome: Outcome, errors_mm: list[float], at_target: bool = True,
                failure: Failure | None = None) -> SimSessionResult:
    cycles = [CycleRecord(k, 0, "object 0", "p", 3, "reached", timings={"plan": plan})
              for k, plan in enumerate((2.0, 0.5, 0.25))]
    session = SessionResult(outcome, f"{outcome.value}: synthetic", 2, cycles, 0, 0, None, [], 10.0, failure=failure)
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
    assert row["failure_class"] == "wrong_done"


def test_a_failed_scenes_recording_is_kept_and_a_successful_ones_dropped(monkeypatch, tmp_path):
    def session(problem, config, record=None, **kw):
        open(record, "wb").write(b"rrd")
        return _sim_result(outcome, [0.4, 2.6], failure=failure)

    monkeypatch.setattr(loop_bench, "scene", lambda objects, seed: SCENE)
    monkeypatch.setattr(loop_bench, "run_sim_session", session)
    config = RuntimeConfig().replace(planner=RuntimeConfig().planner.replace(name="greedy"))
    keep = tmp_path / "kept"
    outcome, failure = Outcome.FAULT, Failure.MISMATCH_STREAK
    row = run_scene(2, 7, config, str(tmp_path), str(keep))
    assert row["failure_class"] == "mismatch_streak" and row["success"] is False
    assert row["recording"] == str(keep / "loop_2_7.rrd") and (keep / "loop_2_7.rrd").read_bytes() == b"rrd"
    assert row["planner_wait_seconds"] == 0.75 and row["session_seconds"] == 10.0  # the first decision not counted
    outcome, failure = Outcome.SOLVED, None
    monkeypatch.setattr(loop_bench, "run_sim_session", lambda *a, record=None, **k: (
        open(record, "wb").write(b"rrd"), _sim_result(Outcome.SOLVED, [0.4, 0.6]))[1])
    row = run_scene(2, 8, config, str(tmp_path), str(keep))
    assert row["success"] is True and row["failure_class"] is None and row["recording"] is None
    assert not (keep / "loop_2_8.rrd").exists() and not (tmp_path / "loop_2_8.rrd").exists()


@pytest.mark.parametrize("outcome, within, off_table, failure, expected", [
    ("solved", True, False, None, None),
    ("solved", False, False, None, "wrong_done"),
    ("solved", False, True, None, "wrong_done"),  # a wrong DONE is named first, whatever else happened
    ("fault", False, True, "perception", "off_table"),  # a tipped part explains the perception fault
    ("fault", False, False, "protective_stop", "protective_stop"),
    ("not_reached", True, False, "not_reached", "not_reached"),  # within, but the cycle did not say DONE
])
def test_each_failed_scene_has_one_failure_class(outcome, within, off_table, failure, expected):
    assert failure_class(outcome, within, off_table, failure) == expected


def test_wilson_intervals_are_honest_at_the_ends():
    lo, hi = wilson_interval(20, 20)
    assert hi == 1.0 and 0.83 < lo < 0.84  # 20 of 20 does not prove 100 %
    lo, hi = wilson_interval(0, 20)
    assert lo == 0.0 and 0.16 < hi < 0.17
    lo, hi = wilson_interval(10, 20)
    assert lo == pytest.approx(0.299, abs=1e-3) and hi == pytest.approx(0.701, abs=1e-3)
    assert planner_wait_seconds([3.0, 0.1, 0.2]) == pytest.approx(0.3)


def _row(objects: int, seed: int, outcome: str, success: bool, success_cell: bool, errors_mm: list[float]) -> dict:
    return {"objects": objects, "seed": seed, "success": success, "success_cell": success_cell,
            "wrong_done": is_wrong_done(outcome, success), "outcome": outcome, "reason": "synthetic",
            "failure_class": failure_class(outcome, success, False, None if outcome == "solved" else outcome),
            "recording": None, "session_seconds": 6.0, "planner_wait_seconds": 0.3,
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
    assert out["failure_classes"] == {"5": {"wrong_done": 1, "fault": 1, "not_reached": 1}, "10": {}}
    assert out["success_interval_95"]["10"][1] == 1.0 and out["success_interval_95"]["10"][0] < 0.25
    assert out["seconds_per_push"]["5"] == 2.0 and out["planner_wait_fraction"]["5"] == 0.05
    assert out["success_rate_cell"] == {"5": 0.75, "10": 1.0}
    assert out["final_position_error_mm"]["5"]["max"] == 9.0 and out["final_position_error_mm"]["5"]["count"] == 8
    assert out["final_yaw_error_deg"]["10"]["p95"] == 1.0
    text = format_loop_bench(out)
    assert "WRONG DONE [wrong_done]: 5 objects seed 2" in text and "failed [not_reached]: 5 objects seed 3" in text
    assert "5 objects: fault 1, not_reached 1, wrong_done 1" in text
    assert "within 2 mm and 3 deg" in text
    assert out["plans_ahead_used_fraction"] == {"5": None, "10": None} and "plans made while pushing" not in text
    rows[0]["plans_ahead"], rows[4]["plans_ahead"] = {"used": 3, "discarded": 1}, {"used": 2, "discarded": 0}
    out = summarise(rows, RuntimeConfig(), 10.0, 1)
    assert out["plans_ahead_used_fraction"] == {"5": 0.75, "10": 1.0}
    assert "plans made while pushing, used: 5 objects 75 %; 10 objects 100 %" in format_loop_bench(out)


def test_unknown_errors_are_left_out_of_the_spread():
    rows = [_row(5, 1, "fault", False, False, [1.0])]
    rows[0]["true_errors"].append({"name": "object 1", "position_error_mm": None, "yaw_error_deg": None,
                                   "on_table": False, "within_tolerance": False})
    out = summarise(rows, RuntimeConfig(), 1.0, 1)
    assert out["final_position_error_mm"]["5"] == {"median": 1.0, "p95": 1.0, "max": 1.0, "count": 1}
