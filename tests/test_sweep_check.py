"""Rigid-body sweeps before a push: a turn that would sweep a body's corners into a touching
neighbour (which the grid world's rules allow) is not executed, and the planner's next-best push is
taken; a slide along a touching neighbour, and a push in the open, sweep clear."""

from __future__ import annotations

import numpy as np

from npmo.policies.grid_world import GridWorld, Primitive
from npmo.policies.problem import Problem
from npmo.runtime.next_push import NoPush, PlannedPush, PushChooser
from npmo.runtime.push_path import press_point
from npmo.runtime.sweep_check import SweepChecker

CELL = 0.0045


def rect(w: int, h: int):
    return tuple((a, b) for a in range(w) for b in range(h))


BAR_BESIDE_SQUARE = Problem(shapes=[rect(6, 2), rect(3, 3)], initial=[(20, 20, 0), (20, 22, 0)],
                            target=[(20, 20, 1), (40, 40, 0)], walls=[(30, y) for y in range(10, 30)])


def _hit(problem: Problem, obj: int, path, clearance: float = 0.0002):
    checker = SweepChecker(problem, CELL, clearance)
    return checker.first_hit(obj, np.asarray(path), press_point(problem.shapes[obj], CELL), problem.initial)


def test_a_turn_beside_a_touching_neighbour_sweeps_into_it():
    hit = _hit(BAR_BESIDE_SQUARE, 0, [[20, 20, 0], [20, 20, 1]])  # 15 deg: the bar's corner reaches over
    assert hit is not None and hit.obstacle == "object 1" and hit.path_index == 1
    assert "object 0 would sweep into object 1" in hit.describe("object 0")


def test_a_slide_along_a_touching_neighbour_and_one_in_the_open_are_clear():
    assert _hit(BAR_BESIDE_SQUARE, 0, [[20 + k, 20, 0] for k in range(6)]) is None  # cells 17..27 beside the square: 0.6 mm gap, 0.2 mm clearance
    assert _hit(BAR_BESIDE_SQUARE, 0, [[20, 20 - k, 0] for k in range(8)]) is None  # away from it
    assert _hit(BAR_BESIDE_SQUARE, 0, [[20, 20 - k, 0] for k in range(3)], clearance=0.0) is None


def test_a_slide_that_ends_against_a_wall_as_the_rules_stop_it_is_clear():
    assert _hit(BAR_BESIDE_SQUARE, 0, [[20 + k, 20, 0] for k in range(8)]) is None  # cells 24..29, the wall at 30


def test_a_push_into_a_wall_or_onto_a_neighbour_is_a_hit():
    assert _hit(BAR_BESIDE_SQUARE, 0, [[20 + k, 20, 0] for k in range(9)]).obstacle == "a wall"  # cells 25..30 at x 28
    hit = _hit(BAR_BESIDE_SQUARE, 1, [[20, 22 - k, 0] for k in range(3)])
    assert hit is not None and hit.obstacle == "object 0"


class Scripted:
    """A planner that offers its actions in order, skipping those the state masks out."""

    name = "scripted"

    def __init__(self, world: GridWorld, actions):
        self.world, self.actions, self.asked = world, list(actions), []

    def reset(self, world, seed=None):
        pass

    def act(self, state):
        mask = self.world.legal_mask(state)
        self.asked.append(set(state.refused))
        return next(((o, p) for o, p in self.actions if mask[o, p]), None)


class Log:
    def add_time(self, stage, seconds):
        pass


def test_a_push_whose_sweep_collides_is_not_executed_and_the_next_best_is_taken():
    world = GridWorld(BAR_BESIDE_SQUARE)
    turn = (0, int(Primitive.ASTAR))  # A* to the target turns the bar beside the square
    away = (1, int(Primitive.ASTAR))
    planner = Scripted(world, [turn, away])
    chooser = PushChooser(world, planner, Log(), SweepChecker(BAR_BESIDE_SQUARE, CELL, 0.0002))
    chosen = chooser.choose(list(BAR_BESIDE_SQUARE.initial), 0)
    assert isinstance(chosen, PlannedPush) and (chosen.obj, chosen.prim) == away
    assert planner.asked == [set(), {turn}]  # asked again with the refused push masked out
    assert len(chooser.refusals) == 1 and "object 0 astar: object 0 would sweep into" in chooser.refusals[0]
    # without the check the planner's first choice is taken as before
    plain = PushChooser(world, Scripted(world, [turn, away]), Log())
    first = plain.choose(list(BAR_BESIDE_SQUARE.initial), 0)
    assert isinstance(first, PlannedPush) and (first.obj, first.prim) == turn


def test_when_every_offered_push_sweeps_into_something_the_session_is_told_why():
    world = GridWorld(BAR_BESIDE_SQUARE)
    turn = (0, int(Primitive.ASTAR))
    chooser = PushChooser(world, Scripted(world, [turn]), Log(), SweepChecker(BAR_BESIDE_SQUARE, CELL, 0.0002))
    chosen = chooser.choose(list(BAR_BESIDE_SQUARE.initial), 0)
    assert isinstance(chosen, NoPush) and chosen.sweep_blocked
    assert chosen.reason.startswith("every push the planner offered was refused: object 0 astar: object 0 would sweep")


def test_a_push_the_arm_cannot_make_is_refused_and_the_next_best_is_taken():
    """The arm's path check refuses object 0's press-slip (out of reach, say): the planner is asked
    again with it masked out, object 1's push is taken with the press-slip that passed; with every
    offered push out of reach the session is told why (``out_of_reach``), not faulted mid-motion."""
    world = GridWorld(BAR_BESIDE_SQUARE)
    turn, away = (0, int(Primitive.ASTAR)), (1, int(Primitive.ASTAR))
    checked: list[int] = []

    def arm_path(obj, path, start):
        checked.append(obj)
        return f"press-slip of {obj}", ("waypoint 3: [0.49, 0.08, 0.00] m is not reachable" if obj == 0 else None)

    planner = Scripted(world, [turn, away])
    chosen = PushChooser(world, planner, Log(), arm_path=arm_path).choose(list(BAR_BESIDE_SQUARE.initial), 0)
    assert isinstance(chosen, PlannedPush) and (chosen.obj, chosen.prim) == away
    assert chosen.arm_path == "press-slip of 1" and planner.asked == [set(), {turn}]
    assert checked.count(0) >= 1  # every candidate path of object 0 was tried first
    alone = PushChooser(world, Scripted(world, [turn]), Log(), arm_path=arm_path).choose(list(BAR_BESIDE_SQUARE.initial), 0)
    assert isinstance(alone, NoPush) and alone.out_of_reach and "is not reachable" in alone.reason


def test_a_refused_push_is_dropped_by_the_next_move():
    world = GridWorld(BAR_BESIDE_SQUARE)
    state = world.state_from_poses(list(BAR_BESIDE_SQUARE.initial))
    legal = world.legal_mask(state)
    state.refused = frozenset({(0, int(Primitive.ASTAR))})
    assert legal[0, int(Primitive.ASTAR)] and not world.legal_mask(state)[0, int(Primitive.ASTAR)]
    assert not world.legal_mask(state.copy())[0, int(Primitive.ASTAR)]  # copies keep it
    moved = state.copy()
    assert world.step(moved, 1, int(Primitive.ASTAR)).legal
    assert moved.refused == frozenset()
