"""Footprints of object shapes at a pose, and the per-shape offset tables the kernels use.

The rule (grid-world.md): centre the shape's local cells on the middle of their bounding box,
rotate by ``2*pi*r/24`` and floor with a 1e-6 tolerance, all in float64. Because the pose's cell
``(x, y)`` is an integer, ``floor(x + u' + 1e-6) == x + floor(u' + 1e-6)``: a footprint is the
pose's cell plus offsets that depend on the shape and the rotation bin only. So every shape gets
a table of 24 offset lists, computed once, plus the *move differences*: the cells a footprint
gains when it moves one step (four translations, +-1 rotation bin). A collision check of a move
from a free pose then reads only those gained cells.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

ROTATION_BINS = 24
# The six unit moves of the pose graph: (dx, dy, dr). The first four are also the slide directions
# of the primitives up, down, left, right.
MOVES: tuple[tuple[int, int, int], ...] = (
    (-1, 0, 0),
    (1, 0, 0),
    (0, -1, 0),
    (0, 1, 0),
    (0, 0, 1),
    (0, 0, -1),
)

Cell = tuple[int, int]


def footprint_offsets_reference(shape: list[Cell] | tuple[Cell, ...], r: int) -> list[Cell]:
    """Sorted footprint offsets of ``shape`` at rotation bin ``r``, literally as the spec says.

    Plain Python on purpose: this is the reference the tables and the tests are checked against.
    """
    if not shape:
        return []
    a_values = [a for a, _ in shape]
    b_values = [b for _, b in shape]
    ca = (min(a_values) + max(a_values)) / 2.0
    cb = (min(b_values) + max(b_values)) / 2.0
    t = 2.0 * math.pi * r / ROTATION_BINS
    cos_t, sin_t = math.cos(t), math.sin(t)
    cells = set()
    for a, b in shape:
        u, v = a - ca, b - cb
        u_rot = cos_t * u - sin_t * v
        v_rot = sin_t * u + cos_t * v
        cells.add((math.floor(u_rot + 1e-6), math.floor(v_rot + 1e-6)))
    return sorted(cells)


def footprint_cells(shape, x: int, y: int, r: int) -> list[Cell]:
    """Sorted grid cells covered by ``shape`` at pose ``(x, y, r)`` (may lie outside the grid)."""
    return [(x + a, y + b) for a, b in footprint_offsets_reference(shape, r)]


@dataclass(frozen=True)
class FootprintTable:
    """Offsets of one shape for every rotation bin and the cells gained by every unit move.

    ``offsets[r, :counts[r]]`` are the footprint offsets at bin r; ``gained[r, m, :gained_counts[r, m]]``
    are the offsets, relative to the *old* pose's cell, that the footprint covers after move m
    (``MOVES[m]``) from bin r and did not cover before. ``reach`` bounds every offset's magnitude.
    """

    offsets: np.ndarray  # (24, K, 2) int64
    counts: np.ndarray  # (24,) int64
    gained: np.ndarray  # (24, 6, D, 2) int64
    gained_counts: np.ndarray  # (24, 6) int64
    reach: int

    @classmethod
    def build(cls, shape) -> "FootprintTable":
        return cls.from_offsets([footprint_offsets_reference(shape, r) for r in range(ROTATION_BINS)])

    @classmethod
    def from_offsets(cls, per_bin: list[list[Cell]]) -> "FootprintTable":
        max_k = max(1, max(len(o) for o in per_bin))
        offsets = np.zeros((ROTATION_BINS, max_k, 2), dtype=np.int64)
        counts = np.zeros(ROTATION_BINS, dtype=np.int64)
        for r, cells in enumerate(per_bin):
            counts[r] = len(cells)
            if cells:
                offsets[r, : len(cells)] = cells
        gained_lists: list[list[list[Cell]]] = []
        for r in range(ROTATION_BINS):
            old = set(per_bin[r])
            row = []
            for dx, dy, dr in MOVES:
                new = {(a + dx, b + dy) for a, b in per_bin[(r + dr) % ROTATION_BINS]}
                row.append(sorted(new - old))
            gained_lists.append(row)
        max_d = max(1, max(len(c) for row in gained_lists for c in row))
        gained = np.zeros((ROTATION_BINS, len(MOVES), max_d, 2), dtype=np.int64)
        gained_counts = np.zeros((ROTATION_BINS, len(MOVES)), dtype=np.int64)
        for r, row in enumerate(gained_lists):
            for m, cells in enumerate(row):
                gained_counts[r, m] = len(cells)
                if cells:
                    gained[r, m, : len(cells)] = cells
        reach = int(max((max(abs(a), abs(b)) for cells in per_bin for a, b in cells), default=0))
        return cls(offsets, counts, gained, gained_counts, reach)


def stack_tables(tables: list[FootprintTable]) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Stack per-object tables into padded arrays indexed by object first (for the kernels)."""
    n = len(tables)
    max_k = max(t.offsets.shape[1] for t in tables)
    max_d = max(t.gained.shape[2] for t in tables)
    offsets = np.zeros((n, ROTATION_BINS, max_k, 2), dtype=np.int64)
    counts = np.zeros((n, ROTATION_BINS), dtype=np.int64)
    gained = np.zeros((n, ROTATION_BINS, len(MOVES), max_d, 2), dtype=np.int64)
    gained_counts = np.zeros((n, ROTATION_BINS, len(MOVES)), dtype=np.int64)
    for i, t in enumerate(tables):
        offsets[i, :, : t.offsets.shape[1]] = t.offsets
        counts[i] = t.counts
        gained[i, :, :, : t.gained.shape[2]] = t.gained
        gained_counts[i] = t.gained_counts
    return offsets, counts, gained, gained_counts
