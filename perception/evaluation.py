"""Perception measured against the simulation's ground truth.

Two poses are the *same* when the bodies they describe cover the grid identically (coverage
templates), which folds in rotation bins that look alike (a rectangle turned half a turn) and
objects of identical or congruent shape standing in for each other. ``pose_exact`` lets
interchangeable objects (identical body at the true poses) be matched either way; an
``identity swap`` is an object placed exactly where a *non*-interchangeable object truly is.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from npmo.policies.footprint import FootprintTable
from npmo.policies.problem import Pose, Problem

from .templates import shape_templates


def body_key(shape, pose: Pose) -> frozenset:
    """The cells a body at ``pose`` covers with their covered fractions (rounded), as a set."""
    tpl = shape_templates(tuple(shape))
    off, cov = tpl.cells(pose[2] % 24)
    return frozenset((int(a) + pose[0], int(b) + pose[1], round(float(c), 3)) for (a, b), c in zip(off, cov))


def _footprint(shape, pose: Pose) -> np.ndarray:
    t = FootprintTable.build(shape)
    x, y, r = pose
    return t.offsets[r, : t.counts[r]] + (x, y)


def _normalised_cover(shape, r: int) -> frozenset:
    off, cov = shape_templates(tuple(shape)).cells(r)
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


def occupancy(problem: Problem, poses) -> np.ndarray:
    m = problem.grid_size
    occ = np.zeros((m, m), dtype=bool)
    for shape, pose in zip(problem.shapes, poses):
        if pose is None:
            continue
        t = FootprintTable.build(shape)
        x, y, r = pose
        cells = t.offsets[r, : t.counts[r]] + (x, y)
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
    exact = int(sum(same[i, j] for i, j in zip(rows, cols)))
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
    return LayoutScore(n, exact, swaps, iou, sum(p is None for p in perceived))
