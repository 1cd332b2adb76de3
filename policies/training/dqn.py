"""DQN for SceneMover's Q-network (the paper's DQN row), CleanRL style: one file, top to bottom.

Per iteration:
1. the workers (``npmo.parallel``; the weights put once into Ray's object store) play ``episodes``
   generated instances (training seeds, never the evaluation ones; provably infeasible ones
   skipped) epsilon-greedily: with probability epsilon a uniformly random legal action, else the
   masked argmax of Q (illegal actions at -inf, never chosen), on the grid world's rewards; the
   LSTM runs along every move, random or not; an episode ends on success, at T_max = 50 moves,
   or when nothing is legal. Epsilon falls linearly from ``epsilon_start`` to ``epsilon_end``
   over the first ``exploration_fraction`` of the iterations. The same workers also play
   ``eval_episodes`` fixed instances greedily (epsilon 0): the curve's "greedy success";
2. the episodes join a replay buffer of the last ``buffer_episodes`` episodes. Whole episodes:
   the LSTM needs each from its first frame (DRQN's bootstrapped sequential updates). Expert
   demonstrations (``demos``, SceneMover pickles with actions, as imitation reads them) stay in
   the buffer for good and make up ``demo_fraction`` of every batch (DQfD's warm start, without
   its margin loss);
3. ``updates`` gradient steps, each on a batch of whole episodes (at least ``batch_frames``
   decisions) drawn with replacement, Q recomputed over each episode by the online and the
   target network; the n-step double-DQN target
       y_t = r_t + g r_{t+1} + ... + g^(n-1) r_{t+n-1} + g^n Q_target(s_{t+n}, argmax_a Q_online(s_{t+n}, a))
   with no bootstrap past the episode's end (success, T_max and "stuck" are terminal, as in PPO's
   GAE); Huber loss on ``(Q - y) / value_scale``, Adam, gradient clipping; the target network is
   copied from the online one every ``target_every`` updates. Updates start once the buffer holds
   ``batch_frames`` decisions;
4. the curve (returns, success rates, epsilon, loss, mean Q of the moves taken) and a checkpoint.

Instance ``j`` of iteration ``i`` has ``n = objects[j % len(objects)]`` objects and is instance
``k = i * episodes + j`` from ``seed`` (the greedy evaluation's are ``EVAL_ID_BASE + j``); worker
``w``'s exploration in iteration ``i`` is seeded by ``(seed, i, w)``. Resuming restores the
online and target weights, Adam, the iteration and update counters and the curves; the replay
buffer is not stored (a resumed run refills it, its demonstrations read again).
"""

from __future__ import annotations

import copy
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F

from npmo.parallel import Engine, Session, in_order, open_session

from ..network import PolicyValueNet, load_checkpoint, save_checkpoint
from ..problem import T_MAX
from ..q_network import masked_argmax, q_config, q_from_heads, q_sequence
from .curves import plot_curves
from .dataset import (DQN_SEED_BASE, Episode, check_training_seed, collate, pad_time, play_network_episode, training_world,
                      worker_network)
from .imitation import load_episodes
from .progress import progress_ticks

EVAL_ID_BASE = 1_000_000_000  # instance ids of the greedy evaluation (training ids stay far below)
UPDATE_SEED_TAG = 99  # the batches of iteration i are drawn with (seed, i, this)


@dataclass
class DQNConfig:
    iterations: int = 100
    episodes: int = 4  # epsilon-greedy episodes per iteration, over all workers
    eval_episodes: int = 8  # greedy episodes per iteration on the same fixed instances (0: none)
    updates: int = 8  # gradient steps per iteration
    batch_frames: int = 128  # decisions per batch, whole episodes
    buffer_episodes: int = 400  # the replay buffer: the last this many episodes (demonstrations beside)
    demos: list[str] = field(default_factory=list)  # expert SceneMover pickles kept in the buffer for good
    demo_fraction: float = 0.25  # of each batch's decisions, from the demonstrations (where there are some)
    lr: float = 1e-4
    gamma: float = 0.99
    n_step: int = 3
    target_every: int = 50  # updates between copies of the online network into the target
    epsilon_start: float = 1.0
    epsilon_end: float = 0.05
    exploration_fraction: float = 0.5  # of the iterations, over which epsilon falls
    max_grad_norm: float = 10.0
    objects: tuple[int, ...] = (5, 10)
    seed: int = DQN_SEED_BASE
    arch: str = "paper"  # architecture of fresh weights; a resumed run keeps its checkpoint's
    threads: int = 1  # torch threads of the update (the workers use 1 each)
    workers: int = 2  # episode workers (1: in this process)
    engine: str = "ray"  # where the episodes run (npmo.parallel): ray or processes
    ray_address: str | None = None


def epsilon_at(cfg: DQNConfig, iteration: int) -> float:
    """The exploration rate of ``iteration``: linear from start to end, then flat."""
    span = max(1.0, cfg.exploration_fraction * cfg.iterations)
    frac = min(1.0, iteration / span)
    return cfg.epsilon_start + frac * (cfg.epsilon_end - cfg.epsilon_start)


# -- episodes (run in the workers) -------------------------------------------------------------
def play_episode(net: PolicyValueNet, world, epsilon: float, rng: np.random.Generator) -> Episode:
    """One episode, epsilon-greedy over the legal actions (epsilon 0: the greedy policy)."""
    scale = net.config.value_scale

    def choose(logits: torch.Tensor, value: torch.Tensor, legal: np.ndarray) -> int:
        if epsilon > 0 and rng.random() < epsilon:
            return int(rng.choice(np.flatnonzero(legal)))
        return int(masked_argmax(q_from_heads(logits, value, scale)))

    return play_network_episode(net, world, choose)


def collect(job: tuple) -> list[dict]:
    """Worker job ``(shared weights, network config, [(slot, instance id)], objects, seed, epsilon,
    evaluation, (iteration, worker))`` -> episode records (``evaluation``: the greedy curve's, never replayed)."""
    weights, config, ids, objects, seed, epsilon, evaluation, (iteration, worker) = job
    net = worker_network(config)
    net.load_state_dict(weights.get())
    rng = np.random.default_rng([seed, iteration, worker])
    out = []
    for j, k in ids:
        n = objects[j % len(objects)]
        episode = play_episode(net, training_world(n, seed, k), epsilon, rng)
        if len(episode):
            out.append({"episode": episode, "objects": n, "evaluation": evaluation})
    return out


# -- the update --------------------------------------------------------------------------------
def n_step_targets(rewards: torch.Tensor, valid: torch.Tensor, q_online: torch.Tensor, q_target: torch.Tensor,
                   gamma: float, n: int) -> torch.Tensor:
    """Double-DQN n-step targets ``(T, B)`` of whole episodes: rewards and valid ``(T, B)`` (zero
    and False after an episode's end), online and target Q ``(T, B, 5N)``. The bootstrap action is
    the online network's masked argmax at ``t + n``, valued by the target network; there is none
    where ``t + n`` is past the episode's end (terminal)."""
    t = rewards.shape[0]
    y = torch.zeros_like(rewards)
    for k in range(min(n, t)):
        y[: t - k] += gamma ** k * rewards[k:]
    if n < t:
        best = masked_argmax(q_online.detach())
        q_next = q_target.gather(-1, best.unsqueeze(-1)).squeeze(-1)
        y[: t - n] += gamma ** n * q_next[n:] * valid[n:].float()
    return y


def batch_loss(cfg: DQNConfig, net: PolicyValueNet, target: PolicyValueNet, episodes: list[Episode]):
    """(Huber loss on scaled TD errors, mean Q of the moves taken) of one batch of whole episodes."""
    b = collate(episodes)
    valid = b["valid"]
    frames = valid.float().sum()
    q = q_sequence(net, b)
    with torch.no_grad():
        q_tgt = q_sequence(target, b)
    y = n_step_targets(pad_time([e.rewards for e in episodes], valid.shape[0]), valid, q, q_tgt, cfg.gamma, cfg.n_step)
    q_taken = q.gather(-1, b["actions"].unsqueeze(-1)).squeeze(-1)
    scale = net.config.value_scale
    td = F.smooth_l1_loss(q_taken / scale, y / scale, reduction="none")
    loss = (td * valid.float()).sum() / frames
    return loss, (q_taken.detach() * valid.float()).sum() / frames


def _draw(rng: np.random.Generator, episodes: list[Episode], frames: float) -> list[Episode]:
    """Episodes drawn uniformly with replacement until they hold ``frames`` decisions."""
    out: list[Episode] = []
    count = 0
    while episodes and count < frames:
        e = episodes[int(rng.integers(len(episodes)))]
        out.append(e)
        count += len(e)
    return out


# -- the loop ----------------------------------------------------------------------------------
@dataclass
class _Run:
    """What a run starts from: the online and target networks, the optimizer, the counters, the
    curves so far and the command lines that produced the weights."""

    net: PolicyValueNet
    target: PolicyValueNet
    optimizer: torch.optim.Optimizer
    start: int
    updates: int
    history: dict[str, list[float]]
    commands: list[str]


HISTORY_KEYS = ("mean_return", "success_rate", "greedy_return", "greedy_success", "epsilon", "loss", "q_mean",
                "seconds")


def train_dqn(cfg: DQNConfig, out: str | Path, *, resume: str | Path | None = None, plot: str | Path | None = None,
              command: str = "", progress: bool = True, log=print) -> dict:
    """Train fresh weights (or ``resume``); checkpoint to ``out`` every iteration."""
    check_training_seed(cfg.seed)
    if resume is None and Path(out).exists():
        raise FileExistsError(f"{out} exists; refusing to overwrite it (resume from it with --resume)")
    torch.set_num_threads(cfg.threads)
    t_start = time.perf_counter()
    run = _start_run(cfg, resume, command, log)
    engine = Engine(cfg.engine, cfg.workers, cfg.ray_address)
    demos, demo_desc = load_episodes(cfg.demos, engine) if cfg.demos else ([], None)
    buffer: list[Episode] = []
    objects = tuple(int(n) for n in cfg.objects)
    last: dict = {}
    with progress_ticks(progress, cfg.iterations, run.start, "dqn", "it") as tick, open_session(engine) as workers:
        torch.set_num_threads(cfg.threads)  # the update's threads (episodes in this process use them too)
        for it in range(run.start, cfg.iterations):
            t0 = time.perf_counter()
            played, greedy = _play(cfg, run, workers, it, objects)
            buffer = (buffer + played)[-cfg.buffer_episodes:]
            stats = _update(cfg, run, it, buffer, demos)
            last = {"iteration": it + 1, "mean_return": float(np.mean([e.rewards.sum() for e in played])),
                    "success_rate": float(np.mean([e.success for e in played])),
                    "greedy_return": float(np.mean([e.rewards.sum() for e in greedy])) if greedy else float("nan"),
                    "greedy_success": float(np.mean([e.success for e in greedy])) if greedy else float("nan"),
                    "greedy_steps": float(np.mean([len(e) if e.success else T_MAX for e in greedy])) if greedy else float("nan"),
                    "epsilon": epsilon_at(cfg, it), **stats, "updates": run.updates, "buffer_episodes": len(buffer),
                    "seconds": time.perf_counter() - t0}
            _save(cfg, run, out, plot, command, objects, demo_desc, last)
            tick(ret=f"{last['mean_return']:.1f}", greedy=f"{last['greedy_success']:.2f}", eps=f"{last['epsilon']:.2f}")
    last["wall_seconds"] = time.perf_counter() - t_start
    return last


def _start_run(cfg: DQNConfig, resume, command: str, log) -> _Run:
    """Fresh seeded weights (the target a copy), or the state of the DQN checkpoint to resume."""
    if resume is not None:
        net, meta, extra = load_checkpoint(resume, with_extra=True, kind=q_config().kind)
        if meta.get("stage") != "dqn":
            raise ValueError(f"{resume} is a {meta.get('stage')} checkpoint, not a DQN one")
        target = copy.deepcopy(net)
        target.load_state_dict(extra["target"])
        optimizer = torch.optim.Adam(net.parameters(), lr=cfg.lr)
        optimizer.load_state_dict(extra["optimizer"])
        log(f"resuming from {resume} at iteration {int(extra['iteration'])}")
        return _Run(net, target.eval(), optimizer, int(extra["iteration"]), int(extra["updates"]), extra["history"],
                    list(meta.get("commands", [])) + [command])
    torch.manual_seed(cfg.seed)
    net = PolicyValueNet(q_config(cfg.arch)).eval()
    optimizer = torch.optim.Adam(net.parameters(), lr=cfg.lr)
    return _Run(net, copy.deepcopy(net).eval(), optimizer, 0, 0, {k: [] for k in HISTORY_KEYS}, [command])


def _play(cfg: DQNConfig, run: _Run, workers: Session, it: int, objects: tuple[int, ...]
          ) -> tuple[list[Episode], list[Episode]]:
    """The iteration's epsilon-greedy episodes and its greedy evaluation, on the workers."""
    weights = workers.share({k: v.detach().clone() for k, v in run.net.state_dict().items()})  # sent once
    config = asdict(run.net.config)
    explore = [(j, it * cfg.episodes + j) for j in range(cfg.episodes)]
    evaluate = [(j, EVAL_ID_BASE + j) for j in range(cfg.eval_episodes)]
    eps = epsilon_at(cfg, it)
    jobs = [(weights, config, explore[w::cfg.workers], objects, cfg.seed, eps, False, (it, w)) for w in range(cfg.workers)]
    jobs += [(weights, config, evaluate[w::cfg.workers], objects, cfg.seed, 0.0, True, (it, cfg.workers + w))
             for w in range(cfg.workers) if evaluate[w::cfg.workers]]
    records = [r for rs in in_order(workers.run(collect, jobs)) for r in rs]
    played = [r["episode"] for r in records if not r["evaluation"]]
    greedy = [r["episode"] for r in records if r["evaluation"]]
    if not played:
        raise RuntimeError("no episode was played this iteration")
    return played, greedy


def _update(cfg: DQNConfig, run: _Run, it: int, buffer: list[Episode], demos: list[Episode]) -> dict[str, float]:
    """``updates`` gradient steps on batches from the buffer and the demonstrations."""
    if sum(len(e) for e in buffer) + sum(len(e) for e in demos) < cfg.batch_frames:
        return {"loss": float("nan"), "q_mean": float("nan")}
    rng = np.random.default_rng([cfg.seed, it, UPDATE_SEED_TAG])
    share = cfg.demo_fraction if demos else 0.0
    losses, qs = [], []
    run.net.train()
    for _ in range(cfg.updates):
        batch = _draw(rng, buffer, (1 - share) * cfg.batch_frames) + _draw(rng, demos, share * cfg.batch_frames)
        loss, q_mean = batch_loss(cfg, run.net, run.target, batch)
        run.optimizer.zero_grad()
        loss.backward()
        torch.nn.utils.clip_grad_norm_(run.net.parameters(), cfg.max_grad_norm)
        run.optimizer.step()
        run.updates += 1
        if run.updates % cfg.target_every == 0:
            run.target.load_state_dict(run.net.state_dict())
        losses.append(loss.item())
        qs.append(q_mean.item())
    run.net.eval()
    return {"loss": float(np.mean(losses)), "q_mean": float(np.mean(qs))}


def _save(cfg: DQNConfig, run: _Run, out, plot, command: str, objects: tuple[int, ...], demo_desc: dict | None,
          last: dict) -> None:
    """The curve and the checkpoint after an iteration."""
    for k in run.history:
        run.history[k].append(float(last[k]))
    meta = {"stage": "dqn", "config": asdict(cfg), "seeds": {"episodes": cfg.seed, "weights": cfg.seed},
            "command": command, "commands": run.commands, "iteration": last["iteration"], "metrics": last,
            "training_seconds": sum(run.history["seconds"]),
            "data": {"episodes": f"generated instances, objects {list(objects)}, seed {cfg.seed}, {cfg.episodes} "
                                 f"epsilon-greedy episodes per iteration", "demos": demo_desc}}
    extra = {"optimizer": run.optimizer.state_dict(), "target": run.target.state_dict(), "iteration": last["iteration"],
             "updates": run.updates, "history": run.history}
    save_checkpoint(out, run.net, meta, overwrite=True, extra=extra)
    if plot:
        plot_curves(run.history, plot, [("episode return", ("mean_return", "greedy_return")),
                                        ("success rate", ("success_rate", "greedy_success")),
                                        ("TD loss (Huber, scaled) / epsilon", ("loss", "epsilon")),
                                        ("mean Q of the moves taken", ("q_mean",))],
                    xlabel="iteration", title=f"DQN: {cfg.episodes} episodes and {cfg.updates} updates per iteration, "
                                              f"{len(cfg.demos) and 'with' or 'no'} demonstrations")
