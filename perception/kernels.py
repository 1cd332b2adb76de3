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
        n = nk[r]
        for t in range(T):
            c0 = cand[t]
            s1 = 0.0
            s2 = 0.0
            for k in range(n):
                i = base[r, k] + c0
                c = np.float64(cov[r, k])
                s1 += c * c * O[i]
                if use_label:
                    if L[i] == label:
                        s2 += c * F[i]
                else:
                    s2 += c * F[i]
            out[r, t] = s1 - 2.0 * s2
    return out


@njit(cache=True)
def pair_overlaps(idx_a, w_a, n_a, xy_a, reach_a, idx_b, w_b, n_b, xy_b, reach_b, scratch):
    """``sum_cells w_a w_b`` for every candidate pair (a rows, b columns): ``idx`` (N, K) flat cells,
    ``w`` (N, K) weights (coverage, coverage x o), ``n`` (N,) real cells, ``xy`` (N, 2) pose cells;
    candidates farther apart than their reaches cannot overlap and are skipped. ``scratch`` is a zeroed
    map-sized float64 array (left zeroed)."""
    A = idx_a.shape[0]
    B = idx_b.shape[0]
    out = np.zeros((A, B), np.float64)
    lim = reach_a + reach_b + 1
    for a in range(A):
        for k in range(n_a[a]):
            scratch[idx_a[a, k]] += w_a[a, k]
        xa = xy_a[a, 0]
        ya = xy_a[a, 1]
        for b in range(B):
            if abs(xy_b[b, 0] - xa) > lim or abs(xy_b[b, 1] - ya) > lim:
                continue
            s = 0.0
            for k in range(n_b[b]):
                s += w_b[b, k] * scratch[idx_b[b, k]]
            out[a, b] = s
        for k in range(n_a[a]):
            scratch[idx_a[a, k]] = 0.0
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
    above the top height; a point is flat when its 3 x 3 height range (borders replicated) is at most
    ``lim``. Grid coordinates ``(a[r] + b[c]) * z + c`` as ``affine_image``."""
    R, C = h.shape
    n = e * e
    low = np.zeros(n, np.int64)
    top = np.zeros(n, np.int64)
    tall = np.zeros(n, np.int64)
    hsum = np.zeros(n, np.float64)
    # the 3 x 3 range, separably: row-wise min and max over 3 columns, then over 3 rows
    rmin = np.empty((R, C), np.float32)
    rmax = np.empty((R, C), np.float32)
    for r in range(R):
        for c in range(C):
            c0 = c - 1 if c > 0 else 0
            c1 = c + 1 if c < C - 1 else C - 1
            a = h[r, c0]
            b = h[r, c]
            d = h[r, c1]
            rmin[r, c] = min(min(a, b), d)
            rmax[r, c] = max(max(a, b), d)
    for r in range(R):
        r0 = r - 1 if r > 0 else 0
        r1 = r + 1 if r < R - 1 else R - 1
        for c in range(C):
            zz = z[r, c]
            if not zz > 0:
                continue
            hi = max(max(rmax[r0, c], rmax[r, c]), rmax[r1, c])
            lo = min(min(rmin[r0, c], rmin[r, c]), rmin[r1, c])
            if hi - lo > lim:
                continue
            gx = (ax[r] + bx[c]) * zz + cx
            if not (gx >= 0 and gx < e):
                continue
            gy = (ay[r] + by[c]) * zz + cy
            if not (gy >= 0 and gy < e):
                continue
            k = np.int64(np.int32(gx)) * e + np.int64(np.int32(gy))
            hv = h[r, c]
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
