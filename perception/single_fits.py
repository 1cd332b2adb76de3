"""Objects alone in their segment: every object fitted in every segment whose area fits its own,
then the cheapest one-to-one assignment of nearly exact fits (``matching.assign``)."""

from __future__ import annotations

import numpy as np

from .fit_context import FitContext
from .matching import Fit, area_candidates, assign

ALONE_AREA_SLACK_CELLS = 0.5  # a segment at least this close to an object's area (or bigger) may hold it alone


def fit_alone(ctx: FitContext) -> dict[int, Fit]:
    """Per object assigned a segment of its own, its fit there (``Fit.region``: the segment's label)."""
    cfg, scene, segmentation = ctx.config, ctx.scene, ctx.segmentation
    segments = list(segmentation.segments)
    labels = ctx.maps.padded(segmentation.labels, fill=-1)
    # each segment's sum f^2: a fit's cost part plus this is its mismatch over the segment
    squared = [float(np.sum(np.where(segmentation.labels == s.label, ctx.top_fraction, 0.0) ** 2)) for s in segments]
    costs = np.full((scene.num_objects, len(segments)), np.inf)
    fits: dict[tuple[int, int], Fit] = {}
    for i, candidates in enumerate(area_candidates(scene.areas, segments, cfg)):
        tpl = scene.templates[i]
        du, dv = scene.centre_offsets[i]
        for k in candidates:
            segment = segments[k]
            if not ctx.color_allows(i, segment):
                continue
            start = (int(round(segment.centroid[0] - du)), int(round(segment.centroid[1] - dv)))
            # one object alone in a segment has the segment's second moments: only the rotations that do
            alone = segment.area >= scene.areas[i] - ALONE_AREA_SLACK_CELLS
            rotations = tpl.rotations_like(segment.moments) if alone else None
            fit = ctx.maps.fit(tpl, i, start, ctx.maps.evidence, labels, segment.label, squared[k],
                               rot_pen=ctx.expectation.rotation_penalties[i], rots=rotations)
            fits[(i, k)] = fit
            costs[i, k] = fit.cost
            distance = ctx.expectation.distance_to_prior(i, *segment.centroid)
            if distance is not None:
                costs[i, k] += cfg.prior_weight * distance
    accept = cfg.accept_frac * scene.areas + cfg.accept_cells
    return {i: fits[(i, k)] for i, k in assign(costs, accept)}
