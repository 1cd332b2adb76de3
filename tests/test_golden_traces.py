"""Replays the golden traces of the SceneMover-format fixture and checks every recorded field.

The fixture (``tests/fixtures/scenemover_format_sample.{pkl,golden.json}``) was made independently
of the project (grid-world.md, "Fixtures"): per instance its object count, initial footprints,
lower bound and a trace of moves with, for every legal move, the reward, done flag, pose after and
the path's length, start and end. Each check is its own test case, named by instance and step.
"""

from __future__ import annotations

import json
import pickle
from pathlib import Path

import numpy as np
import pytest

from npmo.policies.footprint import footprint_cells
from npmo.policies.grid_world import EpisodeOver, GridWorld
from npmo.policies.lower_bound import lower_bound
from npmo.policies.problem import Problem

FIXTURES = Path(__file__).parent / "fixtures"
PKL = FIXTURES / "scenemover_format_sample.pkl"
GOLDEN = FIXTURES / "scenemover_format_sample.golden.json"


def _load():
    with open(PKL, "rb") as fh:
        raw = pickle.load(fh)
    with open(GOLDEN) as fh:
        golden = json.load(fh)
    return raw, golden


RAW, GOLDEN_DATA = _load()


def _problem(inst: dict) -> Problem:
    """The instance as a Problem: objects are the non-empty shape slots, in slot order."""
    slots = [k for k, s in enumerate(inst["shape"]) if len(s) > 0]
    shapes = [[(int(a), int(b)) for a, b in inst["shape"][k]] for k in slots]
    initial = [(int(inst["pos"][k][0]), int(inst["pos"][k][1]), int(inst["cstate"][k])) for k in slots]
    target = [(int(inst["target"][k][0]), int(inst["target"][k][1]), int(inst["tstate"][k])) for k in slots]
    walls = [(int(x), int(y)) for x, y in inst["wall"]]
    return Problem(shapes=shapes, initial=initial, target=target, walls=walls, slots=slots)


_PROBLEMS: dict[int, Problem] = {}
_WORLDS: dict[int, GridWorld] = {}


def problem(k: int) -> Problem:
    if k not in _PROBLEMS:
        _PROBLEMS[k] = _problem(RAW[k])
    return _PROBLEMS[k]


def world(k: int) -> GridWorld:
    if k not in _WORLDS:
        _WORLDS[k] = GridWorld(problem(k))
    return _WORLDS[k]


INSTANCES = list(range(len(GOLDEN_DATA)))
STEP_CASES = [(k, s) for k in INSTANCES for s in range(len(GOLDEN_DATA[k]["trace"]))]


def test_fixture_shape():
    assert len(RAW) == len(GOLDEN_DATA) == 3
    for k, g in enumerate(GOLDEN_DATA):
        assert g.get("instance", k) == k


@pytest.mark.parametrize("k", INSTANCES, ids=lambda k: f"inst{k}")
def test_object_count(k):
    g = GOLDEN_DATA[k]
    assert problem(k).num_objects == g["objects"]
    assert world(k).n == g["objects"]
    # In this fixture the object index equals the slot index.
    assert problem(k).slots == tuple(range(g["objects"]))


@pytest.mark.parametrize("k", INSTANCES, ids=lambda k: f"inst{k}")
def test_initial_footprints(k):
    g = GOLDEN_DATA[k]
    p, w = problem(k), world(k)
    state = w.initial_state()
    assert len(g["footprints_initial"]) == p.num_objects
    for i, expected in enumerate(g["footprints_initial"]):
        expected = [tuple(c) for c in expected]
        # The plain-Python footprint rule ...
        assert footprint_cells(p.shapes[i], *p.initial[i]) == expected, f"inst{k} object {i}: footprint_cells"
        # ... and what the compiled tables wrote into the grid.
        xs, ys = np.nonzero(state.grid == i + 2)
        assert sorted(zip(xs.tolist(), ys.tolist())) == expected, f"inst{k} object {i}: grid cells"


@pytest.mark.parametrize("k", INSTANCES, ids=lambda k: f"inst{k}")
def test_lower_bound(k):
    g = GOLDEN_DATA[k]
    p = problem(k)
    assert lower_bound(p.shapes, p.initial_array(), p.target_array()) == g["lower_bound"]


def _replay(k: int, upto: int):
    """State after replaying the first ``upto`` trace entries (asserting only that they do not raise)."""
    w = world(k)
    state = w.initial_state()
    for entry in GOLDEN_DATA[k]["trace"][:upto]:
        w.step(state, entry["object"], entry["primitive"])
    return w, state


@pytest.mark.parametrize("k,s", STEP_CASES, ids=[f"inst{k}-step{s:02d}" for k, s in STEP_CASES])
def test_trace_step(k, s):
    entry = GOLDEN_DATA[k]["trace"][s]
    w, state = _replay(k, s)
    obj, prim = entry["object"], entry["primitive"]
    where = f"inst{k} step {s} (object {obj}, primitive {prim})"
    mask = w.legal_mask(state)
    assert bool(mask[obj, prim]) == entry["legal"], f"{where}: legal_mask"
    before = state.copy()
    res = w.step(state, obj, prim)
    assert res.legal == entry["legal"], f"{where}: legal"
    if not entry["legal"]:
        assert np.array_equal(state.poses, before.poses), f"{where}: illegal move moved something"
        assert np.array_equal(state.grid, before.grid), f"{where}: illegal move changed the grid"
        assert state.steps == before.steps and state.total_reward == before.total_reward
        return
    assert res.reward == entry["reward"], f"{where}: reward"
    assert res.done == entry["done"], f"{where}: done"
    assert state.done == entry["done"], f"{where}: state.done"
    assert state.poses[obj].tolist() == entry["pose_after"], f"{where}: pose_after"
    assert res.path_length == entry["path_len"], f"{where}: path_len"
    assert len(res.path) - 1 == entry["path_len"], f"{where}: path_len (len(path) - 1)"
    assert res.path[0].tolist() == entry["path_start"], f"{where}: path_start"
    assert res.path[-1].tolist() == entry["path_end"], f"{where}: path_end"
    assert entry["path_start"] == before.poses[obj].tolist(), f"{where}: path starts at the pose before"
    # Only the moved object changed pose.
    others = [i for i in range(w.n) if i != obj]
    assert np.array_equal(state.poses[others], before.poses[others]), f"{where}: another object moved"


@pytest.mark.parametrize("k", INSTANCES, ids=lambda k: f"inst{k}")
def test_full_replay_totals(k):
    """The whole trace in one go: reward sum, step count and done flag agree with the entries."""
    trace = GOLDEN_DATA[k]["trace"]
    w = world(k)
    state = w.initial_state()
    total, steps, cells = 0, 0, 0
    for s, entry in enumerate(trace):
        res = w.step(state, entry["object"], entry["primitive"])
        assert res.legal == entry["legal"], f"inst{k} step {s}: legal"
        if res.legal:
            total += entry["reward"]
            steps += 1
            cells += entry["path_len"]
    assert state.total_reward == total
    assert state.steps == steps
    assert state.path_length == cells
    assert state.done == any(e.get("done", False) for e in trace)
    if state.done:
        assert trace[-1]["done"], "done must only be set on the trace's last entry"
        with pytest.raises(EpisodeOver):
            w.step(state, 0, 0)
