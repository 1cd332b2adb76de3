"""The grid as an RGB image: objects in their colours, their targets as pale outlines of the same
colour, walls dark, free cells the table's light grey. The image of the Gymnasium env's
``rgb_array`` render mode, one cell ``scale`` x ``scale`` pixels, row x of the grid on image row x
(as :func:`npmo.policies.text_view.grid_text` prints it)."""

from __future__ import annotations

import numpy as np

from .grid_world import OBJECT_BASE, WALL, GridState, GridWorld
from .text_view import free_target_cells

FREE_RGB = (232, 232, 228)  # the table
WALL_RGB = (60, 60, 66)
TARGET_MIX = 0.35  # a target cell: this much of its object's colour over the table


def layout_image(world: GridWorld, state: GridState, scale: int = 8, show_targets: bool = True) -> np.ndarray:
    """``(M * scale, M * scale, 3)`` uint8: the layout of ``state``."""
    grid = state.grid
    colours = np.array(world.problem.colors, dtype=np.float64).reshape(-1, 3)
    cells = np.empty(grid.shape + (3,), dtype=np.float64)
    cells[...] = FREE_RGB
    cells[grid == WALL] = WALL_RGB
    if show_targets:
        for i, xs, ys in free_target_cells(world, state):
            cells[xs, ys] = (1 - TARGET_MIX) * np.array(FREE_RGB) + TARGET_MIX * colours[i]
    objects = grid >= OBJECT_BASE
    cells[objects] = colours[grid[objects] - OBJECT_BASE]
    image = np.repeat(np.repeat(cells.round().astype(np.uint8), scale, axis=0), scale, axis=1)
    if scale >= 4:  # a one-pixel grid line, so that touching objects of one colour stay apart
        image[::scale, :, :] = (image[::scale, :, :] * 0.8).astype(np.uint8)
        image[:, ::scale, :] = (image[:, ::scale, :] * 0.8).astype(np.uint8)
    return image
