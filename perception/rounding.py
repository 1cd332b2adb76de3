"""Grid poses for touching bodies that do not overlap on the grid.

Rounded one by one, the continuous poses of two bodies pressed against each other (or against a
wall) a fraction of a cell off the grid may give footprints that share a cell, although the bodies
themselves never overlap: the planner cannot take such a layout. Then each body involved may take,
instead of its nearest grid pose, one of the grid poses around its continuous pose (the cell below
or above in x and in y, the bin on either side of its turn), the nearest that clears the overlap;
a layout still overlapping after that is reported invalid, as before.
"""

from __future__ import annotations

import itertools
import math

import numpy as np

from npmo.calibration.continuous_pose import BIN_DEG, ContinuousPose, of_grid_pose, yaw_difference_deg
from npmo.calibration.workspace import shape_centre_offset
from npmo.policies.footprint import ROTATION_BINS

from .scene_model import SceneModel

Pose = tuple[int, int, int]
ROUNDS = 3  # passes over the overlapping bodies at most


def _cells_by_owner(scene: SceneModel, poses: list[Pose | None]) -> dict[tuple[int, int], list[int]]:
    owners: dict[tuple[int, int], list[int]] = {}
    for i, q in enumerate(poses):
        if q is not None:
            for x, y in scene.footprint(i, q):
                owners.setdefault((int(x), int(y)), []).append(i)
    return owners


def _clashes_of(scene: SceneModel, poses: list[Pose | None], i: int, owners: dict[tuple[int, int], list[int]]) -> int:
    """Cells of body i's footprint that another body or a wall also covers."""
    q = poses[i]
    if q is None:
        return 0
    m = scene.problem.grid_size
    count = 0
    for x, y in scene.footprint(i, q):
        x, y = int(x), int(y)
        on_wall = 0 <= x < m and 0 <= y < m and bool(scene.walls_grid[x, y])
        if on_wall or any(j != i for j in owners.get((x, y), ())):
            count += 1
    return count


def _candidates(shape, pose: ContinuousPose, cell_size: float) -> list[tuple[float, Pose]]:
    """The grid poses around a continuous pose, nearest first (distance in cells plus bins)."""
    du, dv = shape_centre_offset(shape)
    fx, fy, fr = pose.x_m / cell_size - du, pose.y_m / cell_size - dv, pose.yaw_deg / BIN_DEG
    out = []
    for x, y, r in itertools.product((math.floor(fx), math.ceil(fx)), (math.floor(fy), math.ceil(fy)),
                                     (math.floor(fr), math.ceil(fr))):
        q = (int(x), int(y), int(r) % ROTATION_BINS)
        g = of_grid_pose(shape, q, cell_size)
        cost = (math.hypot(g.x_m - pose.x_m, g.y_m - pose.y_m) / cell_size
                + yaw_difference_deg(g.yaw_deg, pose.yaw_deg) / BIN_DEG)
        out.append((cost, q))
    return sorted(set(out))


def without_overlaps(scene: SceneModel, poses: list[Pose | None], continuous: list[ContinuousPose | None],
                     cell_size: float) -> list[Pose | None]:
    """``poses`` with overlapping bodies moved to the nearest grid poses around their continuous ones
    that overlap less (module docstring); unchanged where nothing overlaps. One body moves at a time:
    of all the moves that lower the overlapping cells, the one that strays least from its continuous
    pose (so of two touching bodies, the one nearer its rounding boundary gives way)."""
    out = list(poses)
    for _ in range(ROUNDS * max(1, len(out))):
        owners = _cells_by_owner(scene, out)
        clashing = {i: _clashes_of(scene, out, i, owners) for i in range(len(out))}
        clashing = {i: n for i, n in clashing.items() if n > 0 and continuous[i] is not None}
        if not clashing:
            break
        total = sum(clashing.values())
        best: tuple[int, float, int, Pose] | None = None
        for i in clashing:
            pose = continuous[i]
            assert pose is not None  # clashing holds only bodies with a continuous pose
            options = _candidates(scene.problem.shapes[i], pose, cell_size)
            current = next((cost for cost, q in options if q == out[i]), 0.0)
            for cost, q in options:
                if q == out[i]:
                    continue
                trial = list(out)
                trial[i] = q
                owners_t = _cells_by_owner(scene, trial)
                after = sum(_clashes_of(scene, trial, j, owners_t) for j in range(len(trial)))
                key = (after, cost - current, i, q)
                if after < total and (best is None or key < best):
                    best = key
        if best is None:
            break
        out[best[2]] = best[3]
    return out


def overlapping(scene: SceneModel, poses: list[Pose | None]) -> np.ndarray:
    """(n,) bool: bodies whose footprints share a cell with another body or a wall."""
    owners = _cells_by_owner(scene, poses)
    return np.array([_clashes_of(scene, poses, i, owners) > 0 for i in range(len(poses))])
