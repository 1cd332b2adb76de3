"""Which segment is which object, and at which grid pose: footprints matched to the observation.

The fit of object i at pose (x, y, r) compares its body's coverage ``c`` (templates) with the
observed top fractions ``f`` over the cells, weighted by ``o``: 1 where observed (walls count as
observed and empty, so do unobserved cells where an object's top would have been seen), 0 on
unobserved cells where a top would have been hidden behind something nearer (a wall: nothing
could have been seen there; the lower the objects, the more of the table a wall hides), a small
``unobserved_weight`` elsewhere (shadows, dropouts): the squared mismatch ``sum o (f - c)^2``.
Candidate poses are scored in batches (rotation bins x cells) by gathering from flat arrays, never
per cell in Python.

The fitting stages built on this (``fitting``): every object is tried in every segment whose area
fits its own, and the cheapest one-to-one assignment of nearly exact fits wins (``single_fits``,
``assign``: scipy's ``linear_sum_assignment``; a small position term towards a prior layout and a
rotation term towards the expected bin break ties). Segments left over hold touching objects:
for each, the object sets whose areas add up to its own (``area_subsets``) are fitted jointly
(``touching``, ``joint_fit``), and the disjoint choice of sets that explains the most is kept.
Objects still missing are looked for in what is left (``residual_search``). What is left after
that is reported: objects as missing, regions as blobs.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .kernels import EvidenceTable, FlatTemplate, PoseSearch, fit_template, template_costs
from .segmentation import Segment, components
from .templates import ShapeTemplates


@dataclass(frozen=True)
class MatchConfig:
    area_tol_frac: float = 0.2  # a segment is a candidate for an object when their areas differ by at most
    area_tol_cells: float = 1.5  # area_tol_frac * object area + area_tol_cells
    accept_frac: float = 0.04  # a one-object fit is accepted when its mismatch <= accept_frac * area + accept_cells
    accept_cells: float = 1.0  # cells
    unobserved_weight: float = 0.4  # a body over unobserved cells costs this share: a shadow beside an object is
    # table the object hides from the camera, rarely more object (tops are seen from above)
    hidden_weight: float = 0.0  # and over unobserved cells where its top would be behind something nearer (a wall)
    subset_frac: float = 0.08  # objects sharing a segment: their areas sum to its own within subset_frac * area
    subset_cells: float = 2.0  # + subset_cells (+ the unobserved cells around it)
    subsets_tried: int = 8  # per shared segment, the object subsets fitted jointly (nearest in area first)
    joint_candidates: int = 256  # per object in a shared segment, its best poses considered
    joint_slack_cells: float = 3.0  # poses within this (or joint_slack_frac of its area) of its best change
    joint_slack_frac: float = 0.15
    joint_beam: int = 64  # the joint fit's beam: partial placements kept per object added
    joint_rotations_per_cell: int = 3  # candidates per cell at most, the best rotations (positions stay diverse)
    joint_anchor_candidates: int = 8  # a body with at most this many candidates is an anchor (fits in few places)
    containment: float = 0.8  # inside a residual region: this share of the seen model must be explained
    min_visible: float = 0.4  # and at least this share of the body seen
    # a region of the object's own colour and area needs only this share: a long bar turned half a
    # rotation bin (7.5 deg) is off by a cell at its ends in the bin's template (the sub-cell fit
    # then finds its turn), and nothing else of that colour and size is there to take its place
    containment_matched: float = 0.0
    rotation_weight: float = 0.25  # cost per rotation bin away from the expected one (prior, else target): decides
    # between bins the camera cannot tell apart (a 1-cell cube turned 15 degrees moves its corners 0.5 mm)
    rotation_cap_bins: int = 2  # that cost stops growing this many bins away
    prior_weight: float = 0.05  # cost per cell of distance from the prior pose (breaks ties, never overrides a fit)
    residual_min_cell: float = 0.5  # a residual cell is one still explained by less than this


@dataclass
class Fit:
    obj: int
    x: int  # extended-grid cell of the pose
    y: int
    r: int
    cost: float  # the squared mismatch over the segment (cells)
    second: float  # the best cost of a pose that does not look the same
    visible: float  # observed share of the body
    offset: tuple[float, float]  # seen-body centre minus model centre over the seen cells (cells)
    region: int  # segment label (one-object fits) or -1


FIT_WINDOW_CELLS = 1  # FitMaps.fit searches a window this many cells either side of its start
FIT_CLIMBS = 4  # and moves it at most this many times (onto a best on its edge)
_ARANGE = np.arange(64)
_NO_LABELS = np.zeros(1, dtype=np.int32)
_NO_PENALTY = np.zeros(64)
_NO_CELLS = np.zeros((0, 2), dtype=np.int64)


class FitMaps:
    """The observation padded by ``margin`` cells, flattened for batched gathers: ``weights`` (o, how much
    each cell counts) and ``evidence`` (f, the observed top fraction; 0 on walls and unobserved cells)."""

    def __init__(self, top_fraction: np.ndarray, observed: np.ndarray, walls: np.ndarray, margin: int,
                 unobserved_weight: float = 0.0, free: np.ndarray | None = None, hidden: np.ndarray | None = None,
                 hidden_weight: float = 0.0) -> None:
        size = top_fraction.shape[0]
        self.size, self.margin, self.side = size, margin, size + 2 * margin
        seen = observed | walls if free is None else observed | walls | free  # free: no top there, though no table seen
        weights = np.where(seen, np.float32(1.0), np.float32(unobserved_weight))
        if hidden is not None:  # hidden: a top there would have been behind something nearer
            weights = np.where(hidden & ~seen, np.float32(hidden_weight), weights).astype(np.float32)
        evidence = np.where(walls, 0.0, top_fraction * observed).astype(np.float32)
        self.weights = np.pad(weights, margin).ravel()
        self.evidence = np.pad(evidence, margin).ravel()

    def padded(self, a: np.ndarray, fill=0) -> np.ndarray:
        return np.pad(a, self.margin, constant_values=fill).ravel()

    def table(self, evidence: np.ndarray, labels: np.ndarray | None, label: int) -> EvidenceTable:
        """The kernels' view of ``evidence`` (flat, padded), counted only where ``labels == label`` if labels are given."""
        return EvidenceTable(self.weights, evidence, labels if labels is not None else _NO_LABELS, int(label),
                             labels is not None, self.side)

    def evaluate(self, tpl: ShapeTemplates, rots: np.ndarray, cand: np.ndarray, evidence: np.ndarray,
                 labels: np.ndarray | None, label: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """For rotations ``rots`` x candidate cells ``cand`` ((T, 2), extended grid): the cost part
        ``sum c^2 o - 2 c f`` (add the region's ``sum f^2`` for the mismatch) and the gathered arrays."""
        side, m = self.side, self.margin
        off = tpl.offsets[rots]
        cov = tpl.coverage[rots][:, None, :]
        base = (off[..., 0] + m) * side + off[..., 1] + m
        idx = base[:, None, :] + (cand[:, 0] * side + cand[:, 1])[None, :, None]
        o = self.weights[idx]
        f = evidence[idx]
        if labels is not None:
            f = np.where(labels[idx] == label, f, np.float32(0.0))
        c2o = cov * cov * o
        cost = c2o.sum(-1) - 2.0 * (cov * f).sum(-1)
        return cost, idx, f, c2o

    def flat_template(self, tpl: ShapeTemplates) -> FlatTemplate:
        """The template's cells as flat offsets in the padded map, per rotation bin (cached on the
        template, per map layout)."""
        cache = tpl.__dict__.setdefault("_flat_cache", {})
        key = (self.side, self.margin)
        got = cache.get(key)
        if got is None:
            side, m = self.side, self.margin
            cells = ((tpl.offsets[..., 0] + m) * side + tpl.offsets[..., 1] + m).astype(np.int64)
            counts = (tpl.coverage > 0).sum(1).astype(np.int64)
            got = FlatTemplate(np.ascontiguousarray(cells), np.ascontiguousarray(tpl.coverage, dtype=np.float32), counts,
                               np.ascontiguousarray(tpl.offsets, dtype=np.int64))
            cache[key] = got
        return got

    def costs(self, tpl: ShapeTemplates, rots: np.ndarray, cand: np.ndarray, evidence: np.ndarray,
              labels: np.ndarray | None, label: int) -> np.ndarray:
        """``evaluate``'s cost part alone (float64, compiled; no gathered temporaries)."""
        template = self.flat_template(tpl)
        flat = (cand[:, 0] * self.side + cand[:, 1]).astype(np.int64)
        if len(rots) != template.cells.shape[0] or rots[0] != 0 or rots[-1] != len(rots) - 1:
            template = FlatTemplate(*(a[rots] for a in template))
        return template_costs(template, flat, self.table(evidence, labels, label))

    def fit(self, tpl: ShapeTemplates, obj: int, start: tuple[int, int], evidence: np.ndarray,
            labels: np.ndarray | None, label: int, f2: float, cells: np.ndarray | None = None,
            rot_pen: np.ndarray | None = None, rots: np.ndarray | None = None) -> Fit:
        """Best pose of ``tpl`` explaining region ``label`` of ``evidence``: a window around ``start`` (hill
        climbing while the best lies on its edge), or the given candidate ``cells`` (compiled:
        ``kernels.fit_template``; ties go to the first rotation, then the first cell). ``f2``: the
        region's ``sum f^2``, which turns the kernel's cost part into the mismatch."""
        if rots is None:
            rots = _ARANGE[: tpl.step]
        use_cells = cells is not None
        search = PoseSearch(rots, rot_pen if rot_pen is not None else _NO_PENALTY, rot_pen is not None,
                            int(start[0]), int(start[1]), FIT_WINDOW_CELLS, FIT_CLIMBS,
                            cells.astype(np.int64) if cells is not None else _NO_CELLS, use_cells, -tpl.reach,
                            self.size + tpl.reach - 1)
        best = fit_template(self.flat_template(tpl), self.table(evidence, labels, label), search)
        if not best.found:
            return Fit(obj, start[0], start[1], 0, float("inf"), float("inf"), 0.0, (0.0, 0.0), label)
        r = int(rots[int(best.rotation_index)])
        total = float((tpl.coverage[r] ** 2).sum())
        visible = float(best.seen_model) / max(total, 1e-9)
        return Fit(obj, int(best.x), int(best.y), r, float(best.cost) + f2, float(best.second) + f2, visible,
                   (float(best.offset_x), float(best.offset_y)), label)


def area_candidates(areas: np.ndarray, segments: list[Segment], cfg: MatchConfig) -> list[list[int]]:
    """Per object, the indices of segments whose area fits its own."""
    out = []
    for a in areas:
        tol = cfg.area_tol_frac * a + cfg.area_tol_cells
        out.append([k for k, s in enumerate(segments) if abs(s.area - a) <= tol])
    return out


def assign(costs: np.ndarray, accept: np.ndarray) -> list[tuple[int, int]]:
    """Optimal one-to-one (object, segment) pairs with cost below the object's ``accept`` threshold."""
    from scipy.optimize import linear_sum_assignment

    n, s = costs.shape
    big = 1e9
    full = np.full((n, s + n), big)
    full[:, :s] = np.where(np.isfinite(costs), costs, big)
    # an object left unassigned costs the same for every object: of two objects that could explain a
    # segment, the better fit wins, not the smaller object
    full[:, :s] = np.where(full[:, :s] < accept[:, None], full[:, :s], big)
    full[np.arange(n), s + np.arange(n)] = float(np.max(accept)) + 1.0
    rows, cols = linear_sum_assignment(full)
    return [(int(i), int(k)) for i, k in zip(rows, cols) if k < s and costs[i, k] < accept[i]]


def residual_regions(resid: np.ndarray, cfg: MatchConfig) -> tuple[np.ndarray, list[Segment]]:
    """What no fit explains, as 8-connected regions: a thin bar turned near 45 deg covers cells that touch
    only at their corners, and 4-connectivity would cut it into pieces none of which holds it (touching
    objects are kept apart by the segmentation's 4-connectivity, not here)."""
    return components(resid > cfg.residual_min_cell, resid, connectivity=8)


SUBSET_MAX_OBJECTS = 14  # area_subsets considers the largest this many objects (2^14 subsets)
SUBSET_HIDDEN_SHARE = 0.5  # a subset's area above the segment's, up to the slack, counts this share against it
SUBSET_PER_OBJECT = 0.01  # cells added per object in a subset: of equally near subsets, the one of fewer objects first


def area_subsets(areas: np.ndarray, objs: list[int], target: float, tol: float, slack: float, limit: int) -> list[list[int]]:
    """Subsets of ``objs`` (at most ``SUBSET_MAX_OBJECTS`` are considered, the largest) whose areas sum to
    ``target`` within ``-tol .. tol + slack`` (slack: unobserved cells that may hide object), nearest first."""
    objs = sorted(objs, key=lambda i: -areas[i])[:SUBSET_MAX_OBJECTS]
    k = len(objs)
    if k == 0:
        return []
    masks = np.arange(1, 1 << k, dtype=np.int64)
    bits = (masks[:, None] >> np.arange(k)[None, :]) & 1
    sums = bits @ areas[objs]
    diff = sums - target
    ok = (diff >= -tol) & (diff <= tol + slack)
    if not np.any(ok):
        return []
    sel = np.flatnonzero(ok)
    # nearest first; a sum above the segment's area (part hidden) counts half; fewer objects first on ties
    key = (np.abs(diff[sel]) - SUBSET_HIDDEN_SHARE * np.minimum(np.maximum(diff[sel], 0), slack)
           + SUBSET_PER_OBJECT * bits[sel].sum(1))
    sel = sel[np.argsort(key, kind="stable")][:limit]
    return [[objs[j] for j in np.flatnonzero(bits[m])] for m in sel]
