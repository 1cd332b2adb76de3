"""The paper's rows: the network alone as a planner, the ablation benchmark, the MCTS pieces it rests on."""

import json

import numpy as np
import pytest

from npmo.policies import ablation
from npmo.policies.benchmark import replay_actions, run_episode
from npmo.policies.generator import generate_problem, generate_problems
from npmo.policies.grid_world import GridWorld
from npmo.policies.planners import PLANNERS, Budget, make_planner
from npmo.policies.planners.mcts import RolloutChoice, _value_of
from npmo.runtime.cli import main


def test_every_paper_row_has_a_planner_and_the_paper_numbers():
    for label in ("PPO", "DQN", "IL", "PPO+IL", "MCTS+Random", "MCTS+DQN", "MCTS+PPO", "MCTS+PPO+IL"):
        assert ablation.ROWS[label] in PLANNERS
        assert set(ablation.PAPER_TABLE[label]) == {5, 10, 15, 20}
    assert ablation.PAPER_TABLE["MCTS+PPO+IL"][20] == (60, 43.4)


@pytest.mark.parametrize("name", ["net-il", "net-ppo", "net-ppo-il"])
def test_network_alone_plays_legal_episodes_that_replay(name):
    problem = generate_problem(5, np.random.default_rng([3, 5, 0]))
    record = run_episode(problem, make_planner(name), seed=0)
    assert record.feasible and len(record.actions) >= 1
    assert replay_actions(problem, record.actions) == (record.solved, record.steps, record.reward, record.path_length)


def test_network_policy_is_deterministic_and_carries_its_history():
    problem = generate_problem(5, np.random.default_rng([3, 5, 1]))
    a = run_episode(problem, make_planner("net-ppo-il"), seed=0).actions
    b = run_episode(problem, make_planner("net-ppo-il"), seed=99).actions
    assert a == b  # argmax, no sampling: the seed does not matter


def test_test_sets_are_the_generate_command_sets():
    sets = ablation.test_sets((5,), 3, 2026)
    expected = generate_problems(5, 3, 2026)
    assert [p.initial for _, _, p in sets] == [p.initial for p in expected]


def test_ablation_command_writes_table_json_and_plot(tmp_path, capsys):
    out, plot = tmp_path / "abl.json", tmp_path / "abl.png"
    assert main(["bench", "ablation", "--rows", "greedy", "IL", "MCTS+PPO+IL", "--objects", "5", "--instances", "2",
                 "--budget-seconds", "0.2", "--json", str(out), "--plot", str(plot)]) == 0
    text = capsys.readouterr().out
    assert "MCTS+PPO+IL" in text and "paper" in text and plot.exists()
    result = json.loads(out.read_text())
    assert list(result["rows"]) == ["greedy", "IL", "MCTS+PPO+IL"]
    for label, records in result["records"].items():
        assert len(records) == 2
        for r, (_, _, problem) in zip(records, ablation.test_sets((5,), 2, 2026)):
            if r["feasible"]:
                assert replay_actions(problem, r["actions"])[0] == r["solved"]
    assert main(["bench", "ablation", "--rows", "greedy", "--objects", "5", "--instances", "1", "--json", str(out)]) == 2


def test_rollout_bandit_prefers_the_policy_that_solves():
    choice = RolloutChoice(("a", "b"))
    for _ in range(40):
        kind = choice.pick()
        choice.record(kind, 1.0 if kind == "b" else 0.1)
    assert choice.count["b"] > 3 * choice.count["a"] >= 3  # still explores the other


def test_failed_rollouts_rank_by_what_was_left():
    problem = generate_problem(5, np.random.default_rng([3, 5, 2]))
    world = GridWorld(problem)
    start = world.initial_state()
    moved = start.copy()
    for i in range(world.n):  # send every object home that can go
        if world.astar_legal(moved, i):
            world.step(moved, i, 4)
    assert _value_of(world, moved, 3) >= _value_of(world, start, 0)
    assert _value_of(world, start, 0) < -900  # a failure is far below any solution
