"""Compiled kernels of the sub-cell fit: the evidence score of one body at a continuous pose, summed
over views, and a pattern search for the pose that maximises it.

The score of object i at pose (x, y, yaw) is the sum, over sample points spread evenly over its top
face (body frame, metres), of what each view says about the point's pixel: ``+support`` where the
camera saw a surface at an object top's height there (``support`` in 0..1, blurred over about a
pixel, so the score is smooth below the pixel), times -1 where the colour there is another object's;
``-free`` where the camera saw lower than a top (the ray passed through that point of the top plane
unobstructed: nothing is there); 0 where it could not tell (an invalid pixel, a steep face, something
nearer in front). A point inside a neighbour's body (at the neighbour's current estimate) scores
-1: two rigid bodies never overlap. The tables follow ``kernels.py``'s pattern: named tuples in
Python, plain tuples into the compiled entries.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit

# How much a point seen free counts against a body, relative to a point seen as a top for it. Below 1:
# the free pixels nearest a top begin a pixel or a side face's width beyond its edge, unevenly on its
# two sides, and at full weight they push the fit off centre by a fraction of a pixel; they still
# keep a body off the table it would have to cover.
FREE_WEIGHT = 0.3
CLEAR_VALUE = 0.5  # a sample's evidence beyond this (either way) is clear support or contradiction


class ViewStack(NamedTuple):
    """V views' evidence images, each on its own window of its frame (padded to a common size)."""

    support: np.ndarray  # (V, H, W) float32: top support, 0..1 (blurred)
    free: np.ndarray  # (V, H, W) float32: seen lower than a top, 0..1 (blurred)
    classes: np.ndarray  # (V, H, W) int8: colour class of a top pixel (-1: unknown, no colour)
    sizes: np.ndarray  # (V, 2) int64: each window's rows and columns
    origins: np.ndarray  # (V, 2) float64: the window's first row and column in its frame
    intrinsics: np.ndarray  # (V, 4) float64: fx, fy, cx, cy
    rotations: np.ndarray  # (V, 3, 3) float64: R_cam_grid
    translations: np.ndarray  # (V, 3) float64: t_cam_grid
    planes: np.ndarray  # (V, 4) float64: the table n (grid frame), d: height of p is n.p + d
    top_height: float  # the objects' height (m): the sampled face lies this high above the table
    points: np.ndarray  # (P, 2) float64: every view's top pixels in the grid frame (m), sorted by x
    point_classes: np.ndarray  # (P,) int8: their colour classes (-1 unknown)
    point_weight: float  # what one top pixel no body covers costs (1 / views: each view sees it once)


class Neighbours(NamedTuple):
    """Bodies a pose must not overlap: their current poses and shapes as bitmaps of cells."""

    poses: np.ndarray  # (J, 3) float64: x, y (m, grid frame), yaw (rad)
    bitmaps: np.ndarray  # (J, A, B) uint8: 1 where the body has a cell (local cell a - a_min, b - b_min)
    half_extents: np.ndarray  # (J, 2) float64: half the bounding box (m) along the body's a and b axes
    cell_size: float


class Body(NamedTuple):
    """The object being fitted."""

    samples: np.ndarray  # (K, 2) float64: points on its top face, body frame (m), about its centre
    color_class: int  # its colour class (-1: none known)
    bitmap: np.ndarray  # (A, B) uint8: its cells (local cell a - a_min, b - b_min)
    half_extents: np.ndarray  # (2,) float64: half its bounding box (m) along its a and b axes


@njit(cache=True)
def _camera_affine(rots, trans, planes, top_h):
    """(V, 3, 3): per view, camera coordinates of the top-plane point above grid (x, y) as
    ``A @ (x, y, 1)`` (the plane's height folded in: z = (top_h - d - n0 x - n1 y) / n2)."""
    out = np.zeros((rots.shape[0], 3, 3))
    for v in range(rots.shape[0]):
        n0, n1, n2, d = planes[v, 0], planes[v, 1], planes[v, 2], planes[v, 3]
        zx, zy, z0 = -n0 / n2, -n1 / n2, (top_h - d) / n2
        for r in range(3):
            out[v, r, 0] = rots[v, r, 0] + rots[v, r, 2] * zx
            out[v, r, 1] = rots[v, r, 1] + rots[v, r, 2] * zy
            out[v, r, 2] = rots[v, r, 2] * z0 + trans[v, r]
    return out


@njit(cache=True)
def _inside_neighbour(px, py, nposes, trig, bitmaps, halves, cell):
    for j in range(nposes.shape[0]):
        dx = px - nposes[j, 0]
        dy = py - nposes[j, 1]
        if dx * dx + dy * dy > trig[j, 2]:
            continue
        a = trig[j, 0] * dx + trig[j, 1] * dy + halves[j, 0]
        b = -trig[j, 1] * dx + trig[j, 0] * dy + halves[j, 1]
        if a < 0.0 or b < 0.0:
            continue
        ia = int(a / cell)
        ib = int(b / cell)
        if ia < bitmaps.shape[1] and ib < bitmaps.shape[2] and bitmaps[j, ia, ib] != 0:
            return True
    return False


@njit(cache=True)
def _uncovered(x, y, c, s, my_class, shape, points, pclasses, nposes, trig, bitmaps, halves, cell):
    """Top pixels of this body's colour (or unknown) near it that neither it nor a neighbour covers:
    what the body leaves unexplained (without this, a body half hidden behind a wall slides toward
    the side still seen, where its outline's samples find more support)."""
    bitmap, half_a, half_b = shape
    reach = np.sqrt(half_a * half_a + half_b * half_b) + cell
    lo = np.searchsorted(points[:, 0], x - reach)
    hi = np.searchsorted(points[:, 0], x + reach)
    count = 0
    for k in range(lo, hi):
        px = points[k, 0]
        py = points[k, 1]
        if abs(py - y) > reach:
            continue
        if my_class >= 0 and pclasses[k] >= 0 and pclasses[k] != my_class:
            continue
        dx = px - x
        dy = py - y
        if dx * dx + dy * dy > reach * reach:
            continue
        a = c * dx + s * dy + half_a
        b = -s * dx + c * dy + half_b
        if a >= 0.0 and b >= 0.0:
            ia = int(a / cell)
            ib = int(b / cell)
            if ia < bitmap.shape[0] and ib < bitmap.shape[1] and bitmap[ia, ib] != 0:
                continue
        if nposes.shape[0] > 0 and _inside_neighbour(px, py, nposes, trig, bitmaps, halves, cell):
            continue
        count += 1
    return count


@njit(cache=True)
def _score(x, y, yaw, samples, my_class, shape, views, neighbours):
    support, free, classes, sizes, origins, intr, rots, trans, planes, top_h, points, pclasses, pweight = views
    nposes, bitmaps, halves, cell = neighbours
    cam = _camera_affine(rots, trans, planes, top_h)
    trig = np.empty((nposes.shape[0], 3))
    for j in range(nposes.shape[0]):
        trig[j, 0] = np.cos(nposes[j, 2])
        trig[j, 1] = np.sin(nposes[j, 2])
        trig[j, 2] = halves[j, 0] * halves[j, 0] + halves[j, 1] * halves[j, 1]
    c = np.cos(yaw)
    s = np.sin(yaw)
    total = 0.0
    seen = 0
    supported = 0
    contradicted = 0
    for k in range(samples.shape[0]):
        gx = x + c * samples[k, 0] - s * samples[k, 1]
        gy = y + s * samples[k, 0] + c * samples[k, 1]
        if nposes.shape[0] > 0 and _inside_neighbour(gx, gy, nposes, trig, bitmaps, halves, cell):
            total -= 1.0
            contradicted += 1
            continue
        for v in range(support.shape[0]):
            cz = cam[v, 2, 0] * gx + cam[v, 2, 1] * gy + cam[v, 2, 2]
            if cz <= 1e-3:
                continue
            cx = cam[v, 0, 0] * gx + cam[v, 0, 1] * gy + cam[v, 0, 2]
            cy = cam[v, 1, 0] * gx + cam[v, 1, 1] * gy + cam[v, 1, 2]
            col = intr[v, 0] * cx / cz + intr[v, 2] - origins[v, 1]
            row = intr[v, 1] * cy / cz + intr[v, 3] - origins[v, 0]
            r0 = int(np.floor(row))
            c0 = int(np.floor(col))
            if r0 < 0 or c0 < 0 or r0 + 1 >= sizes[v, 0] or c0 + 1 >= sizes[v, 1]:
                continue
            fr = row - r0
            fc = col - c0
            value = 0.0
            for dr in range(2):
                for dc in range(2):
                    w = (fr if dr else 1.0 - fr) * (fc if dc else 1.0 - fc)
                    rr = r0 + dr
                    cc = c0 + dc
                    sup = support[v, rr, cc]
                    cls = classes[v, rr, cc]
                    if my_class >= 0 and cls >= 0 and cls != my_class:
                        sup = -sup
                    value += w * (sup - FREE_WEIGHT * free[v, rr, cc])
            total += value
            if value != 0.0:
                seen += 1
            if value > CLEAR_VALUE:
                supported += 1
            elif value < -CLEAR_VALUE * FREE_WEIGHT:
                contradicted += 1
    total -= pweight * _uncovered(x, y, c, s, my_class, shape, points, pclasses, nposes, trig, bitmaps, halves, cell)
    return total, seen, supported, contradicted


@njit(cache=True)
def _moved(x, y, yaw, axis, sign, step_m, step_rad):
    """(x, y, yaw) one step along ``axis`` (0 x, 1 y, 2 yaw) in the direction ``sign``."""
    if axis == 0:
        return x + sign * step_m, y, yaw
    if axis == 1:
        return x, y + sign * step_m, yaw
    return x, y, yaw + sign * step_rad


@njit(cache=True)
def _search(x, y, yaw, samples, my_class, shape, views, neighbours, step_m, step_rad, min_step_m, min_step_rad, max_rounds):
    best, seen, supported, contradicted = _score(x, y, yaw, samples, my_class, shape, views, neighbours)
    evals = 1
    sm = step_m
    sr = step_rad
    while sm >= min_step_m or sr >= min_step_rad:
        for _ in range(max_rounds):
            moved = False
            for axis in range(3):
                for sign in (-1.0, 1.0):
                    nx, ny, nyaw = _moved(x, y, yaw, axis, sign, sm, sr)
                    value, vseen, vsup, vcon = _score(nx, ny, nyaw, samples, my_class, shape, views, neighbours)
                    evals += 1
                    if value > best + 1e-9:
                        best, seen, supported, contradicted = value, vseen, vsup, vcon
                        x, y, yaw = nx, ny, nyaw
                        moved = True
            if not moved:
                break
        sm *= 0.5
        sr *= 0.5
    return x, y, yaw, best, seen, evals, supported, contradicted


@njit(cache=True)
def _falls(x, y, yaw, best, samples, my_class, shape, views, neighbours, step_m, step_rad):
    """The score's mean fall a step either side of (x, y, yaw), per axis."""
    out = np.zeros(3)
    for axis in range(3):
        total = 0.0
        for sign in (-1.0, 1.0):
            nx, ny, nyaw = _moved(x, y, yaw, axis, sign, step_m, step_rad)
            total += best - _score(nx, ny, nyaw, samples, my_class, shape, views, neighbours)[0]
        out[axis] = total / 2.0
    return out


class SearchSteps(NamedTuple):
    start_m: float  # first step of x and y
    start_rad: float  # first step of yaw
    min_m: float  # the search stops when both steps fell below these
    min_rad: float
    max_rounds: int  # moves tried at most per step size


class SearchResult(NamedTuple):
    x: float
    y: float
    yaw: float
    score: float
    seen: int  # samples some view could tell something about (at the best pose, summed over views)
    evaluations: int
    supported: int  # samples seen clearly as this body's top
    contradicted: int  # samples seen clearly as no top (the table), another colour's, or inside a neighbour


def search_pose(start: tuple[float, float, float], body: Body, views: ViewStack, neighbours: Neighbours,
                steps: SearchSteps) -> SearchResult:
    """The pose near ``start`` that maximises the score (coordinate pattern search, halving steps)."""
    out = _search(float(start[0]), float(start[1]), float(start[2]), body.samples, int(body.color_class), _shape(body),
                  tuple(views), tuple(neighbours), steps.start_m, steps.start_rad, steps.min_m, steps.min_rad,
                  steps.max_rounds)
    return SearchResult(float(out[0]), float(out[1]), float(out[2]), float(out[3]), int(out[4]), int(out[5]),
                        int(out[6]), int(out[7]))


def score_falls(pose: tuple[float, float, float], best: float, body: Body, views: ViewStack, neighbours: Neighbours,
                step_m: float, step_rad: float) -> np.ndarray:
    """(3,) how much the score drops, on average, ``step_m`` either side in x and in y and ``step_rad``
    either side in yaw from ``pose`` (whose score is ``best``)."""
    return _falls(float(pose[0]), float(pose[1]), float(pose[2]), float(best), body.samples, int(body.color_class), _shape(body),
                  tuple(views), tuple(neighbours), float(step_m), float(step_rad))


def _shape(body: Body) -> tuple:
    return (body.bitmap, float(body.half_extents[0]), float(body.half_extents[1]))
