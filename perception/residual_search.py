"""Objects still missing, looked for in what the placed fits leave unexplained: per round, every
missing object in every residual region that may hold it; the best-explaining fit is placed, the
residual updated, until no missing object explains enough of a region."""

from __future__ import annotations

import numpy as np

from .fit_context import FitContext
from .matching import Fit, residual_regions
from .segmentation import Segment


def find_in_residual(ctx: FitContext, fits: dict[int, Fit], unassigned: list[int],
                     residual: np.ndarray) -> tuple[np.ndarray, list[Segment]]:
    """Place what the residual explains (into ``fits``, out of ``unassigned`` and ``residual``, in place);
    returns the residual's regions (label map, regions) left at the end."""
    region_labels, regions = residual_regions(residual, ctx.config)
    while unassigned and regions:
        fit = _best_residual_fit(ctx, unassigned, residual, region_labels, regions)
        if fit is None:
            break
        # its mismatch against the whole observation, for confidence and residuals (the next pose's
        # cost on the same footing: it was as much worse in the region)
        mismatch = _mismatch(ctx, fit, residual)
        fit.cost, fit.second = mismatch, mismatch + (fit.second - fit.cost)
        fits[fit.obj] = fit
        unassigned.remove(fit.obj)
        ctx.subtract(residual, fit)
        region_labels, regions = residual_regions(residual, ctx.config)
    return region_labels, regions


def _best_residual_fit(ctx: FitContext, unassigned: list[int], residual: np.ndarray, region_labels: np.ndarray,
                       regions: list[Segment]) -> Fit | None:
    """The fit of a missing object in a region that explains the most (less the prior's tie-break), if
    any explains ``containment`` of its seen model with ``min_visible`` of it seen."""
    cfg, maps = ctx.config, ctx.maps
    labels = maps.padded(region_labels, fill=-1)
    evidence = maps.padded(np.where(ctx.observed, residual, 0.0).astype(np.float32))
    region_cells = _region_cells(region_labels, regions)
    best: tuple[float, Fit] | None = None
    for region in regions:
        if region.area < cfg.residual_min_cell:
            continue
        for i in unassigned:
            if not ctx.may_hold(i, region, partly_hidden=True) or not ctx.color_allows_cells(i, region_labels, region.label):
                continue
            tpl = ctx.scene.templates[i]
            du, dv = ctx.scene.centre_offsets[i]
            cells = np.unique(np.floor(region_cells[region.label] + 0.5 - (du, dv)).astype(np.int64), axis=0)
            fit = maps.fit(tpl, i, (0, 0), evidence, labels, region.label, 0.0, cells=cells,
                           rot_pen=ctx.expectation.rotation_penalties[i])
            # sum (2 c f - c^2) o over the region; the rotation penalty (the prior's tie-break between
            # bins) is not evidence: with it, a thin bar turned 4 bins (0.5 of its ~7 cells) fell short
            gain = -(fit.cost - float(ctx.expectation.rotation_penalties[i][fit.r]))
            seen = fit.visible * float((tpl.coverage[fit.r] ** 2).sum())
            matched = (ctx.color_known_in_cells(i, region_labels, region.label)
                       and abs(region.area - ctx.scene.areas[i]) <= cfg.area_tol_frac * ctx.scene.areas[i] + cfg.area_tol_cells)
            containment = cfg.containment_matched if matched else cfg.containment
            if seen <= 0 or gain < containment * seen or fit.visible < cfg.min_visible:
                continue
            fit.region = -1
            distance = ctx.expectation.distance_to_prior(i, fit.x, fit.y)
            score = gain - (cfg.prior_weight * distance if distance is not None else 0.0)
            if best is None or score > best[0]:
                best = (score, fit)
    return None if best is None else best[1]


def _region_cells(region_labels: np.ndarray, regions: list[Segment]) -> dict[int, np.ndarray]:
    """Per region, the cells where a body centre may lie: its cells and their 8 neighbours (centres, cell units)."""
    import cv2

    out = {}
    for region in regions:
        x0, y0, x1, y1 = region.bbox
        crop = np.pad(region_labels[x0:x1 + 1, y0:y1 + 1] == region.label, 1).astype(np.uint8)
        grown = cv2.dilate(crop, np.ones((3, 3), np.uint8))
        xs, ys = np.nonzero(grown)
        out[region.label] = np.stack([xs + x0 - 1 + 0.5, ys + y0 - 1 + 0.5], axis=1)
    return out


def _mismatch(ctx: FitContext, fit: Fit, residual: np.ndarray) -> float:
    """Squared mismatch of a fit placed in a residual region, over the model's own cells."""
    tpl = ctx.scene.templates[fit.obj]
    cost, _idx, f, _c2o = ctx.maps.evaluate(tpl, np.array([fit.r]), np.array([[fit.x, fit.y]]), ctx.maps.padded(residual),
                                            None, 0)
    return float(cost[0, 0] + np.sum(f[0, 0] ** 2))
