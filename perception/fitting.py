"""Segments to fitted poses, in three passes over what is still unexplained: objects alone in a
segment (``single_fits``), touching objects sharing one (``touching``), objects still missing in
what is left (``residual_search``). Whatever no object explains stays in the residual, for the
report's blobs."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .fit_context import FitContext
from .matching import Fit
from .residual_search import find_in_residual
from .segmentation import Segment
from .single_fits import fit_alone
from .touching import place_touching


@dataclass(frozen=True)
class FittedPoses:
    fits: dict[int, Fit]  # per object found, its pose (extended grid) and fit
    residual: np.ndarray  # (E, E) float32: top fraction no fit explains
    region_labels: np.ndarray  # (E, E) int32: the residual's connected regions (0: none)
    regions: list[Segment]


def fit_poses(ctx: FitContext) -> FittedPoses:
    fits = fit_alone(ctx)
    residual = np.where(ctx.segmentation.top_mask, ctx.top_fraction, 0.0).astype(np.float32)
    for fit in fits.values():
        ctx.subtract(residual, fit)
    unassigned = [i for i in range(ctx.scene.num_objects) if i not in fits]
    for fit in place_touching(ctx, unassigned, {fit.region for fit in fits.values()}):
        fits[fit.obj] = fit
        unassigned.remove(fit.obj)
        ctx.subtract(residual, fit)
    region_labels, regions = find_in_residual(ctx, fits, unassigned, residual)
    return FittedPoses(fits, residual, region_labels, regions)
