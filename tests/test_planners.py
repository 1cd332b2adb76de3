import numpy as np
import pytest

from npmo.policies.benchmark import replay_actions, run_episode
from npmo.policies.generator import generate_problem
from npmo.policies.grid_world import GridWorld
from npmo.policies.planners import make_planner, UnknownPlannerError
from npmo.policies.problem import Problem


def _five_free_objects():
    # Each object has a free straight path home: greedy solves it in exactly 5 A* moves.
    shapes = [tuple((a, b) for a in range(3) for b in range(3))] * 5
    initial = [(5, 5 + 10 * i, 0) for i in range(5)]
    target = [(40, 5 + 10 * i, 0) for i in range(5)]
    return Problem(shapes=shapes, initial=initial, target=target)


@pytest.mark.parametrize("name", ["random", "greedy", "greedy-k"])
def test_planners_only_choose_legal_actions_and_replay(name):
    problem = generate_problem(8, np.random.default_rng([1, 8, 0]))
    record = run_episode(problem, make_planner(name), seed=3)
    if record.feasible:
        assert replay_actions(problem, record.actions) == (record.solved, record.steps, record.reward, record.path_length)


def test_greedy_solves_free_objects_at_the_lower_bound():
    problem = _five_free_objects()
    for name in ("greedy", "greedy-k"):
        record = run_episode(problem, make_planner(name), seed=0)
        assert record.solved and record.steps == 5 == record.lower_bound
        assert record.reward == 61


def test_greedy_k_is_no_worse_than_greedy():
    for k in range(4):
        problem = generate_problem(10, np.random.default_rng([7, 10, k]))
        g = run_episode(problem, make_planner("greedy"), seed=k)
        gk = run_episode(problem, make_planner("greedy-k"), seed=k)
        assert (gk.solved, -gk.steps) >= (g.solved, -g.steps)


def test_planners_refuse_infeasible_instances():
    # A wall across the whole grid separates the object from its target.
    walls = [(30, y) for y in range(64)]
    problem = Problem(shapes=[((0, 0), (0, 1))], initial=[(10, 10, 0)], target=[(50, 10, 0)], walls=walls)
    world = GridWorld(problem)
    assert world.infeasible_objects() == [0]
    for name in ("random", "greedy", "greedy-k"):
        planner = make_planner(name)
        planner.reset(world, seed=0)
        assert planner.act(world.initial_state()) is None
    record = run_episode(problem, make_planner("greedy"), seed=0)
    assert not record.feasible and record.infeasible_objects == [0] and record.actions == [] and record.steps == 50


def test_greedy_k_replans_when_the_state_deviates():
    problem = _five_free_objects()
    world = GridWorld(problem)
    planner = make_planner("greedy-k")
    planner.reset(world, seed=0)
    state = world.initial_state()
    first = planner.act(state)
    # Pretend the push went elsewhere: another object moved instead.
    other = (first[0] + 1) % 5
    world.step(state, other, 4)
    action = planner.act(state)
    assert action is not None and world.legal_mask(state)[action]


def test_unknown_planner_is_a_clear_error():
    with pytest.raises(UnknownPlannerError, match="unknown planner 'nope'"):
        make_planner("nope")


def test_a_state_from_invalid_poses_is_a_clear_error():
    from npmo.policies.problem import ProblemError

    problem = _five_free_objects()
    world = GridWorld(problem)
    poses = [list(p) for p in problem.initial]
    poses[1] = list(poses[0])  # on top of object 0
    with pytest.raises(ProblemError, match="object 1: footprint"):
        world.state_from_poses(poses)
    poses[1] = [63, 63, 0]  # a 3 x 3 footprint off the grid
    with pytest.raises(ProblemError, match="off the grid"):
        world.state_from_poses(poses)
