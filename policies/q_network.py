"""SceneMover's Q-network (the paper's DQN and MCTS+DQN rows, ref. wang2020scene) on npmo's trunk.

SceneMover scores every (object, move) of a scene with a Q-value from a CNN over the scene's maps
and an LSTM over the episode's history, and plays the best legal one. Here the trunk is the
policy-value network's (:mod:`npmo.policies.network`: the same masks, CNN, finished flags,
previous action and LSTM cell), so that every row of Table II has the same encoder, and its two
heads are read as a dueling Q-head (Wang et al. 2016): the value head gives the state's value
V(s) (already in reward units), the policy head the advantages A(s, a), and

    Q(s, a) = V(s) + value_scale * (A(s, a) - mean of A over the legal actions)

in the grid world's reward units. Illegal actions get -inf, so the masked argmax never picks one.
A Q-network is a :class:`~npmo.policies.network.PolicyValueNet` whose ``config.kind`` is
``Q_VALUES``; its checkpoints are the same safetensors format, and each loader asks for the kind
it needs (a policy checkpoint handed to the DQN rows, or a DQN one to the policy rows, is refused
in one line).

For planners, :class:`QEvaluator` is the ``NetworkEvaluator`` interface that the network-alone
planner and MCTS call: the priors are the softmax of the legal Q-values at ``PRIOR_TEMPERATURE``
reward units (their argmax is the greedy action: ``net-dqn``; a prior for the search:
``mcts-dqn``), and the value is the largest legal Q (the MCTS here backs up rollout returns, not
network values, so the search reads only the priors).
"""

from __future__ import annotations

import numpy as np
import torch

from .grid_world import NUM_PRIMITIVES, GridState, GridWorld
from .network import Q_VALUES, NetConfig, NetworkEvaluator, PolicyValueNet, make_config

# Reward units per e-fold of the prior: a 5-point Q gap (an arrival's +4 and a move's -1) is a
# factor e, so the search still tries the runner-up moves of a network that is not sure.
PRIOR_TEMPERATURE = 5.0


def q_config(arch: str = "paper", **overrides) -> NetConfig:
    """The architecture ``arch`` as a Q-network."""
    return make_config(arch, kind=Q_VALUES, **overrides)


def q_from_heads(logits: torch.Tensor, value: torch.Tensor, scale: float) -> torch.Tensor:
    """Dueling Q-values ``(..., 5N)`` from the masked advantage logits (illegal: -inf) and the value
    ``(...)``: the advantages centred on their mean over the legal actions; illegal actions -inf."""
    legal = torch.isfinite(logits)
    adv = torch.where(legal, logits, torch.zeros_like(logits))
    mean = adv.sum(-1, keepdim=True) / legal.sum(-1, keepdim=True).clamp(min=1)
    q = value.unsqueeze(-1) + scale * (adv - mean)
    return q.masked_fill(~legal, float("-inf"))


def q_step(net: PolicyValueNet, grid, targets, finished, prev_action, legal, hidden=None):
    """One step of a batch (as ``forward_grids``) -> ``(Q (B, 5N), new hidden)``."""
    logits, value, hidden = net.forward_grids(grid, targets, finished, prev_action, legal, hidden)
    return q_from_heads(logits, value, net.config.value_scale), hidden


def q_sequence(net: PolicyValueNet, batch: dict) -> torch.Tensor:
    """Q-values ``(T, B, 5N)`` of a collated batch of whole episodes (``dataset.collate``), the LSTM
    run from each episode's first frame (the CNN on the valid frames only)."""
    logits, values = net.forward_sequence(batch["grids"], batch["targets"], batch["finished"], batch["prev"],
                                          batch["legal"], batch["valid"])
    return q_from_heads(logits, values, net.config.value_scale)


def masked_argmax(q: torch.Tensor) -> torch.Tensor:
    """The greedy action of each row of masked Q-values (illegal at -inf: never chosen while
    anything is legal)."""
    return q.argmax(-1)


class QEvaluator(NetworkEvaluator):
    """A Q-network as the planners see a policy network: priors ``softmax(Q / temperature)`` over the
    legal actions (zero elsewhere), the value ``max Q``, the LSTM state carried along."""

    kind = Q_VALUES

    def __init__(self, net: PolicyValueNet, threads: int | None = 1, temperature: float = PRIOR_TEMPERATURE):
        if net.config.kind != Q_VALUES:
            raise ValueError(f"a QEvaluator needs a Q-network, not a {net.config.kind} one")
        super().__init__(net, threads)
        self.temperature = temperature

    @torch.no_grad()
    def q_values(self, world: GridWorld, state: GridState, hidden=None, prev_action=None):
        """``(Q (N, 5) float64, illegal -inf; new hidden)`` of one state."""
        _legal, logits, value, new_hidden = self.forward(world, state, hidden, prev_action)
        q = q_from_heads(logits, value, self.net.config.value_scale)[0].double().numpy()
        return q.reshape(self.slots, NUM_PRIMITIVES)[: world.n], new_hidden

    def evaluate(self, world: GridWorld, state: GridState, hidden=None, prev_action=None):
        """``(priors (N, 5) summing to 1 over the legal actions, max Q, new hidden)``; nothing legal:
        zero priors and value 0."""
        q, new_hidden = self.q_values(world, state, hidden, prev_action)
        legal = np.isfinite(q)
        priors = np.zeros_like(q)
        if not legal.any():
            return priors, 0.0, new_hidden
        best = q[legal].max()
        priors[legal] = np.exp((q[legal] - best) / self.temperature)
        return priors / priors.sum(), float(best), new_hidden
