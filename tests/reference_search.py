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


# --- additions for the property tests (still plain Python, independent of the kernels) ----------

def footprint_offsets_spec(shape, r):
    """grid-world.md's footprint rule, re-derived with numpy float64 (a second, independent coding)."""
    import numpy as np

    if not shape:
        return []
    cells = np.asarray(shape, dtype=np.float64).reshape(-1, 2)
    ca = (cells[:, 0].min() + cells[:, 0].max()) / 2.0
    cb = (cells[:, 1].min() + cells[:, 1].max()) / 2.0
    t = 2.0 * np.pi * r / ROTATION_BINS
    u, v = cells[:, 0] - ca, cells[:, 1] - cb
    up = np.cos(t) * u - np.sin(t) * v
    vp = np.sin(t) * u + np.cos(t) * v
    fx = np.floor(up + 1e-6).astype(np.int64)
    fy = np.floor(vp + 1e-6).astype(np.int64)
    return sorted(set(zip(fx.tolist(), fy.tolist())))


class PoseSpace:
    """Pose-freeness for one shape on one blocked set, with the 24 footprints precomputed.

    Same rule as :func:`pose_free`, only faster (so BFS on small grids stays cheap).
    """

    def __init__(self, grid_size, blocked, shape):
        self.m = grid_size
        self.blocked = set(blocked)
        self.table = [footprint_offsets_spec(shape, r) for r in range(ROTATION_BINS)]
        self._memo = {}

    def free(self, pose):
        hit = self._memo.get(pose)
        if hit is None:
            x, y, r = pose
            m, blocked = self.m, self.blocked
            hit = all(0 <= x + a < m and 0 <= y + b < m and (x + a, y + b) not in blocked
                      for a, b in self.table[r])
            self._memo[pose] = hit
        return hit

    def bfs_length(self, start, goal):
        start, goal = tuple(start), tuple(goal)
        if start == goal:
            return 0
        if not self.free(goal):
            return None
        dist = {start: 0}
        queue = deque([start])
        while queue:
            pose = queue.popleft()
            x, y, r = pose
            d = dist[pose] + 1
            for nxt in ((x - 1, y, r), (x + 1, y, r), (x, y - 1, r), (x, y + 1, r),
                        (x, y, (r + 1) % ROTATION_BINS), (x, y, (r - 1) % ROTATION_BINS)):
                if nxt in dist or not self.free(nxt):
                    continue
                if nxt == goal:
                    return d
                dist[nxt] = d
                queue.append(nxt)
        return None

    def slide(self, pose, direction):
        dx, dy = ((-1, 0), (1, 0), (0, -1), (0, 1))[direction]
        x, y, r = pose
        k = 0
        while self.free((x + dx * (k + 1), y + dy * (k + 1), r)):
            k += 1
        return k


def is_acyclic(nodes, edges):
    """Kahn's algorithm on the subgraph induced by ``nodes``."""
    nodes = set(nodes)
    indeg = {v: 0 for v in nodes}
    succ = {v: [] for v in nodes}
    for a, b in edges:
        if a in nodes and b in nodes:
            succ[a].append(b)
            indeg[b] += 1
    ready = [v for v in nodes if indeg[v] == 0]
    seen = 0
    while ready:
        v = ready.pop()
        seen += 1
        for w in succ[v]:
            indeg[w] -= 1
            if indeg[w] == 0:
                ready.append(w)
    return seen == len(nodes)


def brute_force_min_fvs(edges):
    """Minimum feedback vertex set size by enumerating vertex subsets in increasing size."""
    from itertools import combinations

    nodes = sorted({a for a, _ in edges} | {b for _, b in edges})
    for k in range(len(nodes) + 1):
        for removed in combinations(nodes, k):
            if is_acyclic(set(nodes) - set(removed), edges):
                return k
    raise AssertionError("unreachable")


def reference_lower_bound(shapes, poses, targets):
    """LB of grid-world.md: objects off target + brute-force min FVS of the overlap graph."""
    n = len(shapes)
    off = [tuple(poses[i]) != tuple(targets[i]) for i in range(n)]
    cur = [set(footprint_cells(shapes[i], *poses[i])) for i in range(n)]
    tgt = [set(footprint_cells(shapes[j], *targets[j])) for j in range(n)]
    # Literally the spec's graph (no restriction to objects off target: in a layout without
    # overlaps an object at its target cannot take part in an edge anyway).
    edges = [(i, j) for i in range(n) for j in range(n) if i != j and cur[i] & tgt[j]]
    return sum(off) + brute_force_min_fvs(edges)
