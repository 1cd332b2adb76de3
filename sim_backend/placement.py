"""Bodies at continuous poses as oriented rectangles in the grid frame, and the test that none overlap.

A layout off the grid poses (objects a fraction of a cell off, turned a few degrees, pressed against
each other) cannot be checked on cells. Here a body is what MuJoCo collides: the rectangles of its
merged cells (:func:`~npmo.sim_backend.scene.merge_cells`) with their outer faces pulled in by the
scene's clearance, placed at the body centre and yaw of a
:class:`~npmo.calibration.continuous_pose.ContinuousPose`; a wall is its merged cells at full size.
Two rectangles overlap when they interpenetrate by more than ``tolerance_m`` along every
separating axis (the separating axis test; touching is not overlapping). Used by
:meth:`SimWorkcell.place_objects <npmo.sim_backend.workcell.SimWorkcell.place_objects>` before it
places anything, and by the hard perception layouts to slide a body until it touches another.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from functools import lru_cache

import numpy as np

from npmo.calibration.continuous_pose import ContinuousPose

from .scene import _outer_sides, merge_cells

Rects = np.ndarray  # (k, 4, 2) corners in the grid frame (metres), counter-clockwise
# MuJoCo resolves a 1 um interpenetration of resting boxes without moving them visibly; more than that
# is an overlap the placement refuses.
OVERLAP_TOLERANCE_M = 1e-6


def body_rects(shape, pose: ContinuousPose, cell_size: float, clearance_m: float = 0.0) -> Rects:
    """The rectangles of a body of ``shape`` at ``pose`` (its collision boxes with ``clearance_m``;
    0 gives the full cells, what the camera sees)."""
    key = shape if isinstance(shape, tuple) else tuple((int(a), int(b)) for a, b in shape)
    local = _local_rects(key, float(cell_size), float(clearance_m))
    yaw = math.radians(pose.yaw_deg)
    rot = np.array([[math.cos(yaw), -math.sin(yaw)], [math.sin(yaw), math.cos(yaw)]])
    return local @ rot.T + (pose.x_m, pose.y_m)


@lru_cache(maxsize=4096)
def _local_rects(shape: tuple[tuple[int, int], ...], cell_size: float, clearance_m: float) -> np.ndarray:
    """The body's rectangles in its own frame (origin at the body centre), read-only."""
    a_vals = [a for a, _ in shape]
    b_vals = [b for _, b in shape]
    ca, cb = (min(a_vals) + max(a_vals)) / 2.0, (min(b_vals) + max(b_vals)) / 2.0
    local = []
    for a0, b0, a1, b1 in merge_cells(shape):
        lo_a, hi_a, lo_b, hi_b = _outer_sides(shape, a0, b0, a1, b1, clearance_m)
        # cell (a, b)'s centre is at ((a - ca) c, (b - cb) c) in the body frame (scene._add_object)
        u0, u1 = (a0 - 0.5 - ca) * cell_size + lo_a, (a1 + 0.5 - ca) * cell_size - hi_a
        v0, v1 = (b0 - 0.5 - cb) * cell_size + lo_b, (b1 + 0.5 - cb) * cell_size - hi_b
        local.append(((u0, v0), (u1, v0), (u1, v1), (u0, v1)))
    out = np.asarray(local, dtype=float)
    out.flags.writeable = False
    return out


def wall_rects(walls, cell_size: float) -> Rects:
    """The walls' merged cells as rectangles (grid frame); (0, 4, 2) without walls."""
    rects = [((i0 * cell_size, j0 * cell_size), ((i1 + 1) * cell_size, j0 * cell_size),
              ((i1 + 1) * cell_size, (j1 + 1) * cell_size), (i0 * cell_size, (j1 + 1) * cell_size))
             for i0, j0, i1, j1 in (merge_cells(walls) if len(walls) else [])]
    return np.asarray(rects, dtype=float).reshape(-1, 4, 2)


def _axes(rects: Rects) -> np.ndarray:
    """(k, 2, 2): each rectangle's two edge directions, unit length."""
    edges = np.stack([rects[:, 1] - rects[:, 0], rects[:, 3] - rects[:, 0]], axis=1)
    return edges / np.linalg.norm(edges, axis=2, keepdims=True)


def rects_overlap(a: Rects, b: Rects, tolerance_m: float = OVERLAP_TOLERANCE_M) -> np.ndarray:
    """(len(a), len(b)) bool: which rectangle of ``a`` interpenetrates which of ``b`` by more than
    ``tolerance_m`` (the separating axis test on the four edge directions of each pair)."""
    if len(a) == 0 or len(b) == 0:
        return np.zeros((len(a), len(b)), dtype=bool)
    axes = np.concatenate(np.broadcast_arrays(_axes(a)[:, None], _axes(b)[None, :]), axis=2)  # (n, m, 4, 2)
    pa = np.einsum("nkd,nmad->nmak", a, axes)  # a's corners on each axis: (n, m, 4 axes, 4 corners)
    pb = np.einsum("mkd,nmad->nmak", b, axes)
    depth = np.minimum(pa.max(-1), pb.max(-1)) - np.maximum(pa.min(-1), pb.min(-1))
    return np.all(depth > tolerance_m, axis=-1)


def _circle(rects: Rects) -> tuple[np.ndarray, float]:
    centre = rects.reshape(-1, 2).mean(axis=0)
    return centre, float(np.linalg.norm(rects.reshape(-1, 2) - centre, axis=1).max())


def collides(body: Rects, others: Sequence[Rects], walls: Rects, tolerance_m: float = OVERLAP_TOLERANCE_M) -> list[int]:
    """Which of ``others`` ``body`` overlaps (their indices), and -1 when it overlaps a wall."""
    centre, radius = _circle(body)
    hits = []
    for j, other in enumerate(others):
        c, r = _circle(other)
        if np.linalg.norm(c - centre) <= radius + r and rects_overlap(body, other, tolerance_m).any():
            hits.append(j)
    if len(walls):
        near = np.linalg.norm(walls.mean(axis=1) - centre, axis=1) <= radius + np.linalg.norm(walls[:, 0] - walls[:, 2], axis=1)
        if near.any() and rects_overlap(body, walls[near], tolerance_m).any():
            hits.append(-1)
    return hits


def overlaps(bodies: Sequence[Rects], walls: Rects, tolerance_m: float = OVERLAP_TOLERANCE_M) -> list[tuple[int, int]]:
    """Every overlapping pair ``(i, j)``, i < j, of ``bodies``, and ``(i, -1)`` for a body in a wall."""
    pairs = []
    for i, body in enumerate(bodies):
        for j in collides(body, bodies[i + 1:], walls, tolerance_m):
            pairs.append((i, -1 if j < 0 else i + 1 + j))
    return pairs


def inside(body: Rects, side_m: float, margin_m: float = 0.0) -> bool:
    """Whether every corner of ``body`` lies on the grid (``[margin, side - margin]`` on both axes)."""
    return bool(np.all(body >= margin_m) and np.all(body <= side_m - margin_m))
