"""The planners' kernels are compiled before the first decision, once per process, and a slow
(first) compilation says so on one line, phase by phase."""

import numpy as np

from npmo.policies import warm_up


def test_compiling_says_each_phase_when_it_takes_long_and_runs_once(monkeypatch):
    monkeypatch.setattr(warm_up, "_compiled", False)
    monkeypatch.setattr(warm_up, "NOTICE_AFTER_S", 0.0)  # every compilation counts as slow here
    heard: list[str] = []
    assert warm_up.compile_kernels(heard.append) > 0
    line = "".join(heard)
    assert line.startswith("npmo: compiling the planners' numba kernels") and line.endswith("\n")
    assert line.count("\n") == 1 and all(p in line for p, _ in warm_up.PHASES) and " done in " in line
    assert warm_up.compile_kernels(heard.append) == 0.0 and "".join(heard) == line


def test_a_quick_load_from_the_cache_says_nothing(monkeypatch):
    monkeypatch.setattr(warm_up, "_compiled", False)
    monkeypatch.setattr(warm_up, "NOTICE_AFTER_S", 1e6)
    heard: list[str] = []
    warm_up.compile_kernels(heard.append)
    assert heard == []


def test_a_planner_reset_compiles_first(monkeypatch):
    from npmo.policies.generator import generate_problem
    from npmo.policies.grid_world import GridWorld
    from npmo.policies.planners import make_planner

    calls: list[None] = []
    monkeypatch.setattr("npmo.policies.planners.base.compile_kernels", lambda: calls.append(None))
    make_planner("greedy").reset(GridWorld(generate_problem(3, np.random.default_rng(1))), seed=0)
    assert calls == [None]
