"""The planner wrapper that plans while the arm pushes (runtime.plan_ahead)."""

from __future__ import annotations

import threading

from npmo.policies.grid_world import GridWorld
from npmo.policies.problem import Problem
from npmo.runtime.plan_ahead import AheadPlanner, planning_key

PROBLEM = Problem(shapes=[((0, 0),), ((0, 0), (1, 0))], initial=[(5, 5, 0), (20, 20, 0)], target=[(10, 10, 0), (30, 30, 0)])


class Counting:
    """A planner that answers (calls, 0) and records the threads it ran on."""

    name = "counting"

    def __init__(self) -> None:
        self.calls = 0
        self.threads: list[str] = []

    def reset(self, world, seed=None) -> None:
        self.calls = 0

    def act(self, state):
        self.calls += 1
        self.threads.append(threading.current_thread().name)
        return (self.calls % 2, 0)


def test_the_plan_made_ahead_answers_the_state_it_was_made_from_and_nothing_else():
    world = GridWorld(PROBLEM)
    inner = Counting()
    planner = AheadPlanner(inner)
    s = world.initial_state()
    planner.plan_ahead(s)
    planner.settle()
    assert inner.calls == 1 and inner.threads == ["npmo-plan-ahead"]
    assert planner.act(s.copy()) == (1, 0) and inner.calls == 1 and planner.counts.used == 1  # no second call
    planner.plan_ahead(s)
    other = s.copy()
    other.steps += 1  # a different history: its own plan
    assert planning_key(other) != planning_key(s)
    assert planner.act(other) == (1, 0) and inner.calls == 3 and planner.counts.discarded == 1
    assert inner.threads[-1] != "npmo-plan-ahead"


def test_a_planner_that_fails_ahead_is_asked_again_where_its_error_is_handled():
    class Failing(Counting):
        def act(self, state):
            super().act(state)
            raise RuntimeError("planner broke")

    world = GridWorld(PROBLEM)
    planner = AheadPlanner(Failing())
    s = world.initial_state()
    planner.plan_ahead(s)
    try:
        planner.act(s)
    except RuntimeError as e:
        assert "planner broke" in str(e)
    else:
        raise AssertionError("the error of the fresh call was swallowed")
