"""Segments no single object explains hold several touching objects: per such segment, the object
sets whose areas add up to its own, each fitted jointly (``joint_fit``); then the disjoint choice of
sets (one or none per segment, no object in two) that explains the most."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .fit_context import UNOBSERVED_HIDES_SHARE, FitContext
from .joint_fit import JointProblem, joint_fit
from .matching import Fit, FitMaps, area_subsets
from .segmentation import Segment

DISJOINT_SEARCH_NODES = 4000  # the choice of disjoint sets stops after this many search nodes (best found kept)
UNEXPLAINED_MIN = 0.5  # a residual cell is a candidate pose cell while this much of it is unexplained


@dataclass(frozen=True)
class JointOption:
    """One set of objects fitted jointly in one segment."""

    total: float  # change of the segment's squared mismatch
    objects: frozenset[int]
    fits: list[Fit]


def place_touching(ctx: FitContext, unassigned: list[int], used_segments: set[int]) -> list[Fit]:
    """The fits of touching objects (of ``unassigned``) in the segments not in ``used_segments``."""
    options = []
    for segment in sorted((s for s in ctx.segmentation.segments if s.label not in used_segments), key=lambda s: -s.area):
        objects = [i for i in unassigned if ctx.may_hold(i, segment, partly_hidden=False) and ctx.color_allows(i, segment)]
        if objects:
            fitted = _segment_options(ctx, segment, objects)
            if fitted:
                options.append(sorted(fitted, key=lambda o: o.total))
    return choose_disjoint(options)


def _segment_options(ctx: FitContext, segment: Segment, objects: list[int]) -> list[JointOption]:
    """The object sets of ``objects`` whose areas add up to ``segment``'s, each fitted jointly there."""
    cfg, scene = ctx.config, ctx.scene
    inside = (ctx.segmentation.labels == segment.label) & ctx.observed
    residual = ctx.maps.padded(np.where(inside, ctx.top_fraction, 0.0).astype(np.float32))
    slack = UNOBSERVED_HIDES_SHARE * ctx.unobserved_near(segment)
    subsets = area_subsets(scene.areas, objects, segment.area, cfg.subset_frac * segment.area + cfg.subset_cells, slack,
                           cfg.subsets_tried) or [objects]
    problem = JointProblem(ctx.maps, scene.templates, residual, _unexplained_cells(ctx.maps, segment.bbox, residual),
                           ctx.expectation.prior_centres, scene.centre_offsets, cfg, ctx.expectation.rotation_penalties)
    options = []
    for subset in subsets:
        joint = joint_fit(problem, subset)
        for fit in joint.fits:
            fit.region = segment.label
        if joint.fits:
            options.append(JointOption(joint.total, frozenset(fit.obj for fit in joint.fits), joint.fits))
    return options


def _unexplained_cells(maps: FitMaps, bbox: tuple[int, int, int, int], residual: np.ndarray) -> np.ndarray:
    """Candidate pose cells of ``residual`` (flat, padded) within ``bbox`` (extended grid): where it is
    still unexplained, and one cell around."""
    import cv2

    x0, y0, x1, y1 = bbox
    m, side = maps.margin, maps.side
    crop = residual.reshape(side, side)[x0 + m - 1:x1 + m + 2, y0 + m - 1:y1 + m + 2] > UNEXPLAINED_MIN
    grown = cv2.dilate(crop.astype(np.uint8), np.ones((3, 3), np.uint8))
    xs, ys = np.nonzero(grown)
    return np.stack([xs + x0 - 1, ys + y0 - 1], axis=1).astype(np.int64)


def choose_disjoint(options: list[list[JointOption]], budget: int = DISJOINT_SEARCH_NODES) -> list[Fit]:
    """One option or none per segment, no object in two, the lowest summed mismatch change
    (branch and bound, options cheapest first; ``budget`` nodes, then the best found)."""
    best_rest = [0.0] * (len(options) + 1)  # the lowest change still possible from segment k on
    for k in range(len(options) - 1, -1, -1):
        best_rest[k] = best_rest[k + 1] + min(0.0, options[k][0].total)
    best: list = [0.0, []]
    nodes = 0

    def go(k: int, total: float, taken: frozenset, chosen: list[Fit]) -> None:
        nonlocal nodes
        nodes += 1
        if total + best_rest[k] >= best[0] - 1e-9 or nodes > budget:
            return
        if k == len(options):
            best[0], best[1] = total, list(chosen)
            return
        for option in options[k]:
            if not (option.objects & taken):
                go(k + 1, total + option.total, taken | option.objects, chosen + option.fits)
        go(k + 1, total, taken, chosen)

    go(0, 0.0, frozenset(), [])
    return best[1]
