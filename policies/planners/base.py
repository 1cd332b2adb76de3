"""The planner interface: ``reset(world, seed)`` once per episode, then ``act(state)`` per decision.

A planner sees the grid world (rules and static tables) and the current state, and returns one
action ``(object, primitive)``, or ``None`` when it will not push: the instance is provably
infeasible (see ``GridWorld.infeasible_objects``) or nothing is legal. Planners never mutate the
state they are given; they copy it to look ahead.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np

from ..grid_world import GridState, GridWorld
from ..observation import TooManyObjectsError
from ..warm_up import compile_kernels
from ..problem import Action


@dataclass(frozen=True)
class Budget:
    """Limits per decision; a planner stops looking ahead at whichever comes first."""

    seconds: float | None = None
    nodes: int | None = None


class Planner(Protocol):
    name: str

    def reset(self, world: GridWorld, seed: int | None = None) -> None: ...

    def act(self, state: GridState) -> Action | None: ...


def random_action(world: GridWorld, state: GridState, rng: np.random.Generator) -> Action | None:
    """A uniformly random legal action, or None when nothing is legal."""
    legal = np.argwhere(world.legal_mask(state))
    if len(legal) == 0:
        return None
    obj, prim = legal[rng.integers(len(legal))]
    return int(obj), int(prim)


class SeededPlanner:
    """What every planner here shares: a budget, the world it was reset on, a seeded generator,
    and the refusal to push on a provably infeasible instance."""

    name = "planner"

    def __init__(self, budget: Budget = Budget()):
        self.budget = budget
        self.world: GridWorld | None = None
        self.rng = np.random.default_rng()

    def max_objects(self) -> int | None:
        """The most objects this planner takes (a network's object slots), None for any number."""
        return None

    def reset(self, world: GridWorld, seed: int | None = None) -> None:
        limit = self.max_objects()
        if limit is not None and world.n > limit:  # refused here, before a session moves, not mid-search
            raise TooManyObjectsError(f"planner {self.name} takes at most {limit} objects (its network's object "
                                      f"slots), the problem has {world.n}; choose mcts-heuristic or greedy-k, "
                                      "which take any number")
        compile_kernels()  # before the first decision, so that no budget pays for numba's compilation
        self.world = world
        self.rng = np.random.default_rng(seed)

    def _world_to_push_in(self) -> GridWorld | None:
        """The world, or None when the instance is provably infeasible (then nothing is pushed)."""
        if self.world is None:
            raise RuntimeError(f"{self.name}: call reset(world) before act(state)")
        return None if self.world.infeasible_objects() else self.world


class RandomPlanner(SeededPlanner):
    """Uniformly random legal action."""

    name = "random"

    def act(self, state: GridState) -> Action | None:
        world = self._world_to_push_in()
        return None if world is None else random_action(world, state, self.rng)
