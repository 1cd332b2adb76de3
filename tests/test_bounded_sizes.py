"""Every size and number a file or option carries is bounded, each a one-line error before anything
is allocated or run (issue 17, item 3): grid and cell sizes, wall rectangles, object counts per
planner, seeds, budgets, and output paths that could not be written at the end."""

import os
import time

import numpy as np
import pytest

from npmo.policies.generator import GeneratorConfig, generate_problem
from npmo.policies.grid_world import GridWorld
from npmo.policies.instance_errors import InstanceFileError
from npmo.policies.lower_bound import dependency_edges, disjoint_cycles, min_feedback_vertex_set_size
from npmo.policies.planners import make_planner
from npmo.policies.problem import MAX_GRID_SIZE, Problem, ProblemError
from npmo.policies.scenario_yaml import read_scenario
from npmo.runtime.cli import main

SLOW_S = 10.0  # a hang check, not a benchmark: every refusal here takes milliseconds

SCENARIO = """grid_size: {grid_size}
cell_size: {cell_size}
walls: {walls}
objects:
  - name: box1
    rect: [2, 2]
    initial: [10, 10, 0]
    target: [20, 20, 0]
"""


def _scenario(tmp_path, grid_size="64", cell_size="0.0045", walls="[]"):
    path = tmp_path / "s.yaml"
    path.write_text(SCENARIO.format(grid_size=grid_size, cell_size=cell_size, walls=walls))
    return path


def _refused_file(path) -> str:
    start = time.perf_counter()
    with pytest.raises(InstanceFileError) as exc:
        read_scenario(path)
    assert time.perf_counter() - start < SLOW_S
    message = str(exc.value)
    assert "\n" not in message and len(message) < 300, message
    return message


@pytest.mark.parametrize("grid_size", ["1000000000000", "9" * 400, "5000"])
def test_a_huge_grid_size_is_refused_before_the_grid_is_built(tmp_path, grid_size):
    message = _refused_file(_scenario(tmp_path, grid_size=grid_size))
    assert "grid_size" in message and str(MAX_GRID_SIZE) in message


@pytest.mark.parametrize("cell_size", ["1e300", "1e-300", "0.0001", "0.5"])
def test_a_cell_no_ur3_pushes_on_is_refused(tmp_path, cell_size):
    message = _refused_file(_scenario(tmp_path, cell_size=cell_size))
    assert "cell size" in message and "millimetres" not in message


def test_a_cell_size_in_millimetres_gets_a_hint(tmp_path):
    message = _refused_file(_scenario(tmp_path, cell_size="4.5"))
    assert "millimetres" in message and "0.0045 m" in message


def test_a_plausible_cell_size_is_taken(tmp_path):
    (problem,) = read_scenario(_scenario(tmp_path, cell_size="0.01"))
    assert problem.cell_size == 0.01


def test_wall_rectangles_covering_the_grid_over_and_over_are_refused(tmp_path):
    walls = "[" + ", ".join(["{from: [0, 0], to: [63, 63]}"] * 200) + "]"  # 800 000 cells on a 4096-cell grid
    message = _refused_file(_scenario(tmp_path, walls=walls))
    assert "walls" in message and "overlapping" in message


def test_a_problem_checks_its_own_sizes():
    shape = ((0, 0),)
    with pytest.raises(ProblemError, match="larger than"):
        Problem(shapes=[shape], initial=[(0, 0, 0)], target=[(1, 1, 0)], grid_size=MAX_GRID_SIZE + 1)
    with pytest.raises(ProblemError, match="millimetres"):
        Problem(shapes=[shape], initial=[(0, 0, 0)], target=[(1, 1, 0)], cell_size=4.5)


def test_generating_on_a_grid_too_crowded_ends_with_an_error_not_a_hang():
    start = time.perf_counter()
    with pytest.raises(ProblemError, match="too crowded"):
        generate_problem(120, np.random.default_rng(0), GeneratorConfig(grid_size=10, walls=False, infeasible_keep_p=0.0))
    assert time.perf_counter() - start < 60.0


def test_the_lower_bound_of_125_objects_is_a_bound_in_seconds_not_hours():
    problem = generate_problem(125, np.random.default_rng(0))
    edges = dependency_edges(problem.shapes, problem.initial, problem.target)
    start = time.perf_counter()
    fvs = min_feedback_vertex_set_size(edges)
    assert time.perf_counter() - start < 30.0
    assert 0 < fvs <= len({a for a, _ in edges})


def test_a_disjoint_cycle_packing_never_exceeds_the_exact_feedback_vertex_set():
    rng = np.random.default_rng(7)
    for _ in range(200):
        n = int(rng.integers(2, 9))
        edges = {(int(a), int(b)) for a, b in rng.integers(0, n, (int(rng.integers(1, 20)), 2))}
        assert disjoint_cycles(edges) <= min_feedback_vertex_set_size(edges)
    assert disjoint_cycles({(0, 1), (1, 0), (2, 3), (3, 2), (1, 2)}) == 2
    assert disjoint_cycles({(0, 1), (1, 2)}) == 0


def test_generate_refuses_a_count_the_output_format_cannot_hold_before_generating(tmp_path, capsys):
    assert main(["generate", "--objects", "30", "-o", str(tmp_path / "x.pkl")]) == 2
    assert "at most 25" in capsys.readouterr().err
    assert not os.listdir(tmp_path)


def test_a_network_planner_refuses_more_objects_than_its_slots_at_reset():
    problem = generate_problem(30, np.random.default_rng(3))
    for name in ("mcts", "net-il"):
        planner = make_planner(name)
        with pytest.raises(ProblemError, match="at most 25 objects"):
            planner.reset(GridWorld(problem), seed=0)
    make_planner("mcts-heuristic").reset(GridWorld(problem), seed=0)  # no network, any number


def _usage_error(capsys, argv) -> str:
    with pytest.raises(SystemExit) as exc:
        main(argv)
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    return err[0]


@pytest.mark.parametrize("argv", [
    ["plan", "--seed", "-1"], ["generate", "--objects", "3", "--seed", "-5"], ["sim", "--seed", "-1"],
    ["bench", "grid", "--seed", "-1", "--json", "x.json"], ["bench", "loop", "--first-seed", "-1", "--json", "x.json"], ["bench", "soak", "--first-seed", "-1", "--json", "x.json"],
    ["plan", "--seed", "9" * 30],
])
def test_a_seed_outside_0_to_2_63_is_a_usage_error(capsys, argv):
    assert "seed" in _usage_error(capsys, argv)


@pytest.mark.parametrize("value", ["-1", "0", "nan", "inf", "1e9", "soon"])
def test_a_budget_that_is_no_time_is_a_usage_error(capsys, value):
    assert "--budget-seconds" in _usage_error(capsys, ["plan", "--budget-seconds", value])


def test_a_network_planner_on_too_many_objects_is_one_line(capsys):
    assert main(["plan", "--objects", "30", "--planner", "net-il"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "at most 25 objects" in err[0] and "mcts-heuristic" in err[0], err


@pytest.mark.parametrize("where, why", [
    ("missing/out.json", "does not exist"),
    ("afile/out.json", "is not a folder"),
])
def test_an_output_that_could_not_be_written_is_refused_before_any_work(tmp_path, capsys, where, why):
    (tmp_path / "afile").write_text("")
    before = sorted(os.listdir(tmp_path))
    assert main(["bench", "grid", "--objects", "3", "--instances", "1", "--json", str(tmp_path / where)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and why in err[0], err
    assert sorted(os.listdir(tmp_path)) == before


def test_a_dangling_link_where_an_output_goes_is_not_written_through(tmp_path, capsys):
    link = tmp_path / "out.json"
    link.symlink_to(tmp_path / "elsewhere.json")
    assert main(["bench", "grid", "--objects", "3", "--instances", "1", "--json", str(link)]) == 2
    assert "exists" in capsys.readouterr().err
    assert not (tmp_path / "elsewhere.json").exists()
