"""Where a closer look would settle what one look left in doubt: the points a view from straight
above should centre on (grid frame, metres), most useful first. Objects missing where they were
expected, objects placed with low confidence (an unsure split among them), and unexplained blobs."""

from __future__ import annotations

import math

from npmo.calibration.continuous_pose import of_grid_pose

from .result import DiagnosticKind, PerceptionResult
from .scene_model import Expectation, SceneModel

MAX_POINTS = 3  # points asked for at most per look
SAME_POINT_M = 0.02  # points nearer than this are one (one view sees both)


def points_to_look_at(result: PerceptionResult, scene: SceneModel, expectation: Expectation, cell_size: float,
                      low_confidence: float) -> tuple[tuple[float, float], ...]:
    points: list[tuple[float, float]] = []
    pad = scene.pad
    for estimate in result.objects:
        centre = expectation.prior_centres[estimate.index]
        if estimate.pose is None and centre is not None:
            points.append(((centre[0] - pad) * cell_size, (centre[1] - pad) * cell_size))
    for estimate in result.objects:
        if estimate.pose is not None and estimate.confidence < low_confidence:
            c = estimate.continuous or of_grid_pose(scene.problem.shapes[estimate.index], estimate.pose, cell_size)
            points.append((c.x_m, c.y_m))
    for d in result.of_kind(DiagnosticKind.UNEXPECTED_BLOB):
        if d.cells:
            points.append((sum(x + 0.5 for x, _ in d.cells) / len(d.cells) * cell_size,
                           sum(y + 0.5 for _, y in d.cells) / len(d.cells) * cell_size))
    out: list[tuple[float, float]] = []
    for p in points:
        if all(math.dist(p, q) > SAME_POINT_M for q in out):
            out.append((round(p[0], 5), round(p[1], 5)))
    return tuple(out[:MAX_POINTS])
