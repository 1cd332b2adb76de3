"""Scenario colours: ``color:`` per object in a YAML scenario (a palette name, "#rrggbb" or
[r, g, b]), read into Problem.colors, refused in one line naming the file, the object and the key,
and written back only where it differs from the default palette's."""

from __future__ import annotations

from pathlib import Path

import pytest

from npmo.policies.colors import DEFAULT_PALETTE, NAMED_COLORS
from npmo.policies.instance_errors import InstanceFileError
from npmo.policies.problem import Problem
from npmo.policies.scenario_yaml import dumps_scenarios, read_scenario, write_scenario

TWO = """
objects:
  - name: box1
    rect: [3, 2]
    initial: [10, 10, 0]
    target: [40, 40, 0]
{color1}  - name: box3
    cells: [[0, 0], [0, 1], [1, 1]]
    initial: [20, 20, 0]
    target: [50, 50, 0]
{color3}"""


def _file(tmp_path: Path, color1: str = "", color3: str = "", name: str = "s.yaml") -> Path:
    path = tmp_path / name
    line = lambda c: f"    color: {c}\n" if c else ""  # noqa: E731
    path.write_text(TWO.format(color1=line(color1), color3=line(color3)))
    return path


def _one(path: Path) -> Problem:
    (p,) = read_scenario(path)
    return p


@pytest.mark.parametrize("given, rgb", [
    ("red", NAMED_COLORS["red"]),
    ("Light Blue", NAMED_COLORS["light blue"]),
    ('"light blue"', NAMED_COLORS["light blue"]),
    ('"#0A1b2C"', (10, 27, 44)),
    ("'#ffffff'", (255, 255, 255)),
    ("[0, 128, 255]", (0, 128, 255)),
])
def test_good_colours(tmp_path, given, rgb):
    p = _one(_file(tmp_path, color3=given))
    assert p.colors == (DEFAULT_PALETTE[0], rgb)


def test_no_colour_is_the_default_palette(tmp_path):
    assert _one(_file(tmp_path)).colors == DEFAULT_PALETTE[:2]
    assert _one(_file(tmp_path, color1="blue", name="t.yaml")).colors == (NAMED_COLORS["blue"], DEFAULT_PALETTE[1])


@pytest.mark.parametrize("given, said", [
    ("pink", "unknown colour 'pink': expected a palette name (yellow, purple,"),
    ('"#12345"', "unknown colour '#12345'"),
    ("#ff0000", "got nothing (null) (YAML reads an unquoted #rrggbb as a comment: quote it)"),
    ("[1, 2]", "colour [1, 2]: expected a palette name, '#rrggbb' or [r, g, b] of integers 0..255"),
    ("[0, 300, 0]", "colour [0, 300, 0]: expected"),
    ("[0.5, 1, 1]", "colour [0.5, 1, 1]: expected"),
    ("[true, 1, 1]", "colour [True, 1, 1]: expected"),
    ("7", "colour 7: expected"),
    ("{r: 1, g: 2, b: 3}", "colour {'r': 1, 'g': 2, 'b': 3}: expected"),
    ("null", "'color': expected a palette name, '#rrggbb' or [r, g, b] of integers 0..255, got nothing (null)"),
])
def test_bad_colours_are_one_line_naming_file_object_and_key(tmp_path, given, said):
    path = _file(tmp_path, color3=given)
    with pytest.raises(InstanceFileError) as info:
        read_scenario(path)
    message = str(info.value)
    assert "\n" not in message
    assert message.startswith(f"{path}: instance 0: object \"box3\": 'color': "), message
    assert said in message, message


def test_bad_colour_message_exactly(tmp_path):
    path = _file(tmp_path, color1="[1, 2, 3, 4]")
    with pytest.raises(InstanceFileError) as info:
        read_scenario(path)
    assert str(info.value) == (f"{path}: instance 0: object \"box1\": 'color': colour [1, 2, 3, 4]: expected a palette "
                               "name, '#rrggbb' or [r, g, b] of integers 0..255")


def _problem(colors) -> Problem:
    shapes = [((0, 0), (1, 0)), ((0, 0),), ((0, 0), (0, 1)), ((0, 0),)]
    poses = [(5, 5, 0), (10, 10, 0), (20, 20, 0), (30, 30, 0)]
    return Problem(shapes=shapes, initial=poses, target=poses, colors=colors)


def test_round_trip_keeps_colours_and_writes_only_the_ones_not_default(tmp_path):
    p = _problem((NAMED_COLORS["blue"], None, DEFAULT_PALETTE[2], (1, 2, 250)))
    text = dumps_scenarios(p)
    assert text.count("color:") == 2
    assert '    color: "blue"\n' in text and '    color: "#0102fa"\n' in text
    write_scenario(tmp_path / "r.yaml", p)
    back = _one(tmp_path / "r.yaml")
    assert back == p and back.colors == (NAMED_COLORS["blue"], DEFAULT_PALETTE[1], DEFAULT_PALETTE[2], (1, 2, 250))


def test_round_trip_of_several_scenarios_and_names_with_spaces(tmp_path):
    a = _problem((NAMED_COLORS["light blue"],) * 4)
    b = _problem(())
    write_scenario(tmp_path / "two.yaml", [a, b])
    assert "color:" in (tmp_path / "two.yaml").read_text()
    assert read_scenario(tmp_path / "two.yaml") == [a, b]
    assert "color" not in dumps_scenarios(b)
