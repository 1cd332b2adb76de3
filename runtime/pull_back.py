"""Where to push an object that lies partly off the grid back to: the nearest free grid pose.

A bump from a neighbour's push can leave a body on the table but partly outside the grid, where the
planner (whose grid it is) cannot take it. Rather than giving up on the look, the cycle pushes it
back inside with a corrective press-slip (:func:`~npmo.runtime.push_path.plan_correction`) to the
grid pose nearest its continuous pose whose footprint lies inside the grid, off the walls and off
every other object; the planner then goes on from there.
"""

from __future__ import annotations

from collections.abc import Mapping

from npmo.calibration.continuous_pose import BIN_DEG, ContinuousPose, of_grid_pose, pose_error, rounded
from npmo.policies.footprint import ROTATION_BINS, footprint_cells
from npmo.policies.problem import Problem

Pose = tuple[int, int, int]
SEARCH_CELLS = 8  # how far (cells) beyond half the body's extent a free pose is looked for: a large
# tile whose centre was shoved past the grid's edge must come back by half its size and more


def nearest_free_pose(problem: Problem, obj: int, start: ContinuousPose, others: Mapping[int, Pose],
                      cell_size: float) -> Pose | None:
    """The grid pose for object ``obj`` nearest ``start`` (centre distance, then turn) whose
    footprint is inside the grid and covers no wall and no cell of ``others`` (object -> grid
    pose); None when there is none within ``SEARCH_CELLS`` beyond half its extent."""
    shape, n = problem.shapes[obj], problem.grid_size
    taken = set(problem.walls)
    for j, pose in others.items():
        if j != obj:
            taken.update(footprint_cells(problem.shapes[j], *pose))
    x0, y0, r0 = rounded(shape, start, cell_size)
    extent = max(max(a for a, _ in shape) - min(a for a, _ in shape), max(b for _, b in shape) - min(b for _, b in shape)) + 1
    reach = SEARCH_CELLS + (extent + 1) // 2
    best: tuple[float, float, Pose] | None = None
    for dr in (0, -1, 1):
        r = (r0 + dr) % ROTATION_BINS
        for x in range(x0 - reach, x0 + reach + 1):
            for y in range(y0 - reach, y0 + reach + 1):
                cells = footprint_cells(shape, x, y, r)
                if any(not (0 <= a < n and 0 <= b < n) or (a, b) in taken for a, b in cells):
                    continue
                dist, turn = pose_error(shape, of_grid_pose(shape, (x, y, r), cell_size), start)
                key = (round(dist / cell_size, 6), turn)
                if best is None or key < best[:2]:
                    best = (key[0], key[1], (x, y, r))
    if best is None or best[1] > 1.5 * BIN_DEG:
        return None
    return best[2]
