"""Planners behind one interface, by name (``make_planner("greedy-k")``)."""

from __future__ import annotations

from typing import Callable

from .base import Budget, Planner, RandomPlanner
from .greedy import GreedyKPlanner, GreedyPlanner
from .mcts import MCTSConfig, MCTSPlanner, network_mcts


def _mcts_random(budget: Budget = Budget(), **options) -> MCTSPlanner:
    """The paper's MCTS+Random baseline: uniform expansion and uniformly random rollouts."""
    return MCTSPlanner(MCTSConfig(prior="uniform", rollout="random", **options), budget, name="mcts-random")


def _mcts_heuristic(budget: Budget = Budget(), **options) -> MCTSPlanner:
    """MCTS with the lower-bound-aware heuristic prior and randomized greedy rollouts."""
    return MCTSPlanner(MCTSConfig(**options), budget, name="mcts-heuristic")

PLANNERS: dict[str, Callable[..., Planner]] = {
    "random": RandomPlanner,
    "greedy": GreedyPlanner,
    "greedy-k": GreedyKPlanner,
    "mcts": network_mcts,
    "mcts-heuristic": _mcts_heuristic,
    "mcts-random": _mcts_random,
}


class UnknownPlannerError(ValueError):
    pass


def make_planner(name: str, budget: Budget = Budget(), **options) -> Planner:
    try:
        factory = PLANNERS[name]
    except KeyError:
        raise UnknownPlannerError(f"unknown planner {name!r}; choose one of {', '.join(sorted(PLANNERS))}") from None
    return factory(budget=budget, **options)


__all__ = ["Budget", "Planner", "PLANNERS", "make_planner", "UnknownPlannerError"]
