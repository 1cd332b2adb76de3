"""The DQN rows: the Q-network's masked argmax, DQN training end to end (checkpoint, resume, shape and
kind refusals), the net-dqn and mcts-dqn planners, and the ablation's DQN rows beside the paper."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from npmo.policies import ablation
from npmo.policies.benchmark import replay_actions, run_episode
from npmo.policies.generator import generate_problem
from npmo.policies.grid_world import GridWorld
from npmo.policies.network import PolicyValueNet, load_checkpoint, save_checkpoint
from npmo.policies.planners import Budget, make_planner
from npmo.policies.planners.network_policy import load_evaluator, shipped_weights
from npmo.policies.problem import Problem
from npmo.policies.q_network import QEvaluator, masked_argmax, q_config, q_from_heads
from npmo.policies.training.dataset import training_world
from npmo.policies.training.dqn import n_step_targets, play_episode
from npmo.runtime.cli import main

torch.set_num_threads(1)
SQUARE = ((0, 0), (0, 1), (1, 0), (1, 1))


@pytest.fixture(scope="module")
def q_net() -> PolicyValueNet:
    torch.manual_seed(0)
    return PolicyValueNet(q_config()).eval()


def test_the_masked_argmax_never_picks_an_illegal_action(q_net):
    gen = torch.Generator().manual_seed(1)
    for _ in range(200):
        legal = torch.rand(3, 125, generator=gen) < 0.05
        legal[:, int(torch.randint(125, (1,), generator=gen))] = True
        logits = (torch.randn(3, 125, generator=gen) * 10).masked_fill(~legal, float("-inf"))
        q = q_from_heads(logits, torch.randn(3, generator=gen), 50.0)
        assert legal.gather(-1, masked_argmax(q).unsqueeze(-1)).all()
        assert torch.isinf(q[~legal]).all() and torch.isfinite(q[legal]).all()
    world = training_world(5, 40_000, 0)
    evaluator = QEvaluator(q_net)
    state = world.initial_state()
    for _ in range(10):  # the planners' view: priors only on legal actions, their argmax a legal move
        priors, value, _ = evaluator.evaluate(world, state)
        mask = world.legal_mask(state)
        assert np.all(priors[~mask] == 0) and priors.sum() == pytest.approx(1.0) and np.isfinite(value)
        obj, prim = np.unravel_index(int(np.argmax(priors)), priors.shape)
        assert world.step(state, int(obj), int(prim)).legal
        if state.done:
            break
    episode = play_episode(q_net, world, 0.5, np.random.default_rng(0))  # asserts every move legal
    assert len(episode) and episode.legal[np.arange(len(episode)), episode.actions].all()


def test_n_step_targets_stop_at_the_episode_end():
    rewards = torch.tensor([[-1.0], [-1.0], [49.0], [0.0]])
    valid = torch.tensor([[True], [True], [True], [False]])
    q = torch.full((4, 1, 2), 7.0)
    y = n_step_targets(rewards, valid, q, q, gamma=1.0, n=2)
    assert y[:, 0].tolist() == [-2.0 + 7.0, 48.0, 49.0, 0.0]  # t=0 bootstraps from t=2; t=1 would from t=3: past the end


def test_dqn_command_trains_saves_resumes_and_exports(tmp_path, capsys):
    out, plot, shipped = tmp_path / "q.safetensors", tmp_path / "q.png", tmp_path / "ship.safetensors"
    base = ["train", "dqn", "--objects", "2", "--episodes", "1", "--eval-episodes", "1", "--updates", "1",
            "--batch-frames", "8", "--workers", "1", "-o", str(out)]
    assert main(base + ["--iterations", "1", "--plot", str(plot)]) == 0
    assert "iteration 1" in capsys.readouterr().out and plot.exists()
    net, meta, extra = load_checkpoint(out, with_extra=True, kind="q")
    assert meta["stage"] == "dqn" and extra["iteration"] == 1 and net.config.kind == "q"
    assert main(base + ["--resume", str(out), "--iterations", "2", "--eval-episodes", "0"]) == 0
    assert load_checkpoint(out, with_extra=True, kind="q")[2]["iteration"] == 2
    assert main(["train", "export", str(out), "-o", str(shipped)]) == 0
    assert load_evaluator(shipped, "dqn").net.config.kind == "q"
    problem = generate_problem(3, np.random.default_rng([40_000, 3, 5]))
    record = run_episode(problem, make_planner("net-dqn", weights=str(shipped)), seed=0)
    assert replay_actions(problem, record.actions)[0] == record.solved


def test_resuming_a_q_network_of_another_shape_or_a_policy_checkpoint_is_refused_in_one_line(tmp_path, capsys):
    other = tmp_path / "narrow.safetensors"
    save_checkpoint(other, PolicyValueNet(q_config(head_dim=64)), {"stage": "dqn"},
                    extra={"iteration": 1, "updates": 1, "history": {}, "optimizer": {}, "target": {}})
    assert main(["train", "dqn", "--resume", str(other), "--arch", "paper", "-o", str(other), "--iterations", "2"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "another shape than --arch paper" in err
    policy = str(shipped_weights("il"))
    assert main(["train", "dqn", "--resume", policy, "-o", str(tmp_path / "x.safetensors")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "not a Q-network (DQN) one" in err
    assert main(["train", "ppo", "--init", str(other), "-o", str(tmp_path / "p.safetensors")]) == 2  # and the reverse
    assert "a Q-network (DQN) checkpoint, not a policy-value" in capsys.readouterr().err


def test_a_policy_checkpoint_given_as_dqn_weights_is_refused_in_one_line(tmp_path, capsys):
    policy = str(shipped_weights("ppo-il"))
    with pytest.raises(ValueError, match="not a Q-network"):
        load_evaluator(policy, "dqn")
    with pytest.raises(ValueError, match="not a policy-value"):
        load_evaluator(shipped_weights("dqn"), "ppo")
    for option, path in (("--dqn-weights", policy), ("--weights", str(shipped_weights("dqn")))):
        assert main(["bench", "ablation", "--rows", "DQN", "--objects", "5", "--instances", "1", option, path,
                     "--workers", "1", "--json", str(tmp_path / "a.json")]) == 2
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1 and err.startswith(f"npmo bench: error: {option} ") and "give it as" in err
    assert not (tmp_path / "a.json").exists()


@pytest.mark.parametrize("name", ["net-dqn", "mcts-dqn"])
def test_the_dqn_planners_solve_a_trivial_instance(name):
    problem = Problem(shapes=(SQUARE, SQUARE), initial=((10, 10, 0), (40, 40, 0)), target=((20, 30, 0), (45, 12, 0)))
    planner = make_planner(name, Budget(seconds=3600, nodes=20))
    record = run_episode(problem, planner, seed=0)
    assert record.solved and record.steps <= 3
    assert replay_actions(problem, record.actions) == (record.solved, record.steps, record.reward, record.path_length)
    assert GridWorld(problem).infeasible_objects() == []


def test_the_ablation_runs_the_dqn_rows_beside_the_paper(tmp_path, capsys):
    assert ablation.ROWS["DQN"] == "net-dqn" and ablation.ROWS["MCTS+DQN"] == "mcts-dqn"
    assert ablation.PAPER_TABLE["DQN"][10] == (20, 42.0) and ablation.PAPER_TABLE["MCTS+DQN"][15] == (30, 40.6)
    out = tmp_path / "abl.json"
    assert main(["bench", "ablation", "--rows", "DQN", "MCTS+DQN", "--objects", "5", "--instances", "1",
                 "--budget-nodes", "5", "--workers", "1", "--json", str(out)]) == 0
    lines = capsys.readouterr().out.splitlines()
    dqn = next(i for i, line in enumerate(lines) if line.startswith("DQN "))
    assert "net-dqn" in lines[dqn] and lines[dqn + 1].split()[:3] == ["paper", "80%", "/"] and "14.0" in lines[dqn + 1]
    mcts = next(i for i, line in enumerate(lines) if line.startswith("MCTS+DQN"))
    assert "mcts-dqn" in lines[mcts] and "100% / 6.2" in lines[mcts + 1]
    result = json.loads(out.read_text())
    assert list(result["rows"]) == ["DQN", "MCTS+DQN"] and all(len(r) == 1 for r in result["records"].values())
