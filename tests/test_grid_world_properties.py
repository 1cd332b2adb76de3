"""Property tests of the grid world against grid-world.md and the plain-Python references.

Random small instances (10..14 cells, 1..3 objects of random shapes, rotations, walls) are driven
through random moves; after every move the state is checked against what the spec and the
independent references in ``reference_search.py`` say it must be.
"""

from __future__ import annotations

import math
import os
import random

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from npmo.policies.footprint import MOVES, ROTATION_BINS, FootprintTable, footprint_cells, footprint_offsets_reference
from npmo.policies.grid_world import EpisodeOver, GridWorld, Primitive
from npmo.policies.lower_bound import dependency_edges, lower_bound, min_feedback_vertex_set_size
from npmo.policies.problem import Problem, ProblemError

from reference_search import (
    PoseSpace,
    bfs_path_length,
    brute_force_min_fvs,
    footprint_offsets_spec,
    occupied_cells,
    pose_free,
    reference_lower_bound,
    slide_length,
)

# NPMO_HYPOTHESIS_SCALE=k multiplies every example count (a longer soak run; the default keeps the
# module well under a minute on two cores).
SCALE = max(1, int(os.environ.get("NPMO_HYPOTHESIS_SCALE", "1")))


def examples(n: int) -> int:
    return n * SCALE


SETTINGS = dict(deadline=None, suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much,
                                                       HealthCheck.data_too_large])


# --- strategies ---------------------------------------------------------------------------------

@st.composite
def shapes(draw, max_side=4, max_cells=6):
    """Rectangles, notched rectangles and random connected cell sets, at an arbitrary local offset."""
    kind = draw(st.sampled_from(["rect", "notched", "poly"]))
    if kind == "rect":
        w, h = draw(st.integers(1, max_side)), draw(st.integers(1, max_side))
        cells = [(a, b) for a in range(w) for b in range(h)]
    elif kind == "notched":
        w, h = draw(st.integers(2, max_side)), draw(st.integers(2, max_side))
        cells = [(a, b) for a in range(w) for b in range(h)]
        cells.pop(draw(st.integers(0, len(cells) - 1)))  # still connected for w, h >= 2
    else:
        n = draw(st.integers(1, max_cells))
        cells = [(0, 0)]
        while len(cells) < n:
            have = set(cells)
            frontier = sorted({(a + da, b + db) for a, b in cells
                               for da, db in ((1, 0), (-1, 0), (0, 1), (0, -1))} - have)
            cells.append(frontier[draw(st.integers(0, len(frontier) - 1))])
    da, db = draw(st.integers(-3, 3)), draw(st.integers(-3, 3))
    return [(a + da, b + db) for a, b in cells]


def _place(rng, m, shape, taken, rotate, tries=300):
    for _ in range(tries):
        pose = (rng.randrange(m), rng.randrange(m), rng.randrange(ROTATION_BINS) if rotate else 0)
        cells = footprint_cells(shape, *pose)
        if all(0 <= x < m and 0 <= y < m and (x, y) not in taken for x, y in cells):
            taken.update(cells)
            return pose
    return None


@st.composite
def problems(draw, min_grid=10, max_grid=14, max_objects=3, allow_walls=True, allow_rotation=True,
             max_side=4, swaps=True):
    """A well-formed random Problem (initial and target layouts each overlap-free, off walls)."""
    m = draw(st.integers(min_grid, max_grid))
    n = draw(st.integers(1, max_objects))
    rng = draw(st.randoms(use_true_random=False))
    rotate = allow_rotation and draw(st.booleans())
    walls: set[tuple[int, int]] = set()
    if allow_walls and draw(st.booleans()):
        # A random walk of walls, like the published instances (short, on a small grid).
        x, y = rng.randrange(m), rng.randrange(m)
        d = rng.randrange(4)
        for _ in range(draw(st.integers(1, 2 * m))):
            walls.add((x, y))
            if rng.random() < 0.2:
                d = rng.randrange(4)
            dx, dy = ((-1, 0), (1, 0), (0, -1), (0, 1))[d]
            x, y = min(m - 1, max(0, x + dx)), min(m - 1, max(0, y + dy))
    if swaps and n >= 2 and draw(st.booleans()):
        # Same shapes, targets a permutation of the initial poses: dependency cycles.
        shape = draw(shapes(max_side=max_side))
        shape_list = [shape] * n
        taken = set(walls)
        initial = [_place(rng, m, shape, taken, rotate) for _ in range(n)]
        assume(all(p is not None for p in initial))
        perm = list(range(n))
        rng.shuffle(perm)
        target = [initial[perm[i]] for i in range(n)]
    else:
        shape_list = [draw(shapes(max_side=max_side)) for _ in range(n)]
        taken = set(walls)
        initial = [_place(rng, m, s, taken, rotate) for s in shape_list]
        assume(all(p is not None for p in initial))
        taken = set(walls)
        target = [_place(rng, m, s, taken, rotate or draw(st.booleans())) for s in shape_list]
        assume(all(p is not None for p in target))
    return Problem(shapes=shape_list, initial=initial, target=target, walls=sorted(walls), grid_size=m)


actions = st.lists(st.tuples(st.integers(0, 2), st.integers(0, 4)), min_size=1, max_size=12)


# --- helpers ------------------------------------------------------------------------------------

def reference_grid(world: GridWorld, poses) -> np.ndarray:
    """The grid as the spec defines it, from walls and footprints; asserts nothing overlaps."""
    m = world.m
    grid = np.zeros((m, m), dtype=np.int64)
    for x, y in world.problem.walls:
        grid[x, y] = 1
    for i, pose in enumerate(np.asarray(poses).tolist()):
        for x, y in footprint_cells(world.problem.shapes[i], *pose):
            assert 0 <= x < m and 0 <= y < m, f"object {i} at {pose} leaves the grid at {(x, y)}"
            assert grid[x, y] == 0, f"object {i} at {pose} claims cell {(x, y)} already holding {grid[x, y]}"
            grid[x, y] = i + 2
    return grid


def assert_consistent(world: GridWorld, state) -> None:
    expected = reference_grid(world, state.poses)
    assert np.array_equal(state.grid.astype(np.int64), expected), "grid differs from walls + footprints"


def blocked_for(world: GridWorld, state, obj: int) -> set:
    p = world.problem
    return occupied_cells(p.grid_size, p.walls, p.shapes, state.poses.tolist(), obj)


def snapshot(state):
    return (state.grid.copy(), state.poses.copy(), state.arrived_before.copy(), frozenset(state.seen),
            state.steps, state.total_reward, state.path_length, state.success, state.done, state.last_action)


def assert_same(a, b):
    assert np.array_equal(a[0], b[0]), "grid changed"
    assert np.array_equal(a[1], b[1]), "poses changed"
    assert np.array_equal(a[2], b[2]), "arrival flags changed"
    assert a[3:] == b[3:], "seen set, steps, rewards or flags changed"


def is_unit_move(p, q) -> bool:
    dx, dy = q[0] - p[0], q[1] - p[1]
    dr = (q[2] - p[2]) % ROTATION_BINS
    if dr == 0:
        return abs(dx) + abs(dy) == 1
    return dx == 0 and dy == 0 and dr in (1, ROTATION_BINS - 1)


def check_astar(world: GridWorld, state, obj: int):
    """Checks the A* primitive of ``obj`` in ``state`` (on a copy) against the reference BFS."""
    p = world.problem
    pose = tuple(state.poses[obj].tolist())
    target = tuple(p.target[obj])
    blocked = blocked_for(world, state, obj)
    space = PoseSpace(p.grid_size, blocked, p.shapes[obj])
    ref = None if pose == target else space.bfs_length(pose, target)
    trial = state.copy()
    res = world.step(trial, obj, Primitive.ASTAR)
    if ref is None:
        assert not res.legal, f"A* legal for object {obj} {pose} -> {target} but BFS finds no path / at target"
        return res
    assert res.legal, f"A* illegal for object {obj} {pose} -> {target} but BFS finds a path of {ref}"
    path = res.path.tolist()
    assert tuple(path[0]) == pose and tuple(path[-1]) == target
    assert len(path) - 1 == ref, f"A* path of {len(path) - 1} moves, BFS shortest is {ref}"
    for a, b in zip(path, path[1:]):
        assert is_unit_move(a, b), f"A* step {a} -> {b} is not a unit move"
    for q in path:
        assert 0 <= q[2] < ROTATION_BINS
        assert pose_free(p.grid_size, blocked, p.shapes[obj], tuple(q)), f"A* pose {q} collides"
    assert tuple(trial.poses[obj].tolist()) == target
    assert_consistent(world, trial)
    return res


# --- footprints ---------------------------------------------------------------------------------

@settings(max_examples=examples(150), **SETTINGS)
@given(shapes(max_side=6, max_cells=10))
def test_footprint_tables_match_reference(shape):
    table = FootprintTable.build(shape)
    for r in range(ROTATION_BINS):
        got = sorted(map(tuple, table.offsets[r, : table.counts[r]].tolist()))
        ref = footprint_offsets_reference(shape, r)
        assert got == ref, f"bin {r}"
        assert ref == footprint_offsets_spec(shape, r), f"bin {r}: the two references disagree"
        assert len(set(got)) == len(got)
        for k, ((dx, dy, dr), name) in enumerate(zip(MOVES, ("up", "down", "left", "right", "rot+", "rot-"))):
            after = {(a + dx, b + dy) for a, b in footprint_offsets_reference(shape, (r + dr) % ROTATION_BINS)}
            gained = sorted(map(tuple, table.gained[r, k, : table.gained_counts[r, k]].tolist()))
            assert gained == sorted(after - set(ref)), f"bin {r}, move {name}: gained cells"
        assert all(max(abs(a), abs(b)) <= table.reach for a, b in ref)
    # At r = 0 the footprint is the shape itself, shifted (no cell lost or merged).
    assert len(footprint_offsets_reference(shape, 0)) == len(shape)


@settings(max_examples=examples(60), **SETTINGS)
@given(shapes(max_side=8, max_cells=12), st.integers(0, 63), st.integers(0, 63), st.integers(0, 23))
def test_footprint_literal_rule_at_grid_cells(shape, x, y, r):
    """floor(x + u' + 1e-6) computed at the pose itself (float64) equals the pose plus the table."""
    a = np.array([c[0] for c in shape], dtype=np.float64)
    b = np.array([c[1] for c in shape], dtype=np.float64)
    ca, cb = (a.min() + a.max()) / 2, (b.min() + b.max()) / 2
    t = 2 * math.pi * r / 24
    u, v = a - ca, b - cb
    cx = np.floor(x + (math.cos(t) * u - math.sin(t) * v) + 1e-6).astype(int)
    cy = np.floor(y + (math.sin(t) * u + math.cos(t) * v) + 1e-6).astype(int)
    literal = sorted(set(zip(cx.tolist(), cy.tolist())))
    assert footprint_cells(shape, x, y, r) == literal
    table = FootprintTable.build(shape)
    assert sorted((x + p, y + q) for p, q in table.offsets[r, : table.counts[r]].tolist()) == literal


@pytest.mark.parametrize("w,h", [(1, 1), (2, 3), (3, 2), (4, 4), (5, 1), (1, 6), (7, 4)])
def test_rectangle_at_r0_covers_documented_rows_and_columns(w, h):
    shape = [(a, b) for a in range(w) for b in range(h)]
    x, y = 20, 30
    rows = range(x - w // 2, x - w // 2 + w)
    cols = range(y - h // 2, y - h // 2 + h)
    assert footprint_cells(shape, x, y, 0) == sorted((i, j) for i in rows for j in cols)


# --- slides -------------------------------------------------------------------------------------

@settings(max_examples=examples(60), **SETTINGS)
@given(problems(), actions)
def test_slides_never_overlap_and_match_reference(problem, moves):
    world = GridWorld(problem)
    state = world.initial_state()
    assert_consistent(world, state)
    for obj, prim in moves:
        obj %= world.n
        if state.done:
            break
        if prim == Primitive.ASTAR:
            world.step(state, obj, prim)
            assert_consistent(world, state)
            continue
        pose = tuple(state.poses[obj].tolist())
        space = PoseSpace(problem.grid_size, blocked_for(world, state, obj), problem.shapes[obj])
        expected = space.slide(pose, prim)
        res = world.step(state, obj, prim)
        assert res.legal == (expected > 0), f"slide {prim} of {obj} at {pose}: legal={res.legal}, reference {expected}"
        if res.legal:
            dx, dy, _ = MOVES[prim]
            assert res.path_length == expected
            assert res.path.tolist() == [[pose[0] + dx * k, pose[1] + dy * k, pose[2]] for k in range(expected + 1)]
            assert tuple(state.poses[obj].tolist()) == (pose[0] + dx * expected, pose[1] + dy * expected, pose[2])
        assert_consistent(world, state)


@settings(max_examples=examples(15), **SETTINGS)
@given(problems(max_objects=2), st.integers(0, 1), st.integers(0, 3))
def test_slide_reference_agrees_with_plain_reference(problem, obj, direction):
    """The cached PoseSpace equals the unmodified plain references (slide_length, bfs_path_length)."""
    world = GridWorld(problem)
    state = world.initial_state()
    obj %= world.n
    blocked = blocked_for(world, state, obj)
    pose = tuple(state.poses[obj].tolist())
    space = PoseSpace(problem.grid_size, blocked, problem.shapes[obj])
    assert space.slide(pose, direction) == slide_length(problem.grid_size, blocked, problem.shapes[obj], pose, direction)
    assert space.bfs_length(pose, problem.target[obj]) == bfs_path_length(
        problem.grid_size, blocked, problem.shapes[obj], pose, problem.target[obj])


def test_slide_passes_over_the_target():
    """The target lies on the slide's way: the slide goes on to the first collision."""
    p = Problem(shapes=[[(0, 0)], [(0, 0)]], initial=[(2, 2, 0), (0, 0, 0)], target=[(5, 2, 0), (9, 9, 0)],
                walls=[(8, 2)], grid_size=10)
    world = GridWorld(p)
    state = world.initial_state()
    res = world.step(state, 0, Primitive.DOWN)
    assert res.legal and res.path_length == 5
    assert state.poses[0].tolist() == [7, 2, 0]
    assert res.reward == -1


def test_slide_stops_before_edge_and_objects():
    p = Problem(shapes=[[(0, 0), (0, 1)], [(0, 0)]], initial=[(3, 3, 0), (3, 8, 0)], target=[(0, 1, 0), (9, 9, 0)],
                grid_size=10)
    world = GridWorld(p)
    state = world.initial_state()
    # Shape (0,0),(0,1) at r=0 covers columns y-1, y (floor(-0.5+1e-6) = -1).
    assert footprint_cells(p.shapes[0], 3, 3, 0) == [(3, 2), (3, 3)]
    res = world.step(state, 0, Primitive.RIGHT)
    assert res.legal and state.poses[0].tolist() == [3, 7, 0]  # stops next to object 1 at (3, 8)
    res = world.step(state, 0, Primitive.UP)
    assert res.legal and state.poses[0].tolist() == [0, 7, 0]
    assert not world.step(state, 0, Primitive.UP).legal  # at the edge: zero cells, illegal
    assert_consistent(world, state)


# --- A* -----------------------------------------------------------------------------------------

@settings(max_examples=examples(60), **SETTINGS)
@given(problems(), st.lists(st.tuples(st.integers(0, 2), st.integers(0, 3)), max_size=4))
def test_astar_is_shortest_collision_free_and_complete(problem, slides):
    world = GridWorld(problem)
    state = world.initial_state()
    for obj in range(world.n):
        check_astar(world, state, obj)
    for obj, prim in slides:  # shuffle the layout a little and check again
        world.step(state, obj % world.n, prim)
        if state.done:
            return
    for obj in range(world.n):
        check_astar(world, state, obj)


@settings(max_examples=examples(25), **SETTINGS)
@given(problems(allow_walls=False, max_objects=1), st.integers(1, 23))
def test_astar_pure_rotation(problem, dr):
    """Target = the initial cell at another rotation bin (r != 0 targets, rotation moves mod 24)."""
    x, y, r = problem.initial[0]
    try:
        p = Problem(shapes=problem.shapes, initial=problem.initial, target=[(x, y, (r + dr) % 24)],
                    grid_size=problem.grid_size)
    except ProblemError:
        assume(False)
    world = GridWorld(p)
    res = check_astar(world, world.initial_state(), 0)
    if res.legal:
        assert res.path_length >= min(dr, 24 - dr)


def test_astar_through_a_gap_with_rotation():
    """A 1x3 bar must rotate to pass a one-cell gap in a wall; BFS and A* agree."""
    m = 12
    walls = [(6, y) for y in range(m) if y != 5]
    shape = [(0, 0), (0, 1), (0, 2)]  # horizontal bar: 1 row, 3 columns
    p = Problem(shapes=[shape], initial=[(2, 5, 0)], target=[(9, 5, 0)], walls=walls, grid_size=m)
    world = GridWorld(p)
    res = check_astar(world, world.initial_state(), 0)
    assert res.legal
    assert any(q[2] != 0 for q in res.path.tolist())


def test_astar_illegal_at_target_and_when_sealed():
    m = 10
    walls = [(x, y) for x in range(6, 9) for y in range(6, 9) if (x, y) != (7, 7)]  # sealed ring around (7,7)
    p = Problem(shapes=[[(0, 0)], [(0, 0)]], initial=[(1, 1, 0), (3, 3, 0)], target=[(7, 7, 0), (3, 3, 0)],
                walls=walls, grid_size=m)
    world = GridWorld(p)
    state = world.initial_state()
    assert not world.step(state, 0, Primitive.ASTAR).legal  # sealed target
    assert not world.step(state, 1, Primitive.ASTAR).legal  # at target already
    assert world.infeasible_objects() == [0]


@settings(max_examples=examples(40), **SETTINGS)
@given(problems())
def test_infeasible_objects_match_walls_only_bfs(problem):
    world = GridWorld(problem)
    expected = []
    for i in range(problem.num_objects):
        if problem.initial[i] == problem.target[i]:
            continue
        space = PoseSpace(problem.grid_size, set(problem.walls), problem.shapes[i])
        if space.bfs_length(problem.initial[i], problem.target[i]) is None:
            expected.append(i)
    assert world.infeasible_objects() == expected


# --- illegal moves, masks, copies ---------------------------------------------------------------

@settings(max_examples=examples(40), **SETTINGS)
@given(problems(), actions)
def test_illegal_moves_change_nothing_and_mask_agrees(problem, moves):
    world = GridWorld(problem)
    state = world.initial_state()
    for obj, prim in moves + [(0, 0)]:
        if state.done:
            break
        mask = world.legal_mask(state)
        assert mask.shape == (world.n, 5) and mask.dtype == bool
        for i in range(world.n):
            for a in range(5):
                trial = state.copy()
                before = snapshot(trial)
                res = world.step(trial, i, a)
                assert res.legal == bool(mask[i, a]), f"mask[{i},{a}]={mask[i, a]} but step legal={res.legal}"
                if not res.legal:
                    assert_same(before, snapshot(trial))
                    assert res.reward == 0 and not res.done
        # Out-of-range actions are illegal and change nothing.
        before = snapshot(state)
        for i, a in ((world.n, 0), (-1, 0), (0, 5), (0, -1)):
            assert not world.step(state, i, a).legal
        assert_same(before, snapshot(state))
        # The mask must not be a stale cache: asking twice gives the same answer.
        assert np.array_equal(world.legal_mask(state), mask)
        world.step(state, obj % world.n, prim)


@settings(max_examples=examples(30), **SETTINGS)
@given(problems(), actions)
def test_copy_is_independent(problem, moves):
    world = GridWorld(problem)
    state = world.initial_state()
    original = snapshot(state)
    clone = state.copy()
    assert_same(original, snapshot(clone))
    for obj, prim in moves:
        if clone.done:
            break
        world.step(clone, obj % world.n, prim)
    assert_same(original, snapshot(state))
    # And the other way round: moving the original leaves a fresh copy alone.
    clone2 = state.copy()
    copied = snapshot(clone2)
    for obj, prim in moves:
        if state.done:
            break
        world.step(state, obj % world.n, prim)
    assert_same(copied, snapshot(clone2))
    # Direct mutation of arrays and sets does not leak either.
    clone3 = clone2.copy()
    clone3.grid[0, 0] = 99
    clone3.poses[0, 0] += 1
    clone3.arrived_before[:] = True
    clone3.seen.add(b"x")
    assert_same(copied, snapshot(clone2))
    # The A* cache of a copy answers for the copy's own layout.
    clone4 = clone2.copy()
    world.legal_mask(clone2)
    for obj in range(world.n):
        check_astar(world, clone4, obj)


# --- rewards and episodes -----------------------------------------------------------------------

def _two_dots():
    """Object 0: (2,2) -> (2,6); object 1 on the bottom edge: (9,2) -> (8,8); 10 x 10, no walls."""
    return Problem(shapes=[[(0, 0)], [(0, 0)]], initial=[(2, 2, 0), (9, 2, 0)], target=[(2, 6, 0), (8, 8, 0)],
                   grid_size=10)


def test_reward_first_arrival_is_plus_3():
    world = GridWorld(_two_dots())
    state = world.initial_state()
    res = world.step(state, 0, Primitive.ASTAR)
    assert res.legal and res.reward == 3 and not res.done


def test_reward_first_arrival_by_slide_is_plus_3():
    # object 0 at (2,2) -> target at the grid's edge (2,9): a slide right ends exactly there
    p = Problem(shapes=[[(0, 0)], [(0, 0)]], initial=[(2, 2, 0), (8, 2, 0)], target=[(2, 9, 0), (8, 8, 0)],
                grid_size=10)
    world = GridWorld(p)
    state = world.initial_state()
    res = world.step(state, 0, Primitive.RIGHT)
    assert res.legal and res.reward == 3


def test_reward_leave_minus_5_and_later_arrival_plus_1():
    world = GridWorld(_two_dots())
    state = world.initial_state()
    assert world.step(state, 0, Primitive.ASTAR).reward == 3  # first arrival
    assert world.step(state, 0, Primitive.UP).reward == -5  # leaving the target
    assert world.step(state, 1, Primitive.UP).reward == -1  # new layout
    res = world.step(state, 0, Primitive.ASTAR)  # back home, a layout not seen before
    assert res.legal and res.reward == 1


def test_reward_repeated_layout_minus_3():
    world = GridWorld(_two_dots())
    state = world.initial_state()
    assert world.step(state, 1, Primitive.UP).reward == -1
    res = world.step(state, 1, Primitive.DOWN)  # back to the initial layout, which counts as seen
    assert res.legal and res.reward == -3
    assert world.step(state, 1, Primitive.UP).reward == -3  # seen again


def test_reward_repeated_layout_with_arrival_gets_no_bonus():
    world = GridWorld(_two_dots())
    state = world.initial_state()
    assert world.step(state, 0, Primitive.ASTAR).reward == 3
    assert world.step(state, 0, Primitive.UP).reward == -5
    res = world.step(state, 0, Primitive.ASTAR)  # home again, but this layout was seen: -1 - 2
    assert res.reward == -3


def test_reward_leaving_into_a_seen_layout_minus_7():
    """Leaving (-4) and a repeat (-2) add up with the move's -1."""
    world = GridWorld(_two_dots())
    state = world.initial_state()
    assert world.step(state, 0, Primitive.ASTAR).reward == 3
    assert world.step(state, 0, Primitive.UP).reward == -5  # (0,6)
    assert world.step(state, 0, Primitive.ASTAR).reward == -3  # home, repeat
    assert world.step(state, 0, Primitive.UP).reward == -7  # leave into the seen (0,6) layout


@pytest.mark.parametrize("last", ["astar", "slide", "later_arrival"])
def test_completion_is_plus_49_whatever_primitive(last):
    p = Problem(shapes=[[(0, 0)], [(0, 0)]], initial=[(2, 2, 0), (5, 5, 0)], target=[(2, 9, 0), (5, 7, 0)],
                grid_size=10)
    world = GridWorld(p)
    state = world.initial_state()
    if last == "later_arrival":
        assert world.step(state, 0, Primitive.ASTAR).reward == 3
        assert world.step(state, 0, Primitive.LEFT).reward == -5
    assert world.step(state, 1, Primitive.ASTAR).reward == 3
    prim = Primitive.RIGHT if last == "slide" else Primitive.ASTAR
    res = world.step(state, 0, prim)
    assert res.legal and res.reward == 49 and res.done and res.success
    assert state.success and state.done
    with pytest.raises(EpisodeOver):
        world.step(state, 0, Primitive.LEFT)
    assert not world.legal_mask(state).any()


def test_five_objects_home_by_astar_score_61():
    shape = [(0, 0), (1, 0)]
    initial = [(1, 2 * k + 1, 0) for k in range(5)]
    target = [(7, 2 * k + 1, 0) for k in range(5)]
    world = GridWorld(Problem(shapes=[shape] * 5, initial=initial, target=target, grid_size=12))
    state = world.initial_state()
    rewards = []
    for i in range(5):
        res = world.step(state, i, Primitive.ASTAR)
        assert res.legal
        rewards.append(res.reward)
    assert rewards == [3, 3, 3, 3, 49]
    assert state.total_reward == 61 and state.steps == 5 and state.success


def test_episode_ends_after_50_legal_moves():
    world = GridWorld(_two_dots())
    state = world.initial_state()
    for k in range(1, 51):
        assert not world.step(state, 1, 5).legal  # illegal moves are not counted
        res = world.step(state, 1, Primitive.UP if k % 2 else Primitive.DOWN)
        assert res.legal
        assert res.done == (k == 50), f"move {k}: done={res.done}"
        assert not res.success
    assert state.steps == 50 and state.done and not state.success
    with pytest.raises(EpisodeOver):
        world.step(state, 0, Primitive.ASTAR)
    with pytest.raises(EpisodeOver):
        world.step(state, 1, Primitive.UP)


def test_success_on_the_50th_move_is_success():
    world = GridWorld(_two_dots())
    state = world.initial_state()
    assert world.step(state, 0, Primitive.ASTAR).legal
    for k in range(48):
        assert world.step(state, 1, Primitive.UP if k % 2 == 0 else Primitive.DOWN).legal
    assert state.steps == 49 and not state.done
    res = world.step(state, 1, Primitive.ASTAR)
    assert res.legal and res.done and res.success and res.reward == 49


@settings(max_examples=examples(40), **SETTINGS)
@given(problems(), actions)
def test_rewards_follow_the_rules_on_random_walks(problem, moves):
    """An independent bookkeeping of grid-world.md's reward rules along random moves."""
    world = GridWorld(problem)
    state = world.initial_state()
    targets = [tuple(t) for t in problem.target]
    seen = {tuple(map(tuple, state.poses.tolist()))}
    arrived = [False] * world.n
    total = 0
    for obj, prim in moves:
        obj %= world.n
        if state.done:
            break
        before = tuple(state.poses[obj].tolist())
        res = world.step(state, obj, prim)
        if not res.legal:
            continue
        after = tuple(state.poses[obj].tolist())
        layout = tuple(map(tuple, state.poses.tolist()))
        expected = -1
        if before == targets[obj] and after != targets[obj]:
            expected -= 4
        if all(layout[i] == targets[i] for i in range(world.n)):
            expected += 50
            assert res.done and res.success
        elif layout in seen:
            expected -= 2
        elif after == targets[obj] and before != targets[obj]:
            expected += 2 if arrived[obj] else 4
        if after == targets[obj] and before != targets[obj]:
            arrived[obj] = True
        seen.add(layout)
        total += expected
        assert res.reward == expected, f"move ({obj}, {prim}) {before} -> {after}"
    assert state.total_reward == total


# --- lower bound --------------------------------------------------------------------------------

digraphs = st.integers(1, 8).flatmap(
    lambda n: st.lists(st.tuples(st.integers(0, n - 1), st.integers(0, n - 1)), max_size=3 * n))


@settings(max_examples=examples(300), **SETTINGS)
@given(digraphs)
def test_min_fvs_matches_brute_force(edges):
    assert min_feedback_vertex_set_size(edges) == brute_force_min_fvs(edges)


@settings(max_examples=examples(150), **SETTINGS)
@given(digraphs)
def test_min_fvs_matches_brute_force_without_loops(edges):
    edges = [(a, b) for a, b in edges if a != b]
    assert min_feedback_vertex_set_size(edges) == brute_force_min_fvs(edges)


def test_min_fvs_known_graphs():
    assert min_feedback_vertex_set_size([]) == 0
    assert min_feedback_vertex_set_size([(0, 1), (1, 0)]) == 1
    assert min_feedback_vertex_set_size([(0, 1), (1, 2), (2, 0)]) == 1
    assert min_feedback_vertex_set_size([(0, 1), (1, 0), (2, 3), (3, 2)]) == 2
    complete4 = [(a, b) for a in range(4) for b in range(4) if a != b]
    assert min_feedback_vertex_set_size(complete4) == 3
    assert min_feedback_vertex_set_size([(0, 0)]) == 1


@settings(max_examples=examples(60), **SETTINGS)
@given(problems())
def test_lower_bound_matches_reference(problem):
    lb = lower_bound(problem.shapes, problem.initial_array(), problem.target_array())
    assert lb == reference_lower_bound(problem.shapes, problem.initial, problem.target)
    off = sum(1 for a, b in zip(problem.initial, problem.target) if a != b)
    assert off <= lb <= off + max(0, off - 1) if off else lb == 0
    for i, j in dependency_edges(problem.shapes, problem.initial, problem.target):
        assert i != j


def test_lower_bound_of_a_swap_is_3():
    p = Problem(shapes=[[(0, 0)], [(0, 0)]], initial=[(2, 2, 0), (2, 5, 0)], target=[(2, 5, 0), (2, 2, 0)],
                grid_size=8)
    assert lower_bound(p.shapes, p.initial_array(), p.target_array()) == 3


def _greedy_rollout(world: GridWorld, rng: random.Random, max_moves=50):
    """Random greedy play: an A* home for a random object that can go, else a random legal slide."""
    state = world.initial_state()
    poses = [state.poses.copy()]
    while not state.done:
        mask = world.legal_mask(state)
        home = [i for i in range(world.n) if mask[i, 4]]
        if home and rng.random() < 0.8:
            action = (rng.choice(home), 4)
        else:
            legal = [(i, a) for i in range(world.n) for a in range(5) if mask[i, a]]
            if not legal:
                return None
            action = rng.choice(legal)
        assert world.step(state, *action).legal
        poses.append(state.poses.copy())
    return poses if state.success else None


@settings(max_examples=examples(40), **SETTINGS)
@given(problems(max_grid=12, max_side=3), st.randoms(use_true_random=False))
def test_lower_bound_never_exceeds_a_successful_episode(problem, rng):
    world = GridWorld(problem)
    for _ in range(3):
        poses = _greedy_rollout(world, rng)
        if poses is None:
            continue
        moves = len(poses) - 1
        for k, layout in enumerate(poses):  # from every layout on the way, LB <= the moves left
            lb = lower_bound(problem.shapes, layout, problem.target_array())
            assert lb <= moves - k, f"LB {lb} at move {k} but the episode finished {moves - k} moves later"


# --- many objects -------------------------------------------------------------------------------

@pytest.mark.parametrize("n", [126, 127, 130])
def test_many_objects_keep_their_own_cell_values(n):
    """grid-world.md: object i is stored as i + 2, and the spec sets no limit on the object count.

    With n objects the last one is stored as n + 1; its A* move onto a target that overlaps its
    own current footprint (one cell to the right) must be legal, with a 1-move path. Either the
    world handles this, or Problem refuses so many objects with a ProblemError; silently
    mis-reading its own cells as another object's is a bug.
    """
    shapes = [[(0, 0)]] * (n - 1) + [[(0, 0), (0, 1)]]
    initial = [(k // 60, k % 60, 0) for k in range(n - 1)] + [(60, 10, 0)]
    target = list(initial[:-1]) + [(60, 11, 0)]
    try:
        p = Problem(shapes=shapes, initial=initial, target=target, grid_size=64)
    except ProblemError:
        return
    world = GridWorld(p)
    state = world.initial_state()
    last = n - 1
    xs, ys = np.nonzero(state.grid.astype(np.int64) == last + 2)
    assert sorted(zip(xs.tolist(), ys.tolist())) == [(60, 9), (60, 10)], "object's cells hold the wrong value"
    res = world.step(state, last, Primitive.ASTAR)
    assert res.legal and res.path_length == 1 and res.reward == 49


# --- states at other poses ----------------------------------------------------------------------

def test_state_from_poses_astar_uses_the_given_poses():
    """A* legality depends on the state's poses, not on the problem's initial poses.

    Object 0 starts sealed in a walled corner (so the instance is infeasible), but a state built at
    another pose, in the open next to the target, has a 2-move A* path (BFS agrees).
    """
    walls = [(x, y) for x in range(0, 4) for y in range(0, 4) if not (x < 3 and y < 3)]
    p = Problem(shapes=[[(0, 0)]], initial=[(1, 1, 0)], target=[(7, 7, 0)], walls=walls, grid_size=10)
    world = GridWorld(p)
    assert world.infeasible_objects() == [0]
    state = world.state_from_poses([(7, 5, 0)])
    assert bool(world.legal_mask(state)[0, 4]), "legal_mask says A* is illegal"
    res = check_astar(world, state, 0)
    assert res.legal and res.path_length == 2


@settings(max_examples=examples(40), **SETTINGS)
@given(problems(), st.randoms(use_true_random=False))
def test_state_from_other_poses_matches_reference(problem, rng):
    """state_from_poses at a random overlap-free layout: A* and the mask still follow the spec."""
    m = problem.grid_size
    taken = set(problem.walls)
    poses = [_place(rng, m, s, taken, rotate=True) for s in problem.shapes]
    assume(all(q is not None for q in poses))
    world = GridWorld(problem)
    state = world.state_from_poses(poses)
    assert_consistent(world, state)
    for obj in range(world.n):
        check_astar(world, state, obj)
    mask = world.legal_mask(state)
    for i in range(world.n):
        for a in range(5):
            assert world.step(state.copy(), i, a).legal == bool(mask[i, a]), f"mask[{i},{a}]"
