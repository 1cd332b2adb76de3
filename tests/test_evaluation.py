"""Perception's scores (:mod:`npmo.perception.evaluation`) on synthetic results whose figures are
known by hand: recall, exact poses, continuous errors (with and without a sub-cell estimate,
symmetric and congruent bodies), unsure splits, spreads."""

from __future__ import annotations

import numpy as np
import pytest

from npmo.calibration.continuous_pose import ContinuousPose, of_grid_pose
from npmo.perception.evaluation import (beyond_two_sigmas, continuous_errors, near_rounding_boundary, score_result, spread,
                                        turn_between)
from npmo.perception.result import Diagnostic, DiagnosticKind, ObjectEstimate, PerceptionResult
from npmo.perception.table_plane import TablePlane
from npmo.policies.problem import Problem

C = 0.0045
RECT = tuple((a, b) for a in range(4) for b in range(2))  # 4 x 2: half-turn symmetric
ELL = ((0, 0), (1, 0), (2, 0), (0, 1))  # no symmetry
TALL = tuple((a, b) for a in range(2) for b in range(4))  # RECT turned a quarter
SQUARE = tuple((a, b) for a in range(3) for b in range(3))


def _result(objects, diagnostics=()) -> PerceptionResult:
    plane = TablePlane(np.array([0.0, 0.0, 1.0]), 0.0, 0, 0, False, 0.0)
    return PerceptionResult(tuple(objects), None, tuple(diagnostics), plane, np.zeros((64, 64), np.int8),
                            np.zeros((64, 64), np.float32))


def _est(i, pose, continuous=None):
    return ObjectEstimate(i, f"object {i}", pose, 0.9, 0.0, 0.0, continuous=continuous)


def test_turn_between_congruent_shapes():
    assert turn_between(RECT, RECT) == 0.0
    assert turn_between(RECT, TALL) in (90.0, 270.0)
    assert turn_between(RECT, SQUARE) is None and turn_between(RECT, ELL) is None


def test_score_result_on_a_synthetic_layout():
    problem = Problem(shapes=(RECT, ELL, SQUARE), initial=((5, 5, 0), (20, 20, 0), (40, 40, 0)),
                      target=((5, 5, 0), (20, 20, 0), (40, 40, 0)))
    truth_poses = [(5, 5, 0), (20, 20, 1), (40, 40, 0)]
    g0, g1, g2 = (of_grid_pose(s, p, C) for s, p in zip(problem.shapes, problem.initial))
    truth = [ContinuousPose(g0.x_m + 3e-4, g0.y_m, 182.0), ContinuousPose(g1.x_m, g1.y_m, 14.0), g2]
    objects = [
        # a sub-cell estimate 0.1 mm off in x and 1 degree off the truth's 182 (a half turn is the same body)
        _est(0, (5, 5, 0), ContinuousPose(g0.x_m + 4e-4, g0.y_m, 1.0, 2e-5, 0.4)),
        # no sub-cell fit: scored on the grid pose's continuous pose (yaw 15) against 14 degrees
        _est(1, (20, 20, 1)),
        _est(2, None),  # missing
    ]
    merged = Diagnostic(DiagnosticKind.MERGED, "unsure", ("object 0", "object 1"), blocking=True)
    settled = Diagnostic(DiagnosticKind.MERGED, "settled", ("object 0",), blocking=False)
    score = score_result(problem, _result(objects, (merged, settled)), truth_poses, truth)
    assert score.found == 2 and score.recall == pytest.approx(2 / 3)
    assert score.layout.exact == 2 and score.layout.missing == 1 and score.layout.swaps == 0
    assert score.no_continuous == 1 and score.unsure_splits == 1
    assert score.position_errors_m == pytest.approx((1e-4, 0.0), abs=1e-12)
    assert score.yaw_errors_deg == pytest.approx((1.0, 1.0))
    assert score.near_boundary == 0 and score.exact_clear == 2
    assert score.sigmas == (pytest.approx((2e-5, 0.4)), None)  # one per error; none without a sub-cell pose


def test_beyond_two_sigmas_with_and_without_a_floor():
    errors, sigmas = [1e-4, 5e-4, 3e-4, 9e-4], [1e-4, 1e-4, None, 4e-4]
    assert beyond_two_sigmas(errors, sigmas) == pytest.approx(2 / 3)  # 0.5 > 0.2 and 0.9 > 0.8 mm; no sigma: left out
    # with 0.3 mm in quadrature: 2 x 0.32 and 2 x 0.5 mm, none beyond
    assert beyond_two_sigmas(errors, sigmas, 3e-4) == 0.0
    assert beyond_two_sigmas([1e-3], [None]) is None


def test_near_rounding_boundary():
    g = of_grid_pose(RECT, (5, 5, 0), C)  # RECT's centre lies on a cell corner (even sides)
    assert not near_rounding_boundary(RECT, g, C)
    assert near_rounding_boundary(RECT, ContinuousPose(g.x_m + C / 2 - 4e-4, g.y_m, 0.0), C)  # 0.4 mm short of half a cell
    assert not near_rounding_boundary(RECT, ContinuousPose(g.x_m + C / 2 - 6e-4, g.y_m, 0.0), C)
    assert near_rounding_boundary(RECT, ContinuousPose(g.x_m, g.y_m, 7.2), C)  # 0.3 deg from 7.5
    assert not near_rounding_boundary(RECT, ContinuousPose(g.x_m, g.y_m, 6.8), C)


def test_congruent_objects_swapped_are_scored_on_the_body_they_stand_for():
    problem = Problem(shapes=(RECT, TALL), initial=((5, 5, 0), (30, 30, 0)), target=((5, 5, 0), (30, 30, 0)))
    truth = [of_grid_pose(RECT, (5, 5, 0), C), of_grid_pose(TALL, (30, 30, 0), C)]
    t0, t1 = truth
    turn = turn_between(RECT, TALL)
    assert turn is not None
    # RECT estimated where TALL lies (turned so it covers the same cells) and TALL where RECT lies
    swapped = [_est(0, (30, 30, 6), ContinuousPose(t1.x_m, t1.y_m, (360.0 - turn) % 360.0 + 0.5)),
               _est(1, (5, 5, 6), ContinuousPose(t0.x_m, t0.y_m, turn % 360.0))]
    pos, yaw = continuous_errors(problem, swapped, truth)
    assert pos == pytest.approx([0.0, 0.0], abs=1e-12) and sorted(yaw) == pytest.approx([0.0, 0.5])


def test_spread_in_other_units():
    assert spread([1e-3, 2e-3, 3e-3, 4e-3], 1e3) == {"median": 2.5, "p95": 3.85, "max": 4.0}
    assert spread([]) == {"median": None, "p95": None, "max": None}
