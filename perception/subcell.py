"""Sub-cell poses: each found object's continuous pose fitted to the pixels of every view.

The cell-level stages place each object on a grid pose (the cell and the 15-degree bin whose
coverage best explains the height map). From there this stage moves the body continuously (x, y,
yaw) to where its top face best explains the pixels (``subcell_kernels``: ray reasoning at the top
plane, colour, no overlap with neighbours), twice over all objects so that touching objects settle
against each other's refined poses. The uncertainty comes from the score's curvature at the
optimum (a heuristic: the score counts samples, not independent measurements, so it is an order of
magnitude, checked against ground truth by ``npmo bench perception --suite hard``). An object the
views barely see keeps its grid pose, with half a cell of uncertainty.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from npmo.calibration.continuous_pose import ContinuousPose, of_grid_pose

from .color_classes import ColorClasses
from .fitting import FittedPoses
from .scene_model import SceneModel
from .subcell_kernels import Body, Neighbours, SearchResult, SearchSteps, ViewStack, score_falls, search_pose

SAMPLES_PER_CELL = 6  # per side: 36 sample points on each cell of a top face
BAND_M = 0.003  # only points this near the outline are sampled (a fit starts within half a cell)
MIN_SEEN_SHARE = 0.25  # of a body's samples, this share must be seen (by some view) to refine it
NEAR_MARGIN_M = 0.003  # bodies whose bounding circles come this close are neighbours
PASSES = 2
STEPS = SearchSteps(start_m=0.001, start_rad=math.radians(2.0), min_m=0.00006, min_rad=math.radians(0.06), max_rounds=8)
# the second pass starts where the first ended, beside neighbours that moved a fraction of a millimetre
SETTLE_STEPS = STEPS._replace(start_m=STEPS.start_m / 4, start_rad=STEPS.start_rad / 4)
CURVATURE_STEP_M = 0.0003  # the score's curvature is measured this far (and CURVATURE_STEP_RAD) from the optimum
CURVATURE_STEP_RAD = math.radians(0.5)
CURVATURE_SCALES = (1.0, 2.0, 4.0)  # the step, and wider where the score is flat over it
FLAT_FALL = 1e-6  # a score fall below this is none


@dataclass(frozen=True)
class BodyModel:
    """What the sub-cell fit needs of one object's shape."""

    samples: np.ndarray  # (K, 2) body frame (m)
    bitmap: np.ndarray  # (A, B) uint8
    half_extents: tuple[float, float]
    radius_m: float  # of its bounding circle


def body_model(shape, cell_size: float) -> BodyModel:
    cells = np.array(shape, dtype=np.int64).reshape(-1, 2)
    lo, hi = cells.min(axis=0), cells.max(axis=0)
    half = (hi - lo + 1) * cell_size / 2.0
    bitmap = np.zeros(tuple(hi - lo + 1), dtype=np.uint8)
    bitmap[cells[:, 0] - lo[0], cells[:, 1] - lo[1]] = 1
    return BodyModel(_band_samples(bitmap, cell_size, half), bitmap, (float(half[0]), float(half[1])),
                     float(math.hypot(*half)))


def _band_samples(bitmap: np.ndarray, cell_size: float, half: np.ndarray) -> np.ndarray:
    """Sample points of the top face within ``BAND_M`` of its outline (body frame, m). Points deeper
    inside score the same wherever a fit within the band moves the body, so they are left out."""
    import cv2

    n = SAMPLES_PER_CELL
    fine = np.kron(bitmap, np.ones((n, n), np.uint8))
    inside = cv2.distanceTransform(np.pad(fine, 1), cv2.DIST_L2, 5)[1:-1, 1:-1] * (cell_size / n)
    ia, ib = np.nonzero(fine & (inside <= BAND_M))
    samples = (np.stack([ia, ib], 1) + 0.5) * (cell_size / n) - half
    return np.ascontiguousarray(samples, dtype=np.float64)


@dataclass(frozen=True)
class SubcellFit:
    pose: ContinuousPose
    seen_share: float  # of the body's samples, the share some view could tell something about
    refined: bool  # False: too little seen, the grid pose kept
    tracked: bool = False  # fitted from where it was expected (the cell-level stages had not found it)
    supported_share: float = 0.0  # of its samples, those seen clearly as its top
    contradicted_share: float = 0.0  # those seen clearly as not its top (table, another colour, a neighbour)


def _near(i: int, poses: dict[int, tuple[float, float, float]], bodies: list[BodyModel]) -> list[int]:
    """The bodies whose bounding circles come within ``NEAR_MARGIN_M`` of body i's."""
    return [j for j in poses if j != i and math.hypot(poses[j][0] - poses[i][0], poses[j][1] - poses[i][1])
            < bodies[i].radius_m + bodies[j].radius_m + NEAR_MARGIN_M]


def _neighbours(near: list[int], poses: dict[int, tuple[float, float, float]], bodies: list[BodyModel],
                cell_size: float) -> Neighbours:
    if not near:
        return Neighbours(np.zeros((0, 3)), np.zeros((0, 1, 1), np.uint8), np.zeros((0, 2)), cell_size)
    a = max(bodies[j].bitmap.shape[0] for j in near)
    b = max(bodies[j].bitmap.shape[1] for j in near)
    bitmaps = np.zeros((len(near), a, b), np.uint8)
    for k, j in enumerate(near):
        bm = bodies[j].bitmap
        bitmaps[k, :bm.shape[0], :bm.shape[1]] = bm
    return Neighbours(np.array([poses[j] for j in near], dtype=np.float64), bitmaps,
                      np.array([bodies[j].half_extents for j in near], dtype=np.float64), cell_size)


def _sigma(pose: tuple[float, float, float], best: float, body: Body, views: ViewStack,
           neighbours: Neighbours) -> tuple[float, float]:
    """(sigma_xy m, sigma_yaw rad) from the score's fall-off around the optimum (its curvature, read as
    that of a log-likelihood)."""
    # The score is piecewise constant between pixels: where a step moves no sample across one, the
    # score does not fall at all and the curvature would read as none (an unbounded sigma). Such an
    # axis is measured again at twice and four times the step.
    curvature = np.zeros(3)
    for scale in CURVATURE_SCALES:
        steps = np.array([CURVATURE_STEP_M, CURVATURE_STEP_M, CURVATURE_STEP_RAD]) * scale
        falls = score_falls(pose, best, body, views, neighbours, float(steps[0]), float(steps[2]))
        todo = curvature == 0
        curvature[todo] = np.where(falls[todo] > FLAT_FALL, 2 * falls[todo] / steps[todo] ** 2, 0.0)
        if np.all(curvature > 0):
            break
    steps = np.array([CURVATURE_STEP_M, CURVATURE_STEP_M, CURVATURE_STEP_RAD]) * CURVATURE_SCALES[-1]
    curvature = np.where(curvature > 0, curvature, 2 * FLAT_FALL / steps ** 2)  # flat at every scale
    return math.sqrt(1.0 / curvature[0] + 1.0 / curvature[1]), 1.0 / math.sqrt(curvature[2])


def refine_poses(scene: SceneModel, bodies: list[BodyModel], fitted: FittedPoses, views: ViewStack,
                 colors: ColorClasses | None, cell_size: float,
                 expected: dict[int, ContinuousPose] | None = None) -> dict[int, SubcellFit]:
    """Per object found, its continuous pose (grid frame) fitted to ``views``; and per object of
    ``expected`` (objects the cell-level stages did not find, where the prior expects them) its fit
    from there, marked ``tracked`` (the caller decides whether the evidence keeps it)."""
    shapes = scene.problem.shapes
    start: dict[int, tuple[float, float, float]] = {}
    for i, fit in fitted.fits.items():
        g = of_grid_pose(shapes[i], (fit.x - scene.pad, fit.y - scene.pad, fit.r), cell_size)
        start[i] = (g.x_m, g.y_m, math.radians(g.yaw_deg))
    for i, q in (expected or {}).items():
        start.setdefault(i, (q.x_m, q.y_m, math.radians(q.yaw_deg)))
    poses = dict(start)
    found: dict[int, SearchResult] = {}
    sigmas: dict[int, tuple[float, float]] = {}
    for round_ in range(PASSES):
        for i in sorted(poses):
            near = _near(i, poses, bodies)
            if round_ > 0 and not near:
                continue
            body = Body(bodies[i].samples, colors.object_class[i] if colors is not None else -1, bodies[i].bitmap,
                        np.array(bodies[i].half_extents))
            neighbours = _neighbours(near, poses, bodies, cell_size)
            found[i] = search_pose(poses[i], body, views, neighbours, STEPS if round_ == 0 else SETTLE_STEPS)
            if found[i].seen < MIN_SEEN_SHARE * len(body.samples):
                poses[i] = start[i]
                continue
            poses[i] = (found[i].x, found[i].y, found[i].yaw)
            sigmas[i] = _sigma(poses[i], found[i].score, body, views, neighbours)
    out = {}
    half_cell = cell_size / 2
    for i, (x, y, yaw) in poses.items():
        n = max(1, len(bodies[i].samples))
        seen = min(1.0, found[i].seen / n)
        refined = seen >= MIN_SEEN_SHARE
        s_xy, s_yaw = sigmas[i] if refined else (half_cell, math.radians(7.5))
        out[i] = SubcellFit(ContinuousPose(x, y, math.degrees(yaw) % 360.0, s_xy, math.degrees(s_yaw)), seen, refined,
                            i not in fitted.fits, min(1.0, found[i].supported / n), min(1.0, found[i].contradicted / n))
    return out


COVERAGE_SAMPLES_PER_CELL = 4  # per side: 16 points per cell of a body, binned to measure its coverage


def coverage_at(bodies: list[BodyModel], shapes, fits: dict[int, SubcellFit], size: int, pad: int,
                cell_size: float) -> np.ndarray:
    """(E, E) float32: the share of each extended-grid cell the bodies cover at their sub-cell poses."""
    out = np.zeros(size * size, dtype=np.float64)
    k = (np.arange(COVERAGE_SAMPLES_PER_CELL) + 0.5) / COVERAGE_SAMPLES_PER_CELL
    su, sv = np.meshgrid(k, k, indexing="ij")
    within = np.stack([su.ravel(), sv.ravel()], 1)
    weight = 1.0 / len(within)
    for i, fit in fits.items():
        cells = np.array(shapes[i], dtype=np.float64).reshape(-1, 2)
        local = ((cells - cells.min(axis=0))[:, None, :] + within[None]).reshape(-1, 2) * cell_size
        local -= np.array(bodies[i].half_extents)
        yaw = math.radians(fit.pose.yaw_deg)
        c, s = math.cos(yaw), math.sin(yaw)
        gx = fit.pose.x_m + c * local[:, 0] - s * local[:, 1]
        gy = fit.pose.y_m + s * local[:, 0] + c * local[:, 1]
        ix = np.floor(gx / cell_size).astype(np.int64) + pad
        iy = np.floor(gy / cell_size).astype(np.int64) + pad
        ok = (ix >= 0) & (ix < size) & (iy >= 0) & (iy < size)
        out += np.bincount(ix[ok] * size + iy[ok], minlength=size * size) * weight
    return np.minimum(out, 1.0).reshape(size, size).astype(np.float32)
