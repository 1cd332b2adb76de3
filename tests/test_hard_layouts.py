"""The hard perception layouts (:mod:`npmo.runtime.hard_layouts`): seeded, of the three kinds in
turn, never overlapping, pushed ones off their cells and turned within the stated bounds, bars
pressed against their walls."""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np  # noqa: E402

from npmo.calibration.continuous_pose import of_grid_pose, yaw_difference_deg  # noqa: E402
from npmo.runtime.hard_layouts import KINDS, TURN_DEG, hard_layout  # noqa: E402
from npmo.sim_backend.placement import body_rects, inside, overlaps, rects_overlap, wall_rects  # noqa: E402
from npmo.sim_backend.scene import SceneConfig  # noqa: E402

CLEARANCE = SceneConfig().object_clearance_m


def _touches(body, obstacles, within_m: float = 1e-4) -> bool:
    """Whether ``body`` moved ``within_m`` along a grid axis would overlap one of ``obstacles``."""
    return any(rects_overlap(body + d, obstacles).any() for d in np.array([(1, 0), (-1, 0), (0, 1), (0, -1)]) * within_m)


def _bodies(layout):
    c = layout.problem.cell_size
    return [body_rects(s, p, c, CLEARANCE) for s, p in zip(layout.problem.shapes, layout.poses)]


def test_layouts_are_seeded_and_take_the_kinds_in_turn():
    a, b = hard_layout(3, 1), hard_layout(3, 1)
    assert a.poses == b.poses and a.problem.shapes == b.problem.shapes
    assert [hard_layout(3, k).kind for k in range(3)] == list(KINDS)
    assert hard_layout(4, 1).poses != a.poses


def test_layouts_never_overlap_and_stay_on_the_grid():
    for k in range(3):
        layout = hard_layout(5, k)
        c, side = layout.problem.cell_size, layout.problem.grid_size * layout.problem.cell_size
        assert 5 <= layout.problem.num_objects <= 20
        assert overlaps(_bodies(layout), wall_rects(layout.problem.walls, c)) == []
        assert all(inside(body_rects(s, p, c), side) for s, p in zip(layout.problem.shapes, layout.poses))


def test_pushed_objects_are_off_their_cells_turned_and_some_pressed():
    layout = hard_layout(5, 1)
    assert layout.kind == "pushed" and layout.pressed > 0
    c = layout.problem.cell_size
    grid = [of_grid_pose(s, p, c) for s, p in zip(layout.problem.shapes, layout.problem.initial)]
    turns = [yaw_difference_deg(p.yaw_deg, g.yaw_deg) for p, g in zip(layout.poses, grid)]
    offsets = [np.hypot(p.x_m - g.x_m, p.y_m - g.y_m) for p, g in zip(layout.poses, grid)]
    assert max(turns) <= TURN_DEG + 1e-9 and sum(t > 1.0 for t in turns) >= len(turns) // 2
    assert sum(o > 0.1 * c for o in offsets) >= len(offsets) // 2
    bodies = _bodies(layout)
    walls = wall_rects(layout.problem.walls, c)
    touching = sum(_touches(b, np.concatenate(bodies[:i] + bodies[i + 1:] + [walls])) for i, b in enumerate(bodies))
    assert touching >= layout.pressed


def test_bars_lie_against_walls():
    layout = hard_layout(5, 2)
    assert layout.kind == "bars" and layout.bars >= 1
    c = layout.problem.cell_size
    walls = wall_rects(layout.problem.walls, c)
    n = layout.problem.num_objects
    for i in range(n - layout.bars, n):
        shape = layout.problem.shapes[i]
        assert min(len({a for a, _ in shape}), len({b for _, b in shape})) == 1 and len(shape) >= 3  # one cell wide
        assert _touches(body_rects(shape, layout.poses[i], c, CLEARANCE), walls)
