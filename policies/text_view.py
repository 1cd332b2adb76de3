"""A layout as readable text: '#' wall, 'A'.. objects, lower-case letters their free target cells."""

from __future__ import annotations

import numpy as np

from .grid_world import OBJECT_BASE, WALL, GridState, GridWorld

OBJECT_SYMBOLS = "ABCDEFGHIJKLMNOPQRSTUVWXY"
TARGET_SYMBOLS = OBJECT_SYMBOLS.lower()


def free_target_cells(world: GridWorld, state: GridState):
    """Per object not at its target: (object, xs, ys) of its target's cells that are free now (what
    a view draws as the target; the text grid's lower-case letters, the image's pale cells)."""
    grid = state.grid
    home = world.at_target(state)
    for i in range(world.n):
        if home[i]:
            continue
        x, y, r = (int(v) for v in world.targets[i])
        offs = world.offsets[i, r, : world.counts[i, r]]
        xs, ys = x + offs[:, 0], y + offs[:, 1]
        free = grid[xs, ys] == 0
        yield i, xs[free], ys[free]


def grid_text(world: GridWorld, state: GridState, show_targets: bool = True) -> str:
    """The grid, one text line per row x; object i is the i-th letter (``*`` past 25)."""
    grid = state.grid
    chars = np.full(grid.shape, ".", dtype="<U1")
    chars[grid == WALL] = "#"
    if show_targets:
        for i, xs, ys in free_target_cells(world, state):
            chars[xs, ys] = TARGET_SYMBOLS[i] if i < len(TARGET_SYMBOLS) else "+"
    for i in range(world.n):
        chars[grid == i + OBJECT_BASE] = OBJECT_SYMBOLS[i] if i < len(OBJECT_SYMBOLS) else "*"
    return "\n".join("".join(row) for row in chars) + "\n"


def side_by_side(left: str, right: str, titles: tuple[str, str] = ("before", "after"), gap: int = 4) -> str:
    """Two text grids next to each other, with titles."""
    a, b = left.rstrip("\n").split("\n"), right.rstrip("\n").split("\n")
    width = max(len(line) for line in a)
    rows = [titles[0].ljust(width + gap) + titles[1]]
    for i in range(max(len(a), len(b))):
        rows.append((a[i] if i < len(a) else "").ljust(width + gap) + (b[i] if i < len(b) else ""))
    return "\n".join(rows) + "\n"
