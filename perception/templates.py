"""What each object's rigid body covers on the grid, per rotation bin, at sub-cell precision.

A pose's footprint (grid-world.md) is the planner's discretisation of the body; what the camera
sees is the body itself. For matching, each shape gets per rotation bin the cells its body
touches and the *fraction* of each cell it covers (supersampled ``q x q`` per cell), relative to
the pose's cell: a body at pose (x, y, r) has its centre ``(x + du, y + dv)`` cells from the grid
origin (``calibration.workspace.shape_centre_offset``) and yaw ``2 pi r / 24``. At r = 0 the
covered cells are exactly the footprint, each covered fully.

A body may look the same at several rotation bins (a rectangle turned half a turn, a square a
quarter turn): ``step`` is the smallest turn (in bins) that leaves its coverage unchanged, and
poses ``r`` and ``r + k step`` cannot be told apart by any camera.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import lru_cache

import numpy as np

from npmo.calibration.workspace import shape_centre_offset
from npmo.policies.footprint import ROTATION_BINS

Shape = tuple[tuple[int, int], ...]


@dataclass(frozen=True)
class ShapeTemplates:
    shape: Shape
    area: int  # cells of the body
    step: int  # rotation symmetry in bins: 24 (none), 12 (half turn) or 6 (quarter turn)
    offsets: np.ndarray  # (24, K, 2) int64 cell offsets from the pose's cell, zero-padded
    coverage: np.ndarray  # (24, K) float32 covered fraction of each cell (0 in the padding)
    reach: int  # no offset's magnitude exceeds this
    # (24, 3) coverage-weighted second moments (xx, yy, xy) about the body's centroid
    moments: np.ndarray = field(default_factory=lambda: np.zeros((ROTATION_BINS, 3)))

    def rotations_like(self, m: tuple[float, float, float], tol_frac: float = 0.12, keep: int = 3) -> np.ndarray:
        """Rotation bins (of 0..step-1) whose second moments are near ``m`` (a segment's): at least the
        ``keep`` nearest, and all within ``tol_frac`` of the moments' size of the nearest."""
        mm = self.moments[: self.step]
        d = np.abs(mm[:, 0] - m[0]) + np.abs(mm[:, 1] - m[1]) + 2 * np.abs(mm[:, 2] - m[2])
        size = max(m[0] + m[1], 1e-3)
        lim = d.min() + tol_frac * size + 0.05
        order = np.argsort(d, kind="stable")
        out = set(order[:keep].tolist()) | set(np.flatnonzero(d <= lim).tolist())
        return np.array(sorted(out), dtype=np.int64)

    def cells(self, r: int) -> tuple[np.ndarray, np.ndarray]:
        """(offsets, coverage) of rotation bin ``r`` without the padding."""
        keep = self.coverage[r] > 0
        return self.offsets[r][keep], self.coverage[r][keep]

    def equivalent_rotations(self, r: int) -> tuple[int, ...]:
        return tuple(sorted((r + k * self.step) % ROTATION_BINS for k in range(ROTATION_BINS // self.step)))

    def canonical_rotation(self, r: int, preferred: int) -> int:
        """Of the bins that look like ``r``, the one nearest ``preferred`` (ties: the smaller)."""
        def dist(b: int) -> int:
            d = abs(b - preferred) % ROTATION_BINS
            return min(d, ROTATION_BINS - d)

        return min(self.equivalent_rotations(r), key=lambda b: (dist(b), b))


def _coverage(shape: Shape, r: int, q: int, edge: float = 0.0) -> dict[tuple[int, int], float]:
    """Per cell, the covered fraction of its ``q x q`` samples. With ``edge`` > 0 (cells), only samples
    at least ``edge`` from the body's outline count (top or table), as the height map drops the pixels
    beside an edge: a corner just poking into a cell then shows less, a notch more, as the camera sees."""
    cells = np.array(shape, dtype=np.int64)
    a_min, b_min = cells.min(axis=0)
    a_max, b_max = cells.max(axis=0)
    ca, cb = (a_min + a_max) / 2.0, (b_min + b_max) / 2.0
    member = np.zeros((a_max - a_min + 1, b_max - b_min + 1), dtype=bool)
    member[cells[:, 0] - a_min, cells[:, 1] - b_min] = True
    du, dv = shape_centre_offset(shape)
    t = 2.0 * math.pi * r / ROTATION_BINS
    cos_t, sin_t = math.cos(t), math.sin(t)
    radius = math.hypot(max(abs(a_min - ca), abs(a_max - ca)) + 0.5, max(abs(b_min - cb), abs(b_max - cb)) + 0.5)
    reach = int(math.ceil(radius + 1.0))
    idx = np.arange(-reach, reach + 1)
    sub = (np.arange(q) + 0.5) / q
    px = (idx[:, None] + sub[None, :]).ravel() - du  # sample positions relative to the body centre
    py = (idx[:, None] + sub[None, :]).ravel() - dv
    gx0, gy0 = np.meshgrid(px, py, indexing="ij")

    def inside(gx, gy):
        bu = cos_t * gx + sin_t * gy  # rotate back into the body frame
        bv = -sin_t * gx + cos_t * gy
        a = np.floor(bu + ca + 0.5 + 1e-9).astype(np.int64) - a_min
        b = np.floor(bv + cb + 0.5 + 1e-9).astype(np.int64) - b_min
        ok = (a >= 0) & (a < member.shape[0]) & (b >= 0) & (b < member.shape[1])
        out = np.zeros(a.shape, dtype=bool)
        out[ok] = member[a[ok], b[ok]]
        return out

    n = len(idx)
    ins = inside(gx0, gy0)
    if edge <= 0:
        frac = ins.reshape(n, q, n, q).mean(axis=(1, 3))
    else:
        top = ins.copy()
        table = ~ins
        for dx in (-edge, 0.0, edge):
            for dy in (-edge, 0.0, edge):
                if dx == 0.0 and dy == 0.0:
                    continue
                other = inside(gx0 + dx, gy0 + dy)
                top &= other
                table &= ~other
        t_n = top.reshape(n, q, n, q).sum(axis=(1, 3)).astype(np.float64)
        s_n = t_n + table.reshape(n, q, n, q).sum(axis=(1, 3))
        frac = np.where(s_n > 0, t_n / np.maximum(s_n, 1), ins.reshape(n, q, n, q).mean(axis=(1, 3)))
    return {(int(idx[i]), int(idx[j])): float(frac[i, j]) for i, j in zip(*np.nonzero(frac > 1e-9))}


def _same(c1: dict, c2: dict) -> bool:
    return c1.keys() == c2.keys() and all(abs(c1[k] - c2[k]) < 1e-6 for k in c1)


@lru_cache(maxsize=512)
def shape_templates(shape: Shape, q: int = 8, edge: float = 0.0) -> ShapeTemplates:
    """Coverage templates of ``shape`` for all 24 rotation bins (cached per shape); ``edge`` > 0: as seen
    by a height map that drops the pixels within ``edge`` cells of an edge (see ``_coverage``)."""
    shape = tuple((int(a), int(b)) for a, b in shape)
    covs = [_coverage(shape, r, q, edge) for r in range(ROTATION_BINS)]
    step = ROTATION_BINS
    for s in (6, 12):
        if all(_same(covs[r], covs[(r + s) % ROTATION_BINS]) for r in range(ROTATION_BINS)):
            step = s
            break
    k = max(len(c) for c in covs)
    offsets = np.zeros((ROTATION_BINS, k, 2), dtype=np.int64)
    coverage = np.zeros((ROTATION_BINS, k), dtype=np.float32)
    for r, c in enumerate(covs):
        keys = sorted(c)
        offsets[r, : len(keys)] = keys
        coverage[r, : len(keys)] = [c[key] for key in keys]
    reach = int(np.abs(offsets).max())
    moments = np.zeros((ROTATION_BINS, 3))
    for r in range(ROTATION_BINS):
        w = coverage[r].astype(np.float64)
        x = offsets[r, :, 0] + 0.5
        y = offsets[r, :, 1] + 0.5
        sw = w.sum()
        mx, my = (w @ x) / sw, (w @ y) / sw
        moments[r] = ((w @ (x - mx) ** 2) / sw, (w @ (y - my) ** 2) / sw, (w @ ((x - mx) * (y - my))) / sw)
    return ShapeTemplates(shape, len(set(shape)), step, offsets, coverage, reach, moments)


def normalised_shape(shape) -> frozenset:
    """The shape's cells moved to start at (0, 0): equal for objects of identical shape."""
    a0 = min(a for a, _ in shape)
    b0 = min(b for _, b in shape)
    return frozenset((a - a0, b - b0) for a, b in shape)
