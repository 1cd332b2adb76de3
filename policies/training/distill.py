"""Search distillation (expert iteration): the network learns from the search it guides.

Per round:
1. self-play: the workers (``npmo.parallel``; the round's weights put once into Ray's object store)
   each play generated instances (training seeds) with MCTS guided by the current network, on a
   simulation budget with no clock (the same data on any machine); every decision keeps the
   search's target: the played move mixed with the root's visit distribution
   (``VISIT_SHARE``; a decision taken from a plan already proven optimal has no new search, its
   target is the move alone), and the episode keeps its rewards (the value target is the
   discounted return, as in imitation);
2. the episodes join a buffer of the last ``buffer_rounds`` rounds;
3. ``epochs`` passes over the buffer: cross-entropy of the masked policy against the search's
   targets plus ``value_coef`` times the value loss (``imitation.batch_loss`` with soft targets).

The checkpoint (safetensors) is written after every round with the curves; it starts from an
imitation or PPO checkpoint (``init``) or fresh weights (``SCRATCH``) and resumes from itself.
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import numpy as np
import torch

from npmo.parallel import Engine, Session, in_order, open_session

from ..generator import generate_problem
from ..grid_world import NUM_PRIMITIVES, GridWorld, encode_action
from ..network import NetworkEvaluator, PolicyValueNet, load_checkpoint, save_checkpoint
from ..observation import action_mask_flat
from ..planners import Budget
from ..planners.mcts import MCTSConfig, MCTSPlanner, NetworkPrior
from .curves import plot_curves
from .dataset import DISTILL_SEED_BASE, Episode, EpisodeRecorder, check_training_seed, pack_batches, worker_network
from .imitation import ILConfig, batch_loss
from .progress import progress_ticks
from .ppo import SCRATCH, initial_network  # noqa: F401  (SCRATCH: the one spelling of fresh weights)

VISIT_SHARE = 0.5  # of a decision's target: the rest is the played move (the incumbent plan's first, what the search chose)
INFEASIBLE_RETRIES = 5


@dataclass
class DistillConfig:
    rounds: int = 10
    episodes: int = 16  # self-play episodes per round, over all workers
    objects: tuple[int, ...] = (10, 15, 20)
    budget_nodes: int = 50  # simulations per decision of the self-play search
    epochs: int = 2  # passes over the buffer per round
    buffer_rounds: int = 4  # rounds of episodes trained on
    lr: float = 2e-4
    batch_frames: int = 256
    value_coef: float = 0.5
    gamma: float = 0.99
    max_grad_norm: float = 1.0
    seed: int = DISTILL_SEED_BASE
    arch: str = "paper"  # architecture of fresh weights (init SCRATCH)
    threads: int = 1
    workers: int = 2
    engine: str = "ray"
    ray_address: str | None = None


HISTORY_KEYS = ("self_play_success", "self_play_steps", "policy_loss", "value_loss", "agreement", "frames", "seconds")


# -- self-play (runs in the workers) ---------------------------------------------------------------
def visit_target(visits: dict, played: tuple[int, int], slots: int) -> np.ndarray:
    """A decision's policy target over the flat actions: ``VISIT_SHARE`` of the root's visit
    distribution (where the search ran) and the rest on the played move."""
    target = np.zeros(NUM_PRIMITIVES * slots, dtype=np.float32)
    total = sum(visits.values())
    share = VISIT_SHARE if total > 0 else 0.0
    for action, count in visits.items():
        target[encode_action(*action)] += share * count / total
    target[encode_action(*played)] += 1.0 - share
    return target


def self_play(job: tuple) -> Episode | None:
    """One generated instance played by network-guided MCTS: the episode with its search targets."""
    weights, config, n, k, seed, budget_nodes = job
    net = worker_network(config)
    net.load_state_dict(weights.get())
    for attempt in range(INFEASIBLE_RETRIES):  # provably infeasible instances: the next ids of this slot
        problem = generate_problem(n, np.random.default_rng([seed, n, k + attempt * 1_000_003]))
        world = GridWorld(problem)
        if not world.infeasible_objects():
            break
    else:
        return None
    planner = MCTSPlanner(MCTSConfig(prior="network"), Budget(seconds=3600.0, nodes=budget_nodes),
                          prior_fn=NetworkPrior(NetworkEvaluator(net, threads=None)), name="mcts-distill")
    planner.reset(world, seed=int(np.random.default_rng([seed, n, k, 1]).integers(2**31)))
    slots = net.config.slots
    state = world.initial_state()
    rec = EpisodeRecorder(world, slots)
    targets: list[np.ndarray] = []
    prev = -1
    while not state.done:
        legal = action_mask_flat(world, state, slots)
        if not legal.any():
            break
        searched_before = planner.last_result
        action = planner.act(state.copy())
        if action is None:
            break
        searched = planner.last_result is not searched_before and planner.last_result is not None
        rec.frame(state, legal, prev)
        targets.append(visit_target(planner.last_result.visits if searched and planner.last_result else {}, action, slots))
        result = world.step(state, *action)
        rec.outcome(encode_action(*action), float(result.reward))
        prev = encode_action(*action)
    if not targets:
        return None
    episode = rec.episode(state.success)
    return replace(episode, policy_targets=np.stack(targets))


# -- training (in this process) ---------------------------------------------------------------------
@dataclass
class _Run:
    net: PolicyValueNet
    optimizer: torch.optim.Optimizer
    start: int
    history: dict[str, list[float]]
    init: dict
    commands: list[str] = field(default_factory=list)


def train_distill(cfg: DistillConfig, out: str | Path, *, init: str | Path | None = None, resume: str | Path | None = None,
                  plot: str | Path | None = None, command: str = "", progress: bool = True, log=print) -> dict:
    """Rounds of self-play and training from ``init`` (a checkpoint or SCRATCH) or ``resume``;
    the checkpoint is written to ``out`` after every round."""
    check_training_seed(cfg.seed)
    if resume is None and Path(out).exists():
        raise FileExistsError(f"{out} exists; refusing to overwrite it (resume from it with --resume)")
    if (init is None) == (resume is None):
        raise ValueError("give exactly one of init (a checkpoint or SCRATCH) and resume (a distillation checkpoint)")
    torch.set_num_threads(cfg.threads)
    t_start = time.perf_counter()
    run = _start_run(cfg, init, resume, command, log)
    loss_cfg = ILConfig(data=[], gamma=cfg.gamma, value_coef=cfg.value_coef)
    buffer: list[list[Episode]] = []
    last: dict = {}
    with (progress_ticks(progress, cfg.rounds, run.start, "distill", "round") as tick,
          open_session(Engine(cfg.engine, cfg.workers, cfg.ray_address)) as workers):
        torch.set_num_threads(cfg.threads)
        for r in range(run.start, cfg.rounds):
            t0 = time.perf_counter()
            episodes = _self_play(cfg, run, workers, r)
            buffer = (buffer + [episodes])[-cfg.buffer_rounds:]
            stats = _train(cfg, run, [e for b in buffer for e in b], loss_cfg, r)
            last = {"round": r + 1, "self_play_success": float(np.mean([e.success for e in episodes])),
                    "self_play_steps": float(np.mean([len(e) if e.success else 50 for e in episodes])),
                    **stats, "frames": float(sum(len(e) for e in episodes)), "seconds": time.perf_counter() - t0}
            _save(cfg, run, out, plot, last)
            tick(sr=f"{last['self_play_success']:.2f}", loss=f"{last['policy_loss']:.3f}")
    last["wall_seconds"] = time.perf_counter() - t_start
    return last


def _start_run(cfg: DistillConfig, init, resume, command: str, log) -> _Run:
    if resume is not None:
        net, meta, extra = load_checkpoint(resume, with_extra=True)
        if meta.get("stage") != "distill":
            raise ValueError(f"{resume} is a {meta.get('stage')} checkpoint, not a distillation one; start from it with init")
        optimizer = torch.optim.Adam(net.parameters(), lr=cfg.lr)
        optimizer.load_state_dict(extra["optimizer"])
        log(f"resuming from {resume} at round {int(extra['round'])}")
        return _Run(net, optimizer, int(extra["round"]), extra["history"], meta.get("init", {}),
                    list(meta.get("commands", [])) + [command])
    net, init_desc = initial_network(init, cfg.arch, cfg.seed)
    optimizer = torch.optim.Adam(net.parameters(), lr=cfg.lr)
    return _Run(net, optimizer, 0, {k: [] for k in HISTORY_KEYS}, init_desc, [command])


def _self_play(cfg: DistillConfig, run: _Run, workers: Session, r: int) -> list[Episode]:
    weights = workers.share({k: v.detach().clone() for k, v in run.net.state_dict().items()})
    config = asdict(run.net.config)
    jobs = [(weights, config, cfg.objects[j % len(cfg.objects)], r * cfg.episodes + j, cfg.seed, cfg.budget_nodes)
            for j in range(cfg.episodes)]
    episodes = [e for e in in_order(workers.run(self_play, jobs)) if e is not None]
    if not episodes:
        raise RuntimeError("self-play gave no episode this round")
    return episodes


def _train(cfg: DistillConfig, run: _Run, episodes: list[Episode], loss_cfg: ILConfig, r: int) -> dict[str, float]:
    """``epochs`` passes over ``episodes``; the figures of the last pass."""
    run.net.train()
    rng = np.random.default_rng([cfg.seed, r, 7])
    lengths = [len(e) for e in episodes]
    sums = np.zeros(4)
    for _ in range(cfg.epochs):
        sums[:] = 0
        for batch in pack_batches(lengths, rng.permutation(len(episodes)), cfg.batch_frames):
            loss, pl, vl, agree, frames = batch_loss(run.net, [episodes[i] for i in batch], loss_cfg)
            run.optimizer.zero_grad()
            loss.backward()
            torch.nn.utils.clip_grad_norm_(run.net.parameters(), cfg.max_grad_norm)
            run.optimizer.step()
            sums += [pl.item() * frames.item(), vl.item() * frames.item(), agree.item(), frames.item()]
    run.net.eval()
    return {"policy_loss": sums[0] / sums[3], "value_loss": sums[1] / sums[3], "agreement": sums[2] / sums[3]}


def _save(cfg: DistillConfig, run: _Run, out, plot, last: dict) -> None:
    for k in HISTORY_KEYS:
        run.history[k].append(float(last[k]))
    meta = {"stage": "distill", "config": asdict(cfg), "init": run.init, "seeds": {"self_play": cfg.seed},
            "command": run.commands[-1] if run.commands else "", "commands": run.commands, "round": last["round"],
            "metrics": last, "training_seconds": sum(run.history["seconds"])}
    extra = {"optimizer": run.optimizer.state_dict(), "round": last["round"], "history": run.history}
    save_checkpoint(out, run.net, meta, overwrite=True, extra=extra)
    if plot:
        plot_curves(run.history, plot, [("self-play success", ["self_play_success"]), ("losses", ["policy_loss", "value_loss"]),
                                        ("agreement with the search", ["agreement"])],
                    xlabel="round", title=f"search distillation: {cfg.episodes} episodes a round, "
                                          f"{cfg.budget_nodes} simulations a decision")
