"""Touching objects in one segment, placed jointly: the poses of a set of objects that together
explain a residual best.

The squared mismatch of a union of bodies is exactly pairwise: ``sum o (R - sum_i C_i)^2 =
sum o R^2 + sum_i (sum o C_i^2 - 2 C_i R) + 2 sum_{i<j} sum o C_i C_j``. So each object gets its
candidate poses (those within ``joint_slack`` of its best one-object change, ties included, up to
``joint_candidates``) with their one-object change, pairs of candidates their overlap, and a beam
search over the objects (fewest candidates first) picks one candidate or none per object.
Touching rectangles that could each slide into the other are so resolved jointly.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple, TypeGuard

import numpy as np

from .kernels import CandidateBodies, pair_overlaps
from .matching import Fit, FitMaps, MatchConfig
from .templates import ShapeTemplates


class Candidates(NamedTuple):
    """One object's candidate poses in a residual."""

    obj: int
    rotations: np.ndarray  # (N,) rotation bins
    cells: np.ndarray  # (N, 2) extended-grid pose cells
    flat_cells: np.ndarray  # (N, K) flat indices of the template's cells in the padded map
    coverage: np.ndarray  # (N, K) their coverage
    change: np.ndarray  # (N,) float64 change of the squared mismatch when placed (with the tie-break terms)


@dataclass(frozen=True)
class JointProblem:
    """What the joint fit of one segment works on."""

    maps: FitMaps
    templates: list[ShapeTemplates]
    residual: np.ndarray  # (padded map,) float32: the segment's observed top fractions
    cells: np.ndarray  # (T, 2) candidate pose cells (extended grid)
    prior_centres: list[tuple[float, float] | None]  # per object: where the prior puts its centre
    centre_offsets: list[tuple[float, float]]  # per object: its body centre relative to its pose cell
    config: MatchConfig
    rotation_penalties: list[np.ndarray] | None  # per object, cost per rotation bin


@dataclass(frozen=True)
class JointFit:
    total: float  # change of the segment's squared mismatch with the fits placed
    fits: list[Fit]


_KEY_ROTATION_SHIFT = 40  # a candidate's key: rotation << 40 | x << 20 | y (cells, well under 2^20)
_KEY_X_SHIFT = 20


def joint_fit(problem: JointProblem, objs: list[int]) -> JointFit:
    """Poses of objects ``objs`` that together explain ``problem.residual`` best (module docstring)."""
    first = [_candidates(problem, i, problem.residual) for i in objs]
    improving = [e for e in map(_improving, _with_anchors(problem, first)) if e is not None]
    if not improving:
        return JointFit(0.0, [])
    overlaps = _Overlaps(problem.maps, problem.templates, improving)
    order = sorted(range(len(improving)), key=lambda a: len(improving[a].change))
    total, best = _beam_search(improving, order, overlaps, problem.config.joint_beam)
    fits = [_placed_fit(problem, improving, order, overlaps, best, level) for level in range(len(order)) if best[level] >= 0]
    return JointFit(total, fits)


def _improving(e: Candidates | None) -> Candidates | None:
    """The candidates that lower the mismatch (None: none do)."""
    if e is None:
        return None
    keep = e.change < 0
    if not np.any(keep):
        return None
    return Candidates(e.obj, *(a[keep] for a in e[1:]))


def _ranked_costs(problem: JointProblem, i: int, cells: np.ndarray, residual: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(rotations, cells) one-object change of object ``i`` and its rank (with the prior's and the rotation's tie-breaks)."""
    tpl, cfg = problem.templates[i], problem.config
    rots = np.arange(tpl.step)
    cost = problem.maps.costs(tpl, rots, cells, residual, None, 0)
    rank = cost
    prior_centre = problem.prior_centres[i]
    if prior_centre is not None and cfg.prior_weight > 0:
        du, dv = problem.centre_offsets[i]
        distance = np.hypot(cells[:, 0] + du - prior_centre[0], cells[:, 1] + dv - prior_centre[1])
        rank = cost + cfg.prior_weight * distance[None, :]
    if problem.rotation_penalties is not None:
        rank = rank + problem.rotation_penalties[i][rots][:, None]
    return cost, rank


def _few_rotations_per_cell(order: np.ndarray, n_cells: int, keep: int) -> np.ndarray:
    """Of the flat (rotation, cell) indices ``order`` (best first), at most ``keep`` per cell, the best:
    positions stay diverse where many turned copies fit."""
    cell_of = order % n_cells
    rank_in_cell = np.zeros(len(order), dtype=np.int64)
    if len(order):
        # each entry's place among the entries of its cell (they are sorted by rank)
        by_cell = np.argsort(cell_of, kind="stable")
        grouped = cell_of[by_cell]
        starts = np.r_[0, np.flatnonzero(np.diff(grouped)) + 1]
        run = np.arange(len(grouped)) - np.repeat(starts, np.diff(np.r_[starts, len(grouped)]))
        rank_in_cell[by_cell] = run
    return order[rank_in_cell < keep]


def _candidates(problem: JointProblem, i: int, residual: np.ndarray) -> tuple[Candidates | None, bool]:
    """Object ``i``'s candidate poses in ``residual`` and whether ``joint_candidates`` capped them."""
    tpl, cfg, maps = problem.templates[i], problem.config, problem.maps
    lo, hi = -tpl.reach, maps.size + tpl.reach - 1
    cells = problem.cells
    cells = cells[(cells[:, 0] >= lo) & (cells[:, 0] <= hi) & (cells[:, 1] >= lo) & (cells[:, 1] <= hi)]
    if len(cells) == 0:
        return None, False
    cost, rank = _ranked_costs(problem, i, cells, residual)
    flat = rank.ravel()
    limit = flat.min() + max(cfg.joint_slack_cells, cfg.joint_slack_frac * tpl.area)
    chosen = np.flatnonzero(flat <= limit)
    chosen = chosen[np.argsort(flat[chosen], kind="stable")]
    chosen = _few_rotations_per_cell(chosen, cost.shape[1], cfg.joint_rotations_per_cell)
    capped = len(chosen) > cfg.joint_candidates
    if capped:
        chosen = chosen[np.argpartition(flat[chosen], cfg.joint_candidates - 1)[:cfg.joint_candidates]]
    rot_index, cell_index = np.divmod(chosen, cost.shape[1])
    rots = np.arange(tpl.step)[rot_index]
    flat_cells = maps.flat_template(tpl).cells[rots] + (cells[cell_index, 0] * maps.side + cells[cell_index, 1])[:, None]
    return Candidates(i, rots, cells[cell_index], flat_cells, tpl.coverage[rots], flat[chosen].astype(np.float64)), capped


def _union(e1: Candidates, e2: Candidates) -> Candidates:
    """Candidates ``e1`` of one body and those of ``e2`` that it lacks (same rotation and cell), in that order."""
    def keys(e: Candidates) -> np.ndarray:
        return ((e.rotations.astype(np.int64) << _KEY_ROTATION_SHIFT) + (e.cells[:, 0].astype(np.int64) << _KEY_X_SHIFT)
                + e.cells[:, 1].astype(np.int64))

    new = ~np.isin(keys(e2), keys(e1))
    if not np.any(new):
        return e1
    return Candidates(e1.obj, *(np.concatenate([a, b[new]]) for a, b in zip(e1[1:], e2[1:])))


def _with_anchors(problem: JointProblem, first: list[tuple[Candidates | None, bool]]) -> list[Candidates | None]:
    """Where a body fits in more places than the few-candidate bodies ("anchors") do (a small one inside
    a big one's area), choose its candidates again with the anchors in place: in place of its own where
    those were capped, else besides them (its own best poses alone may all lie inside an anchor, its
    true one further from that best than the slack). A body that then fits in few places is an anchor
    too, and the others are chosen again, until no new anchor appears. Their overlap with the anchors
    is taken out of the kept changes again, so the objective stays the same."""
    residual, weights = problem.residual, problem.maps.weights
    entries = [e for e, _capped in first]

    def few(e: Candidates | None) -> TypeGuard[Candidates]:
        return e is not None and len(e.change) <= problem.config.joint_anchor_candidates

    anchored = [few(e) for e in entries]
    new_anchors = [(e.flat_cells[k], e.coverage[k]) for e in entries if few(e) for k in [int(np.argmin(e.change))]]
    anchors = np.zeros_like(residual)
    while new_anchors and not all(a or e is None for a, e in zip(anchored, entries)):
        added = np.zeros_like(residual)
        for flat_cells, coverage in new_anchors:
            added[flat_cells] += coverage
        anchors += added
        new_anchors = []
        seen_anchors = (weights * anchors).astype(np.float32)
        without_anchors = residual - seen_anchors
        for j, (original, capped) in enumerate(first):
            # (a body none of whose candidates touches the new anchors would get the same ones again)
            current = entries[j]  # None exactly where original is
            if current is None or original is None or anchored[j] or not np.any(added[current.flat_cells] * current.coverage > 0):
                continue
            again = _candidates(problem, original.obj, without_anchors)[0]
            if again is None:
                continue
            if few(again):
                anchored[j] = True
                k = int(np.argmin(again.change))
                new_anchors.append((again.flat_cells[k], again.coverage[k]))
            again = again._replace(change=again.change - 2.0 * (again.coverage * seen_anchors[again.flat_cells]).sum(-1))
            entries[j] = again if capped else _union(original, again)
    return entries


class _Overlaps:
    """``sum o^2 C_b C_a`` of two objects' candidates (rows b, columns a), computed on first use."""

    def __init__(self, maps: FitMaps, templates: list[ShapeTemplates], per: list[Candidates]) -> None:
        self.size = maps.weights.size
        self.bodies = []  # sparse candidate bodies: real cells and weights coverage x o
        for e in per:
            counts = maps.flat_template(templates[e.obj]).cell_counts[e.rotations]
            weights = (e.coverage * maps.weights[e.flat_cells]).astype(np.float64)
            self.bodies.append(CandidateBodies(np.ascontiguousarray(e.flat_cells), np.ascontiguousarray(weights), counts))
        self.cache: dict[tuple[int, int], np.ndarray] = {}

    def __call__(self, b: int, a: int) -> np.ndarray:
        got = self.cache.get((b, a))
        if got is None:
            got = self.cache[(b, a)] = pair_overlaps(self.bodies[b], self.bodies[a], self.size)
            self.cache[(a, b)] = got.T
        return got


def _smallest_stable(a: np.ndarray, k: int) -> np.ndarray:
    """``np.argsort(a, kind="stable")[:k]`` without sorting all of ``a``."""
    if a.size <= k:
        return np.argsort(a, kind="stable")
    v = np.partition(a, k - 1)[k - 1]
    idx = np.flatnonzero(a <= v)
    return idx[np.argsort(a[idx], kind="stable")][:k]


def _beam_search(per: list[Candidates], order: list[int], overlaps: _Overlaps, beam: int) -> tuple[float, np.ndarray]:
    """The best total change and its choice per level of ``order`` (a candidate index, or -1 for none).
    States are the choices of the objects placed so far; the ``beam`` cheapest are kept per level."""
    costs = np.zeros(1)
    choices = np.zeros((1, 0), dtype=np.int64)
    for level, a in enumerate(order):
        change = per[a].change
        n = len(change)
        add = np.concatenate([change, [0.0]])[None, :].repeat(len(costs), 0)
        for prev_level in range(level):
            pair = 2.0 * overlaps(order[prev_level], a)  # (n_b, n_a)
            pair = np.concatenate([pair, np.zeros((1, n))], 0)  # the last row and column: "none"
            pair = np.concatenate([pair, np.zeros((pair.shape[0], 1))], 1)
            add += pair[choices[:, prev_level]]
        total = costs[:, None] + add
        flat = total.ravel()
        keep = _smallest_stable(flat, beam)
        state, option = np.unravel_index(keep, total.shape)
        option = np.where(option == n, -1, option)
        costs = flat[keep]
        choices = np.concatenate([choices[state], option[:, None]], 1)
    return float(costs[0]), choices[0]


def _placed_fit(problem: JointProblem, per: list[Candidates], order: list[int], overlaps: _Overlaps,
                best: np.ndarray, level: int) -> Fit:
    """The fit of the object at ``level``, as chosen: its mismatch given the others as chosen, and its
    best other candidate's."""
    a = order[level]
    e = per[a]
    k = int(best[level])
    others = np.zeros(len(e.change))
    for other_level, b in enumerate(order):
        if other_level != level and best[other_level] >= 0:
            others += 2.0 * overlaps(a, b)[:, best[other_level]]
    total = e.change + others
    alternatives = np.delete(total, k)
    second = float(alternatives.min()) if len(alternatives) else float("inf")
    coverage_r = problem.templates[e.obj].coverage[int(e.rotations[k])]
    real = coverage_r > 0
    flat_cells, coverage = e.flat_cells[k][real], coverage_r[real]
    weights = problem.maps.weights[flat_cells]
    seen = float(np.sum(weights * coverage * coverage))
    visible = seen / max(float((coverage * coverage).sum()), 1e-9)
    mismatch = float(np.sum(weights * (problem.residual[flat_cells] - coverage) ** 2)) + float(others[k])
    return Fit(e.obj, int(e.cells[k, 0]), int(e.cells[k, 1]), int(e.rotations[k]), mismatch,
               mismatch + second - float(total[k]), visible, (0.0, 0.0), -1)
