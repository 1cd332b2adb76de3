"""Search distillation (policies/training/distill.py): targets from the search, the soft loss, the
command end to end, resuming and refusing a network of another shape."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from npmo.policies.benchmark import replay_actions, run_episode
from npmo.policies.generator import generate_problem
from npmo.policies.grid_world import GridWorld, encode_action
from npmo.policies.network import PolicyValueNet, load_checkpoint, make_config, save_checkpoint
from npmo.policies.planners import Budget
from npmo.policies.planners.mcts import network_mcts
from npmo.policies.planners.network_policy import shipped_weights
from npmo.policies.training.dataset import replay_expert
from npmo.policies.training.distill import VISIT_SHARE, visit_target
from npmo.policies.training.imitation import ILConfig, batch_loss
from npmo.runtime.cli import main

torch.set_num_threads(1)


def test_a_target_mixes_the_played_move_with_the_visits():
    target = visit_target({(0, 1): 3, (2, 4): 1}, (2, 4), slots=25)
    assert target.sum() == pytest.approx(1.0)
    assert target[encode_action(0, 1)] == pytest.approx(VISIT_SHARE * 0.75)
    assert target[encode_action(2, 4)] == pytest.approx(1 - VISIT_SHARE + VISIT_SHARE * 0.25)
    no_search = visit_target({}, (1, 0), slots=25)  # a move from a plan already proven optimal
    assert no_search[encode_action(1, 0)] == 1.0 and no_search.sum() == 1.0


def test_one_hot_soft_targets_give_the_imitation_loss():
    problem = generate_problem(5, np.random.default_rng([7, 5, 0]))
    from npmo.policies.planners import make_planner

    record = run_episode(problem, make_planner("greedy"), seed=0)
    import dataclasses

    slot_of = {s: i for i, s in enumerate(problem.slots)}
    solved = dataclasses.replace(problem, expert_actions=tuple((slot_of[s], p) for s, p in record.actions))
    episode = replay_expert(solved)
    assert episode is not None
    soft = np.zeros(episode.legal.shape, dtype=np.float32)
    soft[np.arange(len(episode)), episode.actions] = 1.0
    net = load_checkpoint(shipped_weights("il"))[0]
    cfg = ILConfig(data=[])
    hard = batch_loss(net, [episode], cfg)
    same = batch_loss(net, [dataclasses.replace(episode, policy_targets=soft)], cfg)
    assert same[1].item() == pytest.approx(hard[1].item(), rel=1e-5)


def test_distill_command_trains_resumes_and_the_weights_guide_a_search(tmp_path, capsys):
    out, plot = tmp_path / "d.safetensors", tmp_path / "d.png"
    base = ["train", "distill", "--objects", "5", "--episodes", "2", "--budget-nodes", "8", "--epochs", "1", "--workers", "1",
            "-o", str(out)]
    assert main(base + ["--init", str(shipped_weights("ppo-il")), "--rounds", "1", "--plot", str(plot)]) == 0
    assert "round 1" in capsys.readouterr().out and plot.exists()
    _, meta, extra = load_checkpoint(out, with_extra=True)
    assert meta["stage"] == "distill" and extra["round"] == 1 and meta["init"]["path"] == str(shipped_weights("ppo-il"))
    assert main(base + ["--resume", str(out), "--rounds", "2"]) == 0
    assert load_checkpoint(out, with_extra=True)[2]["round"] == 2
    assert main(base + ["--resume", str(out), "--rounds", "3", "--arch", "huge"]) == 2
    assert "unknown architecture" in capsys.readouterr().err
    problem = generate_problem(5, np.random.default_rng([7, 5, 1]))
    record = run_episode(problem, network_mcts(weights=str(out), budget=Budget(seconds=3600, nodes=8)), seed=0)
    assert GridWorld(problem).infeasible_objects() or len(record.actions) >= 1
    assert replay_actions(problem, record.actions)[0] == record.solved


def test_resuming_a_network_of_another_shape_is_refused_in_one_line(tmp_path, capsys):
    other = tmp_path / "narrow.safetensors"
    save_checkpoint(other, PolicyValueNet(make_config("paper", head_dim=64)), {"stage": "distill"},
                    extra={"round": 1, "history": {}, "optimizer": {}})
    assert main(["train", "distill", "--resume", str(other), "--arch", "paper", "-o", str(other), "--rounds", "2"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "another shape than --arch paper" in err
