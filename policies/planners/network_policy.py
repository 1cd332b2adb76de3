"""The policy network alone as a planner (the paper's PPO, IL and PPO+IL rows: no search), and the
Q-network alone (its DQN row: the masked argmax of Q, ``q_network.QEvaluator``'s priors).

Each decision takes the most probable legal action under the network's masked policy; the LSTM
state carries the episode's history from one decision to the next. When the state is not the one
the last action predicted (closed loop: a push slipped), the history is kept: the network was
trained on what it saw, and it sees the new state now.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..grid_world import GridState, GridWorld, decode_action
from ..problem import Action
from .base import Budget, SeededPlanner

WEIGHTS_DIR = Path(__file__).resolve().parent.parent / "weights"
# Shipped checkpoints by training stage (policies/weights/MODEL_CARD.md).
SHIPPED_WEIGHTS = {"il": "il.safetensors", "ppo": "ppo.safetensors", "ppo-il": "ppo_il.safetensors",
                   "dqn": "dqn.safetensors"}
Q_STAGES = frozenset({"dqn"})  # stages whose checkpoint is a Q-network (NetConfig.kind "q")


def shipped_weights(stage: str) -> Path:
    """Path of the shipped checkpoint of ``stage`` ("il", "ppo", "ppo-il" or "dqn")."""
    path = WEIGHTS_DIR / SHIPPED_WEIGHTS[stage]
    if not path.is_file():
        raise FileNotFoundError(f"no shipped {stage} network weights at {path}")
    return path


def load_evaluator(weights: str | Path | None, stage: str):
    """A NetworkEvaluator (a QEvaluator for a Q-network stage) on ``weights`` or, when None, on the
    shipped checkpoint of ``stage``; a checkpoint of the other kind is a one-line ValueError."""
    from ..network import NetworkEvaluator
    from ..q_network import QEvaluator

    path = Path(weights) if weights else shipped_weights(stage)
    if not path.is_file():
        raise FileNotFoundError(f"no network weights at {path}")
    return (QEvaluator if stage in Q_STAGES else NetworkEvaluator).from_checkpoint(path)


class NetworkPolicyPlanner(SeededPlanner):
    """Argmax of the masked policy head, one forward pass per decision."""

    def __init__(self, evaluator, budget: Budget = Budget(), name: str = "net"):
        super().__init__(budget)
        self.evaluator = evaluator
        self.name = name
        self._hidden = None
        self._prev: Action | None = None

    def max_objects(self) -> int | None:
        return self.evaluator.slots

    def reset(self, world: GridWorld, seed: int | None = None) -> None:
        super().reset(world, seed)
        self._hidden, self._prev = None, None

    def act(self, state: GridState) -> Action | None:
        world = self._world_to_push_in()
        if world is None:
            return None
        priors, _value, self._hidden = self.evaluator.evaluate(world, state, self._hidden, self._prev)
        if not priors.any():
            return None
        self._prev = decode_action(int(np.argmax(priors)))
        return self._prev


def network_policy(stage: str, weights: str | None = None, budget: Budget = Budget()) -> NetworkPolicyPlanner:
    return NetworkPolicyPlanner(load_evaluator(weights, stage), budget, name=f"net-{stage}")
