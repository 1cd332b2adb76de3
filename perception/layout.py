"""The perceived poses as the planner's layout: ``problem.with_initial(poses)``, checked vectorised.

``Problem.with_initial`` validates every footprint cell in Python; perception checks the same
(inside the grid, off the walls, no overlap; the first failure in the same order, with the same
message) on arrays, then builds the layout with ``Problem.with_checked_initial``. The targets,
walls and shapes were validated with the problem.
"""

from __future__ import annotations

import numpy as np

from npmo.policies.problem import Pose, Problem, ProblemError

from .scene_model import SceneModel


def checked_layout(scene: SceneModel, poses: list[Pose]) -> Problem:
    """The scenario with ``poses`` as its initial layout; ``ProblemError`` as ``with_initial`` would raise it."""
    problem, m = scene.problem, scene.problem.grid_size
    cells = [scene.footprint(i, q) for i, q in enumerate(poses)]
    owner = np.repeat(np.arange(len(cells)), [len(c) for c in cells])
    all_cells = np.concatenate(cells, 0)
    inside = (all_cells[:, 0] >= 0) & (all_cells[:, 0] < m) & (all_cells[:, 1] >= 0) & (all_cells[:, 1] < m)
    # a cell outside the grid gets a flat index of its own (negative), so it never overlaps another
    flat = np.where(inside, all_cells[:, 0] * m + all_cells[:, 1], -1 - np.arange(len(all_cells)))
    wall = np.zeros(len(all_cells), dtype=bool)
    wall[inside] = scene.walls_grid.ravel()[flat[inside]]
    _unique, first, inverse = np.unique(flat, return_index=True, return_inverse=True)
    first_owner_entry = first[inverse.ravel()]
    bad = ~inside | wall | (first_owner_entry < np.arange(len(all_cells)))
    if np.any(bad):
        k = int(np.argmax(bad))
        i = int(owner[k])
        cell = (int(all_cells[k, 0]), int(all_cells[k, 1]))
        where = f"{problem.names[i]}: initial footprint at {[int(v) for v in poses[i]]}"
        if not inside[k]:
            raise ProblemError(f"{where} covers cell {cell} outside the {m} x {m} grid")
        if wall[k]:
            raise ProblemError(f"{where} covers wall cell {cell}")
        raise ProblemError(f"{where} overlaps {problem.names[int(owner[first_owner_entry[k]])]} at cell {cell}")
    return problem.with_checked_initial(poses)
