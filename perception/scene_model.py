"""What perception knows of the scenario before it sees a frame, and what it expects of this one.

``SceneModel``: per object its coverage templates, footprint table, area, body-centre offset and
the objects of identical shape; the walls as masks on the extended grid (the workspace grid plus
the height map's ``pad`` cells on every side). ``Expectation``: where a frame's objects are
expected (the prior, e.g. the plan's prediction, else the targets), used only to break ties.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from npmo.calibration.workspace import shape_centre_offset
from npmo.policies.colors import object_colors
from npmo.policies.footprint import ROTATION_BINS, FootprintTable
from npmo.policies.problem import Pose, Problem

from .color_classes import ColorClasses
from .config import PerceptionConfig
from .segmentation import wall_mask
from .templates import ShapeTemplates, normalised_shape, shape_templates

TEMPLATE_SAMPLES_PER_CELL = 8  # coverage templates sample each cell 8 x 8 times
MAP_MARGIN_CELLS = 3  # the matching maps reach this many cells beyond the largest template's reach


@dataclass(frozen=True)
class SceneModel:
    problem: Problem
    pad: int  # extended-grid cell (i + pad, j + pad) is grid cell (i, j)
    templates: list[ShapeTemplates]
    footprints: list[FootprintTable]
    areas: np.ndarray  # (n,) float64 cells of each body
    centre_offsets: list[tuple[float, float]]  # per object: its body centre relative to its pose cell (cells)
    twins: list[tuple[int, ...]]  # per object: the other objects of identical shape
    walls: np.ndarray  # (E, E) bool: the scenario's wall cells
    near_walls: np.ndarray  # (E, E) bool: cells beside a wall
    walls_grid: np.ndarray  # (M, M) bool: the wall cells on the workspace grid
    margin: int  # the matching maps' padding (cells)
    colors: ColorClasses  # the objects' colours as classes the camera tells apart

    def twins_seen(self, with_color: bool) -> list[tuple[int, ...]]:
        """Per object the others a frame cannot tell it from: of identical shape, and (when the frame
        has colour) of the same colour class."""
        if not with_color:
            return self.twins
        return [tuple(j for j in t if self.colors.same_class(i, j)) for i, t in enumerate(self.twins)]

    @classmethod
    def build(cls, problem: Problem, config: PerceptionConfig) -> "SceneModel":
        import cv2

        templates = [shape_templates(tuple(s), TEMPLATE_SAMPLES_PER_CELL, config.edge_cells) for s in problem.shapes]
        pad = config.height.pad
        walls = wall_mask(problem.walls, problem.grid_size, pad)
        grown = cv2.dilate(walls.astype(np.uint8), np.ones((3, 3), np.uint8)).astype(bool)
        walls_grid = np.zeros((problem.grid_size, problem.grid_size), dtype=bool)
        for x, y in problem.walls:
            walls_grid[x, y] = True
        same_shape: dict[frozenset, list[int]] = {}
        for i, s in enumerate(problem.shapes):
            same_shape.setdefault(normalised_shape(s), []).append(i)
        twins = [tuple(j for j in same_shape[normalised_shape(s)] if j != i) for i, s in enumerate(problem.shapes)]
        return cls(problem, pad, templates, [FootprintTable.build(s) for s in problem.shapes],
                   np.array([t.area for t in templates], dtype=np.float64),
                   [shape_centre_offset(s) for s in problem.shapes], twins, walls, grown & ~walls, walls_grid,
                   max(t.reach for t in templates) + MAP_MARGIN_CELLS, ColorClasses.build(object_colors(problem.colors, problem.num_objects)))

    @property
    def num_objects(self) -> int:
        return self.problem.num_objects

    def footprint(self, i: int, pose: Pose) -> np.ndarray:
        """(K, 2) int64 grid cells of object i's footprint at ``pose``, sorted as ``footprint_cells``."""
        table = self.footprints[i]
        x, y, r = pose
        return table.offsets[r, : table.counts[r]] + (x, y)

    def body_cells(self, i: int, pose: tuple[int, int, int]) -> tuple[np.ndarray, np.ndarray]:
        """(extended-grid cells, covered fractions) of object i's body at extended-grid ``pose``."""
        offsets, coverage = self.templates[i].cells(pose[2])
        return offsets + (pose[0], pose[1]), coverage

    def expectation(self, prior: list[Pose | None] | None, rotation_weight: float, rotation_cap_bins: int) -> "Expectation":
        """What ``prior`` (per object a grid pose or None; None: no prior at all) says of this frame."""
        expected = [prior[i] if prior is not None and prior[i] is not None else None for i in range(self.num_objects)]
        rotations = [q[2] if q is not None else self.problem.target[i][2] for i, q in enumerate(expected)]
        penalties = [self._rotation_penalty(i, r, rotation_weight, rotation_cap_bins) for i, r in enumerate(rotations)]
        centres = [None if q is None else (q[0] + self.pad + du, q[1] + self.pad + dv)
                   for q, (du, dv) in zip(expected, self.centre_offsets)]
        return Expectation(rotations, penalties, centres)

    def _rotation_penalty(self, i: int, expected: int, weight: float, cap_bins: int) -> np.ndarray:
        """Per rotation bin, ``weight`` times its distance in bins from ``expected`` (symmetric bins
        counted as the same; at most ``cap_bins``: it decides between neighbouring bins, never against
        a clearly seen turn)."""
        step = self.templates[i].step
        d = (np.arange(ROTATION_BINS) - expected) % step
        return weight * np.minimum(np.minimum(d, step - d), cap_bins).astype(np.float64)


@dataclass(frozen=True)
class Expectation:
    """Per object: the rotation bin expected (the prior's, else the target's), the cost of each bin
    away from it, and where the prior puts its body centre (extended-grid cells; None: no prior)."""

    rotations: list[int]
    rotation_penalties: list[np.ndarray]
    prior_centres: list[tuple[float, float] | None]

    def distance_to_prior(self, i: int, x: float, y: float) -> float | None:
        """Cells from ``(x, y)`` to where the prior puts object i's centre (None without a prior)."""
        centre = self.prior_centres[i]
        return None if centre is None else math.hypot(x - centre[0], y - centre[1])
