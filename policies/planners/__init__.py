"""Planners behind one interface, by name (``make_planner("greedy-k")``)."""

from __future__ import annotations

from typing import Callable

from npmo.quoting import shown

from .base import Budget, Planner, RandomPlanner
from .greedy import DEFAULT_K as DEFAULT_GREEDY_K, GreedyKPlanner, GreedyPlanner
from .mcts import DEFAULT_DECISION_SECONDS, UNSOLVED_EXTENSION, MCTSConfig, MCTSPlanner, network_mcts
from .network_policy import network_policy


def _mcts_random(budget: Budget = Budget(), **options) -> MCTSPlanner:
    """The paper's MCTS+Random baseline: uniform expansion and uniformly random rollouts."""
    return MCTSPlanner(MCTSConfig(prior="uniform", rollout="random", **options), budget, name="mcts-random")


def _mcts_heuristic(budget: Budget = Budget(), **options) -> MCTSPlanner:
    """MCTS with the lower-bound-aware heuristic prior and randomized greedy rollouts."""
    return MCTSPlanner(MCTSConfig(**options), budget, name="mcts-heuristic")


def _stage(factory, stage: str):
    def make(budget: Budget = Budget(), **options):
        return factory(budget=budget, stage=stage, **options)

    make.__doc__ = f"{factory.__name__} with the shipped {stage} weights"
    return make


# The paper's Table II rows by our names: PPO, IL, PPO+IL, DQN (network alone), MCTS+Random,
# MCTS+DQN, MCTS+PPO, MCTS+PPO+IL (``mcts``, the default), and the baselines.
PLANNERS: dict[str, Callable[..., Planner]] = {
    "random": RandomPlanner,
    "greedy": GreedyPlanner,
    "greedy-k": GreedyKPlanner,
    "mcts": network_mcts,
    "mcts-ppo": _stage(network_mcts, "ppo"),
    "mcts-dqn": _stage(network_mcts, "dqn"),
    "net-il": _stage(network_policy, "il"),
    "net-ppo": _stage(network_policy, "ppo"),
    "net-ppo-il": _stage(network_policy, "ppo-il"),
    "net-dqn": _stage(network_policy, "dqn"),
    "mcts-heuristic": _mcts_heuristic,
    "mcts-random": _mcts_random,
}


class UnknownPlannerError(ValueError):
    pass


def make_planner(name: str, budget: Budget = Budget(), **options) -> Planner:
    try:
        factory = PLANNERS[name]
    except KeyError:
        raise UnknownPlannerError(f"unknown planner {shown(name)}; choose one of {', '.join(sorted(PLANNERS))}") from None
    return factory(budget=budget, **options)


# What "the planner's own" per-decision budget is, for help texts (the numbers live in mcts.py).
DEFAULT_BUDGET_NOTE = (f"the MCTS planners {DEFAULT_DECISION_SECONDS:g} s, {UNSOLVED_EXTENSION:g}x while no solution "
                       "is known at the start of an episode")

__all__ = ["Budget", "DEFAULT_BUDGET_NOTE", "DEFAULT_GREEDY_K", "Planner", "PLANNERS", "make_planner",
           "UnknownPlannerError"]
