"""The ablation benchmark: the paper's Table II rows, with our implementations, on fixed test sets.

Rows (paper name -> planner), in the paper's order: PPO -> ``net-ppo``, DQN -> ``net-dqn`` (the
Q-network alone: SceneMover's DQN, argmax of the legal Q-values), IL -> ``net-il``, PPO+IL ->
``net-ppo-il`` (the policy network alone, argmax per decision), MCTS+Random -> ``mcts-random``,
MCTS+DQN -> ``mcts-dqn`` (the search with the Q-network's softmax as its prior), MCTS+PPO ->
``mcts-ppo``, MCTS+PPO+IL -> ``mcts``; and the baselines ``greedy``, ``greedy-k`` and
``mcts-heuristic``. Test sets: ``generate_problems(n, instances, seed)`` per object count, seed
2026 by default (never used in training: the dataset, PPO and DQN refuse it). Each row runs
``benchmark.run_benchmark`` on the same instances with the same episode seeds.
"""

from __future__ import annotations

from dataclasses import asdict
from typing import Callable

import numpy as np

from npmo.atomic import save_new_figure
from npmo.journal import Journal, Shard, require_all, run_with_journal
from npmo.parallel import Engine
from npmo.results import start_commit

from . import benchmark
from .generator import generate_problems
from .planners import Budget, make_planner
from .problem import Problem

# The paper's Table II (SR in %, steps; 10 random instances per size, 50-step cap), every column.
PAPER_TABLE = {
    "PPO": {5: (80, 34.0), 10: (0, 50.0), 15: (0, 50.0), 20: (0, 50.0)},
    "DQN": {5: (80, 14.0), 10: (20, 42.0), 15: (0, 50.0), 20: (0, 50.0)},
    "IL": {5: (100, 14.2), 10: (50, 34.9), 15: (0, 50.0), 20: (20, 47.4)},
    "PPO+IL": {5: (100, 6.4), 10: (70, 26.3), 15: (20, 44.9), 20: (0, 50.0)},
    "MCTS+Random": {5: (20, 47.9), 10: (0, 50.0), 15: (0, 50.0), 20: (0, 50.0)},
    "MCTS+DQN": {5: (100, 6.2), 10: (60, 26.7), 15: (30, 40.6), 20: (0, 50.0)},
    "MCTS+PPO": {5: (100, 8.4), 10: (80, 31.3), 15: (50, 40.7), 20: (30, 46.6)},
    "MCTS+PPO+IL": {5: (100, 5.0), 10: (70, 22.1), 15: (90, 29.9), 20: (60, 43.4)},
}
ROWS = {  # row label -> planner name, the paper's columns in its order, then the baselines
    "PPO": "net-ppo",
    "DQN": "net-dqn",
    "IL": "net-il",
    "PPO+IL": "net-ppo-il",
    "MCTS+Random": "mcts-random",
    "MCTS+DQN": "mcts-dqn",
    "MCTS+PPO": "mcts-ppo",
    "MCTS+PPO+IL": "mcts",
    "greedy": "greedy",
    "greedy-k": "greedy-k",
    "mcts-heuristic": "mcts-heuristic",
}
SEARCH_PLANNERS = {"mcts", "mcts-ppo", "mcts-dqn", "mcts-random", "mcts-heuristic", "greedy-k"}
NETWORK_PLANNERS = {"net-ppo", "net-il", "net-ppo-il", "mcts", "mcts-ppo"}  # rows whose policy network ``weights`` replaces
Q_NETWORK_PLANNERS = {"net-dqn", "mcts-dqn"}  # rows whose Q-network ``dqn_weights`` replaces


def test_sets(sizes: tuple[int, ...], instances: int, seed: int) -> list[tuple[str, int, Problem]]:
    """(label, index, problem) for every size, generated exactly as ``npmo generate`` does."""
    out: list[tuple[str, int, Problem]] = []
    for n in sizes:
        for i, p in enumerate(generate_problems(n, instances, seed)):
            out.append((f"generated:{n}obj:seed{seed}", i, p))
    return out


def _episode_job(job: tuple) -> benchmark.EpisodeRecord:
    """One (row, instance) episode; module level so that workers can run it."""
    label, file, index, problem, budget, episode_seed, weights, dqn_weights = job
    planner = _row_planner(label, budget, weights, dqn_weights)
    return benchmark.run_episode(problem, planner, episode_seed, file=file, index=index)


def _row_planner(label: str, budget: Budget, weights: str | None, dqn_weights: str | None = None):
    """The planner of an ablation row: the search budget where it searches, ``weights`` where it
    has a policy network, ``dqn_weights`` where it has a Q-network."""
    name = ROWS[label]
    options = {}
    if weights and name in NETWORK_PLANNERS:
        options["weights"] = weights
    if dqn_weights and name in Q_NETWORK_PLANNERS:
        options["weights"] = dqn_weights
    return make_planner(name, budget if name in SEARCH_PLANNERS else Budget(), **options)


def _weights_entry(path: str | None) -> dict | None:
    return None if path is None else {"path": path, "sha256": benchmark.file_digest(path)}


def identity(rows: list[str], sizes: tuple[int, ...], instances: int, seed: int, budget: Budget, planner_seed: int = 0,
             weights: str | None = None, dqn_weights: str | None = None) -> dict:
    """Everything that decides the ablation's results (a journal resumes or merges only the same run).
    ``weights``: a checkpoint that replaces the shipped network of every policy-network row;
    ``dqn_weights``: one that replaces the shipped Q-network of the DQN rows (named only where given,
    so that the journals of runs before it still resume)."""
    run = {"benchmark": "ablation", "rows": list(rows), "sizes": list(sizes), "instances_per_size": instances,
           "test_seed": seed, "budget_seconds": budget.seconds, "budget_nodes": budget.nodes,
           "planner_seed": planner_seed, "commit": start_commit(), "weights": _weights_entry(weights)}
    if dqn_weights is not None:
        run["dqn_weights"] = _weights_entry(dqn_weights)
    return run


def episode_seeds(count: int, planner_seed: int) -> list[int]:
    """The seed of episode k, the same for every row (those of ``benchmark.run_benchmark``)."""
    return [benchmark.episode_seed(planner_seed, k) for k in range(count)]


def jobs(run: dict) -> list[tuple[str, tuple]]:
    """(key, job) of every episode of the run ``identity`` describes: key ``row/k``."""
    budget = Budget(seconds=run["budget_seconds"], nodes=run["budget_nodes"])
    sets = test_sets(tuple(run["sizes"]), run["instances_per_size"], run["test_seed"])
    seeds = episode_seeds(len(sets), run["planner_seed"])
    weights = run["weights"]["path"] if run.get("weights") else None
    dqn_weights = run["dqn_weights"]["path"] if run.get("dqn_weights") else None
    return [(f"{label}/{k}", (label, f, i, p, budget, seeds[k], weights, dqn_weights))
            for label in run["rows"] for k, (f, i, p) in enumerate(sets)]


def run_ablation(rows: list[str], sizes: tuple[int, ...], instances: int, seed: int, budget: Budget, planner_seed: int = 0,
                 engine: Engine = Engine(workers=1), journal: Journal | None = None, shard: Shard = Shard(),
                 progress: Callable[[str, benchmark.EpisodeRecord], None] | None = None, weights: str | None = None,
                 dqn_weights: str | None = None) -> dict:
    """Every row on the same test sets with the same episode seeds, run on ``engine`` (each planner
    on one thread); finished episodes go to ``journal`` as they arrive (a resumed journal's are not
    run again). Returns the encoded episodes by key (``assemble`` builds the result from them)."""
    run = identity(rows, sizes, instances, seed, budget, planner_seed, weights, dqn_weights)
    for label in rows:  # fail before any episode if a row's weights are missing or of the other kind
        _row_planner(label, budget, weights, dqn_weights)
    return run_with_journal(_episode_job, jobs(run), engine, journal, shard, encode=asdict,
                            progress=lambda key, record: progress(key.split("/")[0], record) if progress else None)


def assemble(run: dict, done: dict[str, dict]) -> dict:
    """The ablation's result from every episode of ``run`` (``done``: encoded records by key):
    {"rows": {label: {"planner", "summary"}}, "records": {label: [...]}, ...}."""
    keys = [key for key, _ in jobs(run)]
    require_all(keys, done)
    count = len(keys) // max(1, len(run["rows"]))
    out: dict = {key: run.get(key) for key in ("sizes", "instances_per_size", "test_seed", "budget_seconds", "budget_nodes",
                                               "planner_seed", "weights", "dqn_weights")}
    out.update({"rows": {}, "records": {}})
    for label in run["rows"]:
        encoded = [done[f"{label}/{k}"] for k in range(count)]
        records = [benchmark.EpisodeRecord(**r) for r in encoded]
        out["rows"][label] = {"planner": ROWS[label], "summary": benchmark.summarize(records)}
        out["records"][label] = encoded
    return out


def _cell(summary: dict, key: str) -> str:
    s = summary.get(key)
    if s is None:
        return "-"
    sr = s["sr_feasible"]
    steps = s["steps_feasible"]
    return f"{'-' if sr is None else format(sr * 100, '.0f')}% / {'-' if steps is None else format(steps, '.1f')}"


def format_ablation(result: dict) -> str:
    """One line per row: SR / mean steps (fail = 50) over instances not proven infeasible, per size,
    decision time median and p95, and the paper's figures for the same row beneath."""
    sizes = [str(n) for n in result["sizes"]]
    head = f"{'row':16s}{'planner':16s}" + "".join(f"{n + ' obj':>14s}" for n in sizes) + f"{'all':>14s}" \
        + f"{'ms med':>9s}{'ms p95':>9s}{'steps/LB':>9s}"
    lines = ["SR / mean steps (a failure counts 50), both over the instances not proven infeasible", head, "-" * len(head)]
    for label, row in result["rows"].items():
        s = row["summary"]
        a = s["all"]
        lines.append(f"{label:16s}{row['planner']:16s}" + "".join(f"{_cell(s, n):>14s}" for n in sizes + ['all'])
                     + f"{a['decision_ms_median'] or 0:9.1f}{a['decision_ms_p95'] or 0:9.1f}"
                     + f"{a['steps_over_lb_solved'] or float('nan'):9.3f}")
        if label in PAPER_TABLE:
            paper = PAPER_TABLE[label]
            cells = "".join(f"{(f'{paper[int(n)][0]}% / {paper[int(n)][1]:.1f}') if int(n) in paper else '-':>14s}" for n in sizes)
            lines.append(f"{'  paper':16s}{'':16s}" + cells)
    lines.append("")
    lines.append("decision time, ms: median / p95 per object count")
    lines.append(f"{'row':16s}{'planner':16s}" + "".join(f"{n + ' obj':>16s}" for n in sizes))
    for label, row in result["rows"].items():
        s = row["summary"]
        lines.append(f"{label:16s}{row['planner']:16s}" + "".join(
            f"{s[n]['decision_ms_median'] or 0:>8.1f} / {s[n]['decision_ms_p95'] or 0:<6.0f}" for n in sizes))
    infeasible = {n: next(iter(result["rows"].values()))["summary"][n]["infeasible"] for n in sizes} if result["rows"] else {}
    lines.append("proven infeasible per size (not pushed on): " + ", ".join(f"{n} obj: {k}" for n, k in infeasible.items()))
    return "\n".join(lines)


def plot_ablation(result: dict, path: str) -> None:
    """SR per size for every row, ours solid beside the paper's hatched."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    sizes = result["sizes"]
    labels = list(result["rows"])
    x = np.arange(len(labels))
    fig, axes = plt.subplots(1, len(sizes), figsize=(4.2 * len(sizes), 4.2), sharey=True)
    axes = np.atleast_1d(axes)
    w = 0.4
    for ax, n in zip(axes, sizes):
        ours = [(result["rows"][lb]["summary"][str(n)]["sr_feasible"] or 0) * 100 for lb in labels]
        paper = [PAPER_TABLE.get(lb, {}).get(n, (np.nan, 0))[0] for lb in labels]
        ax.bar(x - w / 2, ours, w, label="npmo")
        ax.bar(x + w / 2, paper, w, label="paper", hatch="//", alpha=0.6)
        ax.set_title(f"{n} objects")
        ax.set_xticks(x, labels, rotation=60, ha="right", fontsize=8)
        ax.set_ylim(0, 105)
    axes[0].set_ylabel("success rate (%), instances not proven infeasible")
    axes[0].legend(fontsize=8)
    fig.suptitle("npmo bench ablation: the paper's Table II rows")
    fig.tight_layout()
    save_new_figure(fig, path, dpi=110)
