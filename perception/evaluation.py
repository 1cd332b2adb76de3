"""Perception measured against the simulation's ground truth.

Two poses are the *same* when the bodies they describe cover the grid identically (coverage
templates), which folds in rotation bins that look alike (a rectangle turned half a turn) and
objects of identical or congruent shape standing in for each other. ``pose_exact`` lets
interchangeable objects (identical body at the true poses) be matched either way; an
``identity swap`` is an object placed exactly where a *non*-interchangeable object truly is.

Continuous poses (``score_result``) are scored against the simulator's: the distance between body
centres and the yaw difference modulo the body's symmetry, congruent objects matched either way; an
object without a sub-cell estimate is scored on the continuous pose its grid pose stands for.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from npmo.calibration.continuous_pose import BIN_DEG, ContinuousPose, body_radius_m, of_grid_pose, pose_error
from npmo.calibration.workspace import shape_centre_offset
from npmo.policies.footprint import ROTATION_BINS, footprint_offsets_reference
from npmo.policies.problem import Pose, Problem

from .result import DiagnosticKind, ObjectEstimate, PerceptionResult
from .templates import shape_templates


def body_key(shape, pose: Pose) -> frozenset:
    """The cells a body at ``pose`` covers with their covered fractions (rounded), as a set."""
    tpl = shape_templates(tuple(shape))
    off, cov = tpl.cells(pose[2] % 24)
    return frozenset((int(a) + pose[0], int(b) + pose[1], round(float(c), 3)) for (a, b), c in zip(off, cov))


@lru_cache(maxsize=8192)
def _offsets(shape: tuple, r: int) -> np.ndarray:
    """The footprint's offsets at bin ``r`` (one shape and bin at a time: a bench scores hundreds of
    poses of its shapes, each of which a FootprintTable would build for all 24 bins)."""
    out = np.array(footprint_offsets_reference(shape, r), dtype=np.int64).reshape(-1, 2)
    out.flags.writeable = False
    return out


def _footprint(shape, pose: Pose) -> np.ndarray:
    x, y, r = pose
    return _offsets(tuple(map(tuple, shape)), int(r) % ROTATION_BINS) + (x, y)


def _normalised_cover(shape, r: int) -> frozenset:
    return _cover(tuple(map(tuple, shape)), r)


@lru_cache(maxsize=8192)
def _cover(shape: tuple, r: int) -> frozenset:
    off, cov = shape_templates(shape).cells(r)
    a0, b0 = off.min(axis=0)
    return frozenset((int(a - a0), int(b - b0), round(float(c), 3)) for (a, b), c in zip(off, cov))


def congruent(s1, s2) -> bool:
    """Can a body of shape ``s2``, at some pose, cover the grid exactly as ``s1`` does at rotation 0?"""
    if len(set(s1)) != len(set(s2)):
        return False
    k = _normalised_cover(s1, 0)
    return any(_normalised_cover(s2, r) == k for r in range(24))


@dataclass(frozen=True)
class LayoutScore:
    objects: int
    exact: int
    swaps: int
    iou: float
    missing: int
    exact_truths: tuple[int, ...] = ()  # the objects (their true poses) some estimate matched exactly


def occupancy(problem: Problem, poses) -> np.ndarray:
    m = problem.grid_size
    occ = np.zeros((m, m), dtype=bool)
    for shape, pose in zip(problem.shapes, poses):
        if pose is None:
            continue
        cells = _footprint(shape, pose)
        cells = cells[(cells[:, 0] >= 0) & (cells[:, 0] < m) & (cells[:, 1] >= 0) & (cells[:, 1] < m)]
        occ[cells[:, 0], cells[:, 1]] = True
    return occ


def score_layout(problem: Problem, perceived, truth) -> LayoutScore:
    """Exact poses (interchangeable objects matched optimally), swaps, occupancy IoU, missing."""
    from scipy.optimize import linear_sum_assignment

    n = problem.num_objects
    true_keys = [body_key(problem.shapes[j], tuple(truth[j])) for j in range(n)]
    same = np.zeros((n, n), dtype=bool)  # same[i, j]: i perceived where j truly is
    for i in range(n):
        if perceived[i] is None:
            continue
        k = body_key(problem.shapes[i], tuple(perceived[i]))
        for j in range(n):
            same[i, j] = k == true_keys[j]
    rows, cols = linear_sum_assignment(-same.astype(float))
    exact_truths = tuple(sorted(int(j) for i, j in zip(rows, cols) if same[i, j]))
    exact = len(exact_truths)
    fps = [set(map(tuple, _footprint(problem.shapes[j], tuple(truth[j])))) for j in range(n)]
    swaps = 0
    for i in range(n):
        if perceived[i] is None or same[i, i]:
            continue
        mine = set(map(tuple, _footprint(problem.shapes[i], tuple(perceived[i]))))
        for j in range(n):
            if j != i and not same[i, j] and not congruent(problem.shapes[i], problem.shapes[j]):
                inter = len(mine & fps[j])
                if inter and inter / len(mine | fps[j]) > 0.3 and inter > len(mine & fps[i]):
                    swaps += 1
                    break
    p_occ, t_occ = occupancy(problem, perceived), occupancy(problem, truth)
    union = int(np.sum(p_occ | t_occ))
    iou = float(np.sum(p_occ & t_occ)) / union if union else 1.0
    return LayoutScore(n, exact, swaps, iou, sum(p is None for p in perceived), exact_truths)


# -- continuous poses and whole results -----------------------------------------------------------
def turn_between(s_est, s_ref) -> float | None:
    """Degrees to add to a body of ``s_est``'s yaw for the body of ``s_ref`` that covers the grid
    the same way (0 for one shape; None when no turn makes them congruent)."""
    if tuple(s_est) == tuple(s_ref):
        return 0.0
    if len(set(s_est)) != len(set(s_ref)):
        return None
    k = _normalised_cover(s_est, 0)
    r = next((r for r in range(24) if _normalised_cover(s_ref, r) == k), None)
    return None if r is None else r * BIN_DEG


def estimate_pose(shape, estimate: ObjectEstimate, cell_size: float) -> ContinuousPose | None:
    """The estimate's continuous pose, else (no sub-cell fit) the one its grid pose stands for."""
    if estimate.continuous is not None:
        return estimate.continuous
    return None if estimate.pose is None else of_grid_pose(shape, estimate.pose, cell_size)


def continuous_errors(problem: Problem, estimates: Sequence[ObjectEstimate],
                      truth: Sequence[ContinuousPose]) -> tuple[list[float], list[float]]:
    """(position errors in metres, yaw errors in degrees) of every found object against the truth,
    objects of congruent shape matched to the truths that minimise the position errors (as
    ``score_layout`` matches them), yaw modulo the true body's symmetry."""
    from scipy.optimize import linear_sum_assignment

    shapes, n = problem.shapes, problem.num_objects
    found = [i for i in range(n) if estimates[i].pose is not None]
    est = {i: estimate_pose(shapes[i], estimates[i], problem.cell_size) for i in found}
    cost = np.full((len(found), n), 1e6)  # 1 km: a pair that may not be matched
    yaw = np.zeros((len(found), n))
    for row, i in enumerate(found):
        for j in range(n):
            turn = 0.0 if j == i else turn_between(shapes[i], shapes[j])
            if turn is None:
                continue
            e = est[i]
            assert e is not None  # found
            turned = ContinuousPose(e.x_m, e.y_m, (e.yaw_deg + turn) % 360.0)
            cost[row, j], yaw[row, j] = pose_error(shapes[j], turned, truth[j])
    rows, cols = linear_sum_assignment(cost)
    return [float(cost[r, c]) for r, c in zip(rows, cols)], [float(yaw[r, c]) for r, c in zip(rows, cols)]


@dataclass(frozen=True)
class PerceptionScore:
    """One perception result against the truth (the hard suite's figures)."""

    layout: LayoutScore  # grid poses: exact, swaps, IoU, missing
    found: int
    position_errors_m: tuple[float, ...]  # one per found object
    yaw_errors_deg: tuple[float, ...]
    no_continuous: int  # found objects without a sub-cell pose (scored on their grid pose's)
    unsure_splits: int  # MERGED diagnostics left blocking
    near_boundary: int = 0  # objects whose true pose lies within the margins of a rounding boundary
    exact_clear: int = 0  # exact poses among the other objects (pose_exact where rounding is unambiguous)
    # per error above, the estimate's own one-sigma (m, deg); None without a sub-cell pose
    sigmas: tuple[tuple[float, float] | None, ...] = ()
    # per error above, the body's bounding radius (m): a top's yaw error grows as it shrinks
    radii_m: tuple[float, ...] = ()

    @property
    def recall(self) -> float:
        return self.found / max(self.layout.objects, 1)


# A true pose this near the line between two grid poses rounds either way under errors the goals allow
# (the hard suite's goal medians: 0.5 mm, 0.5 degree); ``exact_clear`` leaves such objects out.
BOUNDARY_MARGIN_M = 0.0005
BOUNDARY_MARGIN_DEG = 0.5


def near_rounding_boundary(shape, pose: ContinuousPose, cell_size: float, margin_m: float = BOUNDARY_MARGIN_M,
                           margin_deg: float = BOUNDARY_MARGIN_DEG) -> bool:
    """Whether ``pose`` lies within the margins of where its nearest grid pose changes (half a cell
    between centres along x or y, half a rotation bin in yaw)."""
    du, dv = shape_centre_offset(shape)

    def to_half(value: float) -> float:  # distance from value to the nearest k + 0.5
        return abs(value - math.floor(value) - 0.5)

    return (to_half(pose.x_m / cell_size - du) * cell_size < margin_m or to_half(pose.y_m / cell_size - dv) * cell_size < margin_m
            or to_half(pose.yaw_deg / BIN_DEG) * BIN_DEG < margin_deg)


def score_result(problem: Problem, result: PerceptionResult, truth_poses: Sequence[Pose],
                 truth: Sequence[ContinuousPose]) -> PerceptionScore:
    """Score ``result`` against the true grid poses (``truth_poses``: each object's nearest) and
    continuous poses (``truth``)."""
    objects = result.objects
    layout = score_layout(problem, [o.pose for o in objects], truth_poses)
    pos, yaw = continuous_errors(problem, objects, truth)
    no_continuous = sum(o.pose is not None and o.continuous is None for o in objects)
    unsure = sum(d.kind is DiagnosticKind.MERGED and d.blocking for d in result.diagnostics)
    near = {j for j in range(problem.num_objects) if near_rounding_boundary(problem.shapes[j], truth[j], problem.cell_size)}
    clear = sum(j not in near for j in layout.exact_truths)
    # continuous_errors gives one error per found object, in their order
    sigmas = tuple(None if o.continuous is None else (o.continuous.sigma_xy_m, o.continuous.sigma_yaw_deg)
                   for o in objects if o.pose is not None)
    radii = tuple(body_radius_m(problem.shapes[i], problem.cell_size) for i, o in enumerate(objects) if o.pose is not None)
    return PerceptionScore(layout, sum(o.pose is not None for o in objects), tuple(pos), tuple(yaw), no_continuous, unsure,
                           len(near), clear, sigmas, radii)


def beyond_two_sigmas(errors: Sequence[float], sigmas: Sequence[float | None], floor: float = 0.0) -> float | None:
    """The share of ``errors`` larger than two of their estimate's sigmas (each combined in
    quadrature with ``floor``), those without a sigma left out: near 0.05 for an honest one-axis
    sigma, and what DONE's margin relies on (:class:`npmo.runtime.target_check.SigmaFloor`). None
    when there is none."""
    pairs = [(e, s) for e, s in zip(errors, sigmas) if s is not None]
    if not pairs:
        return None
    return sum(e > 2.0 * math.hypot(s, floor) for e, s in pairs) / len(pairs)


def spread(values: Sequence[float], scale: float = 1.0, digits: int = 4) -> dict[str, float | None]:
    """``{median, p95, max}`` of ``values`` times ``scale`` (None each when there are none)."""
    if not len(values):
        return {"median": None, "p95": None, "max": None}
    v = np.asarray(values, dtype=float) * scale
    return {"median": round(float(np.median(v)), digits), "p95": round(float(np.percentile(v, 95)), digits),
            "max": round(float(v.max()), digits)}
