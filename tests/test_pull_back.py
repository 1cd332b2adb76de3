"""An object bumped partly off the grid is pushed back to the nearest free grid pose."""

from __future__ import annotations

from npmo.calibration.continuous_pose import ContinuousPose, of_grid_pose
from npmo.policies.footprint import footprint_cells
from npmo.policies.problem import Problem
from npmo.runtime.pull_back import nearest_free_pose

C = 0.0045


def rect(w: int, h: int):
    return tuple((a, b) for a in range(w) for b in range(h))


PROBLEM = Problem(shapes=[rect(3, 2), rect(2, 2)], initial=[(10, 10, 0), (5, 5, 0)], target=[(10, 10, 0), (5, 5, 0)],
                  grid_size=20, walls=((3, 0), (3, 1)))


def test_a_body_half_off_the_edge_goes_to_the_nearest_pose_inside():
    inside = min(x for x in range(-3, 5) if all(a >= 0 for a, _ in footprint_cells(PROBLEM.shapes[0], x, 10, 0)))
    nominal = of_grid_pose(PROBLEM.shapes[0], (inside - 1, 10, 0), C)  # one column off the grid's left edge
    start = ContinuousPose(nominal.x_m + 0.001, nominal.y_m, 2.0)
    assert nearest_free_pose(PROBLEM, 0, start, {1: (5, 5, 0)}, C) == (inside, 10, 0)


def test_the_pose_keeps_clear_of_walls_and_other_objects():
    nominal = of_grid_pose(PROBLEM.shapes[0], (3, -1, 0), C)  # off the bottom edge, where object 1 and walls are near
    goal = nearest_free_pose(PROBLEM, 0, ContinuousPose(nominal.x_m, nominal.y_m, 0.0), {1: (5, 1, 0)}, C)
    assert goal is not None
    cells = set(footprint_cells(PROBLEM.shapes[0], *goal))
    assert all(0 <= a < 20 and 0 <= b < 20 for a, b in cells)
    assert not cells & set(PROBLEM.walls) and not cells & set(footprint_cells(PROBLEM.shapes[1], 5, 1, 0))
    assert abs(goal[0] - 3) + abs(goal[1] + 1) <= 6


def test_no_free_pose_nearby_is_none():
    walled = Problem(shapes=[rect(1, 1)], initial=[(0, 0, 0)], target=[(0, 0, 0)], grid_size=20,
                     walls=tuple((a, b) for a in range(20) for b in range(20) if (a, b) != (0, 0)))
    assert nearest_free_pose(walled, 0, ContinuousPose(-0.02, 0.05, 0.0), {0: (0, 0, 0)}, C) is None


def test_a_long_bar_shoved_with_its_centre_past_the_edge_comes_back_by_half_its_length():
    """A 6 x 30 bar (27 x 135 mm) along y pushed by a neighbour until its centre lies 3 mm past the
    grid's edge needs 15 cells and more to come back inside."""
    big = Problem(shapes=[rect(6, 30)], initial=[(20, 20, 0)], target=[(20, 20, 0)], grid_size=64)
    start = ContinuousPose(0.1, 64 * C + 0.003, 1.0)
    goal = nearest_free_pose(big, 0, start, {}, C)
    assert goal is not None
    cells = footprint_cells(big.shapes[0], *goal)
    assert all(0 <= a < 64 and 0 <= b < 64 for a, b in cells) and max(b for _, b in cells) == 63
