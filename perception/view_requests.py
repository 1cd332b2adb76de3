"""Where a closer look would settle what one look left in doubt: the points a view from straight
above should centre on (grid frame, metres), most useful first. Objects missing where they were
expected (without a prior: the largest regions a wall hides), objects placed with low confidence
(an unsure split among them), and unexplained blobs."""

from __future__ import annotations

import math

import numpy as np

from npmo.calibration.continuous_pose import of_grid_pose

from .result import DiagnosticKind, PerceptionResult
from .scene_model import Expectation, SceneModel

MAX_POINTS = 3  # points asked for at most per look
SAME_POINT_M = 0.02  # points nearer than this are one (one view sees both)
MIN_HIDDEN_CELLS = 3
UNFITTED_SIGMA_CELLS = 0.4  # a sub-cell pose this uncertain (cells, one sigma) was not fitted  # a hidden region smaller than this holds no object worth a view


def points_to_look_at(result: PerceptionResult, scene: SceneModel, expectation: Expectation, cell_size: float,
                      low_confidence: float, hidden: np.ndarray | None = None) -> tuple[tuple[float, float], ...]:
    """``hidden`` (extended grid): cells where a top would be hidden behind something nearer; with
    objects missing and no prior saying where, the largest such regions are where they may be."""
    points: list[tuple[float, float]] = []
    pad = scene.pad
    unplaced = 0
    for estimate in result.objects:
        centre = expectation.prior_centres[estimate.index]
        if estimate.pose is None and centre is not None:
            points.append(((centre[0] - pad) * cell_size, (centre[1] - pad) * cell_size))
        elif estimate.pose is None:
            unplaced += 1
    if unplaced and hidden is not None:
        points += _hidden_regions(hidden, pad, cell_size, unplaced)
    # objects of an unsure split, and objects kept where expected though little of them was seen (a
    # low confidence alone, near where the grid pose rounds, is not something a view would change)
    unsure = {n for d in result.of_kind(DiagnosticKind.MERGED) if d.blocking for n in d.objects}
    unsure |= {n for d in result.of_kind(DiagnosticKind.LOW_CONFIDENCE) if "kept where expected" in d.message
               for n in d.objects}
    # and objects placed whose sub-cell pose could not be fitted (too little of them seen: a half-cell
    # uncertainty), which "at target" cannot be decided on
    unsure |= {o.name for o in result.objects if o.pose is not None and o.continuous is not None
               and o.continuous.sigma_xy_m >= UNFITTED_SIGMA_CELLS * cell_size}
    for estimate in result.objects:
        if estimate.pose is not None and estimate.name in unsure and (
                estimate.confidence < low_confidence or estimate.continuous is None
                or estimate.continuous.sigma_xy_m >= UNFITTED_SIGMA_CELLS * cell_size):
            c = estimate.continuous or of_grid_pose(scene.problem.shapes[estimate.index], estimate.pose, cell_size)
            points.append((c.x_m, c.y_m))
    for d in result.of_kind(DiagnosticKind.UNEXPECTED_BLOB):
        if d.cells:
            points.append((sum(x + 0.5 for x, _ in d.cells) / len(d.cells) * cell_size,
                           sum(y + 0.5 for _, y in d.cells) / len(d.cells) * cell_size))
    out: list[tuple[float, float]] = []
    for p in points:
        if all(math.dist(p, q) > SAME_POINT_M for q in out):
            out.append((round(float(p[0]), 5), round(float(p[1]), 5)))
    return tuple(out[:MAX_POINTS])


def _hidden_regions(hidden: np.ndarray, pad: int, cell_size: float, count: int) -> list[tuple[float, float]]:
    """Centres (grid frame, m) of the ``count`` largest regions of hidden cells on the grid."""
    import cv2

    grid = hidden[pad:-pad, pad:-pad] if pad else hidden
    n, labels, stats, centroids = cv2.connectedComponentsWithStats(grid.astype(np.uint8), connectivity=8)
    order = sorted(range(1, n), key=lambda k: -stats[k, cv2.CC_STAT_AREA])[:count]
    # centroids are (column, row) = (grid y, grid x) in cells
    return [((centroids[k][1] + 0.5) * cell_size, (centroids[k][0] + 0.5) * cell_size) for k in order
            if stats[k, cv2.CC_STAT_AREA] >= MIN_HIDDEN_CELLS]
