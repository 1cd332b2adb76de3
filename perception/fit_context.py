"""What the fitting stages share: the frame's evidence as padded maps, the scene, the expectation,
and the bookkeeping of what the fits placed so far leave unexplained (the residual)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .evidence import FrameEvidence
from .matching import Fit, FitMaps, MatchConfig
from .scene_model import Expectation, SceneModel
from .segmentation import Segment, Segmentation

UNOBSERVED_HIDES_SHARE = 0.5  # of the unobserved cells around a segment, this share may hide part of an object
UNOBSERVED_NEAR_CELLS = 3  # "around": within this many cells of its bounding box


@dataclass(frozen=True)
class FitContext:
    scene: SceneModel
    evidence: FrameEvidence
    segmentation: Segmentation
    expectation: Expectation
    config: MatchConfig
    maps: FitMaps  # the evidence padded by scene.margin and flattened, for the kernels

    @classmethod
    def build(cls, scene: SceneModel, evidence: FrameEvidence, segmentation: Segmentation, expectation: Expectation,
              config: MatchConfig) -> "FitContext":
        height_map = evidence.height_map
        maps = FitMaps(height_map.top_fraction, height_map.observed, scene.walls, scene.margin, config.unobserved_weight,
                       evidence.free, evidence.hidden, config.hidden_weight)
        return cls(scene, evidence, segmentation, expectation, config, maps)

    @property
    def top_fraction(self) -> np.ndarray:
        return self.evidence.height_map.top_fraction

    @property
    def observed(self) -> np.ndarray:
        return self.evidence.height_map.observed

    def may_hold(self, i: int, region: Segment, partly_hidden: bool) -> bool:
        """Is ``region`` big enough for object i: within the area tolerance, and (``partly_hidden``) what
        may hide around it?"""
        cfg = self.config
        limit = (1 + cfg.area_tol_frac) * region.area + cfg.area_tol_cells
        if partly_hidden:
            limit = limit + UNOBSERVED_HIDES_SHARE * self.unobserved_near(region)
        return bool(self.scene.areas[i] <= limit)

    def color_allows(self, i: int, region: Segment) -> bool:
        """May object i be in ``region`` by its colour (unknown colour: yes)?"""
        return region.color_class < 0 or self.scene.colors.object_class[i] == region.color_class

    def color_allows_cells(self, i: int, labels: np.ndarray, label: int) -> bool:
        """May object i be in the region ``labels == label`` by its colour: its top cells' most common
        known class is the object's (or none is known)?"""
        known = self._region_class(labels, label)
        return known is None or known == self.scene.colors.object_class[i]

    def color_known_in_cells(self, i: int, labels: np.ndarray, label: int) -> bool:
        """Do the region ``labels == label``'s top cells have known colour classes, most of them object
        i's (a positive match, unlike ``color_allows_cells``, which an unknown colour passes)?"""
        return self._region_class(labels, label) == self.scene.colors.object_class[i]

    def _region_class(self, labels: np.ndarray, label: int) -> int | None:
        """The most common known colour class of the region's top cells (None: none known, or no colour)."""
        classes = self.segmentation.cell_classes
        if classes is None:
            return None
        known = classes[(labels == label) & (classes >= 0)]
        return int(np.bincount(known).argmax()) if known.size else None

    def unobserved_near(self, region: Segment) -> float:
        """Unobserved cells (walls aside) within ``UNOBSERVED_NEAR_CELLS`` of ``region``'s bounding box."""
        x0, y0, x1, y1 = region.bbox
        size, near = self.evidence.height_map.size, UNOBSERVED_NEAR_CELLS
        window = (slice(max(0, x0 - near), min(size, x1 + near + 1)), slice(max(0, y0 - near), min(size, y1 + near + 1)))
        return float(np.sum(~self.observed[window] & ~self.scene.walls[window]))

    def subtract(self, residual: np.ndarray, fit: Fit) -> None:
        """Take ``fit``'s coverage out of ``residual`` (extended grid, in place; not below 0)."""
        cells, coverage = self.scene.body_cells(fit.obj, (fit.x, fit.y, fit.r))
        size = residual.shape[0]
        ok = (cells[:, 0] >= 0) & (cells[:, 0] < size) & (cells[:, 1] >= 0) & (cells[:, 1] < size)
        inside = cells[ok]
        residual[inside[:, 0], inside[:, 1]] = np.maximum(residual[inside[:, 0], inside[:, 1]] - coverage[ok], 0.0)
