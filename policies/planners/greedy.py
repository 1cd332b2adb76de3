"""Greedy baselines: ``greedy`` and ``greedy-k`` (k randomized greedy runs simulated ahead).

Greedy: A* for the first off-target object that has a path, else a random legal slide of an
off-target object (else any legal action). Randomized greedy visits the objects in a random
order instead of index order. ``greedy-k`` simulates k randomized greedy episodes from the
current state, keeps the best (success, then fewest moves, then reward) and follows it; when the
state it is given is not the one its plan predicted (closed loop: the push slipped), it plans
again from what it was given.
"""

from __future__ import annotations

import math
import time
from typing import Callable

import numpy as np

from ..grid_world import GridState, GridWorld, Primitive
from ..lower_bound import lower_bound
from ..problem import Action
from .base import Budget, SeededPlanner


def greedy_action(world: GridWorld, state: GridState, rng: np.random.Generator | None) -> Action | None:
    """One greedy decision; ``rng`` None means index order and the first legal slide."""
    at_target = world.at_target(state)
    off = [i for i in range(world.n) if not at_target[i]]
    if rng is not None:
        rng.shuffle(off)
    for i in off:
        if (i, int(Primitive.ASTAR)) not in state.refused and len(world.astar_path(state, i)) > 0:
            return i, int(Primitive.ASTAR)
    mask = world.legal_mask(state)
    slides = [(i, d) for i in off for d in range(4) if mask[i, d]]
    if not slides:
        slides = [(int(i), int(p)) for i, p in np.argwhere(mask)]
    if not slides:
        return None
    if rng is None:
        return slides[0]
    return slides[int(rng.integers(len(slides)))]


def play_out(world: GridWorld, state: GridState, choose: Callable[[GridWorld, GridState], Action | None],
             max_moves: float = math.inf) -> tuple[list[Action], GridState]:
    """Play ``choose`` on a copy of ``state`` until the episode ends, nothing is chosen, or it is
    clear (by the lower bound, checked every few moves) that it cannot finish within ``max_moves``
    (a simulation that cannot beat the best plan known is not worth finishing)."""
    sim = state.copy()
    actions: list[Action] = []
    while not sim.done and len(actions) < max_moves:
        if max_moves < math.inf and len(actions) % 4 == 0:
            if len(actions) + lower_bound(world.problem.shapes, sim.poses, world.targets) > max_moves:
                break
        action = choose(world, sim)
        if action is None:
            break
        world.step(sim, *action)
        actions.append(action)
    return actions, sim


def rollout(world: GridWorld, state: GridState, rng: np.random.Generator | None) -> tuple[list[Action], GridState]:
    """Play greedy decisions on a copy of ``state`` until the episode ends or nothing is legal."""
    return play_out(world, state, lambda w, s: greedy_action(w, s, rng))


def _score(final: GridState) -> tuple[int, int, int]:
    return (int(final.success), -final.steps, final.total_reward)


class GreedyPlanner(SeededPlanner):
    name = "greedy"

    def act(self, state: GridState) -> Action | None:
        world = self._world_to_push_in()
        return None if world is None else greedy_action(world, state, self.rng)


DEFAULT_K = 10  # greedy-k's randomized runs per plan: the one default every command and config uses


class GreedyKPlanner(SeededPlanner):
    """Best of k randomized greedy episodes simulated ahead (:data:`DEFAULT_K` by default)."""

    name = "greedy-k"

    def __init__(self, k: int = DEFAULT_K, budget: Budget = Budget()):
        if k < 1:
            raise ValueError("greedy-k needs k >= 1")
        super().__init__(budget)
        self.k = k
        self._plan: list[Action] = []
        self._expected: list[bytes] = []  # layout key before each planned action

    def reset(self, world: GridWorld, seed: int | None = None) -> None:
        super().reset(world, seed)
        self._plan, self._expected = [], []

    def act(self, state: GridState) -> Action | None:
        world = self._world_to_push_in()
        if world is None:
            return None
        key = state.layout_key()
        if self._plan and self._expected[0] == key:
            self._expected.pop(0)
            return self._plan.pop(0)
        self._replan(world, state)
        if not self._plan:
            return None
        self._expected.pop(0)
        return self._plan.pop(0)

    def _replan(self, world: GridWorld, state: GridState) -> None:
        deadline = None if self.budget.seconds is None else time.perf_counter() + self.budget.seconds
        best: tuple[int, int, int] | None = None
        best_actions: list[Action] = []
        moves = 0
        for run in range(self.k):
            actions, final = rollout(world, state, None if run == 0 else self.rng)  # run 0: plain greedy
            moves += len(actions)
            if best is None or _score(final) > best:
                best, best_actions = _score(final), actions
            if deadline is not None and time.perf_counter() > deadline:
                break
            if self.budget.nodes is not None and moves >= self.budget.nodes:
                break
        # Record the layout expected before each planned action, to notice a deviation later.
        sim = state.copy()
        expected: list[bytes] = []
        for action in best_actions:
            expected.append(sim.layout_key())
            world.step(sim, *action)
        self._plan, self._expected = list(best_actions), expected
