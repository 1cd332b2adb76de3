"""Continuous placement (:mod:`npmo.sim_backend.placement`, ``SimWorkcell.place_objects``): the
rectangle test, refusals of overlapping poses, and the truth read back from MuJoCo."""

from __future__ import annotations

import math
import os

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np  # noqa: E402
import pytest  # noqa: E402

from npmo.calibration.continuous_pose import ContinuousPose, of_grid_pose, pose_error  # noqa: E402
from npmo.policies.problem import Problem  # noqa: E402
from npmo.sim_backend.placement import body_rects, overlaps, rects_overlap, wall_rects  # noqa: E402
from npmo.sim_backend.workcell import SimWorkcell  # noqa: E402

C = 0.0045
BAR = tuple((a, 0) for a in range(6))  # 27 x 4.5 mm
SQUARE = tuple((a, b) for a in range(4) for b in range(4))  # 18 mm
ELL = ((0, 0), (1, 0), (2, 0), (0, 1))  # merged into two rectangles


def test_body_rects_cover_the_cells_about_the_body_centre():
    r = body_rects(BAR, ContinuousPose(0.1, 0.2, 0.0), C)
    assert r.shape == (1, 4, 2)
    np.testing.assert_allclose(r[0].min(axis=0), (0.1 - 3 * C, 0.2 - C / 2))
    np.testing.assert_allclose(r[0].max(axis=0), (0.1 + 3 * C, 0.2 + C / 2))
    turned = body_rects(BAR, ContinuousPose(0.1, 0.2, 90.0), C, clearance_m=0.0003)
    np.testing.assert_allclose(turned[0].max(axis=0) - turned[0].min(axis=0), (C - 6e-4, 6 * C - 6e-4), atol=1e-12)
    assert body_rects(ELL, ContinuousPose(0.0, 0.0, 0.0), C).shape[0] == 2


def test_touching_is_not_overlapping_but_a_micrometre_in_is():
    a = body_rects(SQUARE, ContinuousPose(0.0, 0.0, 0.0), C)
    beside = body_rects(SQUARE, ContinuousPose(4 * C, 0.0, 0.0), C)
    into = body_rects(SQUARE, ContinuousPose(4 * C - 5e-6, 0.0, 0.0), C)
    assert not rects_overlap(a, beside).any() and rects_overlap(a, into).all()
    # a square turned 45 degrees, its corner 0.1 mm short of the other's face: no overlap
    half_diag = 2 * C * math.sqrt(2)
    corner = body_rects(SQUARE, ContinuousPose(2 * C + half_diag + 1e-4, 0.0, 45.0), C)
    assert not rects_overlap(a, corner).any()
    corner_in = body_rects(SQUARE, ContinuousPose(2 * C + half_diag - 1e-4, 0.0, 45.0), C)
    assert rects_overlap(a, corner_in).any()


def test_overlaps_names_pairs_and_walls():
    walls = wall_rects(tuple((10, y) for y in range(20)), C)
    bodies = [body_rects(BAR, ContinuousPose(3 * C, 5 * C, 0.0), C),
              body_rects(BAR, ContinuousPose(3 * C + 1e-3, 5 * C + 1e-3, 3.0), C),  # on the first
              body_rects(SQUARE, ContinuousPose(10 * C, 15 * C, 0.0), C),  # in the wall
              body_rects(SQUARE, ContinuousPose(30 * C, 30 * C, 10.0), C)]  # free
    assert overlaps(bodies, walls) == [(0, 1), (2, -1)]


def _problem(walls=()):
    return Problem(shapes=(BAR, SQUARE), initial=((10, 10, 0), (20, 20, 0)), target=((10, 10, 0), (20, 20, 0)), walls=walls)


def test_place_objects_refuses_overlapping_poses_and_moves_nothing():
    wall = tuple((30, y) for y in range(5, 40))
    cell = SimWorkcell.build(_problem(wall))
    before = cell.ground_truth()
    grid = [of_grid_pose(s, p, C) for s, p in zip(cell.problem.shapes, cell.problem.initial)]
    with pytest.raises(ValueError, match="object 0 would overlap object 1"):
        cell.place_objects([grid[0], ContinuousPose(grid[0].x_m + 0.01, grid[0].y_m, 5.0)])
    # the square's face 20 um into the wall at x = 30 cells (its collision box is 0.3 mm inside its cells)
    into_wall = ContinuousPose(28 * C + 0.0003 + 2e-5, 0.1, 0.0)
    with pytest.raises(ValueError, match="object 1 would overlap a wall"):
        cell.place_objects([grid[0], into_wall])
    with pytest.raises(ValueError, match="1 poses for 2 objects"):
        cell.place_objects([grid[0]])
    assert cell.ground_truth() == before


def test_place_objects_puts_bodies_at_continuous_poses_read_back_from_mujoco():
    wall = tuple((30, y) for y in range(5, 40))
    cell = SimWorkcell.build(_problem(wall))
    want = [ContinuousPose(10.3 * C, 11.1 * C, 7.0), ContinuousPose(28 * C + 0.0003 - 2e-5, 0.1, 0.0)]  # pressed on the wall
    cell.place_objects(want, settle_s=0.2)
    truth = cell.ground_truth()
    for shape, w, t in zip(cell.problem.shapes, want, truth.objects):
        pos, yaw = pose_error(shape, t.continuous, w)
        assert pos < 5e-5 and yaw < 0.05 and t.on_table
    assert truth.objects[0].pose == (10, 11, 0)  # 0.6 of a cell off in y (the bar's centre is half a cell up): the next cell; 7 degrees: bin 0
