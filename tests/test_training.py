"""Training: expert data, imitation (loss falls on a tiny set), PPO end to end, resuming, the CLI."""

import argparse

import numpy as np
import pytest
import torch

from npmo.policies.instance_files import read_instances
from npmo.policies.network import load_checkpoint
from npmo.policies.training.dataset import DatasetConfig, check_training_seed, collate, generate_dataset, replay_expert
from npmo.policies.training.imitation import ILConfig, discounted_returns, train_imitation
from npmo.policies.training.ppo import SCRATCH, PPOConfig, gae, train_ppo
from npmo.runtime.commands import train as train_cmd
from npmo.runtime.commands._common import UsageError

torch.set_num_threads(1)


@pytest.fixture(scope="module")
def tiny_data(tmp_path_factory):
    path = tmp_path_factory.mktemp("data") / "tiny.pkl"
    summary = generate_dataset(DatasetConfig(episodes=3, objects=(5,), workers=1, seed=10_000), str(path))
    assert summary.solved == 3
    return path


@pytest.fixture(scope="module")
def il_checkpoint(tiny_data, tmp_path_factory):
    out = tmp_path_factory.mktemp("il") / "il.safetensors"
    cfg = ILConfig(data=[str(tiny_data)], epochs=12, lr=1e-3, val_fraction=0.34, workers=1, threads=1)
    train_imitation(cfg, out, progress=False, log=lambda *a: None)
    return out, cfg


def test_seeds_reserved_for_evaluation_are_refused():
    for seed in (2026, 1000, 1999):
        with pytest.raises(ValueError):
            check_training_seed(seed)
    assert check_training_seed(10_000) == 10_000


def test_dataset_holds_solved_replayable_episodes(tiny_data):
    problems = read_instances(tiny_data)
    assert len(problems) == 3
    for p in problems:
        assert p.num_objects == 5 and p.expert_actions
        ep = replay_expert(p)
        assert ep is not None and ep.success and len(ep) == len(p.expert_actions)
        assert np.all(ep.legal[np.arange(len(ep)), ep.actions])  # every expert move was legal
        assert ep.prev[0] == -1 and np.array_equal(ep.prev[1:], ep.actions[:-1])
    with pytest.raises(Exception):
        generate_dataset(DatasetConfig(episodes=1, objects=(5,), workers=1), str(tiny_data))  # never overwritten


def test_collate_pads_time_major(tiny_data):
    eps = [replay_expert(p) for p in read_instances(tiny_data)]
    b = collate(eps)
    t = max(len(e) for e in eps)
    assert b["grids"].shape == (t, 3, 64, 64) and b["legal"].shape == (t, 3, 125)
    assert b["valid"].sum() == sum(len(e) for e in eps)


def test_returns_and_gae():
    r = np.array([-1.0, 3.0, 49.0], dtype=np.float32)
    np.testing.assert_allclose(discounted_returns(r, 0.99), [-1 + 0.99 * 3 + 0.99**2 * 49, 3 + 0.99 * 49, 49], rtol=1e-6)
    adv, ret = gae(r, np.zeros(3, dtype=np.float32), 0.99, 1.0)
    np.testing.assert_allclose(ret, discounted_returns(r, 0.99), rtol=1e-6)


def test_imitation_overfits_a_tiny_set_and_resumes(il_checkpoint):
    out, cfg = il_checkpoint
    net, meta, extra = load_checkpoint(out, with_extra=True)
    hist = extra["history"]
    assert meta["stage"] == "imitation" and meta["epoch"] == 12 and meta["seeds"]["split_shuffle_init"] == 0
    assert hist["train_loss"][-1] < 0.7 * hist["train_loss"][0]
    with pytest.raises(FileExistsError):
        train_imitation(cfg, out, progress=False)
    cfg2 = ILConfig(**{**cfg.__dict__, "epochs": 14})
    r = train_imitation(cfg2, out, resume=out, progress=False, log=lambda *a: None)
    assert r["epoch"] == 14
    _, meta2, extra2 = load_checkpoint(out, with_extra=True)
    assert len(extra2["history"]["train_loss"]) == 14 and extra2["history"]["train_loss"][:12] == hist["train_loss"]
    assert meta2["epoch"] == 14


def test_ppo_one_tiny_iteration_and_resume(il_checkpoint, tmp_path):
    init, _ = il_checkpoint
    out, plot = tmp_path / "ppo.safetensors", tmp_path / "ppo.png"
    cfg = PPOConfig(iterations=1, episodes=2, workers=1, objects=(5,), threads=1, update_epochs=1)
    r = train_ppo(cfg, out, init=init, plot=plot, progress=False)
    assert r["iteration"] == 1 and r["episodes"] == 2 and np.isfinite(r["policy_loss"]) and plot.exists()
    cfg.iterations = 2
    r = train_ppo(cfg, out, resume=out, plot=plot, progress=False, log=lambda *a: None)
    _, meta, extra = load_checkpoint(out, with_extra=True)
    assert r["iteration"] == 2 and extra["iteration"] == 2 and len(extra["history"]["mean_return"]) == 2
    assert meta["init"]["stage"] == "imitation"


def test_ppo_from_scratch_starts_from_seeded_fresh_weights(tmp_path):
    cfg = PPOConfig(iterations=1, episodes=1, workers=1, objects=(5,), threads=1, update_epochs=1)
    r = train_ppo(cfg, tmp_path / "a.safetensors", init=SCRATCH, progress=False, log=lambda *a: None)
    assert r["iteration"] == 1
    _, meta = load_checkpoint(tmp_path / "a.safetensors")
    assert meta["init"]["stage"] == "scratch" and meta["init"]["seeds"] == {"weights": cfg.seed}


def _parse(argv):
    parser = argparse.ArgumentParser(prog="npmo")
    sub = parser.add_subparsers(dest="command")
    train_cmd.register(sub)
    return parser.parse_args(argv)


def test_cli_usage_errors(tmp_path, tiny_data, il_checkpoint):
    with pytest.raises(UsageError):
        args = _parse(["train", "dataset", "--seed", "2026", "-o", str(tmp_path / "x.pkl")])
        args.func(args)
    with pytest.raises(UsageError):
        args = _parse(["train", "il", "--data", str(tmp_path / "missing.pkl"), "-o", str(tmp_path / "a.safetensors")])
        args.func(args)
    with pytest.raises(UsageError):  # output exists and is not being resumed
        args = _parse(["train", "il", "--data", str(tiny_data), "-o", str(il_checkpoint[0])])
        args.func(args)
    bad = tmp_path / "bad.pt"
    bad.write_text("not a checkpoint")
    with pytest.raises(UsageError):
        args = _parse(["train", "ppo", "--init", str(bad), "-o", str(tmp_path / "p.safetensors")])
        args.func(args)


def test_cli_main_exit_code_and_export(tmp_path, il_checkpoint, monkeypatch, capsys):
    from npmo.runtime import cli

    if "train" not in cli.COMMAND_MODULES:  # until runtime/cli.py lists it
        monkeypatch.setattr(cli, "COMMAND_MODULES", tuple(cli.COMMAND_MODULES) + ("train",))
    assert cli.main(["train", "dataset", "--seed", "1234", "-o", str(tmp_path / "x.pkl")]) == 2
    assert "reserved" in capsys.readouterr().err
    out = tmp_path / "w.safetensors"
    assert cli.main(["train", "export", str(il_checkpoint[0]), "-o", str(out)]) == 0
    net, meta, extra = load_checkpoint(out, with_extra=True)
    assert extra == {} and meta["stage"] == "imitation"
    assert cli.main(["train", "export", str(il_checkpoint[0]), "-o", str(out)]) == 2


def test_expert_data_is_the_same_on_ray_as_in_process(tiny_data, tmp_path):
    path = tmp_path / "ray.pkl"
    summary = generate_dataset(DatasetConfig(episodes=3, objects=(5,), workers=2, engine="ray", seed=10_000), str(path))
    assert summary.solved == 3
    assert path.read_bytes() == tiny_data.read_bytes()  # the first 3 solved, whichever worker was faster


def test_ppo_rollouts_on_ray_and_in_a_pool_train_the_same_weights(il_checkpoint, tmp_path):
    init, _ = il_checkpoint
    weights = []
    for engine in ("ray", "processes"):
        cfg = PPOConfig(iterations=2, episodes=4, workers=2, engine=engine, objects=(5,), threads=1, update_epochs=1)
        train_ppo(cfg, tmp_path / f"{engine}.safetensors", init=init, progress=False, log=lambda *a: None)
        weights.append(load_checkpoint(tmp_path / f"{engine}.safetensors")[0].state_dict())
    assert weights[0].keys() == weights[1].keys()
    assert all(torch.equal(weights[0][k], weights[1][k]) for k in weights[0])
