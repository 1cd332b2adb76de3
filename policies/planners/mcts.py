"""Monte Carlo tree search over the grid world (the paper's high-level policy), as data in and out.

One search: from a root state, repeat *select* (PUCT: value + c * prior * sqrt(N) / (1 + n)),
*expand* (the legal actions, with priors from a prior function: the policy network, a heuristic
or uniform), *evaluate* (a rollout to the end of the episode with a rollout policy) and *back up*
(max-backup: a node's value is the best return found below it, discounted by one step per move).
The objective is the one the benchmark scores: success first, then fewest moves. So values are
``-(moves still to make)`` for a found solution and a large negative number, less the final lower
bound, for an episode that failed.

The lower bound (grid-world.md) makes the search stop early: a solution whose length equals the
bound from the root is optimal, and no more search can improve it. The best solution found is the
*incumbent*; the planner follows it move by move, searching again (reusing the tree) only while
it is not proven optimal, or when the state is not the one it predicted (the push slipped).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from ..grid_world import GridState, GridWorld, Primitive, decode_action
from ..lower_bound import lower_bound
from ..problem import Action
from .base import Budget, SeededPlanner, random_action
from .greedy import greedy_action, play_out

UNSOLVED = -1000.0  # the value of a failed episode, less its final lower bound (see _value_of)
MOVE_VALUE = 1.0  # what one move costs: a node's value is its best child's, one move worse
# Budget per decision, where neither the caller's Budget nor the config sets one (MCTSConfig).
DEFAULT_DECISION_SECONDS = 1.0
DEFAULT_DECISION_SIMULATIONS = 400
# The first decisions of an episode may search this many times longer while no solution is known.
UNSOLVED_EXTENSION = 5.0
# Heuristic prior weights (relative: normalised over the legal actions when a node is expanded).
PRIOR_ASTAR = 4.0  # an A* move straight to the target
PRIOR_BLOCKER_SLIDE = 2.0  # a slide of an object in another's way (see _blocking_objects)
PRIOR_OFF_TARGET_SLIDE = 0.5  # a slide of any other off-target object
HOME_SLIDE_WEIGHT = 0.05  # a slide of an object that is already home
NETWORK_PRIOR_MIX = 0.5  # the heuristic prior's share where a policy network guides the search
FIRST_PLAY_URGENCY = 0.1  # an unexpanded action's value estimate: this far below its parent's
BLOCKER_SLIDE_CHANCE = 0.8  # the unstick/defer rollouts' chance of sliding an object in the way
ROLLOUT_UCB_C = 0.5  # exploration constant of the bandit over rollout policies (RolloutChoice)
PARTIAL_ROLLOUT_SCORE = 0.5  # a failed rollout's bandit score: this times the fraction of objects home
# The blocking-object test (rollouts, heuristic prior) treats an object whose A* legality the cheap
# tests leave open and a full search cannot settle within this many poses as stuck (the tree's own
# expansions are exact).
ROLLOUT_SEARCH_LIMIT = 600
GREEDY_ROLLOUTS = ("plain", "unstick", "defer")


class PolicyEvaluator(Protocol):
    """A policy-value network as search uses it (``network.NetworkEvaluator``)."""

    slots: int  # the most objects its input and action layout hold

    def evaluate(self, world: GridWorld, state: GridState, hidden=None,
                 prev_action: Action | None = None) -> tuple[np.ndarray, float, object]: ...


class PriorFn(Protocol):
    """Maps (world, node being expanded, legal mask) to (N, 5) non-negative weights over legal
    actions (it may keep per-node data on the node, as the network its LSTM state). ``evaluator``:
    the policy network behind it, where one guides the search (its rollouts may use it too)."""

    @property
    def evaluator(self) -> PolicyEvaluator | None: ...

    def __call__(self, world: GridWorld, node: "Node", mask: np.ndarray) -> np.ndarray: ...


@dataclass(frozen=True)
class MCTSConfig:
    simulations: int = DEFAULT_DECISION_SIMULATIONS  # per decision, at most (times unsolved_extension while nothing solves it)
    seconds: float | None = DEFAULT_DECISION_SECONDS  # per decision, at most (likewise)
    c_puct: float = 1.0
    prior: str = "heuristic"  # "heuristic" | "uniform" | "network"
    # "greedy": a bandit over "plain", "unstick", "defer" (and "network", sampling the policy
    # network, where one guides the search); or one of those alone; or "random"
    rollout: str = "greedy"
    network_rollouts: bool = True  # the bandit may also roll out with the guiding network's policy
    home_slide_weight: float = HOME_SLIDE_WEIGHT  # prior weight of sliding an object that is already home
    followup_fraction: float = 0.05  # budget share of a decision that already follows a found solution
    # Budget multiple of the first decisions of an episode while no solution is known: a move
    # committed blind is what loses episodes, and once a plan exists later decisions are cheap.
    unsolved_extension: float = UNSOLVED_EXTENSION
    extended_searches: int = 2  # decisions per episode that may use the extension

    def decision_limits(self, budget: Budget) -> tuple[float | None, int]:
        """(seconds, simulations) of one decision: the caller's ``budget`` where it sets them, else
        this config's. The one place the per-decision budget is resolved (extended by
        ``unsolved_extension`` while no solution is known, cut by ``followup_fraction`` after)."""
        seconds = budget.seconds if budget.seconds is not None else self.seconds
        return seconds, budget.nodes if budget.nodes is not None else self.simulations


@dataclass
class Node:
    state: GridState
    parent: "Node | None" = None
    action: Action | None = None
    prior: float = 1.0
    children: dict[Action, "Node"] = field(default_factory=dict)
    visits: int = 0
    value: float = -math.inf  # best (max-backup) value found below this node (none yet: -inf)
    expanded: bool = False
    pending: list[tuple[Action, float]] = field(default_factory=list)  # unexpanded (action, prior)
    hidden: object = None  # the policy network's recurrent state after this node, where one is used


@dataclass(frozen=True)
class SearchResult:
    """What one search returns: the move to make, why, and the best full plan it found."""

    action: Action | None
    plan: list[Action]  # best complete solution from the root (empty when none found)
    plan_optimal: bool  # the plan's length equals the root's lower bound
    root_lower_bound: int
    simulations: int
    visits: dict[Action, int]
    root: Node


def heuristic_prior(world: GridWorld, state: GridState, mask: np.ndarray,
                    home_slide_weight: float = HOME_SLIDE_WEIGHT) -> np.ndarray:
    """A* moves first; slides of objects that sit on another object's target next; other slides
    of off-target objects after; sliding an object that is home last."""
    home = world.at_target(state)
    w = np.zeros(mask.shape, dtype=float)
    blocking = _blocking_objects(world, state)
    for i in range(world.n):
        if mask[i, Primitive.ASTAR]:
            w[i, Primitive.ASTAR] = PRIOR_ASTAR
        slide = home_slide_weight if home[i] else (PRIOR_BLOCKER_SLIDE if blocking[i] else PRIOR_OFF_TARGET_SLIDE)
        w[i, :4] = np.where(mask[i, :4], slide, 0.0)
    return w


def uniform_prior(world: GridWorld, state: GridState, mask: np.ndarray) -> np.ndarray:
    return mask.astype(float)


class HeuristicPrior:
    """:func:`heuristic_prior` as a search's prior function (no network)."""

    evaluator: PolicyEvaluator | None = None

    def __init__(self, home_slide_weight: float = HOME_SLIDE_WEIGHT):
        self.home_slide_weight = home_slide_weight

    def __call__(self, world: GridWorld, node: "Node", mask: np.ndarray) -> np.ndarray:
        return heuristic_prior(world, node.state, mask, self.home_slide_weight)


class UniformPrior:
    """Every legal action alike (the paper's MCTS+Random)."""

    evaluator: PolicyEvaluator | None = None

    def __call__(self, world: GridWorld, node: "Node", mask: np.ndarray) -> np.ndarray:
        return uniform_prior(world, node.state, mask)


def _blocking_objects(world: GridWorld, state: GridState) -> np.ndarray:
    """Objects in the way: on another off-target object's target footprint, or on the cells that
    object's walls-only path would sweep when it has no path now (what must move first)."""
    flat = state.grid.reshape(-1)
    home = world.at_target(state)
    out = np.zeros(world.n, dtype=bool)
    for j in range(world.n):
        if home[j]:
            continue
        x, y, r = world.targets[j]
        offs = world.offsets[j, r, : world.counts[j, r]]
        vals = state.grid[x + offs[:, 0], y + offs[:, 1]]
        if not (state.walls_blocked[j] or world.astar_legal(state, j, max_expansions=ROLLOUT_SEARCH_LIMIT)):
            swept = world.walls_only_swept_cells(j, state.poses[j])
            vals = np.concatenate([vals, flat[swept]])
        objs = np.unique(vals[vals >= 2]) - 2
        out[objs[objs != j]] = True
    return out


def _rollout(world: GridWorld, state: GridState, rng: np.random.Generator, kind: str,
             max_moves: float = math.inf) -> tuple[list[Action], GridState]:
    """A simulation with the rollout policy ``kind``: "random", "plain" (randomized greedy),
    "unstick" or "defer" (see their functions), cut short when it cannot finish in ``max_moves``."""
    policies = {"random": random_action, "plain": greedy_action, "unstick": _greedy_unstick_action,
                "defer": _greedy_defer_action}
    policy = policies[kind]
    return play_out(world, state, lambda w, s: policy(w, s, rng), max_moves)


def _off_target_shuffled(world: GridWorld, state: GridState, rng: np.random.Generator) -> list[int]:
    home = world.at_target(state)
    off = [i for i in range(world.n) if not home[i]]
    rng.shuffle(off)
    return off


def _blocker_slide(world: GridWorld, state: GridState, rng: np.random.Generator,
                   chance: float = BLOCKER_SLIDE_CHANCE) -> Action | None:
    """With probability ``chance``, a random slide of an object in the way (``_blocking_objects``;
    home objects too: one at a narrow entrance must step aside and come back), else None."""
    if rng.random() >= chance:
        return None
    blocking = _blocking_objects(world, state)
    slides = [(int(i), d) for i in np.flatnonzero(blocking) for d in range(4) if world.can_slide(state, int(i), d)]
    return slides[int(rng.integers(len(slides)))] if slides else None


def _greedy_unstick_action(world: GridWorld, state: GridState, rng: np.random.Generator) -> Action | None:
    """Randomized greedy that, when no off-target object has a path, mostly slides an object in
    the way instead of a random off-target object (which never frees a home object's entrance)."""
    for i in _off_target_shuffled(world, state, rng):
        if world.astar_legal(state, i):
            return i, int(Primitive.ASTAR)
    return _blocker_slide(world, state, rng) or greedy_action(world, state, rng)


def _greedy_defer_action(world: GridWorld, state: GridState, rng: np.random.Generator) -> Action | None:
    """Randomized greedy that defers objects whose target lies on another off-target object's
    walls-only path (going home there first would seal that object's way: the deadlock plain
    greedy walks into). Deferred objects go home only when nothing else can and no object in the
    way steps aside."""
    off = _off_target_shuffled(world, state, rng)
    swept = {j: world.walls_only_swept_cells(j, state.poses[j]) for j in off}
    first: list[int] = []
    deferred: list[int] = []
    for i in off:
        target_cells = world.target_cells_flat[i]
        on_a_path = any(np.isin(target_cells, swept[j], assume_unique=True).any() for j in off if j != i)
        (deferred if on_a_path else first).append(i)
    for i in first:
        if world.astar_legal(state, i):
            return i, int(Primitive.ASTAR)
    action = _blocker_slide(world, state, rng)
    if action is not None:
        return action
    for i in deferred:
        if world.astar_legal(state, i):
            return i, int(Primitive.ASTAR)
    return greedy_action(world, state, rng)


def _network_rollout(world: GridWorld, node: Node, evaluator: PolicyEvaluator, rng: np.random.Generator,
                     max_moves: float = math.inf) -> tuple[list[Action], GridState]:
    """A simulation sampling the policy network's masked policy (the paper's rollout), the LSTM
    carried from the node's parent along the simulated moves."""
    hidden = node.parent.hidden if node.parent is not None else None
    prev = node.action

    def choose(w: GridWorld, s: GridState) -> Action | None:
        nonlocal hidden, prev
        priors, _value, hidden = evaluator.evaluate(w, s, hidden, prev)
        flat = priors.reshape(-1)
        total = flat.sum()
        if total <= 0:
            return None
        k = int(rng.choice(flat.size, p=flat / total))
        prev = decode_action(k)
        return prev

    return play_out(world, node.state, choose, max_moves)


class RolloutChoice:
    """Which rollout policy to simulate with: UCB1 over the kinds, scored 1 for a rollout that
    solved the episode and half the fraction of objects home otherwise. Instances differ in which
    policy works (plain greedy is cheap and often enough; "unstick" and "defer" untangle different
    deadlocks but cost more), so the planner learns it per episode instead of alternating blindly."""

    def __init__(self, kinds: tuple[str, ...] = GREEDY_ROLLOUTS, c: float = ROLLOUT_UCB_C):
        self.kinds = kinds
        self.c = c
        self.total = {k: 0.0 for k in kinds}
        self.count = {k: 0 for k in kinds}

    def pick(self) -> str:
        for k in self.kinds:
            if self.count[k] == 0:
                return k
        n = sum(self.count.values())
        return max(self.kinds, key=lambda k: self.total[k] / self.count[k] + self.c * math.sqrt(math.log(n) / self.count[k]))

    def record(self, kind: str, score: float) -> None:
        self.total[kind] += score
        self.count[kind] += 1


def _value_of(world: GridWorld, final: GridState, moves: int) -> float:
    """``-(moves)`` for a solution; for a failure, a large negative number less the moves the
    lower bound says were still missing at the end (so failing branches that got further rank
    higher, and the move chosen without any solution in hand is still informed)."""
    if final.success:
        return -float(moves)
    return UNSOLVED - float(lower_bound(world.problem.shapes, final.poses, world.targets))


class Search:
    """One tree over one world; ``run`` grows it from ``root`` within a budget."""

    def __init__(self, world: GridWorld, config: MCTSConfig, prior_fn: PriorFn, rng: np.random.Generator,
                 rollout_choice: RolloutChoice | None = None):
        self.world = world
        self.config = config
        self.prior_fn = prior_fn
        self.rng = rng
        self.evaluator = prior_fn.evaluator  # the policy network, where one guides the search
        self.rollout_choice = rollout_choice or RolloutChoice()
        self.v_min = math.inf
        self.v_max = -math.inf

    def _expand(self, node: Node) -> None:
        node.expanded = True
        if node.state.done:
            return
        mask = self.world.legal_mask(node.state)
        weights = self.prior_fn(self.world, node, mask)
        total = weights.sum()
        if total <= 0:
            return
        pairs = [((int(i), int(p)), float(weights[i, p] / total)) for i, p in np.argwhere(weights > 0)]
        pairs.sort(key=lambda ap: -ap[1])
        node.pending = pairs

    def _normalised(self, v: float) -> float:
        if v == -math.inf:
            return 0.0
        if self.v_max <= self.v_min:
            return 0.5
        return (v - self.v_min) / (self.v_max - self.v_min)

    def _select_child(self, node: Node) -> tuple[Action, float, Node | None]:
        """Best by PUCT among expanded children and the best-prior unexpanded action."""
        sqrt_n = math.sqrt(node.visits + 1)
        best: tuple[Action, float, Node | None] | None = None
        best_score = -math.inf
        for action, child in node.children.items():
            q = self._normalised(child.value - MOVE_VALUE)
            score = q + self.config.c_puct * child.prior * sqrt_n / (1 + child.visits)
            if score > best_score:
                best, best_score = (action, child.prior, child), score
        if node.pending:
            action, prior = node.pending[0]
            q = self._normalised(node.value) - FIRST_PLAY_URGENCY  # a bit below the parent
            score = q + self.config.c_puct * prior * sqrt_n
            if score > best_score:
                best = (action, prior, None)
        assert best is not None, "simulate selects only at a node with children or pending actions"
        return best

    def simulate(self, root: Node, limit: float = math.inf) -> tuple[list[Action], float]:
        """One selection-expansion-rollout-backup pass; returns (actions from root, value).
        ``limit``: the incumbent's length; rollouts that cannot beat it are cut short."""
        node, path = root, []
        while True:
            if not node.expanded:
                self._expand(node)
            if node.state.done or (not node.children and not node.pending):
                break
            action, prior, child = self._select_child(node)
            path.append(action)
            if child is None:
                node.pending.pop(0)
                state = node.state.copy()
                self.world.step(state, *action)
                child = Node(state, node, action, prior)
                node.children[action] = child
                node = child
                break
            node = child
        kind = self.config.rollout
        if kind == "greedy":  # one of the rollout policies, as the bandit picks
            kind = self.rollout_choice.pick()
        if kind == "network":
            assert self.evaluator is not None, "network rollouts need a prior function with an evaluator"
            rollout, final = _network_rollout(self.world, node, self.evaluator, self.rng, limit - len(path) - 1)
        else:
            rollout, final = _rollout(self.world, node.state, self.rng, kind, limit - len(path) - 1)
        value = _value_of(self.world, final, len(rollout))
        if self.config.rollout == "greedy":
            home = float(self.world.at_target(final).mean())
            self.rollout_choice.record(kind, 1.0 if final.success else PARTIAL_ROLLOUT_SCORE * home)
        actions = path + rollout
        # back up: the value at each ancestor is one move worse per step
        v = value
        n: Node | None = node
        while n is not None:
            n.visits += 1
            if v > n.value:
                n.value = v
            self.v_min = min(self.v_min, v)
            self.v_max = max(self.v_max, v)
            v = v - MOVE_VALUE if v > UNSOLVED else v
            n = n.parent
        return actions, value


def run_search(world: GridWorld, root: Node, config: MCTSConfig, prior_fn: PriorFn, rng: np.random.Generator,
               incumbent: list[Action] | None = None, budget: Budget = Budget(),
               rollout_choice: RolloutChoice | None = None, extension: float = 1.0) -> SearchResult:
    """Grow the tree from ``root`` until the budget is spent or a provably optimal plan is found.
    While no solution is in hand the budget is ``extension`` times longer."""
    lb = lower_bound(world.problem.shapes, root.state.poses, world.targets)
    best = list(incumbent) if incumbent else []
    best_len = len(best) if best else math.inf
    search = Search(world, config, prior_fn, rng, rollout_choice)
    seconds, max_sims = config.decision_limits(budget)
    ext = 1.0 if best else max(1.0, extension)
    start = time.perf_counter()
    sims = 0
    while best_len > lb:
        actions, value = search.simulate(root, min(best_len, world.t_max - root.state.steps + 1))
        sims += 1
        if value > UNSOLVED and len(actions) < best_len:
            best, best_len = actions, len(actions)
        limit = 1.0 if best else ext
        if sims >= max_sims * limit or (seconds is not None and time.perf_counter() - start > seconds * limit):
            break
    visits = {a: c.visits for a, c in root.children.items()}
    action: Action | None
    if best:
        action = best[0]
    elif root.children:
        action = max(root.children.items(), key=lambda kv: (kv[1].value, kv[1].visits))[0]
    else:
        mask = world.legal_mask(root.state)
        legal = np.argwhere(mask)
        action = (int(legal[0][0]), int(legal[0][1])) if len(legal) else None
    return SearchResult(action, best, bool(best) and best_len == lb, lb, sims, visits, root)


class NetworkPrior:
    """The policy network's priors, mixed with the heuristic prior, as a search's prior function.

    The network's LSTM state rides on the nodes: a node is evaluated with its parent's state and
    the action that led to it, so every path through the tree has its own history.
    """

    def __init__(self, evaluator: PolicyEvaluator, mix: float = NETWORK_PRIOR_MIX,
                 home_slide_weight: float = HOME_SLIDE_WEIGHT):
        self.evaluator = evaluator
        self.mix = mix
        self.home_slide_weight = home_slide_weight

    def __call__(self, world: GridWorld, node: Node, mask: np.ndarray) -> np.ndarray:
        parent_hidden = node.parent.hidden if node.parent is not None else None
        priors, _value, node.hidden = self.evaluator.evaluate(world, node.state, parent_hidden, node.action)
        h = heuristic_prior(world, node.state, mask, self.home_slide_weight)
        total = h.sum()
        if total > 0:
            h = h / total
        return np.where(mask, (1.0 - self.mix) * priors + self.mix * h, 0.0)


def network_mcts(weights: str | None = None, budget: Budget = Budget(), stage: str = "ppo-il", **options) -> "MCTSPlanner":
    """MCTS guided by a policy network: the shipped ``stage`` checkpoint ("ppo-il", the paper's
    MCTS+PPO+IL, by default; "ppo" for MCTS+PPO; "dqn" for MCTS+DQN, the Q-network's softmax as
    the prior) or the given ``weights``."""
    from .network_policy import load_evaluator

    config = MCTSConfig(prior="network", **options)
    name = "mcts" if stage == "ppo-il" else f"mcts-{stage}"
    return MCTSPlanner(config, budget, prior_fn=NetworkPrior(load_evaluator(weights, stage)), name=name)


class MCTSPlanner(SeededPlanner):
    """Tree search with an incumbent plan, tree reuse and early stop at a proven-optimal plan."""

    name = "mcts"

    def __init__(self, config: MCTSConfig = MCTSConfig(), budget: Budget = Budget(), prior_fn: PriorFn | None = None,
                 name: str | None = None):
        super().__init__(budget)
        self.config = config
        if name:
            self.name = name
        self.prior_fn: PriorFn
        if prior_fn is not None:
            self.prior_fn = prior_fn
        elif config.prior == "uniform":
            self.prior_fn = UniformPrior()
        else:
            self.prior_fn = HeuristicPrior(config.home_slide_weight)
        self._plan: list[Action] = []
        self._plan_optimal = False
        self._expected: bytes | None = None
        self._root: Node | None = None
        self._rollout_choice = self._new_rollout_choice()
        self._extended = 0
        self.last_result: SearchResult | None = None

    def max_objects(self) -> int | None:
        evaluator = getattr(self.prior_fn, "evaluator", None)
        return evaluator.slots if evaluator is not None else None

    def reset(self, world: GridWorld, seed: int | None = None) -> None:
        super().reset(world, seed)
        self._plan, self._plan_optimal, self._expected, self._root = [], False, None, None
        self._rollout_choice = self._new_rollout_choice()
        self._extended = 0

    def _new_rollout_choice(self) -> RolloutChoice:
        """The bandit's arms: the greedy rollout policies, and the network's where one guides."""
        network = self.config.network_rollouts and self.prior_fn.evaluator is not None
        kinds = GREEDY_ROLLOUTS + (("network",) if network else ())
        return RolloutChoice(kinds)

    def act(self, state: GridState) -> Action | None:
        world = self._world_to_push_in()
        if world is None:
            return None
        key = state.layout_key()
        # the plan in hand and the tree under it hold only while the runtime refuses nothing new from
        # this layout (``GridState.refused``: a push that failed, a sweep that would collide)
        on_plan = self._expected == key and bool(self._plan) and self._plan[0] not in state.refused
        if not on_plan:
            self._plan, self._plan_optimal, self._root = [], False, None
        if not (on_plan and self._plan_optimal):
            reuse = self._root is not None and self._root.state.layout_key() == key and self._root.state.refused == state.refused
            root = self._root if reuse and self._root is not None else Node(state.copy())
            budget = self.budget
            if on_plan:  # a solution is in hand: only look for a shorter one, briefly
                f = self.config.followup_fraction
                seconds, nodes = self.config.decision_limits(self.budget)
                budget = Budget(seconds=None if seconds is None else seconds * f, nodes=max(1, int(nodes * f)))
            extension = 1.0
            if not self._plan and self._extended < self.config.extended_searches:
                extension = self.config.unsolved_extension
                self._extended += 1
            result = run_search(world, root, self.config, self.prior_fn, self.rng, self._plan or None, budget,
                                self._rollout_choice, extension)
            self.last_result = result
            self._plan, self._plan_optimal = list(result.plan), result.plan_optimal
            if not self._plan:
                if result.action is None:
                    return None
                self._plan = [result.action]
            self._root = root
        action = self._plan.pop(0)
        # tree reuse: the chosen child becomes the next root (detached, so backups stop there)
        child = self._root.children.get(action) if self._root is not None else None
        if child is not None:
            child.parent = None
        self._root = child
        nxt = state.copy()
        world.step(nxt, *action)
        self._expected = nxt.layout_key()
        if nxt.done:
            self._plan = []
        return action
