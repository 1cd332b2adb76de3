"""Imitation of an expert (the paper's first stage): masked cross-entropy over the expert's moves.

One file, top to bottom: the hyperparameters, the data (each expert episode replayed in the grid
world into frames: masks as grids, finished flags, previous action, legality mask, expert move),
the split, the loop (whole episodes through the LSTM, padded; cross-entropy of the masked policy
against the expert's move; the value head regressed on the expert episode's discounted return
with a small coefficient), validation accuracy, a checkpoint and the curve after every epoch.

Batches: the paper's batch 64 counts decisions; here whole episodes are packed into a batch until
it holds at least ``batch_frames`` (64) decisions, since the LSTM needs each episode from its start.
Resuming (``resume=CKPT``) restores the weights, Adam's state, the epoch counter, the curves and
the shuffling generator, and trains on to ``epochs`` epochs in total.
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F

from npmo.parallel import Engine

from ..instance_files import read_instances
from ..network import PolicyValueNet, load_checkpoint, make_config, masked_log_softmax, save_checkpoint
from ..problem import Problem
from .curves import plot_curves
from .dataset import Episode, collate, pack_batches, pad_time, replay_all


@dataclass
class ILConfig:
    data: list[str] = field(default_factory=list)  # SceneMover pickles with expert actions
    epochs: int = 30
    lr: float = 1e-4  # paper
    batch_frames: int = 64  # paper's batch 64 (decisions per batch; whole episodes)
    value_coef: float = 0.1  # small: the value head learns the expert's returns on the side
    gamma: float = 0.99
    val_fraction: float = 0.1
    seed: int = 0  # split, shuffling and initial weights
    arch: str = "paper"
    threads: int = 1  # torch threads of the training loop (1: a shared 2-core machine stalls on 2)
    workers: int = 2  # workers replaying the episodes
    engine: str = "ray"  # where (npmo.parallel): ray or processes; one worker: in process
    ray_address: str | None = None
    max_grad_norm: float = 1.0


def discounted_returns(rewards: np.ndarray, gamma: float) -> np.ndarray:
    out = np.zeros(len(rewards), dtype=np.float32)
    g = 0.0
    for t in range(len(rewards) - 1, -1, -1):
        g = rewards[t] + gamma * g
        out[t] = g
    return out


def load_episodes(paths, engine: Engine = Engine("ray", 2)) -> tuple[list[Episode], dict]:
    """Read the expert files and replay every episode; returns the episodes and a description."""
    problems: list[Problem] = []
    for p in paths:
        problems.extend(q for q in read_instances(p) if q.expert_actions)
    replayed = replay_all(problems, engine)
    episodes = [e for e in replayed if e is not None]
    desc = {
        "files": [str(p) for p in paths],
        "episodes": len(episodes),
        "dropped_unreplayable": len(problems) - len(episodes),
        "frames": int(sum(len(e) for e in episodes)),
        "objects": sorted({int(e.num_objects) for e in episodes}),
    }
    return episodes, desc


def batch_loss(net: PolicyValueNet, episodes: list[Episode], cfg: ILConfig):
    """(total loss, policy loss, value loss, correct, frames) of one batch of whole episodes."""
    b = collate(episodes)
    returns = pad_time([discounted_returns(e.rewards, cfg.gamma) for e in episodes])
    logits, values = net.forward_sequence(b["grids"], b["targets"], b["finished"], b["prev"], b["legal"])
    valid = b["valid"].float()
    frames = valid.sum()
    logp = masked_log_softmax(logits)
    if "policy_targets" in b:  # a search's distribution (distillation): cross-entropy, illegal actions carry 0
        soft = b["policy_targets"]
        nll = -torch.where(soft > 0, soft * logp, torch.zeros_like(logp)).sum(-1)
    else:
        nll = -logp.gather(-1, b["actions"].unsqueeze(-1)).squeeze(-1)
    policy_loss = (nll * valid).sum() / frames
    scale = net.config.value_scale
    value_loss = (((values - returns) / scale) ** 2 * valid).sum() / frames
    correct = ((logits.argmax(-1) == b["actions"]).float() * valid).sum()
    return policy_loss + cfg.value_coef * value_loss, policy_loss, value_loss, correct, frames


HISTORY_KEYS = ("train_loss", "val_loss", "train_acc", "val_acc", "train_value_loss", "val_value_loss", "seconds")
VAL_BATCH_FRAMES = 512  # validation needs no gradient: larger batches
SPLIT_SEED_TAG, SHUFFLE_SEED_TAG = 1, 2  # the split and the shuffling are seeded by (seed, tag)


@dataclass
class _Run:
    """What training starts from: the network and optimizer, the epoch, the curves so far, the
    shuffling generator and the command lines that produced the weights."""

    net: PolicyValueNet
    optimizer: torch.optim.Optimizer
    start_epoch: int
    history: dict[str, list[float]]
    shuffle_rng: np.random.Generator
    commands: list[str]


def train_imitation(cfg: ILConfig, out: str | Path, *, resume: str | Path | None = None, plot: str | Path | None = None,
                    command: str = "", progress: bool = True, log=print) -> dict:
    """Train (or resume) and save a checkpoint to ``out`` after every epoch; returns the last epoch's figures."""
    if resume is None and Path(out).exists():
        raise FileExistsError(f"{out} exists; refusing to overwrite it (resume from it with --resume)")
    torch.set_num_threads(cfg.threads)
    t_start = time.perf_counter()
    train, val, data_desc = _split_data(cfg)
    run = _start_run(cfg, resume, command, log)
    lengths = [len(e) for e in train]
    bar = None
    if progress:
        from tqdm import tqdm
        import sys

        bar = tqdm(total=cfg.epochs, initial=run.start_epoch, desc="imitation", unit="epoch", file=sys.stderr,
                   dynamic_ncols=True)
    last: dict = {}
    for epoch in range(run.start_epoch, cfg.epochs):
        t0 = time.perf_counter()
        sums = _train_epoch(cfg, run, train, lengths)
        vsums = _validate(cfg, run.net, val)
        last = {
            "epoch": epoch + 1,
            "train_loss": sums[0] / sums[3], "train_value_loss": sums[1] / sums[3], "train_acc": sums[2] / sums[3],
            "val_loss": vsums[0] / vsums[3], "val_value_loss": vsums[1] / vsums[3], "val_acc": vsums[2] / vsums[3],
            "seconds": time.perf_counter() - t0,
        }
        last = {k: float(v) if k != "epoch" else v for k, v in last.items()}
        _save(cfg, run, out, plot, command, data_desc, last)
        if bar is not None:
            bar.update(1)
            bar.set_postfix(loss=f"{last['train_loss']:.3f}", val=f"{last['val_loss']:.3f}", acc=f"{last['val_acc']:.2f}")
    if bar is not None:
        bar.close()
    last["wall_seconds"] = time.perf_counter() - t_start
    return last


def _split_data(cfg: ILConfig) -> tuple[list[Episode], list[Episode], dict]:
    """The replayed expert episodes, split into training and validation (seeded), and their description."""
    episodes, data_desc = load_episodes(cfg.data, Engine(cfg.engine, cfg.workers, cfg.ray_address))
    if len(episodes) < 2:
        raise ValueError(f"need at least 2 replayable expert episodes in {cfg.data}, found {len(episodes)}")
    split_rng = np.random.default_rng([cfg.seed, SPLIT_SEED_TAG])
    order = split_rng.permutation(len(episodes))
    n_val = max(1, int(round(cfg.val_fraction * len(episodes))))
    val = [episodes[i] for i in order[:n_val]]
    train = [episodes[i] for i in order[n_val:]]
    data_desc.update(train_episodes=len(train), val_episodes=len(val))
    return train, val, data_desc


def _start_run(cfg: ILConfig, resume, command: str, log) -> _Run:
    """Fresh seeded weights, or the state of the checkpoint to resume."""
    shuffle_rng = np.random.default_rng([cfg.seed, SHUFFLE_SEED_TAG])
    if resume is not None:
        net, meta, extra = load_checkpoint(resume, with_extra=True)
        optimizer = torch.optim.Adam(net.parameters(), lr=cfg.lr)
        optimizer.load_state_dict(extra["optimizer"])
        shuffle_rng.bit_generator.state = extra["shuffle_rng"]
        log(f"resuming from {resume} at epoch {int(extra['epoch'])}")
        return _Run(net, optimizer, int(extra["epoch"]), extra["history"], shuffle_rng,
                    list(meta.get("commands", [])) + [command])
    torch.manual_seed(cfg.seed)
    net = PolicyValueNet(make_config(cfg.arch))
    optimizer = torch.optim.Adam(net.parameters(), lr=cfg.lr)
    return _Run(net, optimizer, 0, {k: [] for k in HISTORY_KEYS}, shuffle_rng, [command])


def _train_epoch(cfg: ILConfig, run: _Run, train: list[Episode], lengths: list[int]) -> np.ndarray:
    """One pass over the training episodes; returns (policy loss * frames, value loss * frames,
    correct, frames) summed."""
    run.net.train()
    sums = np.zeros(4)
    for batch in pack_batches(lengths, run.shuffle_rng.permutation(len(train)), cfg.batch_frames):
        loss, pl, vl, correct, frames = batch_loss(run.net, [train[i] for i in batch], cfg)
        run.optimizer.zero_grad()
        loss.backward()
        torch.nn.utils.clip_grad_norm_(run.net.parameters(), cfg.max_grad_norm)
        run.optimizer.step()
        sums += [pl.item() * frames.item(), vl.item() * frames.item(), correct.item(), frames.item()]
    return sums


def _validate(cfg: ILConfig, net: PolicyValueNet, val: list[Episode]) -> np.ndarray:
    """The same sums over the validation episodes, without gradients."""
    net.eval()
    vsums = np.zeros(4)
    with torch.no_grad():
        for batch in pack_batches([len(e) for e in val], range(len(val)), VAL_BATCH_FRAMES):
            _, pl, vl, correct, frames = batch_loss(net, [val[i] for i in batch], cfg)
            vsums += [pl.item() * frames.item(), vl.item() * frames.item(), correct.item(), frames.item()]
    return vsums


def _save(cfg: ILConfig, run: _Run, out, plot, command: str, data_desc: dict, last: dict) -> None:
    """The curve and the checkpoint after every epoch."""
    history = run.history
    for k in history:
        history[k].append(float(last[k]))
    meta = {
        "stage": "imitation", "config": asdict(cfg), "data": data_desc, "seeds": {"split_shuffle_init": cfg.seed},
        "command": command, "commands": run.commands, "epoch": last["epoch"], "metrics": last,
        "training_seconds": sum(history["seconds"]),
    }
    extra = {"optimizer": run.optimizer.state_dict(), "epoch": last["epoch"], "history": history,
             "shuffle_rng": run.shuffle_rng.bit_generator.state}
    save_checkpoint(out, run.net, meta, overwrite=True, extra=extra)
    if plot:
        plot_curves(history, plot, [("cross-entropy (expert move)", ("train_loss", "val_loss")),
                                    ("accuracy (argmax = expert)", ("train_acc", "val_acc")),
                                    ("value loss (scaled)", ("train_value_loss", "val_value_loss"))],
                    xlabel="epoch", title=f"imitation: {data_desc['train_episodes']} train / {data_desc['val_episodes']} val episodes")
