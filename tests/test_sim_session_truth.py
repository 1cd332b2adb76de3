"""The dry run's ground truth on the continuous pose: MuJoCo's body centre and yaw against the
targets with the config's tolerance (twins, identical shapes of one colour, may trade places; an object off the table is
never within), what the result's JSON and the summary say, and the exit code's criterion."""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")

import pytest  # noqa: E402

from npmo.calibration.continuous_pose import ContinuousPose, of_grid_pose  # noqa: E402
from npmo.policies.colors import NAMED_COLORS  # noqa: E402
from npmo.policies.problem import Problem  # noqa: E402
from npmo.runtime.commands.sim import final_error_table, format_summary  # noqa: E402
from npmo.runtime.session_log import Outcome, SessionResult  # noqa: E402
from npmo.runtime.sim_session import SimSessionResult, ground_truth_errors  # noqa: E402
from npmo.runtime.target_check import Tolerance  # noqa: E402
from npmo.sim_backend.workcell import ObjectTruth, SimWorkcell  # noqa: E402

TOLERANCE = Tolerance(0.002, 3.0)


def rect(w: int, h: int):
    return tuple((a, b) for a in range(w) for b in range(h))


SCENE = Problem(shapes=[rect(3, 3), rect(6, 2), rect(3, 3)], initial=[(10, 10, 0), (30, 30, 0), (45, 45, 0)],
                target=[(20, 20, 0), (40, 12, 6), (20, 45, 0)])


def _truth(problem: Problem, poses, moved: dict[int, tuple[float, float, float]] | None = None,
           off_table: tuple[int, ...] = ()) -> list[ObjectTruth]:
    """MuJoCo's answer for bodies at ``poses``, object i moved by ``moved[i]`` (m, m, deg) below the cell."""
    out = []
    for i, pose in enumerate(poses):
        exact = of_grid_pose(problem.shapes[i], pose, problem.cell_size)
        dx, dy, dyaw = (moved or {}).get(i, (0.0, 0.0, 0.0))
        out.append(ObjectTruth(tuple(pose), 0.0, 0.0, 0.0, i not in off_table,
                               ContinuousPose(exact.x_m + dx, exact.y_m + dy, (exact.yaw_deg + dyaw) % 360)))
    return out


def _result(truth, problem: Problem = SCENE, outcome: Outcome = Outcome.SOLVED) -> SimSessionResult:
    session = SessionResult(outcome, "every object is within the tolerance", 4, [], 0, 0, None, [], 1.0)
    errors = ground_truth_errors(problem, truth, problem.cell_size, TOLERANCE)
    off_table = [problem.names[i] for i, t in enumerate(truth) if not t.on_table]
    return SimSessionResult(session, True, [], 0.1, 2.0, errors, off_table)


def test_objects_at_their_targets_are_within_tolerance():
    result = _result(_truth(SCENE, SCENE.target))
    assert result.within_tolerance and result.not_within() == []
    data = result.to_json()
    assert data["ground_truth_within_tolerance"] is True and data["ground_truth_at_target"] is True
    assert [e["position_error_mm"] for e in data["ground_truth_errors"]] == [0.0, 0.0, 0.0]


def test_an_object_2_3_mm_beside_its_target_is_not_within_tolerance_though_on_its_cell():
    result = _result(_truth(SCENE, SCENE.target, {1: (0.0023, 0.0, 0.0)}))
    assert not result.within_tolerance
    assert result.not_within() == ["object 1 is 2.3 mm and 0.0 deg off its target (tolerance 2 mm, 3 deg)"]
    errors = result.to_json()["ground_truth_errors"]
    assert errors[1]["position_error_mm"] == pytest.approx(2.3) and errors[1]["on_target_cell"]
    assert not errors[1]["within_tolerance"] and errors[0]["within_tolerance"]


def test_a_turn_beyond_the_tolerance_counts_and_a_half_turn_of_a_symmetric_bar_does_not():
    turned = _result(_truth(SCENE, SCENE.target, {1: (0.0, 0.0, 5.0)}))  # the 6x2 bar's yaw tolerance: 4.0 deg
    assert not turned.within_tolerance and "object 1 is 0.0 mm and 5.0 deg off" in turned.not_within()[0]
    flipped = _result(_truth(SCENE, SCENE.target, {1: (0.0, 0.0, 180.0)}))  # a rectangle turned 180 deg is the same body
    assert flipped.within_tolerance, flipped.not_within()


def test_twins_of_one_colour_may_trade_places():
    twins = Problem(shapes=SCENE.shapes, initial=SCENE.initial, target=SCENE.target,
                    colors=[NAMED_COLORS["red"], NAMED_COLORS["blue"], NAMED_COLORS["red"]])
    swapped = [SCENE.target[2], SCENE.target[1], SCENE.target[0]]
    result = _result(_truth(twins, swapped, {0: (0.001, 0.0, 0.0)}), twins)
    assert result.within_tolerance, result.not_within()
    assert result.truth.errors[0].position_m == pytest.approx(0.001)


def test_identical_shapes_of_different_colours_keep_their_own_targets():
    assert SCENE.colors[0] != SCENE.colors[2]  # the default palette tells them apart
    swapped = [SCENE.target[2], SCENE.target[1], SCENE.target[0]]
    result = _result(_truth(SCENE, swapped))
    assert not result.within_tolerance
    assert {line.split(" is ")[0] for line in result.not_within()} == {"object 0", "object 2"}


def test_an_object_off_the_table_is_never_within_tolerance():
    result = _result(_truth(SCENE, SCENE.target, off_table=(2,)))
    assert not result.within_tolerance and result.not_within() == ["object 2 is not upright on the table"]
    assert result.to_json()["ground_truth_errors"][2]["on_table"] is False


def test_the_summary_gives_each_objects_final_true_error_and_marks_the_off_one():
    result = _result(_truth(SCENE, SCENE.target, {1: (0.0, 0.0023, 0.0)}))
    text = format_summary(result)
    assert "ground truth: not within tolerance: object 1 is 2.3 mm" in text
    rows = {" ".join(line.split()[:2]): line for line in final_error_table(result)[2:]}
    assert rows["object 1"].split()[-3:] == ["2.30", "0.00", "OFF"] and "OFF" not in rows["object 0"]
    assert rows["object 0"].split()[2:4] == ["-", "-"]  # nothing perceived in this synthetic session


def test_mujocos_ground_truth_of_a_scene_built_at_its_targets_is_within_tolerance():
    at_target = Problem(shapes=SCENE.shapes, initial=SCENE.target, target=SCENE.target)
    cell = SimWorkcell.build(at_target)
    cell.settle(0.2)
    errors = ground_truth_errors(at_target, cell.ground_truth().objects, cell.workspace.cell_size, TOLERANCE)
    assert errors.done, errors.shortfall()
    assert max(e.position_m for e in errors.errors) < 0.5e-3


def test_a_small_body_may_turn_as_far_as_moves_its_points_half_the_position_tolerance():
    """The yaw tolerance of a body is the configured one (3 deg) or the turn that moves none of its
    points more than 1 mm (half of 2 mm), whichever is more, up to half a rotation bin where the
    next bin covers other cells: 18 deg for a 4.5 mm cube (every bin covers its cell), 4 deg for
    the 6x2 bar, 3 deg for anything longer than 38 mm."""
    from npmo.runtime.target_check import Tolerance, target_error
    from npmo.calibration.continuous_pose import of_grid_pose

    tolerance = Tolerance(0.002, 3.0)
    cube = Problem(shapes=[rect(1, 1), rect(6, 2), rect(12, 1)], initial=[(5, 5, 0), (20, 20, 0), (30, 40, 0)],
                   target=[(5, 5, 0), (20, 20, 0), (30, 40, 0)])
    for i, turn, within in ((0, 15.0, True), (0, 20.0, False), (1, 3.8, True), (1, 4.3, False), (2, 3.2, False)):
        exact = of_grid_pose(cube.shapes[i], cube.target[i], cube.cell_size)
        turned = type(exact)(exact.x_m, exact.y_m, exact.yaw_deg + turn)
        assert target_error(cube, i, cube.target[i], turned, cube.cell_size).within(tolerance) is within, (i, turn)
