"""How the engine scales: the same planner episodes in this process and on 1, 2, ... workers.

Every configuration runs the same episodes (generated instances, a simulation budget with no
clock, so each episode is the same work wherever it runs) and must give the same records; the
figure is episodes per second from the first job handed out to the last result (the engine's
start-up, a Ray instance's few seconds, is reported beside it, not in it). A worker's first
episode includes its imports and loading the compiled kernels from the cache, as in every real run.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import asdict

from npmo.parallel import Engine, run_jobs

from . import ablation
from .planners import Budget

TIMING_KEYS = ("decision_seconds",)


WARM_UP_SECONDS = 10.0  # every worker's warm-up job ends at the same moment, this long after it was asked for


def _episode_or_warm_up(job: tuple):
    """A planner episode, or (``("warm-up", until)``) a worker's imports and compiled kernels
    loaded, then a wait until ``until`` so that every worker holds one warm-up job at once."""
    if job[0] != "warm-up":
        return ablation._episode_job(job)
    from .warm_up import compile_kernels

    compile_kernels()
    time.sleep(max(0.0, job[1] - time.time()))
    return None


def _comparable(record) -> dict:
    return {k: v for k, v in asdict(record).items() if k not in TIMING_KEYS}


def run_engine_bench(engines: Sequence[Engine], objects: int, episodes: int, nodes: int, planner_row: str = "mcts-heuristic",
                     seed: int = 2026, progress: Callable[[str, int], None] | None = None,
                     warm_up_seconds: float = WARM_UP_SECONDS) -> dict:
    """Episodes per second of every engine on the same ``episodes`` instances of ``objects`` objects,
    in steady state: the clock starts when every worker has finished a warm-up job (imports, the
    compiled kernels loaded), which the cold ``start_seconds`` beside it include."""
    run = ablation.identity([planner_row], (objects,), episodes, seed, Budget(seconds=3600.0, nodes=nodes))
    jobs = [job for _, job in ablation.jobs(run)]
    rows: list[dict] = []
    reference: list[dict] | None = None
    for engine in engines:
        clock: dict[str, float] = {"asked": time.perf_counter()}
        warm_ups = 0 if engine.in_process else engine.workers
        until = time.time() + warm_up_seconds
        records: dict[int, dict] = {}
        busy = 0.0
        longest = 0.0
        work = [("warm-up", until)] * warm_ups + jobs
        for index, record in run_jobs(_episode_or_warm_up, work, engine, started=lambda: clock.setdefault("engine", time.perf_counter())):
            if record is None:
                warm_ups -= 1
                if warm_ups == 0:
                    clock["started"] = time.perf_counter()
                continue
            index -= len(work) - len(jobs)
            records[index] = _comparable(record)
            busy += sum(record.decision_seconds)
            longest = max(longest, sum(record.decision_seconds))
            if progress is not None:
                progress(engine.label(), len(records))
        end = time.perf_counter()
        clock.setdefault("started", clock["engine"])
        ordered = [records[k] for k in range(len(jobs))]
        if reference is None:
            reference = ordered
        seconds = end - clock["started"]
        rows.append({**engine.describe(), "label": engine.label(), "episodes": len(jobs), "seconds": round(seconds, 2),
                     "start_seconds": round(clock["started"] - clock["asked"], 2),  # engine up, workers warm
                     "episodes_per_second": len(jobs) / seconds, "same_results": ordered == reference,
                     # planning seconds summed over the episodes, and their share of workers x wall: what start-up,
                     # the last episodes' tail and the engine's own work leave idle
                     "planning_seconds": round(busy, 2), "longest_episode_seconds": round(longest, 2),
                     "busy_fraction": busy / (engine.workers * seconds),
                     "solved": sum(r["solved"] for r in ordered)})
    base = next((r for r in rows if r["workers"] == 1 and r["engine"] != "in-process"), rows[0])
    for r in rows:
        r["speedup_over_1_worker"] = r["episodes_per_second"] / base["episodes_per_second"]
    return {"planner_row": planner_row, "objects": objects, "episodes": episodes, "budget_nodes": nodes, "test_seed": seed,
            "rows": rows, "speedup_baseline": base["label"]}


def format_engine_bench(result: dict) -> str:
    head = (f"{'engine':24s}{'episodes':>9s}{'seconds':>9s}{'start s':>9s}{'planning s':>11s}{'longest s':>10s}{'busy':>7s}"
            f"{'episodes/s':>12s}{'speed-up':>10s}  same results")
    lines = [f"{result['episodes']} episodes of {result['planner_row']} on {result['objects']} objects, "
             f"{result['budget_nodes']} simulations a decision (no clock); speed-up over {result['speedup_baseline']}",
             head, "-" * len(head)]
    for r in result["rows"]:
        lines.append(f"{r['label']:24s}{r['episodes']:9d}{r['seconds']:9.1f}{r['start_seconds']:9.1f}{r['planning_seconds']:11.1f}"
                     f"{r['longest_episode_seconds']:10.1f}{r['busy_fraction'] * 100:6.0f}%"
                     f"{r['episodes_per_second']:12.3f}{r['speedup_over_1_worker']:9.2f}x  {'yes' if r['same_results'] else 'NO'}")
    return "\n".join(lines)
