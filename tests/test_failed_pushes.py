"""Pushes that failed: masked until a push goes as predicted, and, failed twice from the same
surroundings (the object's pose and its neighbours'), never offered from them again."""

from __future__ import annotations

import numpy as np

from npmo.policies.grid_world import GridWorld, Primitive
from npmo.policies.problem import Problem
from npmo.runtime.next_push import REPEATED_FAILURES, PushChooser

from test_sweep_check import Log, Scripted, rect  # noqa: E402

ASTAR = int(Primitive.ASTAR)
# a bar, a square touching it, and a square far away
THREE = Problem(shapes=[rect(6, 2), rect(3, 3), rect(3, 3)], initial=[(20, 20, 0), (20, 22, 0), (50, 50, 0)],
                target=[(30, 20, 0), (40, 40, 0), (55, 55, 0)])


def _refused_from(chooser: PushChooser, layout) -> frozenset:
    return chooser._planning_state(layout, 0, np.zeros(3, dtype=bool), frozenset()).refused


def test_a_push_failed_once_is_offered_again_after_a_push_that_went_as_predicted():
    chooser = PushChooser(GridWorld(THREE), Scripted(GridWorld(THREE), []), Log())
    layout = np.asarray(THREE.initial)
    chooser.push_failed(0, ASTAR, layout)
    chooser.push_as_predicted()
    assert (0, ASTAR) not in _refused_from(chooser, layout)


def test_a_push_failed_twice_from_the_same_surroundings_stays_masked_there():
    assert REPEATED_FAILURES == 2
    world = GridWorld(THREE)
    chooser = PushChooser(world, Scripted(world, []), Log())
    layout = np.asarray(THREE.initial)
    for _ in range(2):
        chooser.push_failed(0, ASTAR, layout)
        chooser.push_as_predicted()  # another push went well in between
    assert (0, ASTAR) in _refused_from(chooser, layout)
    far_moved = layout.copy()
    far_moved[2] = (56, 50, 0)  # what happens across the grid changes nothing beside the bar
    assert (0, ASTAR) in _refused_from(chooser, far_moved)
    neighbour_moved = layout.copy()
    neighbour_moved[1] = (20, 24, 0)  # the touching square moved away: worth trying again
    assert (0, ASTAR) not in _refused_from(chooser, neighbour_moved)
    bar_moved = layout.copy()
    bar_moved[0] = (21, 20, 0)
    assert (0, ASTAR) not in _refused_from(chooser, bar_moved)


def test_the_planner_is_not_offered_a_push_that_failed_twice_from_where_it_is_asked():
    world = GridWorld(THREE)
    planner = Scripted(world, [(0, ASTAR), (1, ASTAR)])
    chooser = PushChooser(world, planner, Log())
    layout = np.asarray(THREE.initial)
    for _ in range(2):
        chooser.push_failed(0, ASTAR, layout)
        chooser.push_as_predicted()
    chosen = chooser.choose([tuple(p) for p in layout], 4)
    assert (chosen.obj, chosen.prim) == (1, ASTAR)


def _moved(layout, obj: int, prim: int, world: GridWorld):
    state = world.state_from_poses([tuple(p) for p in layout])
    assert world.step(state, obj, prim).legal
    return [tuple(int(v) for v in p) for p in state.poses]


def test_a_layout_planned_from_twice_is_not_pushed_into_again():
    """The livelock seen in the loop (10 objects, seed 19): one object pushed off its place and
    back, 24 times; from the second visit on, the push back into that layout is refused."""
    from npmo.runtime.next_push import MAX_LAYOUT_VISITS

    assert MAX_LAYOUT_VISITS == 2
    world = GridWorld(THREE)
    down, up = int(Primitive.DOWN), int(Primitive.UP)
    b = _moved([tuple(p) for p in THREE.initial], 2, down, world)  # the far square slid to the bottom wall
    c = _moved(b, 2, up, world)  # ... to the top wall
    assert _moved(c, 2, down, world) == b  # ... and down again: a 2-cycle b, c, b, c
    chooser = PushChooser(world, Scripted(world, [(2, up), (2, down)]), Log())
    chooser.choose(b, 0)
    chooser.choose(c, 1)
    assert (2, down) not in _refused_from(chooser, c)  # b was planned from once: going back is allowed
    chooser.choose(b, 2)
    assert (2, down) in _refused_from(chooser, c)  # b twice: not again
    assert (2, up) not in _refused_from(chooser, b)  # c once so far
