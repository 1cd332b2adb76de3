"""Compiled kernels of perception: binning a frame's flat points, template costs over candidate
poses, the best pose of a template, pairwise body overlaps.

Plain loops over flat (padded) maps, with no gathered (rotations x cells x template) temporaries;
the numpy reference of the costs is ``matching.FitMaps.evaluate``.

The kernels take *named tables* (the ``NamedTuple`` classes below: arrays and the scalars that go
with them) rather than a dozen positional arrays. Numba types a plain tuple of arrays in C but a
named tuple in Python (about 20 us a call, and ``fit_template`` runs ~100 times a frame), so each
public kernel is a thin Python function that hands its tables over as plain tuples to a compiled
entry, which names them again (``FlatTemplate(*fields)``) before the work starts.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit


# -- the tables -----------------------------------------------------------------------------------
class FlatTemplate(NamedTuple):
    """One body's coverage template laid out on a padded map, per rotation bin (``FitMaps.flat_template``)."""

    cells: np.ndarray  # (R, K) int64: flat offsets of its cells in the padded map
    coverage: np.ndarray  # (R, K) float32: covered fraction of each cell (0 in the padding)
    cell_counts: np.ndarray  # (R,) int64: real (covered) cells, listed first
    offsets: np.ndarray  # (R, K, 2) int64: the cells' offsets from the pose's cell


class EvidenceTable(NamedTuple):
    """What a pose is scored against, flat over the padded map (``FitMaps``)."""

    weights: np.ndarray  # (N,) float32: o, how much a cell counts (1 observed, less where unobserved)
    evidence: np.ndarray  # (N,) float32: f, the top fraction (or what is left of it)
    labels: np.ndarray  # (N,) int32: segment labels; only cells of ``label`` count when ``use_labels``
    label: int
    use_labels: bool
    side: int  # the padded map's side in cells: cell (x, y) is flat index x * side + y


class PoseSearch(NamedTuple):
    """Where ``fit_template`` looks: a window around a start cell (hill climbing) or the given cells."""

    rotations: np.ndarray  # (n,) int64: rotation bins tried, in this order (ties go to the first)
    rotation_penalty: np.ndarray  # (24,) float64: cost added per rotation bin, when ``use_penalty``
    use_penalty: bool
    start_x: int  # the window's centre (extended-grid cell)
    start_y: int
    window: int  # half the window's side (cells)
    climbs: int  # windows tried at most, each centred on the previous one's best while that lies on its edge
    cells: np.ndarray  # (T, 2) int64: the candidate cells, when ``use_cells`` (one pass, no window)
    use_cells: bool
    lo: int  # pose cells outside lo..hi (either axis) are not tried
    hi: int


class TemplateFit(NamedTuple):
    """``fit_template``'s answer (``found`` False: no pose was tried; the rest is then 0)."""

    found: bool
    x: int
    y: int
    rotation_index: int  # index into ``PoseSearch.rotations``
    cost: float  # ``sum c^2 o - 2 c f`` (+ rotation penalty) of the best pose
    second: float  # the same of the next-best pose (inf when only one was tried)
    seen_model: float  # ``sum c^2 o`` of the best pose
    seen_evidence: float  # ``sum f`` under it
    offset_x: float  # centre of the evidence under it minus the model's (cells)
    offset_y: float


class CandidateBodies(NamedTuple):
    """Candidate poses of one body as sparse cells (``joint_fit``)."""

    cells: np.ndarray  # (N, K) int64: flat cells of each candidate
    weights: np.ndarray  # (N, K) float64: coverage x o
    cell_counts: np.ndarray  # (N,) int64: real cells of each, listed first


class PixelHeights(NamedTuple):
    """The frame's pixels read for the height map."""

    height: np.ndarray  # (R, C) float32: height above the fitted table (metres)
    depth: np.ndarray  # (R, C) float32: planar depth (0: invalid)


class GridProjection(NamedTuple):
    """Pixel (r, c) lies on extended-grid cell ``((x_row[r] + x_col[c]) z + x_const, (y_row[r] + y_col[c]) z + y_const)``."""

    x_row: np.ndarray  # (R,) float32
    x_col: np.ndarray  # (C,) float32
    x_const: np.float32
    y_row: np.ndarray
    y_col: np.ndarray
    y_const: np.float32
    size: int  # the extended grid's side (cells)


class BinLimits(NamedTuple):
    flat_range_m: np.float32  # a pixel is flat when its valid 3 x 3's height range is at most this
    top_m: np.float32  # a point higher than this is on top of something
    wall_face_m: np.float32  # higher than this too: beside a wall, its face or top edge
    near_walls: np.ndarray  # (size * size,) bool: cells beside a wall


class PointBins(NamedTuple):
    """Per extended-grid cell (flat): the flat points binned there."""

    low: np.ndarray  # (n,) int64: below the top height
    top: np.ndarray  # (n,) int64: above it, up to the wall-face height
    tall: np.ndarray  # (n,) int64: above the wall-face height (0 beside walls)
    height_sum: np.ndarray  # (n,) float64: summed height of the points above the top height


# -- template costs -------------------------------------------------------------------------------
@njit(cache=True)
def _pose_cost(template, r, flat_cell, maps):
    """``sum c^2 o - 2 c f`` of rotation bin ``r`` with its pose cell at ``flat_cell``."""
    s1 = 0.0
    s2 = 0.0
    for k in range(template.cell_counts[r]):
        i = template.cells[r, k] + flat_cell
        c = np.float64(template.coverage[r, k])
        s1 += c * c * maps.weights[i]
        if maps.use_labels:
            if maps.labels[i] == maps.label:
                s2 += c * maps.evidence[i]
        else:
            s2 += c * maps.evidence[i]
    return s1 - 2.0 * s2


@njit(cache=True)
def _template_costs(template_fields, candidates, evidence_fields):
    template = FlatTemplate(*template_fields)
    maps = EvidenceTable(*evidence_fields)
    R = template.cells.shape[0]
    T = candidates.shape[0]
    out = np.empty((R, T), np.float64)
    for r in range(R):
        for t in range(T):
            out[r, t] = _pose_cost(template, r, candidates[t], maps)
    return out


def template_costs(template: FlatTemplate, candidates: np.ndarray, maps: EvidenceTable) -> np.ndarray:
    """(R, T) ``sum c^2 o - 2 c f`` per (rotation bin of ``template``, flat candidate cell)."""
    return _template_costs(tuple(template), candidates, tuple(maps))


# -- the best pose of one template ----------------------------------------------------------------
@njit(cache=True)
def _best_in_pass(template, maps, search, cx, cy):
    """One pass over the window around ``(cx, cy)`` (or the cells): count, best cell and rotation index, best and second cost."""
    side = 2 * search.window + 1
    n_cand = search.cells.shape[0] if search.use_cells else side * side
    best = np.inf
    second = np.inf
    count = 0
    bx = 0
    by = 0
    bri = 0
    for ri in range(search.rotations.shape[0]):
        r = search.rotations[ri]
        add = search.rotation_penalty[r] if search.use_penalty else 0.0
        for t in range(n_cand):
            if search.use_cells:
                x = search.cells[t, 0]
                y = search.cells[t, 1]
            else:
                x = cx + t // side - search.window
                y = cy + t % side - search.window
            if x < search.lo or x > search.hi or y < search.lo or y > search.hi:
                continue
            cost = _pose_cost(template, r, x * maps.side + y, maps) + add
            count += 1
            if cost < best:
                second = best
                best = cost
                bx = x
                by = y
                bri = ri
            elif cost < second:
                second = cost
    return count, bx, by, bri, best, second


@njit(cache=True)
def _seen_sums(template, maps, r, flat_cell):
    """``sum c^2 o`` and ``sum f`` under rotation bin ``r`` at ``flat_cell``, and the evidence's centre minus the model's."""
    sm = 0.0
    sf = 0.0
    fx = 0.0
    fy = 0.0
    mx = 0.0
    my = 0.0
    for k in range(template.cells.shape[1]):
        i = template.cells[r, k] + flat_cell
        c = template.coverage[r, k]
        m = np.float64(c * c * maps.weights[i])
        f = maps.evidence[i]
        if maps.use_labels and maps.labels[i] != maps.label:
            f = 0.0
        f = np.float64(f)
        sm += m
        sf += f
        fx += f * template.offsets[r, k, 0]
        fy += f * template.offsets[r, k, 1]
        mx += m * template.offsets[r, k, 0]
        my += m * template.offsets[r, k, 1]
    ox = 0.0
    oy = 0.0
    if sm > 1e-9 and sf > 1e-9:
        ox = fx / sf - mx / sm
        oy = fy / sf - my / sm
    return sm, sf, ox, oy


@njit(cache=True)
def _fit_template(template_fields, evidence_fields, search_fields):
    template = FlatTemplate(*template_fields)
    maps = EvidenceTable(*evidence_fields)
    search = PoseSearch(*search_fields)
    cx = search.start_x
    cy = search.start_y
    found = False
    bx, by, bri, bcost, bsecond = 0, 0, 0, np.inf, np.inf
    for _ in range(1 if search.use_cells else search.climbs):
        count, ix, iy, iri, best, second = _best_in_pass(template, maps, search, cx, cy)
        if count == 0:
            break
        found = True
        bx, by, bri, bcost = ix, iy, iri, best
        bsecond = second if count > 1 else np.inf
        if search.use_cells or (abs(ix - cx) < search.window and abs(iy - cy) < search.window):
            break
        cx = ix
        cy = iy
    if not found:
        return TemplateFit(False, 0, 0, 0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    sm, sf, ox, oy = _seen_sums(template, maps, search.rotations[bri], bx * maps.side + by)
    return TemplateFit(True, bx, by, bri, bcost, bsecond, sm, sf, ox, oy)


def fit_template(template: FlatTemplate, maps: EvidenceTable, search: PoseSearch) -> TemplateFit:
    """``FitMaps.fit`` compiled: the best (rotation, cell) of ``template`` over ``search``'s window
    (hill climbing up to ``climbs`` times while the best lies on the window's edge) or its cells; ties
    go to the first in (rotation, cell) order."""
    return _fit_template(tuple(template), tuple(maps), tuple(search))


# -- overlaps of candidate bodies -----------------------------------------------------------------
@njit(cache=True)
def _pair_overlaps(a_fields, b_fields, size):
    a = CandidateBodies(*a_fields)
    b = CandidateBodies(*b_fields)
    A = a.cells.shape[0]
    B = b.cells.shape[0]
    out = np.zeros((A, B), np.float64)
    # b's candidates per cell: who[start[c]:start[c + 1]] cover cell c with weights ww
    start = np.zeros(size + 1, np.int64)
    for j in range(B):
        for k in range(b.cell_counts[j]):
            start[b.cells[j, k] + 1] += 1
    for c in range(size):
        start[c + 1] += start[c]
    fill = start[:-1].copy()
    who = np.empty(start[size], np.int64)
    ww = np.empty(start[size], np.float64)
    for j in range(B):
        for k in range(b.cell_counts[j]):
            c = b.cells[j, k]
            slot = fill[c]
            who[slot] = j
            ww[slot] = b.weights[j, k]
            fill[c] = slot + 1
    for i in range(A):
        row = out[i]
        for k in range(a.cell_counts[i]):
            c = a.cells[i, k]
            wa = a.weights[i, k]
            for slot in range(start[c], start[c + 1]):
                row[who[slot]] += wa * ww[slot]
    return out


def pair_overlaps(a: CandidateBodies, b: CandidateBodies, size: int) -> np.ndarray:
    """(n_a, n_b) ``sum_cells w_a w_b`` for every pair of candidates of a map of ``size`` cells, through
    an index of b's candidates per cell: only the cell pairs that do overlap are visited."""
    return _pair_overlaps(tuple(a), tuple(b), size)


# -- per-pixel passes of the height map -----------------------------------------------------------
@njit(cache=True)
def affine_image(a_row, b_col, z, const):
    """``(a_row[r] + b_col[c]) * z[r, c] + const`` in float32 (as numpy's broadcast in that order)."""
    R, C = z.shape
    out = np.empty((R, C), np.float32)
    for r in range(R):
        a = a_row[r]
        for c in range(C):
            out[r, c] = (a + b_col[c]) * z[r, c] + const
    return out


@njit(cache=True)
def median_step(h, z, every):
    """Median of ``|h[r, c+1] - h[r, c]|`` over every ``every``-th row where both pixels are valid (-1: none)."""
    R, C = h.shape
    buf = np.empty(((R + every - 1) // every) * max(C - 1, 0), np.float32)
    n = 0
    for r in range(0, R, every):
        for c in range(C - 1):
            if z[r, c] > 0 and z[r, c + 1] > 0:
                buf[n] = abs(h[r, c + 1] - h[r, c])
                n += 1
    if n == 0:
        return -1.0
    return np.float64(np.median(buf[:n]))


@njit(cache=True)
def _row_ranges(pixels):
    """Per pixel, the min and max height of the valid pixels among it and its row neighbours (an invalid
    pixel enters the min as +inf and the max as -inf), and which pixels are invalid (C >= 3)."""
    h, z = pixels.height, pixels.depth
    R, C = h.shape
    rmin = np.empty((R, C), np.float32)
    rmax = np.empty((R, C), np.float32)
    lo = np.empty(C, np.float32)
    hi = np.empty(C, np.float32)
    bad = np.empty((R, C), np.uint8)
    inf = np.float32(np.inf)
    for r in range(R):
        hr = h[r]
        zr = z[r]
        br = bad[r]
        for c in range(C):
            v = zr[c] > 0
            lo[c] = hr[c] if v else inf
            hi[c] = hr[c] if v else -inf
            br[c] = 0 if v else 1
        mn = rmin[r]
        mx = rmax[r]
        mn[0] = min(lo[0], lo[1])
        mx[0] = max(hi[0], hi[1])
        for c in range(1, C - 1):
            mn[c] = min(min(lo[c - 1], lo[c]), lo[c + 1])
            mx[c] = max(max(hi[c - 1], hi[c]), hi[c + 1])
        mn[C - 1] = min(lo[C - 2], lo[C - 1])
        mx[C - 1] = max(hi[C - 2], hi[C - 1])
    return rmin, rmax, bad


@njit(cache=True)
def _row_flatness(rmin, rmax, bad, r, spread, between):
    """Row ``r``'s 3 x 3 height range (``spread``) and whether each pixel lies between two invalid
    neighbours opposite each other (up and down, left and right, a diagonal: ``between``); borders replicated."""
    R, C = rmin.shape
    r0 = r - 1 if r > 0 else 0
    r1 = r + 1 if r < R - 1 else R - 1
    a0, a1, a2 = rmax[r0], rmax[r], rmax[r1]
    b0, b1, b2 = rmin[r0], rmin[r], rmin[r1]
    bu, bc, bd = bad[r0], bad[r], bad[r1]
    for c in range(C):
        spread[c] = max(max(a0[c], a1[c]), a2[c]) - min(min(b0[c], b1[c]), b2[c])
    between[0] = (bu[0] & bd[0]) | (bc[0] & bc[1]) | (bu[0] & bd[1]) | (bu[1] & bd[0])
    for c in range(1, C - 1):
        between[c] = (bu[c] & bd[c]) | (bc[c - 1] & bc[c + 1]) | (bu[c - 1] & bd[c + 1]) | (bu[c + 1] & bd[c - 1])
    between[C - 1] = (bu[C - 1] & bd[C - 1]) | (bc[C - 2] & bc[C - 1]) | (bu[C - 2] & bd[C - 1]) | (bu[C - 1] & bd[C - 2])


@njit(cache=True)
def _bin_flat_points(pixel_fields, grid_fields, limit_fields):
    pixels = PixelHeights(*pixel_fields)
    grid = GridProjection(*grid_fields)
    limits = BinLimits(*limit_fields)
    R, C = pixels.height.shape
    e = grid.size
    n = e * e
    bins = PointBins(np.zeros(n, np.int64), np.zeros(n, np.int64), np.zeros(n, np.int64), np.zeros(n, np.float64))
    rmin, rmax, bad = _row_ranges(pixels)
    spread = np.empty(C, np.float32)
    between = np.empty(C, np.uint8)
    ef = np.float32(e)
    for r in range(R):
        _row_flatness(rmin, rmax, bad, r, spread, between)
        zr = pixels.depth[r]
        hr = pixels.height[r]
        axr = grid.x_row[r]
        ayr = grid.y_row[r]
        for c in range(C):
            zz = zr[c]
            if zz > 0 and spread[c] <= limits.flat_range_m and between[c] == 0:
                gx = (axr + grid.x_col[c]) * zz + grid.x_const
                gy = (ayr + grid.y_col[c]) * zz + grid.y_const
                if gx >= 0 and gx < ef and gy >= 0 and gy < ef:
                    k = np.int64(np.int32(gx)) * e + np.int64(np.int32(gy))
                    hv = hr[c]
                    if hv > limits.top_m:
                        bins.height_sum[k] += hv
                        if hv > limits.wall_face_m:
                            bins.tall[k] += 1
                        else:
                            bins.top[k] += 1
                    else:
                        bins.low[k] += 1
    for k in range(n):
        if limits.near_walls[k]:
            bins.tall[k] = 0
    return bins


def bin_flat_points(pixels: PixelHeights, grid: GridProjection, limits: BinLimits) -> PointBins:
    """Per extended-grid cell (flat, ``size * size``) the flat points below the top height, those above
    it, those above the wall-face height too (dropped beside walls), and the summed height of the points
    above the top height. A valid pixel (depth > 0) is flat when the height range of the valid pixels of
    its 3 x 3 (borders replicated) is at most ``flat_range_m`` and no two opposite neighbours (up and
    down, left and right, either diagonal) are both invalid."""
    return _bin_flat_points(tuple(pixels), tuple(grid), tuple(limits))


_warm = False


def warm_up() -> None:
    """Load (or compile) every kernel once with the argument types perception uses, so that no frame
    pays for it (a cached kernel still takes tens of milliseconds to load on its first call)."""
    global _warm
    if _warm:
        return
    cells = np.zeros((2, 1), np.int64)
    template = FlatTemplate(cells, np.ones((2, 1), np.float32), np.ones(2, np.int64), np.zeros((2, 1, 2), np.int64))
    maps = EvidenceTable(np.ones(16, np.float32), np.ones(16, np.float32), np.zeros(16, np.int32), 0, True, 4)
    template_costs(template, np.zeros(1, np.int64), maps)
    fit_template(template, maps, PoseSearch(np.arange(2, dtype=np.int64), np.zeros(2), True, 1, 1, 1, 1,
                                            np.zeros((1, 2), np.int64), False, 0, 2))
    bodies = CandidateBodies(cells[:1], np.ones((1, 1), np.float64), np.ones(1, np.int64))
    pair_overlaps(bodies, bodies, 16)
    z = np.ones((3, 3), np.float32)
    a = np.zeros(3, np.float32)
    h = affine_image(a, a, z, np.float32(0.0))
    median_step(h, z, 8)
    bin_flat_points(PixelHeights(h, z), GridProjection(a, a, np.float32(0.0), a, a, np.float32(0.0), 2),
                    BinLimits(np.float32(0.001), np.float32(0.015), np.float32(0.04), np.zeros(4, np.bool_)))
    _warm = True
