"""The planner benchmark: episodes on instance files, summarised as the paper's Table II.

Per instance: feasibility first (a provably infeasible instance is listed with its objects and
not pushed on; it counts as a failure over all instances and is left out of the feasible SR),
then one episode of at most 50 legal moves with every decision timed. Steps of a failed episode
count 50 (the paper's convention). Actions are recorded as ``[slot, primitive]`` so that
replaying them in the grid world reproduces the episode (``replay_actions``).
"""

from __future__ import annotations

import hashlib
import time
from dataclasses import asdict, dataclass, field
from typing import Callable, Iterable

import numpy as np

from npmo.atomic import save_new_figure
from npmo.journal import Journal, Shard, require_all, run_with_journal
from npmo.parallel import Engine
from npmo.results import start_commit, wilson_interval

from .grid_world import GridWorld
from .lower_bound import lower_bound
from .planners import Budget, Planner, make_planner
from .problem import T_MAX, Problem

# The paper's MCTS+PPO+IL row of Table II (10 random instances per size, 50-step cap).
PAPER_ROW = {
    5: {"reward": 61.0, "steps": 5.0, "sr": 1.00},
    10: {"reward": 41.3, "steps": 22.1, "sr": 0.70},
    15: {"reward": 64.1, "steps": 29.9, "sr": 0.90},
    20: {"reward": 51.6, "steps": 43.4, "sr": 0.60},
}


@dataclass
class EpisodeRecord:
    file: str
    index: int
    objects: int
    solved: bool
    steps: int
    reward: int
    path_length: int
    lower_bound: int
    feasible: bool
    infeasible_objects: list[int]  # slots
    decision_seconds: list[float] = field(default_factory=list)
    actions: list[list[int]] = field(default_factory=list)  # [slot, primitive]


def run_episode(problem: Problem, planner: Planner, seed: int, file: str = "", index: int = 0) -> EpisodeRecord:
    world = GridWorld(problem)
    lb = lower_bound(problem.shapes, problem.initial, problem.target)
    blocked = world.infeasible_objects()
    record = EpisodeRecord(
        file=file, index=index, objects=problem.num_objects, solved=False, steps=T_MAX, reward=0,
        path_length=0, lower_bound=lb, feasible=not blocked,
        infeasible_objects=[problem.slots[i] for i in blocked],
    )
    if blocked:
        return record
    planner.reset(world, seed=seed)
    state = world.initial_state()
    if world.at_target(state).all():  # already solved: 0 moves, the planner is not asked
        record.solved, record.steps = True, 0
        return record
    while not state.done:
        t0 = time.perf_counter()
        action = planner.act(state.copy())
        record.decision_seconds.append(time.perf_counter() - t0)
        if action is None:
            break
        obj, prim = action
        result = world.step(state, obj, prim)
        if not result.legal:
            raise RuntimeError(f"planner {planner.name} chose the illegal action {action}")
        record.actions.append([problem.slots[obj], int(prim)])
    record.solved = state.success
    record.steps = state.steps if state.success else T_MAX
    record.reward = state.total_reward
    record.path_length = state.path_length
    return record


def replay_actions(problem: Problem, actions: Iterable[Iterable[int]]) -> tuple[bool, int, int, int]:
    """Replay recorded ``[slot, primitive]`` actions: (solved, steps, reward, path_length)."""
    world = GridWorld(problem)
    state = world.initial_state()
    slot_to_obj = {s: i for i, s in enumerate(problem.slots)}
    for slot, prim in actions:
        result = world.step(state, slot_to_obj[int(slot)], int(prim))
        if not result.legal:
            raise ValueError(f"recorded action ({slot}, {prim}) is illegal on replay")
    return state.success, (state.steps if state.success else T_MAX), state.total_reward, state.path_length


def summarize(records: list[EpisodeRecord]) -> dict:
    """Per object count (and 'all'): the Table II figures plus LB, gap and decision times."""
    groups: dict[str, list[EpisodeRecord]] = {}
    for r in records:
        groups.setdefault(str(r.objects), []).append(r)
    groups = dict(sorted(groups.items(), key=lambda kv: int(kv[0])))
    groups["all"] = list(records)
    out = {}
    for key, rows in groups.items():
        feasible = [r for r in rows if r.feasible]
        solved = [r for r in rows if r.solved]
        times = [t for r in rows for t in r.decision_seconds]
        out[key] = {
            "instances": len(rows),
            "infeasible": len(rows) - len(feasible),
            "sr_all": len(solved) / len(rows) if rows else 0.0,
            "sr_feasible": (sum(r.solved for r in feasible) / len(feasible)) if feasible else None,
            "sr_all_interval_95": list(wilson_interval(len(solved), len(rows))),
            "sr_feasible_interval_95": list(wilson_interval(sum(r.solved for r in feasible), len(feasible)))
            if feasible else None,
            "steps": float(np.mean([r.steps for r in rows])) if rows else None,
            "steps_feasible": float(np.mean([r.steps for r in feasible])) if feasible else None,
            "reward": float(np.mean([r.reward for r in feasible])) if feasible else None,
            "path_length": float(np.mean([r.path_length for r in solved])) if solved else None,
            "lower_bound": float(np.mean([r.lower_bound for r in rows])) if rows else None,
            "steps_over_lb_solved": (float(np.mean([r.steps / r.lower_bound for r in solved if r.lower_bound]))
                                     if any(r.lower_bound for r in solved) else None),
            "decision_ms_median": float(np.median(times) * 1e3) if times else None,
            "decision_ms_p95": float(np.percentile(times, 95) * 1e3) if times else None,
            "decision_ms_max": float(np.max(times) * 1e3) if times else None,
            "planning_s_per_episode": float(np.mean([sum(r.decision_seconds) for r in feasible])) if feasible else None,
        }
    return out


def episode_seed(seed: int, k: int) -> int:
    """The planner seed of episode k of a benchmark seeded ``seed`` (every row of the ablation shares it)."""
    return int(np.random.SeedSequence([seed, k]).generate_state(1)[0])


def planner_job(job: tuple) -> EpisodeRecord:
    """One episode of ``npmo bench planner``; module level so that workers can run it."""
    name, budget, options, file, index, problem, seed = job
    return run_episode(problem, make_planner(name, budget, **options), seed, file=file, index=index)


def file_digest(path: str) -> str:
    with open(path, "rb") as handle:
        return hashlib.sha256(handle.read()).hexdigest()


def identity(planner: str, options: dict, budget: Budget, files: list[str], episodes: int, seed: int) -> dict:
    """Everything that decides a planner benchmark's results, the instance files' contents included."""
    return {"benchmark": "planner", "planner": planner, "options": options, "budget_seconds": budget.seconds,
            "budget_nodes": budget.nodes, "files": [{"path": f, "sha256": file_digest(f)} for f in files],
            "episodes": episodes, "seed": seed, "commit": start_commit()}


def run_benchmark(run: dict, instances: list[tuple[str, int, Problem]], engine: Engine = Engine(workers=1),
                  journal: Journal | None = None, shard: Shard = Shard(),
                  progress: Callable[[EpisodeRecord], None] | None = None) -> dict[str, dict]:
    """One episode per (file, index, problem) of ``run`` (``identity``), each seeded by (seed, k),
    on ``engine``; returns the encoded records by key (``assemble`` builds the result)."""
    budget = Budget(seconds=run["budget_seconds"], nodes=run["budget_nodes"])
    jobs = [(str(k), (run["planner"], budget, run["options"], f, i, p, episode_seed(run["seed"], k)))
            for k, (f, i, p) in enumerate(instances)]
    return run_with_journal(planner_job, jobs, engine, journal, shard, encode=asdict,
                            progress=lambda key, record: progress(record) if progress else None)


def assemble(run: dict, done: dict[str, dict], meta: dict) -> dict:
    """``npmo bench planner``'s JSON from every episode of ``run``."""
    keys = [str(k) for k in range(run["episodes"])]
    require_all(keys, done)
    records = [EpisodeRecord(**done[key]) for key in keys]
    return to_json(records, summarize(records), run["planner"], run["seed"], meta)


def _fmt(v, spec: str, scale: float = 1.0) -> str:
    if v is None:
        return "-"
    return format(v, spec) if spec.endswith("d") else format(v * scale, spec)


def _interval(bounds) -> str:
    return "-" if bounds is None else f"{bounds[0] * 100:.0f}-{bounds[1] * 100:.0f}%"


def format_table(summary: dict, planner_name: str) -> str:
    """Table II layout: one column per object count and the average, plus the paper's row."""
    cols = [k for k in summary if k != "all"]
    head = "".join(f"{c + ' obj':>11s}" for c in cols) + f"{'all':>11s}"
    rows = [f"planner {planner_name}", f"{'':24s}{head}"]

    def line(label: str, key: str, spec: str, scale: float = 1.0, suffix: str = "") -> None:
        cells = "".join(f"{_fmt(summary[c][key], spec, scale) + suffix:>11s}" for c in cols + ["all"])
        rows.append(f"{label:24s}{cells}")

    line("instances", "instances", "d")
    line("proven infeasible", "infeasible", "d")
    line("reward (feasible)", "reward", ".1f")
    line("steps (fail = 50)", "steps", ".1f")
    line("steps, feasible only", "steps_feasible", ".1f")
    line("SR, all", "sr_all", ".0f", 100, "%")
    line("SR, not infeasible", "sr_feasible", ".0f", 100, "%")
    rows.append(f"{'SR 95 % (Wilson), all':24s}" + "".join(
        f"{_interval(summary[c]['sr_all_interval_95']):>11s}" for c in cols + ["all"]))
    line("lower bound", "lower_bound", ".1f")
    line("steps / LB (solved)", "steps_over_lb_solved", ".3f")
    line("path length (solved)", "path_length", ".0f")
    line("decision ms, median", "decision_ms_median", ".2f")
    line("decision ms, p95", "decision_ms_p95", ".2f")
    line("decision ms, max", "decision_ms_max", ".1f")
    line("planning s / episode", "planning_s_per_episode", ".2f")
    paper = "".join(
        f"{(str(int(PAPER_ROW[int(c)]['sr'] * 100)) + '% / ' + format(PAPER_ROW[int(c)]['steps'], '.1f')) if int(c) in PAPER_ROW else '-':>11s}"
        for c in cols
    )
    rows.append(f"{'paper MCTS+PPO+IL SR/steps':24s}{paper}")
    return "\n".join(rows)


def to_json(records: list[EpisodeRecord], summary: dict, planner_name: str, seed: int, meta: dict) -> dict:
    return {
        "planner": planner_name,
        "seed": seed,
        "meta": meta,
        "summary": summary,
        "paper_mcts_ppo_il": {str(k): v for k, v in PAPER_ROW.items()},
        "instances": [asdict(r) for r in records],
    }


def plot(summary: dict, planner_name: str, path: str) -> None:
    """SR and steps per object count beside the paper's MCTS+PPO+IL row."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    counts = [k for k in summary if k != "all"]
    x = np.arange(len(counts))
    fig, axes = plt.subplots(1, 2, figsize=(10, 4))
    ours_sr = [summary[c]["sr_all"] * 100 for c in counts]
    ours_sr_f = [(summary[c]["sr_feasible"] or 0) * 100 for c in counts]
    paper_sr = [PAPER_ROW.get(int(c), {}).get("sr", np.nan) * 100 for c in counts]
    w = 0.27
    axes[0].bar(x - w, ours_sr, w, label=f"{planner_name} (all)")
    axes[0].bar(x, ours_sr_f, w, label=f"{planner_name} (not infeasible)")
    axes[0].bar(x + w, paper_sr, w, label="paper MCTS+PPO+IL")
    axes[0].set_ylabel("success rate (%)")
    axes[0].set_ylim(0, 105)
    ours_steps = [summary[c]["steps"] for c in counts]
    paper_steps = [PAPER_ROW.get(int(c), {}).get("steps", np.nan) for c in counts]
    lbs = [summary[c]["lower_bound"] for c in counts]
    axes[1].bar(x - w / 2, ours_steps, w, label=f"{planner_name} (fail = 50)")
    axes[1].bar(x + w / 2, paper_steps, w, label="paper MCTS+PPO+IL")
    axes[1].plot(x, lbs, "k_", markersize=30, mew=2, label="lower bound")
    axes[1].set_ylabel("steps")
    for ax in axes:
        ax.set_xticks(x, [f"{c} obj" for c in counts])
        ax.legend(fontsize=8)
    fig.suptitle(f"npmo bench planner: {planner_name}")
    fig.tight_layout()
    save_new_figure(fig, path, dpi=120)
