"""Planners behind one interface, by name (``make_planner("greedy-k")``)."""

from __future__ import annotations

from typing import Callable

from .base import Budget, Planner, RandomPlanner
from .greedy import GreedyKPlanner, GreedyPlanner

PLANNERS: dict[str, Callable[..., Planner]] = {
    "random": RandomPlanner,
    "greedy": GreedyPlanner,
    "greedy-k": GreedyKPlanner,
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
