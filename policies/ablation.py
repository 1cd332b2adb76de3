"""The ablation benchmark: the paper's Table II rows, with our implementations, on fixed test sets.

Rows (paper name -> planner): PPO -> ``net-ppo``, IL -> ``net-il``, PPO+IL -> ``net-ppo-il`` (the
policy network alone, argmax per decision), MCTS+Random -> ``mcts-random``, MCTS+PPO ->
``mcts-ppo``, MCTS+PPO+IL -> ``mcts``; and the baselines ``greedy``, ``greedy-k`` and
``mcts-heuristic``. Test sets: ``generate_problems(n, instances, seed)`` per object count, seed
2026 by default (never used in training: the dataset and PPO refuse it). Each row runs
``benchmark.run_benchmark`` on the same instances with the same episode seeds.
"""

from __future__ import annotations

from dataclasses import asdict
from typing import Callable

import numpy as np

from npmo.atomic import save_new_figure

from . import benchmark
from .generator import generate_problems
from .planners import Budget, make_planner
from .problem import Problem

# The paper's Table II (SR in %, steps; 10 random instances per size, 50-step cap).
PAPER_TABLE = {
    "PPO": {5: (80, 34.0), 10: (0, 50.0), 15: (0, 50.0), 20: (0, 50.0)},
    "IL": {5: (100, 14.2), 10: (50, 34.9), 15: (0, 50.0), 20: (20, 47.4)},
    "PPO+IL": {5: (100, 6.4), 10: (70, 26.3), 15: (20, 44.9), 20: (0, 50.0)},
    "MCTS+Random": {5: (20, 47.9), 10: (0, 50.0), 15: (0, 50.0), 20: (0, 50.0)},
    "MCTS+PPO": {5: (100, 8.4), 10: (80, 31.3), 15: (50, 40.7), 20: (30, 46.6)},
    "MCTS+PPO+IL": {5: (100, 5.0), 10: (70, 22.1), 15: (90, 29.9), 20: (60, 43.4)},
}
ROWS = {  # row label -> planner name
    "PPO": "net-ppo",
    "IL": "net-il",
    "PPO+IL": "net-ppo-il",
    "MCTS+Random": "mcts-random",
    "MCTS+PPO": "mcts-ppo",
    "MCTS+PPO+IL": "mcts",
    "greedy": "greedy",
    "greedy-k": "greedy-k",
    "mcts-heuristic": "mcts-heuristic",
}
SEARCH_PLANNERS = {"mcts", "mcts-ppo", "mcts-random", "mcts-heuristic", "greedy-k"}


def test_sets(sizes: tuple[int, ...], instances: int, seed: int) -> list[tuple[str, int, Problem]]:
    """(label, index, problem) for every size, generated exactly as ``npmo generate`` does."""
    out: list[tuple[str, int, Problem]] = []
    for n in sizes:
        for i, p in enumerate(generate_problems(n, instances, seed)):
            out.append((f"generated:{n}obj:seed{seed}", i, p))
    return out


def _episode_job(job: tuple) -> tuple[str, int, benchmark.EpisodeRecord]:
    """One (row, instance) episode; module level so worker processes can run it."""
    label, k, file, index, problem, budget, episode_seed = job
    name = ROWS[label]
    planner = make_planner(name, budget if name in SEARCH_PLANNERS else Budget())
    return label, k, benchmark.run_episode(problem, planner, episode_seed, file=file, index=index)


def _init_worker() -> None:
    import torch

    torch.set_num_threads(1)


def run_ablation(rows: list[str], sizes: tuple[int, ...], instances: int, seed: int, budget: Budget, planner_seed: int = 0,
                 workers: int = 1, progress: Callable[[str, benchmark.EpisodeRecord], None] | None = None) -> dict:
    """Every row on the same test sets with the same episode seeds (those of ``run_benchmark``);
    returns {"rows": {label: {"planner", "summary"}}, "records": {label: [...]}, ...}.
    ``workers`` > 1 runs episodes in that many processes (each planner on one thread)."""
    sets = test_sets(sizes, instances, seed)
    for label in rows:  # fail before any episode if a row's weights are missing
        make_planner(ROWS[label], budget)
    seeds = [int(np.random.SeedSequence([planner_seed, k]).generate_state(1)[0]) for k in range(len(sets))]
    jobs = [(label, k, f, i, p, budget, seeds[k]) for label in rows for k, (f, i, p) in enumerate(sets)]
    done: dict[str, dict[int, benchmark.EpisodeRecord]] = {label: {} for label in rows}

    def collect(results) -> None:
        for label, k, record in results:
            done[label][k] = record
            if progress is not None:
                progress(label, record)

    if workers <= 1:
        collect(map(_episode_job, jobs))
    else:
        import multiprocessing as mp

        with mp.get_context("spawn").Pool(workers, initializer=_init_worker) as pool:
            collect(pool.imap_unordered(_episode_job, jobs, chunksize=1))
    out: dict = {"sizes": list(sizes), "instances_per_size": instances, "test_seed": seed,
                 "budget_seconds": budget.seconds, "budget_nodes": budget.nodes, "workers": workers,
                 "rows": {}, "records": {}}
    for label in rows:
        records = [done[label][k] for k in range(len(sets))]
        out["rows"][label] = {"planner": ROWS[label], "summary": benchmark.summarize(records)}
        out["records"][label] = [asdict(r) for r in records]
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
