"""PPO from the imitation weights (the paper's second stage), CleanRL style: one file, top to bottom.

Per iteration:
1. the workers (Ray tasks by default, ``npmo.parallel``; 2 of them) get the current weights (put once
   into Ray's object store) and each plays its share of
   episodes on generated instances (training seeds, never the evaluation ones) with the network's
   masked policy (illegal actions at -inf, so never sampled), on the grid world's rewards;
   an episode ends on success, at T_max = 50 moves, or when nothing is legal (terminal: value 0);
   provably infeasible instances are skipped;
2. GAE (gamma 0.99, lambda 0.95) per episode from the values the network gave while playing;
   advantages normalised over the iteration's batch;
3. ``update_epochs`` passes over minibatches of whole episodes: the LSTM is recomputed over each
   stored episode from its first step with the current weights (the recurrent state is never
   stored), then the clipped surrogate (epsilon 0.2), the value loss (coefficient 0.5, on values
   divided by the net's ``value_scale``), the entropy bonus (0.001) of the masked distribution,
   Adam at lr 2e-4, gradient clipping;
4. the curve (mean episode return, success rate, losses, KL, clip fraction) and a checkpoint.

Instance ``j`` of iteration ``i`` has ``n = objects[j % len(objects)]`` objects and is instance
``k = i * episodes + j`` of ``generate_problems(n, ., seed)``; the sampling of worker ``w`` in
iteration ``i`` is seeded by ``(seed, i, w)``. Resuming restores weights, Adam, the iteration
counter and the curves.
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import torch

from npmo.parallel import Engine, Session, in_order, open_session

from ..grid_world import GridWorld
from ..network import PolicyValueNet, load_checkpoint, make_config, masked_log_softmax, save_checkpoint
from ..problem import T_MAX
from .curves import plot_curves
from .dataset import (PPO_SEED_BASE, Episode, check_training_seed, collate, pack_batches, pad_time, play_network_episode,
                      training_world, worker_network)
from .progress import progress_ticks


SCRATCH = "scratch"  # init value: start from fresh weights instead of an imitation checkpoint


@dataclass
class PPOConfig:
    iterations: int = 100
    episodes: int = 8  # episodes per iteration, over all workers
    workers: int = 2  # rollout workers (1: in this process)
    engine: str = "ray"  # where the rollouts run (npmo.parallel): ray or processes
    ray_address: str | None = None  # a Ray cluster's head, else a local Ray instance
    objects: tuple[int, ...] = (5, 10, 15, 20)
    seed: int = PPO_SEED_BASE
    lr: float = 2e-4  # paper
    gamma: float = 0.99
    gae_lambda: float = 0.95
    clip: float = 0.2  # paper's epsilon
    value_coef: float = 0.5  # paper's c1
    entropy_coef: float = 0.001  # paper's c2
    update_epochs: int = 4
    minibatch_frames: int = 128  # whole episodes per minibatch, at least this many decisions
    max_grad_norm: float = 0.5
    norm_adv: bool = True
    threads: int = 1  # torch threads of the update (the workers use 1 each)
    arch: str = "paper"  # architecture of fresh weights (init SCRATCH); a checkpoint brings its own


# -- rollouts (run in the workers) -------------------------------------------------------------
def play_episode(net: PolicyValueNet, world: GridWorld, gen: torch.Generator) -> tuple[Episode, np.ndarray, np.ndarray]:
    """One episode with the sampled masked policy: the episode, the log-probabilities and the values."""
    logps, values = [], []

    def sample(logits: torch.Tensor, value: torch.Tensor, legal: np.ndarray) -> int:
        probs = torch.softmax(logits, -1)
        action = int(torch.multinomial(probs, 1, generator=gen))
        logps.append(float(torch.log(probs[action])))
        values.append(float(value))
        return action

    episode = play_network_episode(net, world, sample)
    return episode, np.array(logps, dtype=np.float32), np.array(values, dtype=np.float32)


def collect(job: tuple) -> list[dict]:
    """Worker job ``(shared weights, network config, instance ids, objects, seed, iteration, worker)``
    -> episode records."""
    weights, config, ids, objects, seed, iteration, worker = job
    net = worker_network(config)
    net.load_state_dict(weights.get())
    gen = torch.Generator().manual_seed(int(np.random.default_rng([seed, iteration, worker]).integers(2**62)))
    out = []
    for j, k in ids:
        n = objects[j % len(objects)]
        episode, logps, values = play_episode(net, training_world(n, seed, k), gen)
        if len(episode):
            out.append({"episode": episode, "logp": logps, "value": values, "objects": n})
    return out


def gae(rewards: np.ndarray, values: np.ndarray, gamma: float, lam: float) -> tuple[np.ndarray, np.ndarray]:
    """Advantages and returns of one ended episode (value 0 after its last move)."""
    adv = np.zeros(len(rewards), dtype=np.float32)
    last = 0.0
    for t in range(len(rewards) - 1, -1, -1):
        next_value = values[t + 1] if t + 1 < len(rewards) else 0.0
        delta = rewards[t] + gamma * next_value - values[t]
        last = delta + gamma * lam * last
        adv[t] = last
    return adv, adv + values


@dataclass
class _Run:
    """What a run starts from: the network and its optimizer, the iteration to start at, the curves
    so far, what the weights came from and the command lines that produced them."""

    net: PolicyValueNet
    optimizer: torch.optim.Optimizer
    start: int
    history: dict[str, list[float]]
    init_desc: dict | None
    commands: list[str]


HISTORY_KEYS = ("mean_return", "success_rate", "mean_steps", "policy_loss", "value_loss", "entropy", "approx_kl",
                "clipfrac", "seconds")
ADAM_EPS = 1e-5  # CleanRL's PPO setting
ADV_NORM_EPS = 1e-8  # keeps the advantage normalisation finite on a constant batch
UPDATE_SEED_TAG = 99  # the minibatch order of iteration i is seeded by (seed, i, this)


def train_ppo(cfg: PPOConfig, out: str | Path, *, init: str | Path | None = None, resume: str | Path | None = None,
              plot: str | Path | None = None, command: str = "", progress: bool = True, log=print) -> dict:
    """Train from ``init`` (an imitation checkpoint) or ``resume``; checkpoint to ``out`` every iteration."""
    check_training_seed(cfg.seed)
    if resume is None and Path(out).exists():
        raise FileExistsError(f"{out} exists; refusing to overwrite it (resume from it with --resume)")
    if (init is None) == (resume is None):
        raise ValueError("give exactly one of init (an imitation checkpoint or SCRATCH) and resume (PPO checkpoint)")
    torch.set_num_threads(cfg.threads)
    t_start = time.perf_counter()
    run = _start_run(cfg, init, resume, command, log)
    torch.manual_seed(cfg.seed)
    objects = tuple(int(n) for n in cfg.objects)
    last: dict = {}
    with progress_ticks(progress, cfg.iterations, run.start, "ppo", "it") as tick, open_session(_engine(cfg)) as workers:
        torch.set_num_threads(cfg.threads)  # the update's threads (a rollout in this process uses them too)
        for it in range(run.start, cfg.iterations):
            last = _iteration(cfg, run, workers, it, objects)
            _save(cfg, run, out, plot, command, objects, last)
            tick(ret=f"{last['mean_return']:.1f}", sr=f"{last['success_rate']:.2f}")
    last["wall_seconds"] = time.perf_counter() - t_start
    return last


def _start_run(cfg: PPOConfig, init, resume, command: str, log) -> _Run:
    """The network and optimizer: resumed from a PPO checkpoint, fresh (SCRATCH) or from ``init``."""
    if resume is not None:
        net, meta, extra = load_checkpoint(resume, with_extra=True)
        optimizer = torch.optim.Adam(net.parameters(), lr=cfg.lr, eps=ADAM_EPS)
        optimizer.load_state_dict(extra["optimizer"])
        log(f"resuming from {resume} at iteration {int(extra['iteration'])}")
        return _Run(net, optimizer, int(extra["iteration"]), extra["history"], meta.get("init"),
                    list(meta.get("commands", [])) + [command])
    history: dict[str, list[float]] = {k: [] for k in HISTORY_KEYS}
    net, init_desc = initial_network(init, cfg.arch, cfg.seed)
    optimizer = torch.optim.Adam(net.parameters(), lr=cfg.lr, eps=ADAM_EPS)
    return _Run(net, optimizer, 0, history, init_desc, [command])


def initial_network(init: str | Path, arch: str, seed: int) -> tuple[PolicyValueNet, dict]:
    """(network, what it started from) for a run from ``init``: a checkpoint's weights, or fresh
    weights of ``arch`` from ``seed`` (SCRATCH: the paper's PPO-only rows)."""
    if str(init) == SCRATCH:
        torch.manual_seed(seed)
        return PolicyValueNet(make_config(arch)), {"path": None, "stage": "scratch", "arch": arch, "seeds": {"weights": seed}}
    net, meta = load_checkpoint(init)
    return net, {"path": str(init), "stage": meta.get("stage"), "data": meta.get("data"), "seeds": meta.get("seeds"),
                 "command": meta.get("command")}


def _engine(cfg: PPOConfig) -> Engine:
    """The rollout workers: the same workers every iteration (they keep their network and compiled
    grid world), one in this process."""
    return Engine(cfg.engine, cfg.workers, cfg.ray_address)


def _iteration(cfg: PPOConfig, run: _Run, workers: Session, it: int, objects: tuple[int, ...]) -> dict:
    """One iteration (rollouts, GAE, the clipped update); returns its figures."""
    t0 = time.perf_counter()
    # -- 1. rollouts with the current weights -------------------------------------------------
    weights = workers.share({k: v.detach().clone() for k, v in run.net.state_dict().items()})  # sent once
    ids = [(j, it * cfg.episodes + j) for j in range(cfg.episodes)]
    config = asdict(run.net.config)
    jobs = [(weights, config, ids[w::cfg.workers], objects, cfg.seed, it, w) for w in range(cfg.workers)]
    results = list(in_order(workers.run(collect, jobs)))
    records = [r for rs in results for r in rs]
    if not records:
        raise RuntimeError("no episode was played this iteration")
    episodes = [r["episode"] for r in records]

    # -- 2. GAE per episode, advantages normalised over the batch ------------------------------
    advs, rets = zip(*(gae(e.rewards, r["value"], cfg.gamma, cfg.gae_lambda) for e, r in zip(episodes, records)))
    flat_adv = np.concatenate(advs)
    if cfg.norm_adv and len(flat_adv) > 1:
        advs = [(a - flat_adv.mean()) / (flat_adv.std() + ADV_NORM_EPS) for a in advs]

    # -- 3. clipped PPO update over minibatches of whole episodes -------------------------------
    stats = _update(cfg, run, it, episodes, [r["logp"] for r in records], advs, rets)
    return {
        "iteration": it + 1,
        "mean_return": float(np.mean([e.rewards.sum() for e in episodes])),
        "success_rate": float(np.mean([e.success for e in episodes])),
        "mean_steps": float(np.mean([len(e) if e.success else T_MAX for e in episodes])),  # unsolved: T_max
        **{k: float(np.mean(v)) for k, v in stats.items()},
        "episodes": len(episodes), "frames": int(sum(len(e) for e in episodes)),
        "seconds": time.perf_counter() - t0,
    }


def _update(cfg: PPOConfig, run: _Run, it: int, episodes: list[Episode], logps: list[np.ndarray], advs, rets
            ) -> dict[str, list[float]]:
    """``update_epochs`` passes over minibatches of whole episodes; returns each minibatch's figures."""
    net = run.net
    net.train()
    lengths = [len(e) for e in episodes]
    stats: dict[str, list[float]] = {"policy_loss": [], "value_loss": [], "entropy": [], "approx_kl": [], "clipfrac": []}
    rng = np.random.default_rng([cfg.seed, it, UPDATE_SEED_TAG])
    for _ in range(cfg.update_epochs):
        for mb in pack_batches(lengths, rng.permutation(len(episodes)), cfg.minibatch_frames):
            b = collate([episodes[i] for i in mb])
            t = b["valid"].shape[0]
            old_logp = pad_time([logps[i] for i in mb], t)
            loss, figures = _minibatch_loss(cfg, net, b, old_logp, pad_time([advs[i] for i in mb], t),
                                            pad_time([rets[i] for i in mb], t))
            run.optimizer.zero_grad()
            loss.backward()
            torch.nn.utils.clip_grad_norm_(net.parameters(), cfg.max_grad_norm)
            run.optimizer.step()
            for k, v in figures().items():
                stats[k].append(v)
    net.eval()
    return stats


def _minibatch_loss(cfg: PPOConfig, net: PolicyValueNet, b: dict, old_logp, adv, ret):
    """The PPO loss of one minibatch, and a function giving its figures (read after the step)."""
    valid = b["valid"].float()
    frames = valid.sum()
    # the LSTM recomputed over each stored episode from its first step
    logits, values = net.forward_sequence(b["grids"], b["targets"], b["finished"], b["prev"], b["legal"])
    logp_all = masked_log_softmax(logits)
    logp = logp_all.gather(-1, b["actions"].unsqueeze(-1)).squeeze(-1)
    probs = logp_all.exp() * b["legal"]
    entropy = -(probs * logp_all).sum(-1)  # masked actions: probability 0, no term
    log_ratio = logp - old_logp
    ratio = log_ratio.exp()
    pg_loss = torch.max(-adv * ratio, -adv * ratio.clamp(1 - cfg.clip, 1 + cfg.clip))
    pg_loss = (pg_loss * valid).sum() / frames
    v_loss = 0.5 * ((((values - ret) / net.config.value_scale) ** 2) * valid).sum() / frames
    ent = (entropy * valid).sum() / frames
    loss = pg_loss + cfg.value_coef * v_loss - cfg.entropy_coef * ent

    def figures() -> dict[str, float]:
        with torch.no_grad():
            return {
                "policy_loss": pg_loss.item(), "value_loss": v_loss.item(), "entropy": ent.item(),
                "approx_kl": (((ratio - 1) - log_ratio) * valid).sum().item() / frames.item(),
                "clipfrac": (((ratio - 1).abs() > cfg.clip).float() * valid).sum().item() / frames.item(),
            }

    return loss, figures


def _save(cfg: PPOConfig, run: _Run, out, plot, command: str, objects: tuple[int, ...], last: dict) -> None:
    """The curve and the checkpoint after an iteration."""
    history = run.history
    for k in history:
        history[k].append(float(last[k]))
    meta = {"stage": "ppo", "config": asdict(cfg), "init": run.init_desc, "seeds": {"rollouts": cfg.seed},
            "command": command, "commands": run.commands, "iteration": last["iteration"], "metrics": last,
            "training_seconds": sum(history["seconds"]),
            "data": {"rollouts": f"generated instances, objects {list(objects)}, seed {cfg.seed}, "
                                 f"{cfg.episodes} episodes per iteration"}}
    save_checkpoint(out, run.net, meta, overwrite=True,
                    extra={"optimizer": run.optimizer.state_dict(), "iteration": last["iteration"], "history": history})
    if plot:
        plot_curves(history, plot, [("mean episode return", ("mean_return",)), ("success rate", ("success_rate",)),
                                    ("losses", ("policy_loss", "value_loss")), ("KL / clip fraction", ("approx_kl", "clipfrac"))],
                    xlabel="iteration", title=f"PPO: {cfg.episodes} episodes per iteration, {cfg.workers} workers")
