"""What stands above the table, cut into segments; the scenario's walls kept apart.

A cell is *on top* of something when it was observed and more than ``top_fraction`` of its flat
points lie higher than the height map's top height. Wall cells (known from the scenario) are
never part of a segment: what is seen there is the wall. Segments are the 4-connected components
of the remaining top cells (joined across cells where a top would be hidden behind a wall); objects
that touch share one segment, which matching splits. A cell partly on top (above ``EDGE_FRACTION``,
not above ``top_fraction``) beside exactly one segment belongs to it: a body lying a fraction of a
cell off the grid covers a row of cells partly, and without them a one-cell bar 0.4 cell off has
about half its area and matches no object.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from .height_map import HeightMap

EDGE_FRACTION = 0.2  # a cell this much on top, beside one segment, is that segment's edge (see the module)


@dataclass(frozen=True)
class Segment:
    label: int  # its value in the label map (1..)
    cells: int  # top cells (and the bridge cells joining them)
    area: float  # sum of their top fractions (cells)
    centroid: tuple[float, float]  # top-fraction weighted, extended-grid cell units (cell i's centre at i + 0.5)
    bbox: tuple[int, int, int, int]  # x0, y0, x1, y1 inclusive, extended-grid cells
    moments: tuple[float, float, float] = (0.0, 0.0, 0.0)  # weighted second moments (xx, yy, xy) about the centroid
    color_class: int = -1  # the colour class of its top (-1: unknown, or no colour)


@dataclass(frozen=True)
class Segmentation:
    labels: np.ndarray  # (E, E) int32: 0 nothing, k segment k
    segments: tuple[Segment, ...]
    top_mask: np.ndarray  # (E, E) bool
    wall_mask: np.ndarray  # (E, E) bool
    cell_classes: np.ndarray | None = None  # (E, E) int: each top cell's colour class (-1 unknown); None: no colour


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


def components(mask: np.ndarray, weights: np.ndarray, connectivity: int = 4) -> tuple[np.ndarray, list[Segment]]:
    """Connected components of ``mask`` (4- or 8-connected) with their weighted areas and centroids."""
    import cv2

    n, labels, stats, _ = cv2.connectedComponentsWithStats(mask.astype(np.uint8), connectivity=connectivity,
                                                           ltype=cv2.CV_32S)
    if n <= 1:
        return labels, []
    area, centroids, moments = _weighted_stats(labels, np.where(mask, weights, 0.0), n)
    out = []
    for k in range(1, n):
        left, top, width, height, count = (int(v) for v in stats[k])
        out.append(Segment(k, count, float(area[k]), centroids[k], (top, left, top + height - 1, left + width - 1),
                           moments[k]))
    return labels, out


def _weighted_stats(labels: np.ndarray, weights: np.ndarray, n: int
                    ) -> tuple[np.ndarray, list[tuple[float, float]], list[tuple[float, float, float]]]:
    """Per label 0..n-1 of ``labels``: the sum of ``weights``, the weighted centroid and the weighted
    second moments (xx, yy, xy) about it (cell i's centre at i + 0.5)."""
    flat = labels.ravel()
    w = weights.ravel().astype(np.float64)
    xs, ys = np.divmod(np.arange(flat.size), labels.shape[1])
    xs, ys = xs + 0.5, ys + 0.5
    area = np.bincount(flat, weights=w, minlength=n)
    a = np.maximum(area, 1e-9)
    mx, my = np.bincount(flat, weights=w * xs, minlength=n) / a, np.bincount(flat, weights=w * ys, minlength=n) / a
    mxx = np.bincount(flat, weights=w * xs * xs, minlength=n) / a - mx * mx
    myy = np.bincount(flat, weights=w * ys * ys, minlength=n) / a - my * my
    mxy = np.bincount(flat, weights=w * xs * ys, minlength=n) / a - mx * my
    centroids = [(float(x), float(y)) for x, y in zip(mx, my)]
    moments = [(float(u), float(v), float(c)) for u, v, c in zip(mxx, myy, mxy)]
    return area, centroids, moments


def segment(hm: HeightMap, walls: np.ndarray, top_fraction: float = 0.5, min_top_points: int = 2,
            hidden: np.ndarray | None = None, cell_classes: np.ndarray | None = None) -> Segmentation:
    """Segments of the top cells. ``hidden`` (optional): cells where a top would be hidden behind
    something nearer (a wall's corner); one of them between two top cells (opposite neighbours)
    joins them into one segment, adding nothing to its area (a bar behind a wall's corner is one
    segment, not two; a longer hidden stretch joins nothing: unrelated objects are not merged).
    ``cell_classes`` (optional, -1 unknown): each cell's colour class; top cells of different classes
    never share a segment (touching objects of different colours are apart), cells of unknown class
    take their neighbours' (the cells on a colour boundary, the bridges)."""
    mask = top_cells(hm, walls, top_fraction, min_top_points)
    bridge = np.zeros_like(mask)
    if hidden is not None:
        m = np.pad(mask, 1)
        between = (m[:-2, 1:-1] & m[2:, 1:-1]) | (m[1:-1, :-2] & m[1:-1, 2:])
        bridge = hidden & between & ~mask & ~walls
    cells = mask | bridge
    weights = np.where(mask, hm.top_fraction, 0.0)
    if cell_classes is None or not np.any(cell_classes[cells] >= 0):
        labels, segs = components(cells, weights)
        return _with_edge_cells(hm, walls, min_top_points, Segmentation(labels, tuple(segs), mask, walls))
    classes = fill_unknown_classes(np.where(cells, cell_classes, -1), cells)
    labels = np.zeros(cells.shape, dtype=np.int32)
    out: list[Segment] = []
    for k in np.unique(classes[cells]):
        part_labels, part = components(cells & (classes == k), weights)
        base = len(out)
        labels[part_labels > 0] = part_labels[part_labels > 0] + base
        out += [replace(sg, label=sg.label + base, color_class=int(k)) for sg in part]
    return _with_edge_cells(hm, walls, min_top_points, Segmentation(labels, tuple(out), mask, walls, classes))


def _with_edge_cells(hm: HeightMap, walls: np.ndarray, min_top_points: int, seg: Segmentation) -> Segmentation:
    """``seg`` with its segments' edge cells (the module's): cells partly on top whose 4-neighbours in
    segments are all of one segment join it (never two segments joined), and the segments' areas,
    centroids, moments and boxes taken again."""
    if not seg.segments:
        return seg
    weak = hm.observed & (hm.top_fraction > EDGE_FRACTION) & (hm.top >= min_top_points) & ~walls & (seg.labels == 0)
    if not weak.any():
        return seg
    padded = np.pad(seg.labels, 1)
    near = np.stack([padded[:-2, 1:-1], padded[2:, 1:-1], padded[1:-1, :-2], padded[1:-1, 2:]])
    top = near.max(axis=0)
    low = np.where(near > 0, near, np.iinfo(np.int32).max).min(axis=0)
    join = weak & (top > 0) & (top == low)
    if not join.any():
        return seg
    labels = np.where(join, top, seg.labels).astype(np.int32)
    mask = seg.top_mask | join
    area, centroids, moments = _weighted_stats(labels, np.where(mask, hm.top_fraction, 0.0), int(labels.max()) + 1)
    segments = []
    for sg in seg.segments:
        if np.any(join & (labels == sg.label)):
            xs, ys = np.nonzero(labels == sg.label)
            sg = replace(sg, cells=int(xs.size), area=float(area[sg.label]), centroid=centroids[sg.label],
                         bbox=(int(xs.min()), int(ys.min()), int(xs.max()), int(ys.max())), moments=moments[sg.label])
        segments.append(sg)
    return replace(seg, labels=labels, segments=tuple(segments), top_mask=mask)


def dominant_classes(votes: np.ndarray, min_votes: int = 3, share: float = 0.6) -> np.ndarray:
    """(E, E) int: per cell the colour class most of its classified top pixels have (at least
    ``min_votes`` of them and ``share`` of all), else -1."""
    if votes.ndim != 3 or votes.shape[2] == 0:
        return np.full(votes.shape[:2], -1, dtype=np.int64)
    total = votes.sum(axis=2)
    best = votes.argmax(axis=2)
    count = np.take_along_axis(votes, best[..., None], axis=2)[..., 0]
    return np.where((count >= min_votes) & (count >= share * np.maximum(total, 1)), best, -1)


def fill_unknown_classes(classes: np.ndarray, cells: np.ndarray, rounds: int = 3) -> np.ndarray:
    """Unknown (-1) cells of ``cells`` take the most common known class among their 4 neighbours in
    ``cells`` (ties: the lowest class), for ``rounds`` rounds (what stays unknown is a class of its own)."""
    out = np.where(cells, classes, -1)
    count = int(out.max()) + 1
    if count <= 0:
        return out
    for _ in range(rounds):
        todo = cells & (out < 0)
        if not todo.any():
            break
        padded = np.pad(out, 1, constant_values=-1)
        votes = np.zeros(out.shape + (count,), dtype=np.int16)
        for near in (padded[:-2, 1:-1], padded[2:, 1:-1], padded[1:-1, :-2], padded[1:-1, 2:]):
            known = near >= 0
            votes[known, near[known]] += 1
        best = votes.argmax(axis=2)
        fill = todo & (votes.max(axis=2) > 0)
        out = np.where(fill, best, out)
    return out
