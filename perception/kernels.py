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
