"""Instance files: SceneMover pickles and YAML scenarios, read, written, round-tripped, rejected.

Covers the fixture (tests/fixtures/scenemover_format_sample.pkl), round trips through both formats
(the fixture, and random valid problems from a hypothesis strategy), one test per kind of malformed
input (each error is one line naming the file, the instance and the object), and overwrite
protection.
"""

from __future__ import annotations

import dataclasses
import json
import pickle
import re
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from npmo.policies import scenario_yaml
from npmo.policies.footprint import footprint_cells
from npmo.policies.instance_files import InstanceFileError, read_instances, write_instances
from npmo.policies.problem import DEFAULT_CELL_SIZE_M, Problem, ProblemError
from npmo.schema import file_schema
from npmo.policies.scenario_schema import ObjectEntry, Scenario, ScenarioList, WallRect
from npmo.policies.scenario_yaml import dumps_scenarios, read_scenario, write_scenario
from npmo.policies.scenemover_io import read_scenemover, write_scenemover

FIXTURES = Path(__file__).parent / "fixtures"
PKL = FIXTURES / "scenemover_format_sample.pkl"
GOLDEN = FIXTURES / "scenemover_format_sample.golden.json"


def _raw():
    with open(PKL, "rb") as fh:
        return pickle.load(fh)


def _write_pickle(path: Path, obj) -> Path:
    path.write_bytes(pickle.dumps(obj, protocol=4))
    return path


def _error(path: Path, reader=read_instances, lines: int | None = 1) -> str:
    """The message of reading ``path``: ``lines`` lines (None: any number), each a whole error naming the file."""
    with pytest.raises(InstanceFileError) as info:
        reader(path)
    message = str(info.value)
    assert "\r" not in message and message.split("\n") == info.value.lines, message
    assert lines is None or len(info.value.lines) == lines, message
    for line in info.value.lines:
        assert line.startswith(f"{path}: "), message
    assert isinstance(info.value, ProblemError)
    return message


# -- the fixture ---------------------------------------------------------------------------------


def test_fixture_loads_into_three_problems():
    problems = read_instances(PKL)
    assert [p.num_objects for p in problems] == [3, 6, 10]
    for p in problems:
        assert p.grid_size == 64
        assert p.slots == tuple(range(p.num_objects))
        assert p.names == tuple(f"object {s}" for s in p.slots)
        assert p.expert_actions == ()
    raw = _raw()
    assert problems[0].walls == tuple(raw[0]["wall"])
    assert problems[1].shapes[0] == tuple(raw[1]["shape"][0])


def test_fixture_footprints_match_golden():
    golden = json.loads(GOLDEN.read_text())
    for p, g in zip(read_instances(PKL), golden):
        assert p.num_objects == g["objects"]
        got = [sorted(footprint_cells(p.shapes[i], *p.initial[i])) for i in range(p.num_objects)]
        assert got == [sorted(tuple(c) for c in cells) for cells in g["footprints_initial"]]


def test_fixture_round_trips_through_yaml_and_pickle(tmp_path):
    problems = read_scenemover(PKL)
    write_instances(tmp_path / "all.yaml", problems)
    from_yaml = read_instances(tmp_path / "all.yaml")
    assert from_yaml == problems
    write_instances(tmp_path / "all.pkl", from_yaml)
    assert read_instances(tmp_path / "all.pkl") == problems
    # one scenario per file: a plain mapping, no 'scenarios' list
    write_instances(tmp_path / "one.yml", problems[2])
    assert not (tmp_path / "one.yml").read_text().lstrip("#").split("\n", 1)[1].startswith("scenarios")
    assert read_instances(tmp_path / "one.yml") == [problems[2]]
    # the written pickle is in the format: int64 arrays (25, 2) and (25,), padded shapes
    with open(tmp_path / "all.pkl", "rb") as fh:
        raw = pickle.load(fh)
    for rec, orig in zip(raw, _raw()):
        assert set(rec) == set(orig)
        for key in ("pos", "target"):
            assert rec[key].dtype == np.int64 and rec[key].shape == (25, 2)
            assert np.array_equal(rec[key], orig[key])
        for key in ("cstate", "tstate"):
            assert rec[key].dtype == np.int64 and rec[key].shape == (25,)
        assert rec["shape"] == orig["shape"] and rec["wall"] == orig["wall"]


def test_docstring_example_is_a_valid_scenario(tmp_path):
    doc = scenario_yaml.__doc__
    block = doc.split("Example::\n", 1)[1].split("\nSeveral scenarios::", 1)[0]
    text = "\n".join(line[4:] for line in block.splitlines())
    path = tmp_path / "example.yaml"
    path.write_text(text)
    (p,) = read_scenario(path)
    assert p.names == ("box1", "ell")
    assert p.shapes[0] == tuple((a, b) for a in range(4) for b in range(3))
    assert p.shapes[1] == ((0, 0), (1, 0), (2, 0), (2, 1))
    assert (10, 20) in p.walls and (30, 0) in p.walls and (30, 15) in p.walls and len(p.walls) == 17
    assert p.initial[1] == (20, 40, 6)
    assert p.expert_actions == ((0, 4),)


def test_hand_written_yaml_features(tmp_path):
    path = tmp_path / "hand.yaml"
    path.write_text(
        """
scenarios:
  - grid_size: 16
    cell_size: 1e-3          # YAML 1.1 reads this as a string; accepted as a number
    walls: [{from: [3, 4], to: [2, 3]}, [15, 15]]
    objects:
      - {name: 7, rect: [2, 1], initial: [5, 5, 0], target: [10, 10, 12], slot: 4}
      - {name: b, cells: [[0, 0], [0, 2]], initial: [8, 8, 0], target: [1, 12, 0], slot: 2}
    expert_actions: [[7, 4], [b, left]]
  - objects:
      - {name: only, rect: [1, 1], initial: [0, 0, 0], target: [63, 63, 23]}
"""
    )
    p, q = read_instances(path)
    assert p.grid_size == 16 and p.cell_size == 0.001
    assert p.walls == ((2, 3), (2, 4), (3, 3), (3, 4), (15, 15))
    assert p.names == ("7", "b") and p.slots == (4, 2)
    assert p.expert_actions == ((0, 4), (1, 2))
    assert q.grid_size == 64 and q.cell_size == DEFAULT_CELL_SIZE_M and q.walls == ()
    write_instances(tmp_path / "hand.pkl", [p.__class__(**{**_fields(p), "grid_size": 64})])
    back = read_instances(tmp_path / "hand.pkl")[0]
    # a pickle lists objects by slot: they come back in slot order, actions renumbered to match
    assert back.slots == (2, 4) and back.names == ("object 2", "object 4")
    assert back.shapes == (p.shapes[1], p.shapes[0]) and back.initial == (p.initial[1], p.initial[0])
    assert back.expert_actions == ((1, 4), (0, 2))


def _fields(p: Problem) -> dict:
    return {f.name: getattr(p, f.name) for f in dataclasses.fields(p)}


def test_rectangle_in_any_cell_order_is_written_as_rect(tmp_path):
    column_major = tuple((a, b) for b in range(3) for a in range(2))
    p = Problem(shapes=(column_major, ((0, 0), (1, 1))), initial=((5, 5, 0), (20, 20, 0)), target=((9, 9, 0), (30, 30, 0)))
    text = dumps_scenarios(p)
    assert "rect: [2, 3]" in text and "cells: [[0, 0], [1, 1]]" in text
    write_scenario(tmp_path / "r.yaml", p)
    back = read_scenario(tmp_path / "r.yaml")[0]
    assert set(back.shapes[0]) == set(column_major) and back.shapes[1] == p.shapes[1]


# -- random valid problems round-trip -----------------------------------------------------------


@st.composite
def problems(draw, grid=st.integers(16, 64), names=True, any_slots=True):
    m = draw(grid)
    n = draw(st.integers(1, 6))
    shapes = []
    for _ in range(n):
        if draw(st.booleans()):
            w, h = draw(st.integers(1, 6)), draw(st.integers(1, 6))
            shapes.append(tuple((a, b) for a in range(w) for b in range(h)))
        else:
            cells = draw(st.sets(st.tuples(st.integers(0, 3), st.integers(0, 3)), min_size=1, max_size=8))
            shapes.append(tuple(sorted(cells)))
    layouts = []
    for _ in ("initial", "target"):
        taken: set = set()
        poses = []
        for shape in shapes:
            for _attempt in range(20):
                pose = (draw(st.integers(0, m - 1)), draw(st.integers(0, m - 1)), draw(st.integers(0, 23)))
                cells = footprint_cells(shape, *pose)
                if all(0 <= x < m and 0 <= y < m for x, y in cells) and not taken.intersection(cells):
                    break
            else:
                assume(False)
            taken.update(cells)
            poses.append(pose)
        layouts.append((tuple(poses), taken))
    (initial, used_i), (target, used_t) = layouts
    wall_cells = draw(st.lists(st.tuples(st.integers(0, m - 1), st.integers(0, m - 1)), max_size=30))
    walls = tuple(c for c in wall_cells if c not in used_i and c not in used_t)
    actions = tuple(draw(st.lists(st.tuples(st.integers(0, n - 1), st.integers(0, 4)), max_size=5)))
    # slots in increasing order: a pickle lists objects by slot, so other orders come back sorted
    slots = tuple(sorted(draw(st.permutations(range(25)))[:n])) if any_slots and draw(st.booleans()) else ()
    if names and draw(st.booleans()):
        # a name is one line of printable text (the reader refuses control characters in a label)
        printable = st.characters(blacklist_categories=("Cc", "Cf", "Cs", "Co", "Cn", "Zl", "Zp", "Zs")) | st.just(" ")
        chosen = tuple(draw(st.lists(st.text(printable, min_size=1, max_size=12), min_size=n, max_size=n, unique=True)))
    else:
        chosen = ()
    cell_size = draw(st.sampled_from([DEFAULT_CELL_SIZE_M, 0.01, 0.001, 0.2, 0.05]))  # MIN_CELL_SIZE_M..MAX_CELL_SIZE_M
    return Problem(shapes=tuple(shapes), initial=initial, target=target, walls=walls, grid_size=m,
                   cell_size=cell_size, names=chosen, slots=slots, expert_actions=actions)


_FAST = settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.filter_too_much])


@_FAST
@given(st.lists(problems(), min_size=1, max_size=3))
def test_random_problems_round_trip_through_yaml(tmp_path, batch):
    path = tmp_path / "random.yaml"
    write_instances(path, batch, overwrite=True)
    assert read_instances(path) == batch


@_FAST
@given(st.lists(problems(grid=st.just(64), names=False), min_size=1, max_size=3))
def test_random_problems_round_trip_through_pickle(tmp_path, batch):
    # the pickle keeps no names or cell size: names come back as "object <slot>"
    batch = [dataclasses.replace(p, names=tuple(f"object {s}" for s in p.slots), cell_size=DEFAULT_CELL_SIZE_M) for p in batch]
    path = tmp_path / "random.pkl"
    write_instances(path, batch, overwrite=True)
    assert read_instances(path) == batch
    write_instances(tmp_path / "random.yaml", read_instances(path), overwrite=True)
    assert read_instances(tmp_path / "random.yaml") == batch


# -- malformed SceneMover pickles ---------------------------------------------------------------


def _mutated(tmp_path, name, mutate, instance=1) -> Path:
    raw = _raw()
    mutate(raw[instance])
    return _write_pickle(tmp_path / name, raw)


def _set(key, value):
    def mutate(rec):
        rec[key] = value
    return mutate


def _shift_target(rec):
    rec["target"][2] = (70, 5)


def _overlap_initial(rec):
    rec["pos"][3] = rec["pos"][1]
    rec["cstate"][3] = rec["cstate"][1]


def _wall_under_target(rec):
    rec["wall"].append(tuple(int(v) for v in rec["target"][0]))


def _float_pose(rec):
    arr = rec["pos"].astype(object)
    arr[2, 0] = 3.5
    rec["pos"] = arr


def _float_array(rec):
    rec["target"] = rec["target"].astype(np.float64)  # integral values, but not integers


def _string_pose(rec):
    arr = rec["cstate"].astype(object)
    arr[4] = "a"
    rec["cstate"] = arr


def _bad_shape_cell(rec):
    rec["shape"][5] = [(0, 0), (1, "b")]


def _padding_action(rec):
    rec["actions"] = [(0, 4), (20, 1)]


def _bad_rotation(rec):
    rec["tstate"][1] = 30


@pytest.mark.parametrize(
    "name, mutate, expected",
    [
        ("missing_key.pkl", lambda r: r.pop("wall"), ["instance 1", "missing key", "'wall'"]),
        ("missing_keys.pkl", lambda r: (r.pop("tstate"), r.pop("actions")), ["instance 1", "'tstate'", "'actions'"]),
        ("wrong_shape.pkl", _set("pos", np.zeros((24, 2), np.int64)), ["instance 1", "'pos'", "(25, 2)", "(24, 2)"]),
        ("wrong_shape_1d.pkl", _set("cstate", np.zeros((25, 1), np.int64)), ["instance 1", "'cstate'", "(25,)"]),
        ("ragged.pkl", _set("target", [[1, 2], [3]]), ["instance 1", "'target'"]),
        ("float_pose.pkl", _float_pose, ["instance 1", "slot 2", "'pos'", "3.5"]),
        ("float_array.pkl", _float_array, ["instance 1", "slot 0", "'target'", "float64"]),
        ("string_pose.pkl", _string_pose, ["instance 1", "slot 4", "'cstate'", "'a'"]),
        ("outside.pkl", _shift_target, ["instance 1", "slot 2", "target footprint", "outside the 64 x 64 grid"]),
        ("overlap.pkl", _overlap_initial, ["instance 1", "slot 3", "initial footprint", "overlaps slot 1"]),
        ("wall_target.pkl", _wall_under_target, ["instance 1", "slot 0", "target footprint", "wall cell"]),
        ("bad_rotation.pkl", _bad_rotation, ["instance 1", "slot 1", "rotation bin 30"]),
        ("shape_type.pkl", _set("shape", "not a list"), ["instance 1", "'shape'", "str"]),
        ("shape_count.pkl", lambda r: r["shape"].pop(), ["instance 1", "'shape'", "25", "24"]),
        ("shape_cell.pkl", _bad_shape_cell, ["instance 1", "slot 5", "shape", "'b'"]),
        ("shape_entry.pkl", lambda r: r["shape"].__setitem__(2, 7), ["instance 1", "slot 2", "shape"]),
        ("wall_type.pkl", _set("wall", [(1, 2), (3,)]), ["instance 1", "'wall'", "entry 1"]),
        ("actions_padding.pkl", _padding_action, ["instance 1", "'actions'", "entry 1", "slot 20 holds no object"]),
        ("actions_type.pkl", _set("actions", {"a": 1}), ["instance 1", "'actions'", "dict"]),
        ("no_objects.pkl", lambda r: r.__setitem__("shape", [[] for _ in range(25)]), ["instance 1", "no objects"]),
    ],
)
def test_malformed_pickle_instances(tmp_path, name, mutate, expected):
    message = _error(_mutated(tmp_path, name, mutate))
    for part in expected:
        assert part in message, (part, message)


def test_pickle_instance_not_a_dict(tmp_path):
    raw = _raw()
    raw[2] = [1, 2, 3]
    message = _error(_write_pickle(tmp_path / "notdict.pkl", raw))
    assert "instance 2" in message and "expected a dict" in message


@pytest.mark.parametrize(
    "content, expected",
    [
        (b"", "empty file"),
        (b"this is plainly not a pickle\n", "not a pickle"),
        (pickle.dumps({"pos": 1}), "expected a list of instances, got dict"),
        (pickle.dumps("text"), "expected a list of instances, got str"),
        (pickle.dumps([]), "no instances"),
    ],
)
def test_malformed_pickle_files(tmp_path, content, expected):
    path = tmp_path / "file.pkl"
    path.write_bytes(content)
    assert expected in _error(path)


def test_truncated_pickle(tmp_path):
    data = PKL.read_bytes()
    for cut in (1, 100, len(data) // 2, len(data) - 1):
        path = tmp_path / f"cut{cut}.pickle"
        path.write_bytes(data[:cut])
        assert "truncated" in _error(path) or "not a pickle" in _error(path)
    path = tmp_path / "half.pkl"
    path.write_bytes(data[: len(data) // 2])
    assert "truncated" in _error(path)


class _Evil:
    def __reduce__(self):
        return (print, ("this must never run",))


def test_pickle_with_foreign_globals_is_refused_without_running_them(tmp_path, capsys):
    path = _write_pickle(tmp_path / "evil.pkl", [_Evil()])
    assert "may not contain" in _error(path)
    assert "never run" not in capsys.readouterr().out


def test_pickle_missing_file(tmp_path):
    assert "no such file" in _error(tmp_path / "absent.pkl")


# -- malformed YAML scenarios --------------------------------------------------------------------

GOOD_OBJECTS = """
objects:
  - name: box1
    rect: [3, 2]
    initial: [10, 10, 0]
    target: [40, 40, 0]
  - name: box3
    cells: [[0, 0], [0, 1], [1, 1]]
    initial: [20, 20, 0]
    target: [50, 50, 0]
"""


def _yaml(tmp_path, text, name="bad.yaml") -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


def test_good_objects_read(tmp_path):
    (p,) = read_instances(_yaml(tmp_path, GOOD_OBJECTS, "good.yaml"))
    assert p.names == ("box1", "box3")


@pytest.mark.parametrize(
    "old, new, expected",
    [
        # missing keys
        ("    target: [50, 50, 0]\n", "", ['object "box3"', "missing key 'target'"]),
        ("    rect: [3, 2]\n", "", ['object "box1"', "exactly one shape"]),
        ("    rect: [3, 2]\n", "    rect: [3, 2]\n    cells: [[0, 0]]\n", ['object "box1"', "exactly one shape"]),
        # unknown keys
        ("    initial: [10, 10, 0]\n", "    initial: [10, 10, 0]\n    colour: red\n", ['object "box1"', "unknown key 'colour'"]),
        # wrong types
        ("    rect: [3, 2]\n", "    rect: 3x2\n", ['object "box1"', "'rect'", "'3x2'"]),
        ("    rect: [3, 2]\n", "    rect: [3, 2.5]\n", ['object "box1"', "'rect'"]),
        ("    rect: [3, 2]\n", "    rect: [0, 2]\n", ['object "box1"', "'rect'", "0 x 2"]),
        ("    cells: [[0, 0], [0, 1], [1, 1]]\n", "    cells: [[0, 0], [0, 1, 2]]\n", ['object "box3"', "'cells' entry 1"]),
        ("    cells: [[0, 0], [0, 1], [1, 1]]\n", "    cells: [[0, 0], [0, 0]]\n", ['object "box3"', "shape lists a cell twice"]),
        ("    cells: [[0, 0], [0, 1], [1, 1]]\n", "    cells: []\n", ['object "box3"', "'cells'"]),
        ("  - name: box1\n", "  - name: [box1]\n", ["objects[0]", "'name'", "a list"]),
        ("  - name: box3\n", "  - name: box1\n", ['object "box1"', "name used by an earlier object"]),
        ("    initial: [20, 20, 0]\n", "    initial: {x: 20, y: 20, r: 0}\n", ['object "box3"', "'initial'", "[x, y, r]"]),
        ("    initial: [20, 20, 0]\n", "    initial: [20, 20]\n", ['object "box3"', "'initial'", "[x, y, r]"]),
        # non-integer poses
        ("    initial: [10, 10, 0]\n", "    initial: [3.5, 10, 0]\n", ['object "box1"', "'initial'", "3.5"]),
        ("    target: [50, 50, 0]\n", "    target: [50, a, 0]\n", ['object "box3"', "'target'", "'a'"]),
        ("    target: [50, 50, 0]\n", "    target: [50, 50, true]\n", ['object "box3"', "'target'", "True"]),
        ("    target: [50, 50, 0]\n", "    target: [50, 50, 24]\n", ['object "box3"', "rotation bin 24 outside 0..23"]),
        # geometry
        ("    target: [40, 40, 0]\n", "    target: [5, 70, 0]\n", ['object "box1"', "target footprint at [5, 70, 0] covers cell (4, 69) outside the 64 x 64 grid"]),
        ("    initial: [20, 20, 0]\n", "    initial: [-1, 20, 0]\n", ['object "box3"', "initial footprint", "outside the 64 x 64 grid"]),
        ("    initial: [20, 20, 0]\n", "    initial: [11, 10, 0]\n", ['object "box3"', "initial footprint", 'overlaps object "box1"']),
        ("    target: [50, 50, 0]\n", "    target: [40, 40, 0]\n", ['object "box3"', "target footprint", 'overlaps object "box1"']),
    ],
)
def test_malformed_yaml_objects(tmp_path, old, new, expected):
    assert old in GOOD_OBJECTS
    message = _error(_yaml(tmp_path, GOOD_OBJECTS.replace(old, new, 1)))
    assert "instance 0" in message
    for part in expected:
        assert part in message, (part, message)


def test_every_mistake_of_a_file_at_once(tmp_path):
    # a key misspelt: the name is missing and the misspelling unknown, both said
    path = _yaml(tmp_path, GOOD_OBJECTS.replace("  - name: box1\n", "  - title: box1\n"))
    assert _error(path, lines=2).split("\n") == [
        f"{path}: instance 0: objects[0]: missing key 'name'",
        f"{path}: instance 0: objects[0]: unknown key 'title' in an object (allowed: name, rect, cells, initial, target, slot, color)",
    ]
    # mistakes of structure in several objects and scenarios, and one of geometry in a scenario otherwise right
    body = "\n".join("    " + line for line in GOOD_OBJECTS.strip().splitlines()).strip()
    bad = body.replace("[10, 10, 0]", "[10, 10.5, 0]").replace("[50, 50, 0]", "[50, 50]")
    off_grid = body.replace("[40, 40, 0]", "[5, 70, 0]")
    text = f"scenarios:\n  - {bad}\n  - {off_grid}\n  - {body}\n  - grid_size: 1\n    colour: red\n    {body}\n"
    path = _yaml(tmp_path, text, "several.yaml")
    assert _error(path, lines=5).split("\n") == [
        f"{path}: instance 0: object \"box1\": 'initial': expected a pose [x, y, r] of integers, got float 10.5 in [10, 10.5, 0]",
        f"{path}: instance 0: object \"box3\": 'target': expected a pose [x, y, r] of integers, got a list [50, 50]",
        f"{path}: instance 1: object \"box1\": target footprint at [5, 70, 0] covers cell (4, 69) outside the 64 x 64 grid",
        f"{path}: instance 3: 'grid_size': expected an integer number of cells per side, 2..1024, got int 1",
        f"{path}: instance 3: unknown key 'colour' in a scenario (allowed: grid_size, cell_size, walls, objects, expert_actions)",
    ]


def test_every_scenario_key_says_what_it_takes():
    """Each field's description is the "expected ..." of its messages and its line in the JSON schema."""
    for model in (ScenarioList, Scenario, ObjectEntry, WallRect):
        for key, field in model.model_fields.items():
            assert field.description, f"{model.__name__}.{key}"
    schema = file_schema(ScenarioList)
    assert schema["properties"]["scenarios"]["minItems"] == 1
    assert set(schema["$defs"]["ObjectEntry"]["properties"]) == {"name", "rect", "cells", "initial", "target", "slot", "color"}


def test_null_is_not_a_shape_or_slot(tmp_path):
    for old, new in (("rect: [3, 2]", "rect: null"), ("cells: [[0, 0], [0, 1], [1, 1]]", "cells: null")):
        message = _error(_yaml(tmp_path, GOOD_OBJECTS.replace(old, new)))
        assert f"'{new.split(':')[0]}': expected" in message and "got nothing (null)" in message, message
    text = GOOD_OBJECTS.replace("    rect: [3, 2]\n", "    rect: [3, 2]\n    slot: null\n")
    assert "'slot': expected a non-negative integer, got nothing (null)" in _error(_yaml(tmp_path, text))
    (p,) = read_instances(_yaml(tmp_path, "walls: null\nexpert_actions: null\n" + GOOD_OBJECTS))
    assert p.walls == () and p.expert_actions == ()


def test_example_message_exactly(tmp_path):
    text = GOOD_OBJECTS.replace("[[0, 0], [0, 1], [1, 1]]", "[[0, 0]]").replace("target: [50, 50, 0]", "target: [5, 70, 0]")
    path = _yaml(tmp_path, text)
    assert _error(path) == (
        f'{path}: instance 0: object "box3": target footprint at [5, 70, 0] covers cell (5, 70) outside the 64 x 64 grid'
    )


@pytest.mark.parametrize(
    "prefix, expected",
    [
        ("walls: [[40, 40]]\n", ['object "box1"', "target footprint", "wall cell (40, 40)"]),
        ("walls: [{from: [39, 39], to: [41, 41]}]\n", ['object "box1"', "target footprint", "wall cell"]),
        ("walls: [[64, 0]]\n", ["walls[0]", "wall cell (64, 0) outside the 64 x 64 grid"]),
        ("walls: [[1, 2.5]]\n", ["walls[0]", "wall cell"]),
        ("walls: [{from: [0, 0], to: [99, 3]}]\n", ["walls[0]", "corner [99, 3] outside"]),
        ("walls: [{from: [0, 0]}]\n", ["walls[0]", "missing key 'to'"]),
        ("walls: [{from: [0, 0], to: [1, 1], thick: 2}]\n", ["walls[0]", "unknown key 'thick'"]),
        ("walls: 5\n", ["'walls'"]),
        ("grid_size: 64.0\n", ["'grid_size'", "64.0"]),
        ("grid_size: '64'\n", ["'grid_size'", "'64'"]),
        ("grid_size: 32\n", ['object "box1"', "target footprint", "outside the 32 x 32 grid"]),
        ("cell_size: -1\n", ["'cell_size'"]),
        ("cell_size: wide\n", ["'cell_size'", "'wide'"]),
        ("cell_size: true\n", ["'cell_size'"]),
        ("colour: blue\n", ["unknown key 'colour'"]),
        ("expert_actions: [[box1, astar], [box2, up]]\n", ["expert_actions[1]", "names no object: 'box2'"]),
        ("expert_actions: [[box3, jump]]\n", ['object "box3"', "unknown primitive 'jump'"]),
        ("expert_actions: [[box3, 5]]\n", ['object "box3"', "unknown primitive 5"]),
        ("expert_actions: [box3]\n", ["expert_actions[0]", "[object name, primitive]"]),
        ("expert_actions: {box3: up}\n", ["'expert_actions'"]),
    ],
)
def test_malformed_yaml_scenario_keys(tmp_path, prefix, expected):
    message = _error(_yaml(tmp_path, prefix + GOOD_OBJECTS))
    assert "instance 0" in message
    for part in expected:
        assert part in message, (part, message)


def test_yaml_slots_all_or_none(tmp_path):
    text = GOOD_OBJECTS.replace("    rect: [3, 2]\n", "    rect: [3, 2]\n    slot: 3\n")
    message = _error(_yaml(tmp_path, text))
    assert 'instance 0: object "box3"' in message and "'slot'" in message
    text = text.replace("    cells:", "    slot: 3\n    cells:")
    assert "slot 3 is taken" in _error(_yaml(tmp_path, text, "dup.yaml"))


def test_yaml_error_in_a_later_scenario_names_it(tmp_path):
    body = "\n".join("    " + line for line in GOOD_OBJECTS.strip().splitlines())
    text = "scenarios:\n  - " + body.strip() + "\n  - " + body.replace("[10, 10, 0]", "[10, 10.5, 0]").strip() + "\n"
    message = _error(_yaml(tmp_path, text))
    assert 'instance 1: object "box1"' in message and "10.5" in message


def test_yaml_missing_objects_and_empty_lists(tmp_path):
    assert "instance 0: missing key 'objects'" in _error(_yaml(tmp_path, "grid_size: 64\n"))
    assert "'objects' is empty" in _error(_yaml(tmp_path, "objects: []\n", "e.yaml"))
    assert "'objects': expected a list" in _error(_yaml(tmp_path, "objects: {box1: {}}\n", "m.yaml"))
    assert "'scenarios' is empty" in _error(_yaml(tmp_path, "scenarios: []\n", "s.yaml"))
    assert "unknown key 'grid_size' beside 'scenarios'" in _error(_yaml(tmp_path, "scenarios: []\ngrid_size: 3\n", "t.yaml"), lines=2)
    assert "instance 0: expected a scenario mapping" in _error(_yaml(tmp_path, "scenarios: [3]\n", "u.yaml"))
    assert "instance 0: objects[0]: expected an object mapping" in _error(_yaml(tmp_path, "objects: [box]\n", "v.yaml"))


@pytest.mark.parametrize(
    "content, expected",
    [
        ("", "empty file"),
        ("\n# only a comment\n\n", "empty file"),
        ("- objects: []\n", "expected a mapping"),
        ("just a string\n", "expected a mapping"),
        ("objects: [\n", "not valid YAML"),
        ("a: 1\n  b: 2\n", "not valid YAML"),
        ("objects: []\n---\nobjects: []\n", "not valid YAML"),
        ("grid_size: 64\ngrid_size: 32\n" + GOOD_OBJECTS, "duplicate key 'grid_size'"),
        (GOOD_OBJECTS.replace("    target: [40, 40, 0]\n", "    target: [40, 40, 0]\n    target: [41, 41, 0]\n"), "duplicate key 'target'"),
    ],
)
def test_malformed_yaml_files(tmp_path, content, expected):
    assert expected in _error(_yaml(tmp_path, content))


def test_yaml_binary_garbage(tmp_path):
    path = tmp_path / "garbage.yml"
    path.write_bytes(PKL.read_bytes())
    assert "not valid YAML" in _error(path)


def test_unknown_extension(tmp_path):
    path = _yaml(tmp_path, GOOD_OBJECTS, "scene.json")
    assert "unknown instance file type" in _error(path)
    p = read_scenario(_yaml(tmp_path, GOOD_OBJECTS, "good.yaml"))
    with pytest.raises(InstanceFileError, match=re.escape(str(tmp_path / "out.txt"))):
        write_instances(tmp_path / "out.txt", p)
    assert not (tmp_path / "out.txt").exists()


# -- writing: format limits and overwrite protection ---------------------------------------------


def test_pickle_write_limits(tmp_path):
    small = Problem(shapes=(((0, 0),),), initial=((1, 1, 0),), target=((2, 2, 0),), grid_size=32)
    with pytest.raises(InstanceFileError, match="32 x 32.*64 x 64"):
        write_scenemover(tmp_path / "a.pkl", [small])
    many = Problem(
        shapes=(((0, 0),),) * 26, initial=tuple((i, 0, 0) for i in range(26)), target=tuple((i, 5, 0) for i in range(26))
    )
    with pytest.raises(InstanceFileError, match=r"instance 1: 26 objects.*at most 25"):
        write_scenemover(tmp_path / "a.pkl", [dataclasses.replace(small, grid_size=64), many])
    far = dataclasses.replace(small, grid_size=64, slots=(25,))
    with pytest.raises(InstanceFileError, match="slot 25 outside"):
        write_scenemover(tmp_path / "a.pkl", far)
    with pytest.raises(InstanceFileError, match="no problems"):
        write_scenemover(tmp_path / "a.pkl", [])
    with pytest.raises(InstanceFileError, match="expected a Problem"):
        write_scenario(tmp_path / "a.yaml", [small, "nope"])
    assert not (tmp_path / "a.pkl").exists() and not (tmp_path / "a.yaml").exists()


@pytest.mark.parametrize("name", ["keep.pkl", "keep.pickle", "keep.yaml", "keep.yml"])
def test_existing_files_are_never_overwritten(tmp_path, name):
    problems = read_instances(PKL)
    path = tmp_path / name
    path.write_bytes(b"the user's own file")
    with pytest.raises(InstanceFileError) as info:
        write_instances(path, problems)
    assert str(path) in str(info.value) and "exists" in str(info.value)
    assert path.read_bytes() == b"the user's own file"
    write_instances(path, problems, overwrite=True)
    assert read_instances(path) == problems
    assert sorted(p.name for p in tmp_path.iterdir()) == [name]  # no temporary left behind


def test_format_writers_protect_too(tmp_path):
    problems = read_instances(PKL)
    for writer, name in ((write_scenemover, "w.pkl"), (write_scenario, "w.yaml")):
        path = tmp_path / name
        writer(path, problems)
        before = path.read_bytes()
        with pytest.raises(InstanceFileError, match="exists already"):
            writer(path, problems[:1])
        assert path.read_bytes() == before


# -- damaged files never escape as anything but InstanceFileError --------------------------------


@settings(max_examples=80, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(st.sampled_from(["pkl", "yaml"]), st.lists(st.tuples(st.floats(0, 1, exclude_max=True), st.integers(0, 255)), min_size=1, max_size=4), st.floats(0.05, 1))
def test_damaged_files_fail_cleanly(tmp_path, kind, flips, keep):
    if kind == "pkl":
        data = bytearray(PKL.read_bytes())
    else:
        data = bytearray((GOOD_OBJECTS + "walls: [[1, 1], {from: [60, 60], to: [63, 63]}]\n").encode())
    for where, value in flips:
        data[int(where * len(data))] = value
    path = tmp_path / f"damaged.{kind}"
    path.write_bytes(bytes(data[: max(1, int(keep * len(data)))]))
    try:
        problems = read_instances(path)
    except InstanceFileError as exc:
        assert str(exc).split("\n") == exc.lines and all(line.startswith(f"{path}: ") for line in exc.lines), str(exc)
    else:
        assert problems and all(isinstance(p, Problem) for p in problems)
