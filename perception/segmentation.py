"""What stands above the table, cut into segments; the scenario's walls kept apart.

A cell is *on top* of something when it was observed and more than ``top_fraction`` of its flat
points lie higher than the height map's top height. Wall cells (known from the scenario) are
never part of a segment: what is seen there is the wall. Segments are the 4-connected components
of the remaining top cells (joined across cells where a top would be hidden behind a wall); objects
that touch share one segment, which matching splits.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .height_map import HeightMap


@dataclass(frozen=True)
class Segment:
    label: int  # its value in the label map (1..)
    cells: int  # top cells (and the bridge cells joining them)
    area: float  # sum of their top fractions (cells)
    centroid: tuple[float, float]  # top-fraction weighted, extended-grid cell units (cell i's centre at i + 0.5)
    bbox: tuple[int, int, int, int]  # x0, y0, x1, y1 inclusive, extended-grid cells
    moments: tuple[float, float, float] = (0.0, 0.0, 0.0)  # weighted second moments (xx, yy, xy) about the centroid


@dataclass(frozen=True)
class Segmentation:
    labels: np.ndarray  # (E, E) int32: 0 nothing, k segment k
    segments: tuple[Segment, ...]
    top_mask: np.ndarray  # (E, E) bool
    wall_mask: np.ndarray  # (E, E) bool


def wall_mask(walls, grid_size: int, pad: int) -> np.ndarray:
    """Extended-grid mask of the scenario's wall cells."""
    e = grid_size + 2 * pad
    mask = np.zeros((e, e), dtype=bool)
    if walls:
        w = np.asarray(walls, dtype=np.int64).reshape(-1, 2) + pad
        mask[w[:, 0], w[:, 1]] = True
    return mask


def top_cells(hm: HeightMap, walls: np.ndarray, top_fraction: float = 0.5, min_top_points: int = 2) -> np.ndarray:
    return hm.observed & (hm.top_fraction > top_fraction) & (hm.top >= min_top_points) & ~walls


def components(mask: np.ndarray, weights: np.ndarray) -> tuple[np.ndarray, list[Segment]]:
    """4-connected components of ``mask`` with their weighted areas and centroids."""
    import cv2

    n, labels, stats, _ = cv2.connectedComponentsWithStats(mask.astype(np.uint8), connectivity=4, ltype=cv2.CV_32S)
    if n <= 1:
        return labels, []
    flat = labels.ravel()
    w = np.where(mask, weights, 0.0).ravel().astype(np.float64)
    xs, ys = np.divmod(np.arange(flat.size), labels.shape[1])
    area = np.bincount(flat, weights=w, minlength=n)
    sx = np.bincount(flat, weights=w * (xs + 0.5), minlength=n)
    sy = np.bincount(flat, weights=w * (ys + 0.5), minlength=n)
    sxx = np.bincount(flat, weights=w * (xs + 0.5) ** 2, minlength=n)
    syy = np.bincount(flat, weights=w * (ys + 0.5) ** 2, minlength=n)
    sxy = np.bincount(flat, weights=w * (xs + 0.5) * (ys + 0.5), minlength=n)
    out = []
    for k in range(1, n):
        left, top, width, height, count = (int(v) for v in stats[k])
        a = max(area[k], 1e-9)
        mx, my = sx[k] / a, sy[k] / a
        out.append(Segment(k, count, float(area[k]), (float(mx), float(my)),
                           (top, left, top + height - 1, left + width - 1),
                           (float(sxx[k] / a - mx * mx), float(syy[k] / a - my * my), float(sxy[k] / a - mx * my))))
    return labels, out


def segment(hm: HeightMap, walls: np.ndarray, top_fraction: float = 0.5, min_top_points: int = 2,
            hidden: np.ndarray | None = None) -> Segmentation:
    """Segments of the top cells. ``hidden`` (optional): cells where a top would be hidden behind
    something nearer (a wall's corner); one of them between two top cells (opposite neighbours)
    joins them into one segment, adding nothing to its area (a bar behind a wall's corner is one
    segment, not two; a longer hidden stretch joins nothing: unrelated objects are not merged)."""
    mask = top_cells(hm, walls, top_fraction, min_top_points)
    bridge = np.zeros_like(mask)
    if hidden is not None:
        m = np.pad(mask, 1)
        between = (m[:-2, 1:-1] & m[2:, 1:-1]) | (m[1:-1, :-2] & m[1:-1, 2:])
        bridge = hidden & between & ~mask & ~walls
    labels, segs = components(mask | bridge, np.where(mask, hm.top_fraction, 0.0))
    return Segmentation(labels, tuple(segs), mask, walls)
