"""The lower bound on the moves of any plan: objects off target + a minimum feedback vertex set.

Dependency graph: an edge i -> j when object i's current footprint overlaps object j's target
footprint (j cannot go home before i moves). An object moved once goes straight home, so in every
cycle some object must move twice; hence LB = objects off target + min feedback vertex set.
The FVS is exact: reductions (sources, sinks, self-loops), strongly connected components, and
branching on a vertex (delete it, or bypass it), memoised. Small graphs (N <= 25) solve instantly.
Past ``EXACT_BRANCHES`` branchings (dense scenes of far more objects: 125 took hours) the FVS term is
a packing of vertex-disjoint cycles instead: every such cycle needs a vertex of its own in any FVS,
so the sum stays a true lower bound, only a weaker one.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np

from .footprint import footprint_cells

Graph = frozenset[tuple[int, int]]


def dependency_edges(shapes, poses, targets) -> list[tuple[int, int]]:
    """Edges i -> j (i != j, both off target) where i's current footprint overlaps j's target."""
    n = len(shapes)
    off = [tuple(poses[i]) != tuple(targets[i]) for i in range(n)]
    target_owner: dict[tuple[int, int], int] = {}
    for j in range(n):
        if off[j]:
            for cell in footprint_cells(shapes[j], *targets[j]):
                target_owner[cell] = j
    edges: set[tuple[int, int]] = set()
    for i in range(n):
        if not off[i]:
            continue
        for cell in footprint_cells(shapes[i], *poses[i]):
            owner = target_owner.get(cell)
            if owner is not None and owner != i:
                edges.add((i, owner))
    return sorted(edges)


def _sccs(nodes: set[int], edges: Graph) -> list[set[int]]:
    succ: dict[int, list[int]] = {v: [] for v in nodes}
    for a, b in edges:
        succ[a].append(b)
    index: dict[int, int] = {}
    low: dict[int, int] = {}
    on_stack: set[int] = set()
    stack: list[int] = []
    out: list[set[int]] = []
    counter = [0]

    def visit(v: int) -> None:  # recursion depth <= number of objects
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on_stack.add(v)
        for w in succ[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = set()
            while True:
                w = stack.pop()
                on_stack.discard(w)
                comp.add(w)
                if w == v:
                    break
            out.append(comp)

    for v in sorted(nodes):
        if v not in index:
            visit(v)
    return out


EXACT_BRANCHES = 2_000  # branchings of one exact search; generated scenes of 20-25 objects need at most 3


class _OverBudget(Exception):
    pass


_branches = [0]  # branchings of the search in progress (lru_cache keeps only finished results)


@lru_cache(maxsize=4096)
def _min_fvs(graph: Graph) -> int:
    edges: set[tuple[int, int]] = set(graph)
    forced = 0
    while True:  # reductions to a fixed point
        loops = {a for a, b in edges if a == b}
        if loops:
            forced += len(loops)
            edges = {(a, b) for a, b in edges if a not in loops and b not in loops}
        nodes = {a for a, _ in edges} & {b for _, b in edges}  # drop sources and sinks
        kept = {(a, b) for a, b in edges if a in nodes and b in nodes}
        if kept == edges and not loops:
            break
        edges = kept
    if not edges:
        return forced
    nodes = {a for a, _ in edges} | {b for _, b in edges}
    comps = [c for c in _sccs(nodes, frozenset(edges)) if len(c) > 1]
    if len(comps) > 1 or (comps and comps[0] != nodes):
        return forced + sum(
            _min_fvs(frozenset((a, b) for a, b in edges if a in c and b in c)) for c in comps
        )
    # One strongly connected component: branch on the vertex of largest degree.
    _branches[0] += 1
    if _branches[0] > EXACT_BRANCHES:
        raise _OverBudget
    degree: dict[int, int] = {}
    for a, b in edges:
        degree[a] = degree.get(a, 0) + 1
        degree[b] = degree.get(b, 0) + 1
    v = max(sorted(degree), key=lambda k: degree[k])
    without_v = frozenset((a, b) for a, b in edges if a != v and b != v)
    preds = [a for a, b in edges if b == v]
    succs = [b for a, b in edges if a == v]
    bypass = frozenset(without_v | {(p, s) for p in preds for s in succs})
    return forced + min(1 + _min_fvs(without_v), _min_fvs(bypass))


def _shortest_cycle(succ: dict[int, set[int]]) -> list[int] | None:
    """The vertices of a shortest directed cycle (breadth first from every vertex), None if acyclic."""
    best: list[int] | None = None
    for start in sorted(succ):
        parent = {start: start}
        frontier, depth = [start], 1
        while frontier and (best is None or depth < len(best)):
            nxt: list[int] = []
            for v in frontier:
                if start in succ[v]:  # the cycle start -> ... -> v -> start, of length ``depth``
                    best = [v]
                    while best[-1] != start:
                        best.append(parent[best[-1]])
                    break
                for w in sorted(succ[v]):
                    if w not in parent:
                        parent[w] = v
                        nxt.append(w)
            else:
                frontier, depth = nxt, depth + 1
                continue
            break
    return best


def disjoint_cycles(edges) -> int:
    """How many vertex-disjoint cycles a greedy packing (shortest cycle first) finds: a lower bound
    on the minimum feedback vertex set."""
    succ: dict[int, set[int]] = {}
    for a, b in edges:
        succ.setdefault(a, set()).add(b)
        succ.setdefault(b, set())
    count = 0
    while (cycle := _shortest_cycle(succ)) is not None:
        count += 1
        gone = set(cycle)
        succ = {v: {w for w in ws if w not in gone} for v, ws in succ.items() if v not in gone}
    return count


def min_feedback_vertex_set_size(edges) -> int:
    """Size of a minimum set of vertices whose removal leaves the directed graph acyclic; past the
    exact search's budget, a disjoint-cycle packing's size (still at most the minimum)."""
    _branches[0] = 0
    try:
        return _min_fvs(frozenset(edges))
    except _OverBudget:
        return disjoint_cycles(edges)


def lower_bound(shapes, poses, targets) -> int:
    """Objects off target plus the minimum FVS of their dependency graph."""
    poses = np.asarray(poses).reshape(-1, 3).tolist()
    targets = np.asarray(targets).reshape(-1, 3).tolist()
    off = sum(1 for p, t in zip(poses, targets) if p != t)
    return off + min_feedback_vertex_set_size(dependency_edges(shapes, poses, targets))
