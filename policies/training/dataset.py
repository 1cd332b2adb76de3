"""Expert data for imitation: a planner's solved episodes on generated instances.

A planner (default ``greedy-k``) plays generated instances; each solved episode is kept as its
:class:`~npmo.policies.problem.Problem` with ``expert_actions`` = the episode's moves, and the
set is written as a SceneMover pickle (the ``actions`` field), never overwriting a file.
Provably infeasible instances are skipped before the first move; unsolved episodes are dropped.

Seeds: instance ``k`` with ``n`` objects is ``generate_problem(n, default_rng([seed, n, k]))``,
exactly instance ``k`` of ``generate_problems(n, count, seed)``. Training seeds must stay out of
the evaluation seeds (2026 and the benchmark range 1000-1999, see :func:`check_training_seed`);
the project's training data uses seeds from :data:`TRAINING_SEED_BASE` (10_000) up, PPO rollouts
from :data:`PPO_SEED_BASE` (20_000) up, DQN's episodes from :data:`DQN_SEED_BASE` (40_000).
Attempts go round-robin over the object counts (attempt ``a``: ``n = objects[a % len(objects)]``,
``k = a // len(objects)``), so a dataset is reproducible from (planner, seed, objects, episodes).
The trainers' own episodes come from :func:`training_world` and :func:`play_network_episode`.
"""

from __future__ import annotations

import dataclasses
import os
import time
from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import dataclass, field

import numpy as np

from npmo.parallel import Engine, in_order, run_jobs

from ..generator import generate_problem
from ..grid_world import NUM_PRIMITIVES, GridWorld, decode_action, encode_action
from ..planners import DEFAULT_GREEDY_K
from ..problem import Problem

TRAINING_SEED_BASE = 10_000
PPO_SEED_BASE = 20_000
DISTILL_SEED_BASE = 30_000  # search distillation's self-play instances (training/distill.py)
DQN_SEED_BASE = 40_000  # DQN's episodes (training/dqn.py)
RESERVED_SEEDS = frozenset({2026, *range(1000, 2000)})


def check_training_seed(seed: int) -> int:
    """``seed`` if it may be used for training data; ValueError for an evaluation seed."""
    if int(seed) in RESERVED_SEEDS:
        raise ValueError(f"seed {seed} is reserved for evaluation (2026 and 1000-1999); use {TRAINING_SEED_BASE} or above")
    return int(seed)


@dataclass
class DatasetConfig:
    planner: str = "greedy-k"
    k: int = DEFAULT_GREEDY_K  # greedy-k: randomized greedy runs per plan
    episodes: int = 300  # solved episodes wanted
    objects: tuple[int, ...] = (5, 10, 15, 20)
    seed: int = TRAINING_SEED_BASE
    workers: int = 2
    max_attempts: int | None = None  # default 4 x episodes
    engine: str = "ray"  # where the expert episodes run (npmo.parallel): ray or processes; one worker: in process
    ray_address: str | None = None  # a Ray cluster's head, else a local Ray instance


@dataclass
class EpisodeOutcome:
    num_objects: int
    index: int
    status: str  # "solved", "unsolved", "infeasible"
    problem: Problem | None = None
    steps: int = 0
    reward: int = 0
    seconds: float = 0.0


@dataclass
class DatasetSummary:
    path: str
    solved: int = 0
    attempts: int = 0
    infeasible: int = 0
    unsolved: int = 0
    seconds: float = 0.0
    per_objects: dict[int, int] = field(default_factory=dict)
    mean_steps: float = 0.0
    interrupted: bool = False  # stopped by Ctrl-C; what was collected is written

    def describe(self) -> str:
        counts = ", ".join(f"{n}: {c}" for n, c in sorted(self.per_objects.items()))
        return (f"{'interrupted: ' if self.interrupted else ''}{self.solved} solved episodes ({counts} by object count; mean {self.mean_steps:.1f} moves) "
                f"from {self.attempts} instances ({self.infeasible} infeasible skipped, {self.unsolved} unsolved) "
                f"in {self.seconds:.0f} s -> {self.path}")


def attempt_task(a: int, objects: Sequence[int]) -> tuple[int, int]:
    return int(objects[a % len(objects)]), a // len(objects)


def make_expert(planner: str, k: int):
    from ..planners import make_planner

    return make_planner(planner, k=k) if planner == "greedy-k" else make_planner(planner)


def run_expert_episode(task: tuple[int, int, int, str, int]) -> EpisodeOutcome:
    """Play one generated instance ``(n, k, seed, planner, planner_k)`` with the planner."""
    n, k, seed, planner_name, planner_k = task
    t0 = time.perf_counter()
    problem = generate_problem(n, np.random.default_rng([seed, n, k]))
    world = GridWorld(problem)
    if world.infeasible_objects():
        return EpisodeOutcome(n, k, "infeasible", seconds=time.perf_counter() - t0)
    planner = make_expert(planner_name, planner_k)
    planner.reset(world, seed=int(np.random.default_rng([seed, n, k, 1]).integers(2**31)))
    state = world.initial_state()
    actions = []
    while not state.done:
        action = planner.act(state)
        if action is None or not world.step(state, *action).legal:
            break
        actions.append((int(action[0]), int(action[1])))
    if not state.success:
        return EpisodeOutcome(n, k, "unsolved", steps=state.steps, seconds=time.perf_counter() - t0)
    solved = dataclasses.replace(problem, expert_actions=tuple(actions))
    return EpisodeOutcome(n, k, "solved", solved, state.steps, state.total_reward, time.perf_counter() - t0)


def iter_outcomes(tasks: Sequence[tuple], engine: Engine) -> Iterator[EpisodeOutcome]:
    """The expert's outcome of every task, in task order (the dataset is the first N solved, the
    same whichever worker was faster); stopping early cancels the tasks not started."""
    yield from in_order(run_jobs(run_expert_episode, tasks, engine))


def generate_dataset(cfg: DatasetConfig, path: str, progress: Callable[[EpisodeOutcome], None] | None = None) -> DatasetSummary:
    """Collect ``cfg.episodes`` solved episodes and write them to ``path`` (never overwritten)."""
    from ..instance_files import instance_format, write_instances
    from ..instance_errors import InstanceFileError

    check_training_seed(cfg.seed)
    if instance_format(path) != "scenemover":
        raise InstanceFileError(path, "expert data is written as a SceneMover pickle (.pkl)")
    if os.path.exists(path):
        raise InstanceFileError(path, "exists; choose another output file (nothing is overwritten)")
    max_attempts = cfg.max_attempts or 4 * cfg.episodes
    tasks = [attempt_task(a, cfg.objects) + (cfg.seed, cfg.planner, cfg.k) for a in range(max_attempts)]
    summary = DatasetSummary(path=str(path))
    problems: list[Problem] = []
    steps = []
    t0 = time.perf_counter()
    try:
        for outcome in iter_outcomes(tasks, Engine(cfg.engine, cfg.workers, cfg.ray_address)):
            summary.attempts += 1
            if outcome.status == "solved":
                assert outcome.problem is not None, "a solved outcome carries its problem"
                problems.append(outcome.problem)
                steps.append(outcome.steps)
                summary.per_objects[outcome.num_objects] = summary.per_objects.get(outcome.num_objects, 0) + 1
            elif outcome.status == "infeasible":
                summary.infeasible += 1
            else:
                summary.unsolved += 1
            if progress is not None:
                progress(outcome)
            if len(problems) >= cfg.episodes:
                break
    except KeyboardInterrupt:  # keep what was collected: hours of expert time are not thrown away
        summary.interrupted = True
    summary.solved = len(problems)
    summary.mean_steps = float(np.mean(steps)) if steps else 0.0
    summary.seconds = time.perf_counter() - t0
    if not problems:
        raise RuntimeError(f"the planner solved none of {summary.attempts} instances; nothing written")
    write_instances(path, problems)
    return summary


# -- episodes as frames: what imitation and PPO train on -------------------------------------------
@dataclass
class Episode:
    """One episode in the network's compact input form (see ``network.masks_from_grids``).

    Frame t is the state *before* move t: ``grids[t]`` the occupancy grid, ``finished[t]`` the
    objects at target, ``prev[t]`` the previous flat action (-1 at t = 0), ``legal[t]`` the flat
    legality mask, ``actions[t]`` the move taken, ``rewards[t]`` its reward.
    """

    grids: np.ndarray  # (T, M, M) int8
    targets: np.ndarray  # (M, M) int8
    finished: np.ndarray  # (T, N) bool
    prev: np.ndarray  # (T,) int64
    legal: np.ndarray  # (T, 5N) bool
    actions: np.ndarray  # (T,) int64
    rewards: np.ndarray  # (T,) float32
    success: bool = False
    num_objects: int = 0
    policy_targets: np.ndarray | None = None  # (T, 5N) float32: a search's distribution per frame (distillation)

    def __len__(self) -> int:
        return len(self.actions)


class EpisodeRecorder:
    """Builds an :class:`Episode` frame by frame while a world is played."""

    def __init__(self, world: GridWorld, slots: int = 25):
        from ..network import target_grid

        self.world, self.slots = world, slots
        self.targets = target_grid(world)
        self.grids: list[np.ndarray] = []
        self.finished: list[np.ndarray] = []
        self.prev: list[int] = []
        self.legal: list[np.ndarray] = []
        self.actions: list[int] = []
        self.rewards: list[float] = []

    def frame(self, state, legal_flat: np.ndarray, prev: int) -> None:
        fin = np.zeros(self.slots, dtype=bool)
        fin[: self.world.n] = self.world.at_target(state)
        self.grids.append(state.grid.copy())
        self.finished.append(fin)
        self.prev.append(prev)
        self.legal.append(legal_flat)

    def outcome(self, action: int, reward: float) -> None:
        self.actions.append(action)
        self.rewards.append(reward)

    def episode(self, success: bool) -> Episode:
        t = len(self.actions)
        m = self.world.m
        return Episode(
            np.array(self.grids[:t], dtype=np.int8).reshape(t, m, m), self.targets,
            np.array(self.finished[:t], dtype=bool).reshape(t, self.slots), np.array(self.prev[:t], dtype=np.int64),
            np.array(self.legal[:t], dtype=bool).reshape(t, NUM_PRIMITIVES * self.slots), np.array(self.actions, dtype=np.int64),
            np.array(self.rewards, dtype=np.float32), bool(success), self.world.n,
        )


INFEASIBLE_RETRIES = 20  # instance ids tried per episode slot before playing an infeasible one
RETRY_ID_STRIDE = 1_000_003  # a retry's instance id offset (a prime, far beyond any slot's own ids)


def training_world(n: int, seed: int, k: int) -> GridWorld:
    """Instance ``k`` of ``n`` objects from ``seed`` as a world, skipping provably infeasible
    instances (the next ids of this slot are tried, ``INFEASIBLE_RETRIES`` at most)."""
    for attempt in range(INFEASIBLE_RETRIES):
        world = GridWorld(generate_problem(n, np.random.default_rng([seed, n, k + attempt * RETRY_ID_STRIDE])))
        if not world.infeasible_objects():
            break
    return world


def play_network_episode(net, world: GridWorld, choose: Callable) -> Episode:
    """One episode of ``net`` on ``world``, the LSTM carried from move to move:
    ``choose(masked logits (5N,), value, flat legal mask) -> flat action`` decides each move (a
    masked choice: illegal actions are never taken). The episode ends on success, at T_max, or
    when nothing is legal (stuck: nothing can ever change)."""
    import torch

    from ..observation import action_mask_flat

    slots = net.config.slots
    state = world.initial_state()
    rec = EpisodeRecorder(world, slots)
    targets = torch.from_numpy(rec.targets).unsqueeze(0)
    hidden, prev = net.initial_hidden(1), -1
    with torch.no_grad():
        while not state.done:
            legal = action_mask_flat(world, state, slots)
            if not legal.any():
                break
            rec.frame(state, legal, prev)
            fin = torch.from_numpy(rec.finished[-1].astype(np.float32)).unsqueeze(0)
            logits, value, hidden = net.forward_grids(torch.from_numpy(state.grid).unsqueeze(0), targets, fin,
                                                      torch.tensor([prev]), torch.from_numpy(legal).unsqueeze(0), hidden)
            action = int(choose(logits[0], value[0], legal))
            result = world.step(state, *decode_action(action))
            assert result.legal, "a masked choice took an illegal action"
            rec.outcome(action, float(result.reward))
            prev = action
    return rec.episode(state.success)


def replay_expert(problem: Problem, slots: int = 25) -> Episode | None:
    """Replay ``problem.expert_actions`` in the grid world; None where a move is illegal."""
    from ..observation import action_mask_flat

    world = GridWorld(problem)
    state = world.initial_state()
    rec = EpisodeRecorder(world, slots)
    prev = -1
    for obj, prim in problem.expert_actions:
        if state.done:
            return None
        rec.frame(state, action_mask_flat(world, state, slots), prev)
        result = world.step(state, obj, prim)
        if not result.legal:
            return None
        prev = encode_action(obj, prim)
        rec.outcome(prev, float(result.reward))
    return rec.episode(state.success) if len(rec.actions) else None


REPLAY_CHUNK = 8  # episodes per job: one replay takes milliseconds, a job's hand-over about ten


def _replay_chunk(problems: Sequence[Problem]) -> list[Episode | None]:
    return [replay_expert(p) for p in problems]


def replay_all(problems: Sequence[Problem], engine: Engine = Engine("ray", 2)) -> list[Episode | None]:
    """Every expert episode replayed into frames, in order; a handful is replayed in this process."""
    if len(problems) < REPLAY_CHUNK:
        engine = Engine(workers=1)
    chunks = [problems[i:i + REPLAY_CHUNK] for i in range(0, len(problems), REPLAY_CHUNK)]
    return [episode for chunk in in_order(run_jobs(_replay_chunk, chunks, engine)) for episode in chunk]


def collate(episodes: Sequence[Episode]):
    """Pad a batch of episodes to time-major tensors ``(T, B, ...)`` plus ``valid`` ``(T, B)``."""
    import torch

    b = len(episodes)
    t = max(len(e) for e in episodes)
    m = episodes[0].grids.shape[-1]
    slots = episodes[0].finished.shape[-1]
    grids = np.zeros((t, b, m, m), dtype=np.int8)
    targets = np.zeros((t, b, m, m), dtype=np.int8)
    finished = np.zeros((t, b, slots), dtype=np.float32)
    prev = np.full((t, b), -1, dtype=np.int64)
    legal = np.ones((t, b, NUM_PRIMITIVES * slots), dtype=bool)  # padding: all legal, so no row is all -inf
    actions = np.zeros((t, b), dtype=np.int64)
    valid = np.zeros((t, b), dtype=bool)
    for j, e in enumerate(episodes):
        n = len(e)
        grids[:n, j] = e.grids
        targets[:, j] = e.targets
        finished[:n, j] = e.finished
        prev[:n, j] = e.prev
        legal[:n, j] = e.legal
        actions[:n, j] = e.actions
        valid[:n, j] = True
    as_t = torch.from_numpy
    out = {"grids": as_t(grids), "targets": as_t(targets), "finished": as_t(finished), "prev": as_t(prev),
           "legal": as_t(legal), "actions": as_t(actions), "valid": as_t(valid)}
    if all(e.policy_targets is not None for e in episodes):  # soft targets (a search's), else the actions alone
        soft = np.zeros((t, b, NUM_PRIMITIVES * slots), dtype=np.float32)
        for j, e in enumerate(episodes):
            soft[: len(e), j] = e.policy_targets
        out["policy_targets"] = as_t(soft)
    return out


def pad_time(values: Sequence[np.ndarray], t: int | None = None):
    """Per-episode 1-D arrays padded with zeros into a ``(T, B)`` float tensor."""
    import torch

    t = t or max(len(v) for v in values)
    out = np.zeros((t, len(values)), dtype=np.float32)
    for j, v in enumerate(values):
        out[: len(v), j] = v
    return torch.from_numpy(out)


def pack_batches(lengths: Sequence[int], order: Iterable[int], frames: int) -> list[list[int]]:
    """Whole episodes in ``order``, packed into batches of at least ``frames`` frames (the last may be smaller)."""
    batches, cur, count = [], [], 0
    for i in order:
        cur.append(int(i))
        count += lengths[i]
        if count >= frames:
            batches.append(cur)
            cur, count = [], 0
    if cur:
        batches.append(cur)
    return batches


_WORKER_NET = None  # this worker process's network (rollouts, self-play), kept across iterations


def worker_network(config: dict):
    """This worker's network of ``config``'s shape, built once and kept across iterations (each
    iteration only loads new weights into it)."""
    from dataclasses import asdict

    from ..network import NetConfig, PolicyValueNet

    global _WORKER_NET
    if _WORKER_NET is None or asdict(_WORKER_NET.config) != config:
        _WORKER_NET = PolicyValueNet(NetConfig(**config)).eval()
    return _WORKER_NET
