"""The target tolerance (perception.target_tolerance_mm and _deg): defaults, one-line errors naming
file and key, the bound of half a cell (the simulation's scenarios, the workcell's grid), the schema."""

from __future__ import annotations

import pytest

from npmo.runtime.config import ConfigError, RuntimeConfig, apply_overrides, json_schema, load_config, parse_config

UR3 = {"backend": "ur3", "robot": {"host": "127.0.0.1"}, "calibration_file": "handeye.yaml"}


def _error(tmp_path, text: str) -> str:
    path = tmp_path / "x.yaml"
    path.write_text(text)
    with pytest.raises(ConfigError) as exc:
        load_config(path)
    message = str(exc.value)
    assert "\n" not in message and message.startswith(f"{path}: "), message
    return message.removeprefix(f"{path}: ")


def test_the_defaults_are_2_mm_and_3_degrees():
    perception = RuntimeConfig().perception
    assert (perception.target_tolerance_mm, perception.target_tolerance_deg) == (2.0, 3.0)


@pytest.mark.parametrize("text, expected", [
    ("perception:\n  target_tolerance_mm: 0\n", "perception.target_tolerance_mm: expected a number in (0, 25], got 0"),
    ("perception:\n  target_tolerance_mm: -1\n", "perception.target_tolerance_mm: expected a number in (0, 25]"),
    ("perception:\n  target_tolerance_mm: two\n", "perception.target_tolerance_mm: expected a number in (0, 25]"),
    ("perception:\n  target_tolerance_mm: .nan\n", "perception.target_tolerance_mm: expected a number in (0, 25]"),
    ("perception:\n  target_tolerance_mm: 2.25\n",
     "perception.target_tolerance_mm: 2.25 mm is not below half a cell (2.25 mm of 4.5 mm cells)"),
    ("perception:\n  target_tolerance_deg: 0\n", "perception.target_tolerance_deg: expected a number in (0, 7.5), got 0"),
    ("perception:\n  target_tolerance_deg: 7.5\n", "perception.target_tolerance_deg: expected a number in (0, 7.5), got 7.5"),
    ("perception:\n  target_tolerance_deg: null\n", "perception.target_tolerance_deg: expected a number in (0, 7.5)"),
])
def test_a_bad_tolerance_is_one_line_naming_the_key(tmp_path, text, expected):
    assert _error(tmp_path, text).startswith(expected)


def test_both_tolerances_wrong_are_reported_at_once(tmp_path):
    path = tmp_path / "x.yaml"
    path.write_text("perception:\n  target_tolerance_mm: 0\n  target_tolerance_deg: 9\n")
    with pytest.raises(ConfigError) as exc:
        load_config(path)
    assert [line.split(": ")[1] for line in exc.value.lines] == ["perception.target_tolerance_mm",
                                                                 "perception.target_tolerance_deg"]


def test_a_tolerance_within_the_bounds_is_taken_and_set_overrides_it():
    config = parse_config({"perception": {"target_tolerance_mm": 1.0, "target_tolerance_deg": 7.4}})
    assert (config.perception.target_tolerance_mm, config.perception.target_tolerance_deg) == (1.0, 7.4)
    assert apply_overrides(RuntimeConfig(), ["perception.target_tolerance_mm=0.5"]).perception.target_tolerance_mm == 0.5
    with pytest.raises(ConfigError, match=r"^--set: perception.target_tolerance_deg: expected a number in \(0, 7.5\)"):
        apply_overrides(RuntimeConfig(), ["perception.target_tolerance_deg=8"])


def test_the_workcell_bounds_the_tolerance_by_its_own_cells():
    coarse = {**UR3, "workspace": {"cell_size_m": 0.01}, "perception": {"target_tolerance_mm": 4.0}}
    assert parse_config(coarse, "ur3.yaml").perception.target_tolerance_mm == 4.0  # below 5 mm
    with pytest.raises(ConfigError, match=r"^ur3.yaml: perception.target_tolerance_mm: 4 mm is not below half a cell "
                                          r"\(2.25 mm of 4.5 mm cells\)$"):
        parse_config({**UR3, "perception": {"target_tolerance_mm": 4.0}}, "ur3.yaml")


def test_the_schema_shows_both_tolerances_with_their_bounds():
    schema = json_schema()
    assert schema["properties"]["perception"]["$ref"] == "#/$defs/PerceptionSettings"
    fields = schema["$defs"]["PerceptionSettings"]["properties"]
    mm, deg = fields["target_tolerance_mm"], fields["target_tolerance_deg"]
    assert mm["default"] == 2.0 and mm["exclusiveMinimum"] == 0 and "half a cell" in mm["description"]
    assert deg["default"] == 3.0 and deg["exclusiveMaximum"] == 7.5 and "symmetry" in deg["description"]
