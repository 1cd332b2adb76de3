"""Compiled kernels of the grid world: collision checks, slides and A* over plain arrays.

Grid cells hold 0 (free), 1 (wall) or i + 2 (object i). A pose is free for the object whose cell
value is ``self_val`` when each footprint cell is inside the grid and holds 0 or ``self_val`` (the
object does not collide with where it stands now). Moves from a free pose only need to check the
cells the footprint gains (see footprint.py), which is what makes these kernels fast.

A* runs over poses (x, y, r) with unit-cost moves and the consistent heuristic
``|dx| + |dy| + circular |dr|``. Every move changes f = g + h by 0 or 2, so the open list is two
stacks (this f, next f): a bucket queue with depth-first ties, no heap needed.
Pure-Python references for the tests live in ``tests/reference_search.py``.

The searches take their inputs as two tuples, :class:`ShapeTables` (an object's footprint
tables: what never changes in an episode) and :class:`SearchScratch` (the reusable per-pose work
arrays), then the state (grid, poses) and the question (start, goal, object); each kernel unpacks
them into named locals in the named tuples' field order. Python callers pass them as plain tuples
(``tuple(tables)``): numba's dispatcher types a plain tuple of arrays in C but a named tuple in
Python, several microseconds a call. The slide kernels, called most often, take the two arrays
they read.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit

from .footprint import MOVES, ROTATION_BINS

MOVE_DELTAS = np.array(MOVES, dtype=np.int64)


class ShapeTables(NamedTuple):
    """Footprint tables (see ``footprint.FootprintTable``): one object's, or every object's stacked
    with the object first (``footprint.stack_tables``)."""

    offsets: np.ndarray  # (24, K, 2): footprint offsets per rotation bin
    counts: np.ndarray  # (24,): offsets in use per bin
    gained: np.ndarray  # (24, 6, D, 2): cells a unit move gains, per bin and move
    gained_counts: np.ndarray  # (24, 6)


class SearchScratch(NamedTuple):
    """Work arrays of the searches over (M + 2 margin)^2 * 24 poses (:class:`AStarWorkspace`).

    An entry counts only where a stamp array holds the current search's stamp, so nothing is
    cleared between searches. A* uses them as named; the two-sided reachability searches use
    ``seen_stamp``/``closed_stamp`` as the forward/backward visited stamps, ``stack_now``/
    ``stack_next`` as their stacks and ``parent``/``parent_back`` as their parents (the projected
    flood keeps its fitting rotation bins in ``parent``).
    """

    margin: int  # poses may stand this far off the grid (a footprint's reach)
    g_cost: np.ndarray  # int32
    seen_stamp: np.ndarray  # int32
    closed_stamp: np.ndarray  # int32
    parent: np.ndarray  # int64
    parent_back: np.ndarray  # int64
    stack_now: np.ndarray  # int64, twice the poses
    stack_next: np.ndarray  # int64, twice the poses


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
def place_footprint(grid, offsets, counts, x, y, r, value):
    """Write ``value`` into the pose's footprint if every cell is inside the grid and free;
    returns 0, or 1 (a cell off the grid) or 2 (a cell taken) and writes nothing then."""
    m = grid.shape[0]
    for k in range(counts[r]):
        cx = x + offsets[r, k, 0]
        cy = y + offsets[r, k, 1]
        if cx < 0 or cy < 0 or cx >= m or cy >= m:
            return 1
        if grid[cx, cy] != 0:
            return 2
    for k in range(counts[r]):
        grid[x + offsets[r, k, 0], y + offsets[r, k, 1]] = value
    return 0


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
def astar(tables, scratch, grid, start, goal, self_val, stamp):
    """Shortest collision-free pose path from ``start`` to ``goal``; returns an (L + 1, 3) array.

    Returns an empty (0, 3) array when the goal is not reachable (or start equals goal, which the
    caller handles). ``stamp`` marks the scratch entries written by this call.
    """
    offsets, counts, gained, gained_counts = tables
    margin, g_cost, seen_stamp, closed_stamp, parent, _, stack_now, stack_next = scratch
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


@njit(cache=True, inline="always")
def _first_blocked(grid, offsets, count, x, y, self_val):
    """-1 when every cell is free; -2 when a cell is off the grid (a reason that never changes);
    else the index ``cx * M + cy`` of the first occupied cell."""
    m = grid.shape[0]
    for k in range(count):
        cx = x + offsets[k, 0]
        cy = y + offsets[k, 1]
        if cx < 0 or cy < 0 or cx >= m or cy >= m:
            return -2
        v = grid[cx, cy]
        if v != 0 and v != self_val:
            return cx * m + cy
    return -1


@njit(cache=True, inline="always")
def _set_bit(bits, index):
    bits[index >> 6] |= np.uint64(1) << np.uint64(index & 63)


@njit(cache=True, inline="always")
def _push_neighbours(tables, margin, grid, node, width, gx, gy, gr, self_val,
                     mine, theirs, stamp, stack, n_stack, n_moves, parent, blocked_bits):
    """Greedy-DFS step: push the unvisited free neighbours of ``node``, best (lowest h) on top.

    Records each pushed pose's parent, and in ``blocked_bits`` the first occupied cell of every
    move that failed. Returns (new stack size, met) where met is the neighbour the other side has
    visited, or -1.
    """
    _, _, gained, gained_counts = tables
    m = grid.shape[0]
    r = node % ROTATION_BINS
    cell = node // ROTATION_BINS
    x = cell // width - margin
    y = cell % width - margin
    cand = np.empty(6, dtype=np.int64)
    cand_h = np.empty(6, dtype=np.int64)
    k = 0
    for mv in range(n_moves):
        nx = x + MOVE_DELTAS[mv, 0]
        ny = y + MOVE_DELTAS[mv, 1]
        nr = (r + MOVE_DELTAS[mv, 2]) % ROTATION_BINS
        if nx < -margin or ny < -margin or nx >= m + margin or ny >= m + margin:
            continue
        nidx = ((nx + margin) * width + (ny + margin)) * ROTATION_BINS + nr
        if mine[nidx] == stamp:
            continue
        hit = _first_blocked(grid, gained[r, mv], gained_counts[r, mv], x, y, self_val)
        if hit != -1:
            if hit >= 0:
                _set_bit(blocked_bits, hit)
            continue
        if theirs[nidx] == stamp:
            return n_stack, nidx
        mine[nidx] = stamp
        parent[nidx] = node
        h = _heuristic(nx, ny, nr, gx, gy, gr)
        j = k  # insertion sort, highest h first so the lowest ends on top of the stack
        while j > 0 and cand_h[j - 1] < h:
            cand[j] = cand[j - 1]
            cand_h[j] = cand_h[j - 1]
            j -= 1
        cand[j] = nidx
        cand_h[j] = h
        k += 1
    for j in range(k):
        stack[n_stack] = cand[j]
        n_stack += 1
    return n_stack, -1


@njit(cache=True, inline="always")
def _mark_chain(tables, margin, node, parent, width, m, bits):
    """Mark the footprint cells of every pose from ``node`` back along ``parent`` to the root."""
    offsets, counts, _, _ = tables
    while node >= 0:
        r = node % ROTATION_BINS
        cell = node // ROTATION_BINS
        x = cell // width - margin
        y = cell % width - margin
        for k in range(counts[r]):
            _set_bit(bits, (x + offsets[r, k, 0]) * m + (y + offsets[r, k, 1]))
        node = parent[node]


@njit(cache=True)
def reachable(tables, scratch, grid, start, goal, self_val, stamp, n_moves, certificate, max_expansions=-1):
    """1 when some collision-free pose path joins ``start`` and ``goal`` (start != goal), else 0;
    -1 (unknown, no certificate) when ``max_expansions`` (>= 0) poses were expanded first.

    Two greedy depth-first searches, one from each end toward the other, take turns; the answer
    is known as soon as they meet (reachable) or either runs out of poses (not reachable). So a
    target boxed in by other objects, or an object boxed in itself, is settled in a few steps,
    and a path through open space is found almost straight. ``n_moves`` 4 allows translations
    only (a path found so is still a path).

    ``certificate`` (a bitset over grid cells) receives why the answer holds: when reachable, the
    cells swept by a witness path (the answer stands while none of them gets occupied); when not,
    the first occupied cell of every move the exhausted side could not make (the answer stands
    while none of them gets vacated). See ``invalidate_certificates``.
    """
    offsets, counts, _, _ = tables
    margin, _, fwd_stamp, bwd_stamp, fwd_parent, bwd_parent, fwd_stack, bwd_stack = scratch
    m = grid.shape[0]
    width = m + 2 * margin
    certificate[:] = 0
    sx, sy, sr = start[0], start[1], start[2]
    gx, gy, gr = goal[0], goal[1], goal[2]
    hit = _first_blocked(grid, offsets[gr], counts[gr], gx, gy, self_val)
    if hit != -1:
        if hit >= 0:
            _set_bit(certificate, hit)
        return 0
    s_idx = ((sx + margin) * width + (sy + margin)) * ROTATION_BINS + sr
    g_idx = ((gx + margin) * width + (gy + margin)) * ROTATION_BINS + gr
    words = certificate.shape[0]
    fwd_blocked = np.zeros(words, dtype=np.uint64)
    bwd_blocked = np.zeros(words, dtype=np.uint64)
    fwd_stamp[s_idx] = stamp
    bwd_stamp[g_idx] = stamp
    fwd_parent[s_idx] = -1
    bwd_parent[g_idx] = -1
    fwd_stack[0] = s_idx
    bwd_stack[0] = g_idx
    n_f = 1
    n_b = 1
    expansions = 0
    while True:
        if max_expansions >= 0 and expansions >= max_expansions:
            return -1
        expansions += 2
        if n_f == 0:
            certificate[:] = fwd_blocked
            return 0
        n_f -= 1
        node = fwd_stack[n_f]
        n_f, met = _push_neighbours(tables, margin, grid, node, width, gx, gy, gr, self_val,
                                    fwd_stamp, bwd_stamp, stamp, fwd_stack, n_f, n_moves, fwd_parent, fwd_blocked)
        if met >= 0:
            _mark_chain(tables, margin, node, fwd_parent, width, m, certificate)
            _mark_chain(tables, margin, met, bwd_parent, width, m, certificate)
            return 1
        if n_b == 0:
            certificate[:] = bwd_blocked
            return 0
        n_b -= 1
        node = bwd_stack[n_b]
        n_b, met = _push_neighbours(tables, margin, grid, node, width, sx, sy, sr, self_val,
                                    bwd_stamp, fwd_stamp, stamp, bwd_stack, n_b, n_moves, bwd_parent, bwd_blocked)
        if met >= 0:
            _mark_chain(tables, margin, met, fwd_parent, width, m, certificate)
            _mark_chain(tables, margin, node, bwd_parent, width, m, certificate)
            return 1


@njit(cache=True, inline="always")
def _fitting_rotation(tables, grid, px, py, pr, mv, self_val, blocked_bits):
    """A rotation bin in which the object fits at the cell one move ``mv`` from (px, py), or -1.

    It fits at (px, py) in bin ``pr``, so that bin is tried first by the cells the move gains
    (the common case in open space); then every bin in full. When none fits, the first occupied
    cell of each full check goes into ``blocked_bits`` (a failed gained-cell check is settled by
    the full check of the same bin, so it needs no record).
    """
    offsets, counts, gained, gained_counts = tables
    if _first_blocked(grid, gained[pr, mv], gained_counts[pr, mv], px, py, self_val) == -1:
        return pr
    x = px + MOVE_DELTAS[mv, 0]
    y = py + MOVE_DELTAS[mv, 1]
    for r in range(ROTATION_BINS):
        if r == pr:
            continue
        hit = _first_blocked(grid, offsets[r], counts[r], x, y, self_val)
        if hit == -1:
            return r
        if hit >= 0:
            _set_bit(blocked_bits, hit)
    hit = _first_blocked(grid, offsets[pr], counts[pr], x, y, self_val)
    if hit >= 0:
        _set_bit(blocked_bits, hit)
    return -1


@njit(cache=True, inline="always")
def _flood_cell(tables, margin, grid, cell, width, self_val, mine, theirs, stamp, stack, n_stack, blocked_bits, fit):
    """One step of a projected flood: push the unvisited open neighbours of ``cell`` (recording a
    rotation bin that fits in ``fit``); returns (new stack size, met the other side)."""
    m = grid.shape[0]
    x = cell // width - margin
    y = cell % width - margin
    pr = fit[cell * ROTATION_BINS]
    for mv in range(4):
        nx = x + MOVE_DELTAS[mv, 0]
        ny = y + MOVE_DELTAS[mv, 1]
        if nx < -margin or ny < -margin or nx >= m + margin or ny >= m + margin:
            continue
        ncell = (nx + margin) * width + (ny + margin)
        key = ncell * ROTATION_BINS
        if mine[key] == stamp:
            continue
        r = _fitting_rotation(tables, grid, x, y, pr, mv, self_val, blocked_bits)
        if r < 0:
            continue
        if theirs[key] == stamp:
            return n_stack, True
        mine[key] = stamp
        stack[n_stack] = ncell
        n_stack += 1
        fit[key] = r
    return n_stack, False


@njit(cache=True)
def projected_reachable(tables, scratch, grid, start, goal, self_val, stamp, certificate, max_cells=-1):
    """False only when no path can exist: a relaxation of the pose graph onto grid cells.

    A cell is open when the object fits there in *some* rotation bin; every pose path projects to
    a 4-connected path of open cells. So when the open cells around the start (or the target)
    run out before the two floods meet, the target is unreachable, and ``certificate`` gets the
    occupied cells that closed the exhausted side's cells. True means "maybe": search in full.
    This settles cheaply the common slow case of the full search: a large region sealed off.
    """
    offsets, counts, _, _ = tables
    # the flood keeps a rotation bin that fits at each visited cell in ``parent``
    margin, _, fwd_stamp, bwd_stamp, fit, _, fwd_stack, bwd_stack = scratch
    m = grid.shape[0]
    width = m + 2 * margin
    words = certificate.shape[0]
    fwd_blocked = np.zeros(words, dtype=np.uint64)
    bwd_blocked = np.zeros(words, dtype=np.uint64)
    certificate[:] = 0
    hit = _first_blocked(grid, offsets[goal[2]], counts[goal[2]], goal[0], goal[1], self_val)
    if hit != -1:  # both end poses must be free (the start is, being where the object stands)
        if hit >= 0:
            _set_bit(certificate, hit)
        return False
    s_cell = (start[0] + margin) * width + (start[1] + margin)
    g_cell = (goal[0] + margin) * width + (goal[1] + margin)
    if s_cell == g_cell:
        return True
    fwd_stamp[s_cell * ROTATION_BINS] = stamp
    bwd_stamp[g_cell * ROTATION_BINS] = stamp
    fit[s_cell * ROTATION_BINS] = start[2]  # a rotation bin that fits at each visited cell
    fit[g_cell * ROTATION_BINS] = goal[2]
    fwd_stack[0] = s_cell
    bwd_stack[0] = g_cell
    n_f = 1
    n_b = 1
    side = 0
    popped = 0
    while True:
        if max_cells >= 0 and popped >= max_cells:
            return True  # undecided within the budget: "maybe"
        popped += 1
        if side == 0:
            if n_f == 0:
                certificate[:] = fwd_blocked
                return False
            n_f -= 1
            cell = fwd_stack[n_f]
        else:
            if n_b == 0:
                certificate[:] = bwd_blocked
                return False
            n_b -= 1
            cell = bwd_stack[n_b]
        if side == 0:
            n_f, met = _flood_cell(tables, margin, grid, cell, width, self_val,
                                   fwd_stamp, bwd_stamp, stamp, fwd_stack, n_f, fwd_blocked, fit)
        else:
            n_b, met = _flood_cell(tables, margin, grid, cell, width, self_val,
                                   bwd_stamp, fwd_stamp, stamp, bwd_stack, n_b, bwd_blocked, fit)
        if met:
            return True
        side = 1 - side


CERT_UNKNOWN = 0
CERT_REACHABLE = 1
CERT_UNREACHABLE = 2


@njit(cache=True)
def astar_legal_kernel(tables, scratch, grid, pose, target, val, stamp, certificate, max_expansions=-1):
    """Whether object ``val - 2`` has a path from ``pose`` to ``target`` (pose != target); returns
    (1 yes / 0 no / -1 unknown, last stamp used) and writes the answer's certificate (see
    ``reachable``). ``max_expansions`` (>= 0) bounds each stage's work; -1 means exact.

    Cheap searches go first: the target pose occupied settles it at once; at equal rotation bins
    a translation-only search (a 2-D space) finds most paths; the projection onto cells
    (``projected_reachable``) proves most of the rest impossible. Only what they leave open is
    searched over all 24 rotation bins.
    """
    offsets, counts, _, _ = tables
    tr = target[2]
    hit = _first_blocked(grid, offsets[tr], counts[tr], target[0], target[1], val)
    if hit != -1:  # the target pose is occupied: no path, for as long as that cell stays so
        certificate[:] = 0
        if hit >= 0:
            _set_bit(certificate, hit)
        return 0, stamp
    if pose[2] == tr:
        stamp += 1
        if reachable(tables, scratch, grid, pose, target, val, stamp, 4, certificate, max_expansions) == 1:
            return 1, stamp
    stamp += 1
    if not projected_reachable(tables, scratch, grid, pose, target, val, stamp, certificate, max_expansions):
        return 0, stamp
    stamp += 1
    ok = reachable(tables, scratch, grid, pose, target, val, stamp, 6, certificate, max_expansions)
    return ok, stamp


@njit(cache=True)
def legal_mask_kernel(tables, scratch, grid, poses, targets, walls_blocked, cert_kind, cert_bits, stamp, out):
    """Fill ``out`` (N, 5) with the legality of every action; returns the last stamp used.
    ``tables``: every object's, stacked (object first).

    A* legality is reachability (``astar_legal_kernel``); objects whose certificate still holds
    are answered from it.
    """
    offsets, counts, gained, gained_counts = tables
    n = poses.shape[0]
    for i in range(n):
        x, y, r = poses[i, 0], poses[i, 1], poses[i, 2]
        val = i + 2
        for d in range(4):
            out[i, d] = _cells_free(grid, gained[i, r, d], gained_counts[i, r, d], x, y, val)
        at_target = x == targets[i, 0] and y == targets[i, 1] and r == targets[i, 2]
        if at_target or walls_blocked[i]:
            out[i, 4] = False
            continue
        if cert_kind[i] != CERT_UNKNOWN:
            out[i, 4] = cert_kind[i] == CERT_REACHABLE
            continue
        mine = (offsets[i], counts[i], gained[i], gained_counts[i])  # object i's ShapeTables
        ok, stamp = astar_legal_kernel(mine, scratch, grid, poses[i], targets[i], val, stamp, cert_bits[i], -1)
        cert_kind[i] = CERT_REACHABLE if ok == 1 else CERT_UNREACHABLE
        out[i, 4] = ok == 1
    return stamp


@njit(cache=True)
def invalidate_certificates(cert_kind, cert_bits, offsets, counts, old_pose, new_pose, moved, m):
    """After object ``moved`` went from ``old_pose`` to ``new_pose``, drop the certificates the
    move may have broken: a witness path over a newly occupied cell, or a proof of no path that
    relied on a cell now vacated. The moved object's own certificate always goes."""
    words = cert_bits.shape[1]
    old = np.zeros(words, dtype=np.uint64)
    new = np.zeros(words, dtype=np.uint64)
    r0 = old_pose[2]
    r1 = new_pose[2]
    for k in range(counts[r0]):
        _set_bit(old, (old_pose[0] + offsets[r0, k, 0]) * m + (old_pose[1] + offsets[r0, k, 1]))
    for k in range(counts[r1]):
        _set_bit(new, (new_pose[0] + offsets[r1, k, 0]) * m + (new_pose[1] + offsets[r1, k, 1]))
    for i in range(cert_kind.shape[0]):
        if i == moved:
            cert_kind[i] = CERT_UNKNOWN
            continue
        kind = cert_kind[i]
        if kind == CERT_UNKNOWN:
            continue
        for w in range(words):
            if kind == CERT_REACHABLE:
                changed = new[w] & ~old[w]  # newly occupied
            else:
                changed = old[w] & ~new[w]  # vacated
            if cert_bits[i, w] & changed:
                cert_kind[i] = CERT_UNKNOWN
                break


@njit(cache=True)
def apply_move(grid, poses, targets, offsets, counts, cert_kind, cert_bits, obj, end):
    """Move object ``obj`` to pose ``end`` in grid and poses, drop the certificates the move may
    break; returns (was at target, is at target, every object at target)."""
    start = poses[obj].copy()
    r0 = start[2]
    r1 = end[2]
    for k in range(counts[obj, r0]):
        grid[start[0] + offsets[obj, r0, k, 0], start[1] + offsets[obj, r0, k, 1]] = 0
    for k in range(counts[obj, r1]):
        grid[end[0] + offsets[obj, r1, k, 0], end[1] + offsets[obj, r1, k, 1]] = obj + 2
    poses[obj, 0] = end[0]
    poses[obj, 1] = end[1]
    poses[obj, 2] = end[2]
    invalidate_certificates(cert_kind, cert_bits, offsets[obj], counts[obj], start, end, obj, grid.shape[0])
    was_home = start[0] == targets[obj, 0] and start[1] == targets[obj, 1] and start[2] == targets[obj, 2]
    is_home = end[0] == targets[obj, 0] and end[1] == targets[obj, 1] and end[2] == targets[obj, 2]
    all_home = is_home
    if is_home:
        for i in range(poses.shape[0]):
            if poses[i, 0] != targets[i, 0] or poses[i, 1] != targets[i, 1] or poses[i, 2] != targets[i, 2]:
                all_home = False
                break
    return was_home, is_home, all_home


@njit(cache=True)
def slide_path(grid, gained, gained_counts, x, y, r, direction, self_val):
    """Poses of a slide from a free pose, start included; (1, 3) when it cannot move."""
    steps = slide_distance(grid, gained, gained_counts, x, y, r, direction, self_val)
    dx = MOVE_DELTAS[direction, 0]
    dy = MOVE_DELTAS[direction, 1]
    path = np.empty((steps + 1, 3), dtype=np.int64)
    for k in range(steps + 1):
        path[k, 0] = x + dx * k
        path[k, 1] = y + dy * k
        path[k, 2] = r
    return path


class AStarWorkspace:
    """Reusable scratch arrays for the searches on one grid size and margin (not thread-safe)."""

    def __init__(self, grid_size: int, margin: int):
        self.margin = margin
        nodes = (grid_size + 2 * margin) ** 2 * ROTATION_BINS
        self.grid_size = grid_size
        self.certificate_words = (grid_size * grid_size + 63) // 64
        # Each node enters the open stacks at most twice (first seen at f + 2, improved to f).
        self.scratch = SearchScratch(
            margin=margin,
            g_cost=np.zeros(nodes, dtype=np.int32),
            seen_stamp=np.zeros(nodes, dtype=np.int32),
            closed_stamp=np.zeros(nodes, dtype=np.int32),
            parent=np.zeros(nodes, dtype=np.int64),
            parent_back=np.zeros(nodes, dtype=np.int64),
            stack_now=np.zeros(2 * nodes, dtype=np.int64),
            stack_next=np.zeros(2 * nodes, dtype=np.int64),
        )
        self._scratch = tuple(self.scratch)  # what the kernels get (see the module docstring)
        self.stamp = 0

    def _next_stamp(self, reserve: int = 1) -> int:
        if self.stamp + reserve >= 2**31 - 1:
            self.scratch.seen_stamp[:] = 0
            self.scratch.closed_stamp[:] = 0
            self.stamp = 0
        self.stamp += 1
        return self.stamp

    def reachable(self, tables: ShapeTables, grid, start, goal, self_val, certificate: np.ndarray | None = None) -> bool:
        stamp = self._next_stamp()
        if certificate is None:
            certificate = np.zeros(self.certificate_words, dtype=np.uint64)
        return reachable(tuple(tables), self._scratch, grid, start, goal, self_val, stamp, 6, certificate, -1) == 1

    def legal_mask(self, tables: ShapeTables, grid, poses, targets, walls_blocked, cert_kind, cert_bits, out) -> None:
        """``tables``: every object's, stacked (object first)."""
        stamp = self._next_stamp(reserve=3 * len(poses) + 1)
        self.stamp = legal_mask_kernel(tuple(tables), self._scratch, grid, poses, targets, walls_blocked, cert_kind, cert_bits,
                                       stamp, out)

    def astar_legal(self, tables: ShapeTables, grid, pose, target, self_val, certificate,
                    max_expansions: int = -1) -> int:
        """The staged reachability test of the legality mask, for one object: 1, 0, or -1 when
        the full search would take more than ``max_expansions`` (>= 0) poses."""
        stamp = self._next_stamp(reserve=4)
        ok, self.stamp = astar_legal_kernel(tuple(tables), self._scratch, grid, pose, target, self_val, stamp, certificate,
                                            max_expansions)
        return int(ok)

    def search(self, tables: ShapeTables, grid, start, goal, self_val) -> np.ndarray:
        self._next_stamp()
        return astar(tuple(tables), self._scratch, grid, start, goal, self_val, self.stamp)
