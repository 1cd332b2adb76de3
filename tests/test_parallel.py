"""One engine for the benchmarks (npmo.parallel): the same answers in this process, in a process
pool and on Ray; a worker that dies mid-run has its job rerun once; a cluster address that does not
answer is one line within seconds."""

from __future__ import annotations

import json
import socket
import subprocess
import sys
import time

import pytest

from npmo.parallel import Engine, EngineError, check_address, run_jobs
from npmo.policies import ablation
from npmo.policies.planners import Budget

import dying_jobs

ENGINES = [Engine("ray", 1), Engine("processes", 2), Engine("ray", 2)]
TIMING_KEYS = ("decision_seconds", "decision_ms", "planning_s")


def without_timings(value):
    """``value`` without the figures that are timings (they differ run to run, whatever the engine)."""
    if isinstance(value, dict):
        return {k: without_timings(v) for k, v in value.items() if not k.startswith(TIMING_KEYS)}
    if isinstance(value, list):
        return [without_timings(v) for v in value]
    return value


def small_ablation(engine: Engine) -> dict:
    """Two rows, 5 and 10 objects, a simulation budget (no clock): results that depend on nothing but the seeds."""
    budget = Budget(seconds=3600, nodes=40)  # simulations decide (seconds None would be the planner's default clock)
    run = ablation.identity(["greedy", "mcts-heuristic"], (5, 10), 2, 2026, budget)
    done = ablation.run_ablation(run["rows"], (5, 10), 2, 2026, budget, engine=engine)
    return without_timings(ablation.assemble(run, done))


def test_every_engine_gives_the_in_process_results():
    reference = small_ablation(Engine("ray", 1))  # one worker, no address: in this process
    for engine in ENGINES[1:]:
        assert small_ablation(engine) == reference, engine


def test_results_come_once_each_in_any_order():
    for engine in (Engine("processes", 2), Engine("ray", 2)):
        got = list(run_jobs(dying_jobs.fail_on_three, [0, 1, 2, 4], engine))
        assert sorted(got) == [(0, 0), (1, 1), (2, 2), (3, 4)]


def test_a_job_that_raises_raises_its_own_error_on_every_engine():
    for engine in ENGINES:
        with pytest.raises(ValueError, match="job three is bad"):
            list(run_jobs(dying_jobs.fail_on_three, [1, 3, 5], engine))


def test_ray_reruns_the_job_of_a_worker_that_died_and_counts_it_once(tmp_path):
    marker = str(tmp_path / "died")
    got = sorted(run_jobs(dying_jobs.die_once, [(marker, v) for v in range(5)], Engine("ray", 2)))
    assert got == [(0, 0), (1, 10), (2, 20), (3, 30), (4, 40)]
    assert (tmp_path / "died").exists()  # the worker did die once


def test_the_process_pool_stops_with_one_line_when_a_worker_dies(tmp_path):
    marker = str(tmp_path / "died")
    with pytest.raises(EngineError, match="worker process died.*--engine ray"):
        list(run_jobs(dying_jobs.die_once, [(marker, v) for v in range(5)], Engine("processes", 2)))


def test_a_refused_or_silent_cluster_address_is_one_line_within_seconds():
    with socket.socket() as silent:  # accepts connections (the kernel does) but never says a word
        silent.bind(("127.0.0.1", 0))
        silent.listen()
        port = silent.getsockname()[1]
        t0 = time.monotonic()
        with pytest.raises(EngineError, match="no Ray cluster answers"):
            check_address(f"127.0.0.1:{port}")
        assert time.monotonic() - t0 < 20
    with socket.socket() as free:
        free.bind(("127.0.0.1", 0))
        closed = free.getsockname()[1]
    with pytest.raises(EngineError, match="no Ray cluster answers"):
        check_address(f"127.0.0.1:{closed}")
    for bad in ("nohost", "host:", ":80", "host:99999", "host:port"):
        with pytest.raises(EngineError, match="expected host:port"):
            check_address(bad)


def test_the_command_line_refuses_a_dead_cluster_with_exit_2(tmp_path):
    with socket.socket() as free:
        free.bind(("127.0.0.1", 0))
        closed = free.getsockname()[1]
    out = tmp_path / "a.json"
    done = subprocess.run([sys.executable, "-m", "npmo.runtime.cli", "bench", "ablation", "--rows", "greedy", "--objects", "5",
                           "--instances", "1", "--json", str(out), "--ray-address", f"127.0.0.1:{closed}"],
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 2
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and "no Ray cluster answers" in lines[0], done.stderr
    assert not out.exists() and not (tmp_path / "a.episodes.jsonl").exists()


def test_engine_options_are_checked():
    with pytest.raises(EngineError):
        Engine("threads", 2)
    with pytest.raises(EngineError):
        Engine("processes", 2, address="head:6379")
    with pytest.raises(EngineError):
        Engine("ray", 0)
    assert json.dumps(Engine("ray", 1).describe()) == '{"engine": "in-process", "workers": 1, "address": null}'


def test_the_engine_benchmark_checks_every_configuration_gives_the_same_records():
    from npmo.policies.engine_bench import format_engine_bench, run_engine_bench

    engines = [Engine("ray", 1), Engine("processes", 1, pool=True), Engine("processes", 2, pool=True)]
    result = run_engine_bench(engines, objects=5, episodes=6, nodes=20, planner_row="greedy-k", warm_up_seconds=1.0)
    assert [r["same_results"] for r in result["rows"]] == [True, True, True]
    assert result["speedup_baseline"] == "processes, 1 worker"
    assert all(r["episodes"] == 6 and r["episodes_per_second"] > 0 for r in result["rows"])
    assert "same results" in format_engine_bench(result)
