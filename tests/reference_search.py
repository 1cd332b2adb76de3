"""Plain-Python references for the grid world's kernels, written from the spec independently.

Slow on purpose: these are what the compiled kernels are checked against in the tests.
"""

from __future__ import annotations

from collections import deque

from npmo.policies.footprint import ROTATION_BINS, footprint_cells


def occupied_cells(grid_size, walls, shapes, poses, skip):
    """Cells blocked for object ``skip``: walls and every other object's footprint."""
    blocked = set(map(tuple, walls))
    for i, (shape, pose) in enumerate(zip(shapes, poses)):
        if i != skip:
            blocked.update(footprint_cells(shape, *pose))
    return blocked


def pose_free(grid_size, blocked, shape, pose):
    return all(0 <= x < grid_size and 0 <= y < grid_size and (x, y) not in blocked
               for x, y in footprint_cells(shape, *pose))


def bfs_path_length(grid_size, blocked, shape, start, goal, limit_nodes=2_000_000):
    """Length of a shortest pose path by breadth-first search, or None when there is none."""
    start, goal = tuple(start), tuple(goal)
    if start == goal:
        return 0
    if not pose_free(grid_size, blocked, shape, goal):
        return None
    dist = {start: 0}
    queue = deque([start])
    while queue:
        pose = queue.popleft()
        x, y, r = pose
        for nxt in ((x - 1, y, r), (x + 1, y, r), (x, y - 1, r), (x, y + 1, r),
                    (x, y, (r + 1) % ROTATION_BINS), (x, y, (r - 1) % ROTATION_BINS)):
            if nxt in dist or not pose_free(grid_size, blocked, shape, nxt):
                continue
            dist[nxt] = dist[pose] + 1
            if nxt == goal:
                return dist[nxt]
            if len(dist) > limit_nodes:
                raise RuntimeError("BFS budget exceeded")
            queue.append(nxt)
    return None


def slide_length(grid_size, blocked, shape, pose, direction):
    dx, dy = ((-1, 0), (1, 0), (0, -1), (0, 1))[direction]
    x, y, r = pose
    k = 0
    while pose_free(grid_size, blocked, shape, (x + dx * (k + 1), y + dy * (k + 1), r)):
        k += 1
    return k
