"""Compiled kernels of matching: template costs over candidate poses and pairwise body overlaps.

Plain loops over flat (padded) maps, with no gathered (rotations x cells x template) temporaries;
numpy references are in ``matching.FitMaps.evaluate`` (the tests compare them).
"""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True)
def template_costs(base, cov, nk, cand, O, F, L, label, use_label):
    """``sum c^2 o - 2 c f`` per (rotation, candidate): ``base`` (R, K) flat offsets, ``cov`` (R, K),
    ``nk`` (R,) real cells per rotation, ``cand`` (T,) flat candidate cells; ``f`` is 0 where
    ``L != label`` when ``use_label``."""
    R = base.shape[0]
    T = cand.shape[0]
    out = np.empty((R, T), np.float64)
    for r in range(R):
        for t in range(T):
            out[r, t] = _pose_cost(base, cov, nk, r, cand[t], O, F, L, label, use_label)
    return out


@njit(cache=True)
def pair_overlaps(idx_a, w_a, n_a, idx_b, w_b, n_b, size):
    """``sum_cells w_a w_b`` for every candidate pair (a rows, b columns): ``idx`` (N, K) flat cells of a
    map of ``size`` cells, ``w`` (N, K) weights (coverage x o), ``n`` (N,) real cells. Through an index
    of b's candidates per cell: only the cell pairs that do overlap are visited."""
    A = idx_a.shape[0]
    B = idx_b.shape[0]
    out = np.zeros((A, B), np.float64)
    start = np.zeros(size + 1, np.int64)
    for b in range(B):
        for k in range(n_b[b]):
            start[idx_b[b, k] + 1] += 1
    for c in range(size):
        start[c + 1] += start[c]
    fill = start[:-1].copy()
    who = np.empty(start[size], np.int64)
    ww = np.empty(start[size], np.float64)
    for b in range(B):
        for k in range(n_b[b]):
            c = idx_b[b, k]
            j = fill[c]
            who[j] = b
            ww[j] = w_b[b, k]
            fill[c] = j + 1
    for a in range(A):
        row = out[a]
        for k in range(n_a[a]):
            c = idx_a[a, k]
            wa = w_a[a, k]
            for j in range(start[c], start[c + 1]):
                row[who[j]] += wa * ww[j]
    return out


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
def bin_flat_points(h, z, ax, bx, cx, ay, by, cy, e, lim, top_m, tall_m, near_walls):
    """Per extended-grid cell (flat, ``e * e``) the flat points below the top height, those above it,
    those above the wall-face height too (dropped beside walls), and the summed height of the points
    above the top height; a valid point (``z > 0``) is flat when the height range of the valid pixels
    of its 3 x 3 (borders replicated) is at most ``lim`` and no two opposite neighbours (up and down,
    left and right, either diagonal) are both invalid. Grid coordinates ``(a[r] + b[c]) * z + c`` as
    ``affine_image``."""
    R, C = h.shape
    n = e * e
    low = np.zeros(n, np.int64)
    top = np.zeros(n, np.int64)
    tall = np.zeros(n, np.int64)
    hsum = np.zeros(n, np.float64)
    # the 3 x 3 range of the valid pixels, separably: row-wise min and max over 3 columns (C >= 3), then
    # over 3 rows (an invalid pixel enters the min as +inf and the max as -inf); ``bad``: invalid pixels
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
    sp = np.empty(C, np.float32)
    pair = np.empty(C, np.uint8)
    ef = np.float32(e)
    for r in range(R):
        r0 = r - 1 if r > 0 else 0
        r1 = r + 1 if r < R - 1 else R - 1
        a0, a1, a2 = rmax[r0], rmax[r], rmax[r1]
        b0, b1, b2 = rmin[r0], rmin[r], rmin[r1]
        bu, bc, bd = bad[r0], bad[r], bad[r1]
        for c in range(C):
            sp[c] = max(max(a0[c], a1[c]), a2[c]) - min(min(b0[c], b1[c]), b2[c])
        # a pixel between two invalid neighbours opposite each other (up and down, left and right, a
        # diagonal) is not seen to lie on a surface (a lone sample of a face between dropped edges)
        pair[0] = (bu[0] & bd[0]) | (bc[0] & bc[1]) | (bu[0] & bd[1]) | (bu[1] & bd[0])
        for c in range(1, C - 1):
            pair[c] = (bu[c] & bd[c]) | (bc[c - 1] & bc[c + 1]) | (bu[c - 1] & bd[c + 1]) | (bu[c + 1] & bd[c - 1])
        pair[C - 1] = (bu[C - 1] & bd[C - 1]) | (bc[C - 2] & bc[C - 1]) | (bu[C - 2] & bd[C - 1]) | (bu[C - 1] & bd[C - 2])
        zr = z[r]
        hr = h[r]
        axr = ax[r]
        ayr = ay[r]
        for c in range(C):
            zz = zr[c]
            if zz > 0 and sp[c] <= lim and pair[c] == 0:
                gx = (axr + bx[c]) * zz + cx
                gy = (ayr + by[c]) * zz + cy
                if gx >= 0 and gx < ef and gy >= 0 and gy < ef:
                    k = np.int64(np.int32(gx)) * e + np.int64(np.int32(gy))
                    hv = hr[c]
                    if hv > top_m:
                        hsum[k] += hv
                        if hv > tall_m:
                            tall[k] += 1
                        else:
                            top[k] += 1
                    else:
                        low[k] += 1
    for k in range(n):
        if near_walls[k]:
            tall[k] = 0
    return low, top, tall, hsum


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
def _pose_cost(base, cov, nk, r, c0, O, F, L, label, use_label):
    s1 = 0.0
    s2 = 0.0
    for k in range(nk[r]):
        i = base[r, k] + c0
        c = np.float64(cov[r, k])
        s1 += c * c * O[i]
        if use_label:
            if L[i] == label:
                s2 += c * F[i]
        else:
            s2 += c * F[i]
    return s1 - 2.0 * s2


@njit(cache=True)
def fit_template(base, cov, nk, rots, pen, use_pen, sx, sy, window, climb, cells, use_cells, lo, hi, p, O, F, L, label,
                 use_label, offsets):
    """``FitMaps.fit`` compiled: the best (rotation, cell) of the template over a window around
    ``(sx, sy)`` (hill climbing up to ``climb`` times while the best lies on the window's edge) or over
    ``cells``; ties go to the first in (rotation, cell) order. Returns ``ok, x, y, rotation index,
    cost, second cost, seen model sum, seen f sum, seen f . offsets (2)``, all as float64."""
    res = np.zeros(10, np.float64)
    cx = sx
    cy = sy
    found = False
    bx = 0
    by = 0
    bri = 0
    bcost = np.inf
    bsecond = np.inf
    iters = 1 if use_cells else climb
    side = 2 * window + 1
    for _ in range(iters):
        n_cand = cells.shape[0] if use_cells else side * side
        best = np.inf
        second = np.inf
        cnt = 0
        ix = 0
        iy = 0
        iri = 0
        for ri in range(rots.shape[0]):
            r = rots[ri]
            add = pen[r] if use_pen else 0.0
            for t in range(n_cand):
                if use_cells:
                    x = cells[t, 0]
                    y = cells[t, 1]
                else:
                    x = cx + t // side - window
                    y = cy + t % side - window
                if x < lo or x > hi or y < lo or y > hi:
                    continue
                cst = _pose_cost(base, cov, nk, r, x * p + y, O, F, L, label, use_label) + add
                cnt += 1
                if cst < best:
                    second = best
                    best = cst
                    ix = x
                    iy = y
                    iri = ri
                elif cst < second:
                    second = cst
        if cnt == 0:
            break
        found = True
        bx, by, bri, bcost = ix, iy, iri, best
        bsecond = second if cnt > 1 else np.inf
        if use_cells or (abs(ix - cx) < window and abs(iy - cy) < window):
            break
        cx = ix
        cy = iy
    if not found:
        return res
    r = rots[bri]
    c0 = bx * p + by
    sm = 0.0
    sf = 0.0
    fx = 0.0
    fy = 0.0
    mx = 0.0
    my = 0.0
    for k in range(base.shape[1]):
        i = base[r, k] + c0
        c = cov[r, k]
        m = np.float64(c * c * O[i])
        f = F[i]
        if use_label and L[i] != label:
            f = 0.0
        f = np.float64(f)
        sm += m
        sf += f
        fx += f * offsets[r, k, 0]
        fy += f * offsets[r, k, 1]
        mx += m * offsets[r, k, 0]
        my += m * offsets[r, k, 1]
    res[0] = 1.0
    res[1] = bx
    res[2] = by
    res[3] = bri
    res[4] = bcost
    res[5] = bsecond
    res[6] = sm
    res[7] = sf
    if sm > 1e-9 and sf > 1e-9:
        res[8] = fx / sf - mx / sm
        res[9] = fy / sf - my / sm
    return res


_warm = False


def warm_up() -> None:
    """Load (or compile) every kernel once with the argument types perception uses, so that no frame
    pays for it (a cached kernel still takes tens of milliseconds to load on its first call)."""
    global _warm
    if _warm:
        return
    base = np.zeros((2, 1), np.int64)
    cov = np.ones((2, 1), np.float32)
    nk = np.ones(2, np.int64)
    O = np.ones(16, np.float32)
    F = np.ones(16, np.float32)
    L = np.zeros(16, np.int32)
    cand = np.zeros(1, np.int64)
    template_costs(base, cov, nk, cand, O, F, L, 0, True)
    offsets = np.zeros((2, 1, 2), np.int64)
    rots = np.arange(2, dtype=np.int64)
    cells = np.zeros((1, 2), np.int64)
    fit_template(base, cov, nk, rots, np.zeros(2), True, 1, 1, 1, 1, cells, False, 0, 2, 4, O, F, L, 0, True, offsets)
    w = np.ones((1, 1), np.float64)
    pair_overlaps(base[:1], w, nk[:1], base[:1], w, nk[:1], 16)
    z = np.ones((3, 3), np.float32)
    a = np.zeros(3, np.float32)
    h = affine_image(a, a, z, np.float32(0.0))
    median_step(h, z, 8)
    bin_flat_points(h, z, a, a, np.float32(0.0), a, a, np.float32(0.0), 2, np.float32(0.001), np.float32(0.015),
                    np.float32(0.04), np.zeros(4, np.bool_))
    _warm = True
