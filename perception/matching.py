"""Which segment is which object, and at which grid pose: footprints matched to the observation.

The fit of object i at pose (x, y, r) compares its body's coverage ``c`` (templates) with the
observed top fractions ``f`` over the cells, weighted by ``o``: 1 where observed (walls count as
observed and empty, so do unobserved cells where an object's top would have been seen), 0 on
unobserved cells where a top would have been hidden behind something nearer (a wall: nothing
could have been seen there; the lower the objects, the more of the table a wall hides), a small
``unobserved_weight`` elsewhere (shadows, dropouts): the squared mismatch ``sum o (f - c)^2``.
Candidate poses are scored in batches (rotation bins x cells) by gathering from flat arrays, never
per cell in Python.

Identity: every object is tried in every segment whose area fits its own (a segment may be smaller
by what is unobserved around it); the cheapest one-to-one assignment of nearly exact fits
(scipy's ``linear_sum_assignment``; a small position term towards a prior layout and a rotation
term towards the expected bin break ties) wins. Segments left over hold touching objects: for each,
the object sets whose areas add up to its own are fitted jointly (``joint_fit``: the mismatch of a
union of bodies is exactly pairwise, so candidates per body, overlaps per pair and a beam search),
and the disjoint choice of sets over all such segments that explains the most is kept. What is left
is reported: objects as missing, regions as blobs.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .kernels import fit_template, pair_overlaps, template_costs
from .segmentation import Segment, components
from .templates import ShapeTemplates


@dataclass(frozen=True)
class MatchConfig:
    area_tol_frac: float = 0.2  # a segment is a candidate for an object when their areas differ by at most
    area_tol_cells: float = 1.5  # area_tol_frac * object area + area_tol_cells
    accept_frac: float = 0.04  # a one-object fit is accepted when its mismatch <= accept_frac * area + accept_cells
    accept_cells: float = 1.0
    unobserved_weight: float = 0.4  # a body over unobserved cells costs this share: a shadow beside an object is
    # table the object hides from the camera, rarely more object (tops are seen from above)
    hidden_weight: float = 0.0  # and over unobserved cells where its top would be behind something nearer (a wall)
    subset_frac: float = 0.08  # objects sharing a segment: their areas sum to its own within subset_frac * area
    subset_cells: float = 2.0  # + subset_cells (+ the unobserved cells around it)
    subsets_tried: int = 8
    joint_candidates: int = 256  # per object in a shared segment, its best poses considered
    joint_slack_cells: float = 3.0  # poses within this (or joint_slack_frac of its area) of its best change
    joint_slack_frac: float = 0.15
    joint_beam: int = 64
    joint_rotations_per_cell: int = 3
    joint_anchor_candidates: int = 8
    containment: float = 0.8  # inside a residual region: this share of the seen model must be explained
    min_visible: float = 0.4  # and at least this share of the body seen
    rotation_weight: float = 0.25  # cost per rotation bin away from the expected one (prior, else target): decides
    # between bins the camera cannot tell apart (a 1-cell cube turned 15 degrees moves its corners 0.5 mm)
    rotation_cap_bins: int = 2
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


class FitMaps:
    """The observation padded by ``margin`` cells, flattened for batched gathers."""

    def __init__(self, f: np.ndarray, observed: np.ndarray, walls: np.ndarray, margin: int, unobserved_weight: float = 0.0,
                 free: np.ndarray | None = None, hidden: np.ndarray | None = None, hidden_weight: float = 0.0) -> None:
        e = f.shape[0]
        self.e, self.margin, self.p = e, margin, e + 2 * margin
        seen = observed | walls if free is None else observed | walls | free  # free: no top there, though no table seen
        o = np.where(seen, np.float32(1.0), np.float32(unobserved_weight))
        if hidden is not None:  # hidden: a top there would have been behind something nearer
            o = np.where(hidden & ~seen, np.float32(hidden_weight), o).astype(np.float32)
        fo = np.where(walls, 0.0, f * observed).astype(np.float32)
        self.O = np.pad(o, margin).ravel()
        self.F = np.pad(fo, margin).ravel()

    def padded(self, a: np.ndarray, fill=0) -> np.ndarray:
        return np.pad(a, self.margin, constant_values=fill).ravel()

    def evaluate(self, tpl: ShapeTemplates, rots: np.ndarray, cand: np.ndarray, F: np.ndarray, L: np.ndarray | None,
                 label: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """For rotations ``rots`` x candidate cells ``cand`` ((T, 2), extended grid): the cost part
        ``sum c^2 o - 2 c f`` (add the region's ``sum f^2`` for the mismatch) and the gathered arrays."""
        p, m = self.p, self.margin
        off = tpl.offsets[rots]
        cov = tpl.coverage[rots][:, None, :]
        base = (off[..., 0] + m) * p + off[..., 1] + m
        idx = base[:, None, :] + (cand[:, 0] * p + cand[:, 1])[None, :, None]
        o = self.O[idx]
        f = F[idx]
        if L is not None:
            f = np.where(L[idx] == label, f, np.float32(0.0))
        c2o = cov * cov * o
        cost = c2o.sum(-1) - 2.0 * (cov * f).sum(-1)
        return cost, idx, f, c2o

    def flat_template(self, tpl: ShapeTemplates) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Per rotation bin: the template's flat offsets in the padded map, coverage and real cell count
        (cached on the template, per map layout)."""
        cache = tpl.__dict__.setdefault("_flat_cache", {})
        key = (self.p, self.margin)
        got = cache.get(key)
        if got is None:
            p, m = self.p, self.margin
            base = ((tpl.offsets[..., 0] + m) * p + tpl.offsets[..., 1] + m).astype(np.int64)
            nk = (tpl.coverage > 0).sum(1).astype(np.int64)
            got = (np.ascontiguousarray(base), np.ascontiguousarray(tpl.coverage, dtype=np.float32), nk)
            cache[key] = got
        return got

    def costs(self, tpl: ShapeTemplates, rots: np.ndarray, cand: np.ndarray, F: np.ndarray, L: np.ndarray | None,
              label: int) -> np.ndarray:
        """``evaluate``'s cost part alone (float64, compiled; no gathered temporaries)."""
        base, cov, nk = self.flat_template(tpl)
        flat = (cand[:, 0] * self.p + cand[:, 1]).astype(np.int64)
        if len(rots) != base.shape[0] or rots[0] != 0 or rots[-1] != len(rots) - 1:
            base, cov, nk = base[rots], cov[rots], nk[rots]
        use = L is not None
        return template_costs(base, cov, nk, flat, self.O, F, L if use else _NO_LABELS, int(label), use)

    def fit(self, tpl: ShapeTemplates, obj: int, start: tuple[int, int], F: np.ndarray, L: np.ndarray | None,
            label: int, f2: float, window: int = 1, climb: int = 4, cells: np.ndarray | None = None,
            rot_pen: np.ndarray | None = None, rots: np.ndarray | None = None) -> Fit:
        """Best pose of ``tpl`` explaining region ``label`` of ``F``: a window around ``start`` (hill
        climbing while the best lies on its edge), or the given candidate ``cells`` (compiled:
        ``kernels.fit_template``; ties go to the first rotation, then the first cell)."""
        if rots is None:
            rots = _ARANGE[: tpl.step]
        base, cov, nk = self.flat_template(tpl)
        use_cells = cells is not None
        res = fit_template(base, cov, nk, rots, rot_pen if rot_pen is not None else _NO_PEN, rot_pen is not None,
                           int(start[0]), int(start[1]), int(window), int(climb),
                           cells.astype(np.int64) if use_cells else _NO_CELLS, use_cells, -tpl.reach, self.e + tpl.reach - 1,
                           self.p, self.O, F, L if L is not None else _NO_LABELS, int(label), L is not None, tpl.offsets)
        if res[0] == 0.0:
            return Fit(obj, start[0], start[1], 0, float("inf"), float("inf"), 0.0, (0.0, 0.0), label)
        br = int(rots[int(res[3])])
        total = float((tpl.coverage[br] ** 2).sum())
        vis = float(res[6]) / max(total, 1e-9)
        return Fit(obj, int(res[1]), int(res[2]), br, float(res[4]) + f2, float(res[5]) + f2, vis,
                   (float(res[8]), float(res[9])), label)


_ARANGE = np.arange(64)
_NO_LABELS = np.zeros(1, dtype=np.int32)
_NO_PEN = np.zeros(64)
_NO_CELLS = np.zeros((0, 2), dtype=np.int64)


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
    return components(resid > cfg.residual_min_cell, resid)


@dataclass
class Placement:
    """One object's best pose in a residual: its fit and what placing it changes."""

    fit: Fit
    delta: float  # change of the total squared mismatch when placed
    margin: float  # the next-best pose's delta minus this one's
    ratio: float  # share of the seen model the residual explains
    idx: np.ndarray  # flat indices of its model cells
    cov: np.ndarray  # their coverage


def area_subsets(areas: np.ndarray, objs: list[int], target: float, tol: float, slack: float, limit: int) -> list[list[int]]:
    """Subsets of ``objs`` (at most 14 are considered, the largest) whose areas sum to ``target`` within
    ``-tol .. tol + slack`` (slack: unobserved cells that may hide object), nearest first."""
    objs = sorted(objs, key=lambda i: -areas[i])[:14]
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
    key = np.abs(diff[sel]) - 0.5 * np.minimum(np.maximum(diff[sel], 0), slack) + 0.01 * bits[sel].sum(1)
    sel = sel[np.argsort(key, kind="stable")][:limit]
    return [[objs[j] for j in np.flatnonzero(bits[m])] for m in sel]


def _smallest_stable(a: np.ndarray, k: int) -> np.ndarray:
    """``np.argsort(a, kind="stable")[:k]`` without sorting all of ``a``."""
    if a.size <= k:
        return np.argsort(a, kind="stable")
    v = np.partition(a, k - 1)[k - 1]
    idx = np.flatnonzero(a <= v)
    return idx[np.argsort(a[idx], kind="stable")][:k]


def _union(e1: tuple, e2: tuple) -> tuple:
    """Candidates ``e1`` of one body and those of ``e2`` that it lacks (same rotation and cell), in that order."""
    def keys(e):
        return (e[1].astype(np.int64) << 40) + (e[2][:, 0].astype(np.int64) << 20) + e[2][:, 1].astype(np.int64)

    new = ~np.isin(keys(e2), keys(e1))
    if not np.any(new):
        return e1
    return (e1[0],) + tuple(np.concatenate([a, b[new]]) for a, b in zip(e1[1:], e2[1:]))


def joint_fit(maps: FitMaps, templates, objs: list[int], R0: np.ndarray, cand: np.ndarray, prior_centres, offsets,
              cfg: "MatchConfig", rot_pens=None) -> tuple[float, list[Placement]]:
    """Poses of objects ``objs`` that together explain the residual ``R0`` (flat, padded) best.

    The squared mismatch of a union of bodies is exactly pairwise: ``sum o (R - sum_i C_i)^2 =
    sum o R^2 + sum_i (sum o C_i^2 - 2 C_i R) + 2 sum_{i<j} sum o C_i C_j``; so each object gets its
    candidate poses (those within ``joint_slack`` of its best one-object change, ties included, up to
    ``joint_candidates``) with their one-object change, pairs of candidates their overlap, and a
    beam search over the objects (fewest candidates first) picks one candidate or none per object.
    Touching rectangles that could each slide into the other are so resolved jointly."""
    def candidates(i: int, R: np.ndarray):
        tpl = templates[i]
        rots = np.arange(tpl.step)
        lo, hi = -tpl.reach, maps.e + tpl.reach - 1
        c = cand[(cand[:, 0] >= lo) & (cand[:, 0] <= hi) & (cand[:, 1] >= lo) & (cand[:, 1] <= hi)]
        if len(c) == 0:
            return None, False
        cost = maps.costs(tpl, rots, c, R, None, 0)
        rank = cost
        pc = prior_centres[i]
        if pc is not None and cfg.prior_weight > 0:
            d = np.hypot(c[:, 0] + offsets[i][0] - pc[0], c[:, 1] + offsets[i][1] - pc[1])
            rank = cost + cfg.prior_weight * d[None, :]
        if rot_pens is not None:
            rank = rank + rot_pens[i][rots][:, None]
        flat = rank.ravel()
        lim = flat.min() + max(cfg.joint_slack_cells, cfg.joint_slack_frac * tpl.area)
        sel = np.flatnonzero(flat <= lim)
        # at most joint_rotations_per_cell rotations per cell, the best: positions stay diverse where
        # many turned copies fit
        sel = sel[np.argsort(flat[sel], kind="stable")]
        cell_of = sel % cost.shape[1]
        rank_in_cell = np.zeros(len(sel), dtype=np.int64)
        if len(sel):
            # each entry's place among the entries of its cell (they are sorted by rank)
            srt = np.argsort(cell_of, kind="stable")
            grp = cell_of[srt]
            starts = np.r_[0, np.flatnonzero(np.diff(grp)) + 1]
            run = np.arange(len(grp)) - np.repeat(starts, np.diff(np.r_[starts, len(grp)]))
            rank_in_cell[srt] = run
        sel = sel[rank_in_cell < cfg.joint_rotations_per_cell]
        capped = len(sel) > cfg.joint_candidates
        if capped:
            sel = sel[np.argpartition(flat[sel], cfg.joint_candidates - 1)[:cfg.joint_candidates]]
        ri, ti = np.divmod(sel, cost.shape[1])
        base, _cov, _nk = maps.flat_template(tpl)
        rr = rots[ri]
        ii = base[rr] + (c[ti, 0] * maps.p + c[ti, 1])[:, None]
        return (i, rr, c[ti], ii, tpl.coverage[rr], flat[sel].astype(np.float64)), capped

    first = [candidates(i, R0) for i in objs]
    # where a body fits in more places than the few-candidate bodies ("anchors") do (a small one inside
    # a big one's area), choose its candidates again with the anchors in place: in place of its own
    # where those were capped, else besides them (its own best poses alone may all lie inside an
    # anchor, its true one further from that best than the slack). A body that then fits in few places
    # is an anchor too, and the others are chosen again, until no new anchor appears. Their overlap
    # with the anchors is taken out of the kept changes again, so the objective stays the same
    entries = [e for e, _cap in first]

    def few(e) -> bool:
        return e is not None and len(e[5]) <= cfg.joint_anchor_candidates

    anchored = [few(e) for e in entries]
    new_anchors = [(e[3][k], e[4][k]) for e in entries if few(e) for k in [int(np.argmin(e[5]))]]
    A = np.zeros_like(R0)
    while new_anchors and not all(a or e is None for a, e in zip(anchored, entries)):
        added = np.zeros_like(R0)
        for idx, cov in new_anchors:
            added[idx] += cov
        A += added
        new_anchors = []
        OA = (maps.O * A).astype(np.float32)
        R1 = R0 - OA
        for j, (e0, cap) in enumerate(first):
            # (a body none of whose candidates touches the new anchors would get the same ones again)
            if e0 is None or anchored[j] or not np.any(added[entries[j][3]] * entries[j][4] > 0):
                continue
            e2 = candidates(e0[0], R1)[0]
            if e2 is None:
                continue
            if few(e2):
                anchored[j] = True
                k = int(np.argmin(e2[5]))
                new_anchors.append((e2[3][k], e2[4][k]))
            e2 = (*e2[:5], e2[5] - 2.0 * (e2[4] * OA[e2[3]]).sum(-1))
            entries[j] = e2 if cap else _union(e0, e2)
    first = [(e, False) for e in entries]
    per = []
    for e, _cap in first:
        if e is None:
            continue
        keep = e[5] < 0  # a pose must lower the mismatch
        if np.any(keep):
            per.append((e[0], e[1][keep], e[2][keep], e[3][keep], e[4][keep], e[5][keep]))
    if not per:
        return 0.0, []
    # sparse candidate bodies: real cells and weights coverage x o; overlaps per pair of objects, on demand
    bodies = []
    for p in per:
        tpl = templates[p[0]]
        _base, _cov, nk = maps.flat_template(tpl)
        n_real = nk[p[1]]
        w = (p[4] * maps.O[p[3]]).astype(np.float64)
        bodies.append((np.ascontiguousarray(p[3]), np.ascontiguousarray(w), n_real))
    overlaps: dict[tuple[int, int], np.ndarray] = {}

    def overlap(b: int, a: int) -> np.ndarray:
        """(n_b, n_a) overlaps ``sum o^2 C_b C_a`` of the two objects' candidates."""
        got = overlaps.get((b, a))
        if got is None:
            got = overlaps[(b, a)] = pair_overlaps(*bodies[b], *bodies[a], maps.O.size)
            overlaps[(a, b)] = got.T
        return got

    order = sorted(range(len(per)), key=lambda a: len(per[a][5]))
    # beam search: states are choices (candidate index or -1 for none) of the objects placed so far
    costs = np.zeros(1)
    choices = np.zeros((1, 0), dtype=np.int64)
    for level, a in enumerate(order):
        u = per[a][5]
        n = len(u)
        add = np.concatenate([u, [0.0]])[None, :].repeat(len(costs), 0)
        for prev_level in range(level):
            b = order[prev_level]
            pair = 2.0 * overlap(b, a)  # (n_b, n_a)
            pair = np.concatenate([pair, np.zeros((1, n))], 0)
            pair = np.concatenate([pair, np.zeros((pair.shape[0], 1))], 1)
            add += pair[choices[:, prev_level]]
        total = costs[:, None] + add
        flat = total.ravel()
        keep = _smallest_stable(flat, cfg.joint_beam)
        s_i, o_i = np.unravel_index(keep, total.shape)
        o_i = np.where(o_i == n, -1, o_i)
        costs = flat[keep]
        choices = np.concatenate([choices[s_i], o_i[:, None]], 1)
    best = choices[0]
    out = []
    for level, a in enumerate(order):
        k = int(best[level])
        if k < 0:
            continue
        i, rr, cc, ii, cv, u = per[a]
        # this object's change given the others as chosen, and its best other candidate's
        others = np.zeros(len(u))
        for l2, b in enumerate(order):
            if l2 != level and best[l2] >= 0:
                others += 2.0 * overlap(a, b)[:, best[l2]]
        tot = u + others
        alt = np.delete(tot, k)
        second = float(alt.min()) if len(alt) else float("inf")
        tpl = templates[i]
        keepc = tpl.coverage[int(rr[k])] > 0
        idx_k = ii[k][keepc]
        cov_k = tpl.coverage[int(rr[k])][keepc]
        o_k = maps.O[idx_k]
        seen = float(np.sum(o_k * cov_k * cov_k))
        vis = seen / max(float((cov_k * cov_k).sum()), 1e-9)
        mismatch = float(np.sum(o_k * (R0[idx_k] - cov_k) ** 2)) + float(others[k])
        fit = Fit(i, int(cc[k, 0]), int(cc[k, 1]), int(rr[k]), mismatch, mismatch + second - float(tot[k]), vis, (0.0, 0.0), -1)
        out.append(Placement(fit, float(tot[k]), second - float(tot[k]), 1.0, idx_k, cov_k))
    return float(costs[0]), out
