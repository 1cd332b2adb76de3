import numpy as np

from npmo.policies.benchmark import replay_actions, run_episode
from npmo.policies.generator import generate_problem
from npmo.policies.grid_world import GridWorld
from npmo.policies.planners import Budget, make_planner
from npmo.policies.planners.mcts import HeuristicPrior, MCTSConfig, Node, run_search
from npmo.policies.problem import Problem


def _swap_problem():
    """Two objects on each other's targets in a corridor-free grid: LB = 3 (one must step aside)."""
    sq = tuple((a, b) for a in range(4) for b in range(4))
    return Problem(shapes=[sq, sq], initial=[(10, 10, 0), (10, 20, 0)], target=[(10, 20, 0), (10, 10, 0)])


def test_search_stops_at_a_proven_optimal_plan():
    problem = _swap_problem()
    world = GridWorld(problem)
    result = run_search(world, Node(world.initial_state()), MCTSConfig(seconds=10.0, simulations=5000),
                        HeuristicPrior(), np.random.default_rng(0))
    assert result.root_lower_bound == 3
    assert result.plan_optimal and len(result.plan) == 3
    assert result.simulations < 5000  # it stopped at the proof, not at the budget
    solved, steps, _, _ = replay_actions(problem, [[problem.slots[o], p] for o, p in result.plan])
    assert solved and steps == 3


def test_mcts_planners_play_legal_episodes_that_replay():
    problem = generate_problem(6, np.random.default_rng([2, 6, 0]))
    for name in ("mcts-heuristic", "mcts-random", "mcts"):
        planner = make_planner(name, Budget(seconds=0.5))
        record = run_episode(problem, planner, seed=1)
        if record.feasible:
            assert replay_actions(problem, record.actions) == (record.solved, record.steps, record.reward, record.path_length)


def _first_decision_of_the_swap():
    """(world, planner, initial state, the planner's first action) for ``_swap_problem``."""
    world = GridWorld(_swap_problem())
    planner = make_planner("mcts-heuristic", Budget(seconds=2.0))
    planner.reset(world, seed=0)
    state = world.initial_state()
    return world, planner, state, planner.act(state)


def test_mcts_replans_when_the_state_is_not_the_predicted_one():
    world, planner, state, first = _first_decision_of_the_swap()
    assert world.legal_mask(state)[first]
    # the push "slipped": a different legal move happened instead
    legal = [tuple(a) for a in np.argwhere(world.legal_mask(state)) if tuple(a) != first]
    world.step(state, *legal[0])
    action = planner.act(state)
    assert action is not None and world.legal_mask(state)[action]


def test_mcts_drops_its_plan_when_the_runtime_refuses_its_next_step():
    """On plan, the next step of the plan in hand is refused from the layout it reached (the push
    failed there before): the planner does not offer it, it searches again."""
    world, planner, state, first = _first_decision_of_the_swap()
    world.step(state, *first)  # as predicted
    following = planner._plan[0]
    state.refused = frozenset({following})
    action = planner.act(state)
    assert action is not None and action != following and world.legal_mask(state)[action]


def test_network_guided_mcts_is_deterministic_under_a_simulation_budget():
    """With the clock out of the budget (simulations only), the same seed gives the same plan:
    search as data in and out, no hidden state (what makes refactors checkable decision by decision)."""
    from npmo.policies.generator import generate_problems

    problem = generate_problems(8, 1, 5)[0]

    def episode() -> list[tuple[int, int]]:
        world = GridWorld(problem)
        planner = make_planner("mcts", Budget(seconds=1e6, nodes=60))
        planner.reset(world, seed=5)
        state, actions = world.initial_state(), []
        while not state.done:
            action = planner.act(state.copy())
            if action is None:
                break
            actions.append((int(action[0]), int(action[1])))
            world.step(state, *action)
        return actions

    first = episode()
    assert first and episode() == first
