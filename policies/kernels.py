"""Compiled kernels of the grid world: collision checks, slides and A* over plain arrays.

Grid cells hold 0 (free), 1 (wall) or i + 2 (object i). A pose is free for the object whose cell
value is ``self_val`` when each footprint cell is inside the grid and holds 0 or ``self_val`` (the
object does not collide with where it stands now). Moves from a free pose only need to check the
cells the footprint gains (see footprint.py), which is what makes these kernels fast.

A* runs over poses (x, y, r) with unit-cost moves and the consistent heuristic
``|dx| + |dy| + circular |dr|``. Every move changes f = g + h by 0 or 2, so the open list is two
stacks (this f, next f): a bucket queue with depth-first ties, no heap needed.
Pure-Python references for the tests live in ``tests/reference_search.py``.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from .footprint import MOVES, ROTATION_BINS

MOVE_DELTAS = np.array(MOVES, dtype=np.int64)


@njit(cache=True, inline="always")
def _cells_free(grid, offsets, count, x, y, self_val):
    m = grid.shape[0]
    for k in range(count):
        cx = x + offsets[k, 0]
        cy = y + offsets[k, 1]
        if cx < 0 or cy < 0 or cx >= m or cy >= m:
            return False
        v = grid[cx, cy]
        if v != 0 and v != self_val:
            return False
    return True


@njit(cache=True)
def pose_is_free(grid, offsets, counts, x, y, r, self_val):
    """True when the footprint at (x, y, r) is inside the grid and collides with nothing."""
    return _cells_free(grid, offsets[r], counts[r], x, y, self_val)


@njit(cache=True)
def write_footprint(grid, offsets, counts, x, y, r, value):
    """Write ``value`` into every footprint cell of the pose (all assumed inside the grid)."""
    for k in range(counts[r]):
        grid[x + offsets[r, k, 0], y + offsets[r, k, 1]] = value


@njit(cache=True)
def slide_distance(grid, gained, gained_counts, x, y, r, direction, self_val):
    """Cells a slide in ``direction`` (0 up, 1 down, 2 left, 3 right) travels from a free pose."""
    dx = MOVE_DELTAS[direction, 0]
    dy = MOVE_DELTAS[direction, 1]
    offs = gained[r, direction]
    n = gained_counts[r, direction]
    steps = 0
    while _cells_free(grid, offs, n, x, y, self_val):
        x += dx
        y += dy
        steps += 1
    return steps


@njit(cache=True)
def can_slide(grid, gained, gained_counts, x, y, r, direction, self_val):
    """True when a slide would travel at least one cell (the slide primitive is legal)."""
    return _cells_free(grid, gained[r, direction], gained_counts[r, direction], x, y, self_val)


@njit(cache=True, inline="always")
def _heuristic(x, y, r, gx, gy, gr):
    dr = abs(r - gr)
    if dr > ROTATION_BINS - dr:
        dr = ROTATION_BINS - dr
    return abs(x - gx) + abs(y - gy) + dr


@njit(cache=True)
def astar(grid, offsets, counts, gained, gained_counts, start, goal, self_val, margin,
          g_cost, seen_stamp, closed_stamp, parent, stack_now, stack_next, stamp):
    """Shortest collision-free pose path from ``start`` to ``goal``; returns an (L + 1, 3) array.

    Returns an empty (0, 3) array when the goal is not reachable (or start equals goal, which the
    caller handles). Workspace arrays are sized for (M + 2 margin)^2 * 24 nodes; ``stamp`` marks
    entries written by this call so they never need clearing.
    """
    m = grid.shape[0]
    width = m + 2 * margin
    sx, sy, sr = start[0], start[1], start[2]
    gx, gy, gr = goal[0], goal[1], goal[2]
    empty = np.zeros((0, 3), dtype=np.int64)
    if not _cells_free(grid, offsets[gr], counts[gr], gx, gy, self_val):
        return empty
    start_idx = ((sx + margin) * width + (sy + margin)) * ROTATION_BINS + sr
    goal_idx = ((gx + margin) * width + (gy + margin)) * ROTATION_BINS + gr
    g_cost[start_idx] = 0
    seen_stamp[start_idx] = stamp
    parent[start_idx] = -1
    n_now = 0
    n_next = 0
    stack_now[n_now] = start_idx
    n_now += 1
    f_now = _heuristic(sx, sy, sr, gx, gy, gr)
    found = False
    while True:
        if n_now == 0:
            if n_next == 0:
                break
            stack_now, stack_next = stack_next, stack_now
            n_now, n_next = n_next, 0
            f_now += 2
        n_now -= 1
        idx = stack_now[n_now]
        if closed_stamp[idx] == stamp:
            continue
        closed_stamp[idx] = stamp
        if idx == goal_idx:
            found = True
            break
        r = idx % ROTATION_BINS
        cell = idx // ROTATION_BINS
        x = cell // width - margin
        y = cell % width - margin
        g_next = g_cost[idx] + 1
        for mv in range(6):
            nx = x + MOVE_DELTAS[mv, 0]
            ny = y + MOVE_DELTAS[mv, 1]
            nr = (r + MOVE_DELTAS[mv, 2]) % ROTATION_BINS
            if nx < -margin or ny < -margin or nx >= m + margin or ny >= m + margin:
                continue
            nidx = ((nx + margin) * width + (ny + margin)) * ROTATION_BINS + nr
            if closed_stamp[nidx] == stamp:
                continue
            if seen_stamp[nidx] == stamp and g_cost[nidx] <= g_next:
                continue
            if not _cells_free(grid, gained[r, mv], gained_counts[r, mv], x, y, self_val):
                continue
            seen_stamp[nidx] = stamp
            g_cost[nidx] = g_next
            parent[nidx] = idx
            if g_next + _heuristic(nx, ny, nr, gx, gy, gr) == f_now:
                stack_now[n_now] = nidx
                n_now += 1
            else:
                stack_next[n_next] = nidx
                n_next += 1
    if not found:
        return empty
    length = g_cost[goal_idx]
    path = np.empty((length + 1, 3), dtype=np.int64)
    idx = goal_idx
    for k in range(length, -1, -1):
        r = idx % ROTATION_BINS
        cell = idx // ROTATION_BINS
        path[k, 0] = cell // width - margin
        path[k, 1] = cell % width - margin
        path[k, 2] = r
        idx = parent[idx]
    return path


class AStarWorkspace:
    """Reusable scratch arrays for :func:`astar` on one grid size and margin (not thread-safe)."""

    def __init__(self, grid_size: int, margin: int):
        self.margin = margin
        nodes = (grid_size + 2 * margin) ** 2 * ROTATION_BINS
        self.g_cost = np.zeros(nodes, dtype=np.int32)
        self.seen_stamp = np.zeros(nodes, dtype=np.int32)
        self.closed_stamp = np.zeros(nodes, dtype=np.int32)
        self.parent = np.zeros(nodes, dtype=np.int64)
        # Each node enters the open stacks at most twice (first seen at f + 2, improved to f).
        self.stack_now = np.zeros(2 * nodes, dtype=np.int64)
        self.stack_next = np.zeros(2 * nodes, dtype=np.int64)
        self.stamp = 0

    def search(self, grid, offsets, counts, gained, gained_counts, start, goal, self_val) -> np.ndarray:
        self.stamp += 1
        if self.stamp >= 2**31 - 1:
            self.seen_stamp[:] = 0
            self.closed_stamp[:] = 0
            self.stamp = 1
        return astar(grid, offsets, counts, gained, gained_counts, start, goal, self_val, self.margin,
                     self.g_cost, self.seen_stamp, self.closed_stamp, self.parent,
                     self.stack_now, self.stack_next, self.stamp)
