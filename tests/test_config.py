"""The runtime configuration: the shipped defaults file, round trips, and one-line errors naming file and key."""

import math
import os
import re
from dataclasses import fields, is_dataclass

import pytest
import yaml

from npmo.drivers.limits import SafetyLimits
from npmo.runtime.config import (_RANGES, DEFAULT_CONFIG_PATH, ConfigError, MotionSettings, PlannerSettings,
                                 RuntimeConfig, load_config, parse_config)


def _write(tmp_path, text: str, name: str = "x.yaml"):
    path = tmp_path / name
    path.write_text(text)
    return path


def _error(path) -> str:
    with pytest.raises(ConfigError) as exc:
        load_config(path)
    message = str(exc.value)
    assert "\n" not in message and "Traceback" not in message
    assert message.startswith(f"{path}: "), message
    return message


def test_defaults_file_matches_the_dataclass_defaults():
    config = load_config(DEFAULT_CONFIG_PATH)
    assert config == RuntimeConfig(source=str(DEFAULT_CONFIG_PATH))
    assert config.source == str(DEFAULT_CONFIG_PATH)


def test_defaults_file_shows_every_key():
    data = yaml.safe_load(DEFAULT_CONFIG_PATH.read_text())
    for f in fields(RuntimeConfig):
        if f.name == "source":
            assert "source" not in data
            continue
        assert f.name in data, f.name
        if is_dataclass(f.default):
            assert set(data[f.name]) == {g.name for g in fields(f.default)}, f.name


def test_every_range_names_a_real_key():
    defaults = RuntimeConfig().to_dict()
    for key in _RANGES:
        section, name = key.split(".")
        assert name in defaults[section], key


def test_defaults_file_comments_every_key():
    for line in DEFAULT_CONFIG_PATH.read_text().splitlines():
        if re.match(r"^\s*\w+:\s*\S", line):  # a key with a value
            assert "#" in line, line


def test_empty_file_and_empty_sections_give_the_defaults(tmp_path):
    assert load_config(_write(tmp_path, "")) == RuntimeConfig()
    assert load_config(_write(tmp_path, "# nothing set\n", "c.yaml")) == RuntimeConfig()
    assert load_config(_write(tmp_path, "planner:\nmotion: {}\n", "s.yaml")) == RuntimeConfig()


def test_partial_file_overrides_only_its_keys(tmp_path):
    path = _write(tmp_path, "planner:\n  name: greedy-k\n  budget_seconds: null\n  k: 3.0\n"
                            "motion:\n  home_position_m: [0.3, 0, 0.2]\n  acceleration: 1\n"
                            "perception:\n  min_confidence: 1\nsim:\n  realtime: true\n")
    config = load_config(path)
    assert config.planner == PlannerSettings(name="greedy-k", budget_seconds=None, k=3)
    assert config.motion == MotionSettings(home_position_m=(0.3, 0.0, 0.2), acceleration=1.0)
    assert isinstance(config.planner.k, int) and isinstance(config.motion.acceleration, float)
    assert all(isinstance(v, float) for v in config.motion.home_position_m)
    assert config.perception.min_confidence == 1.0 and config.sim.realtime is True
    assert config.cycle == RuntimeConfig().cycle and config.source == str(path)


def test_exponent_without_a_dot_is_a_number(tmp_path):
    assert load_config(_write(tmp_path, "motion:\n  press_depth_m: 3e-3\n")).motion.press_depth_m == 0.003


def test_round_trip_through_to_dict(tmp_path):
    config = load_config(_write(tmp_path, "planner:\n  name: greedy\n  seed: 7\nmotion:\n  slide_speed: 0.02\n"
                                          "safety:\n  workspace_max: [0.6, 0.3, 0.5]\n"))
    plain = config.to_dict()
    assert "source" not in plain and plain["motion"]["home_position_m"] == [0.31, 0.0, 0.30]
    assert yaml.safe_load(yaml.safe_dump(plain)) == plain  # plain YAML values only
    assert parse_config(plain) == config
    again = _write(tmp_path, yaml.safe_dump(plain), "again.yaml")
    assert load_config(again) == config
    assert parse_config(RuntimeConfig().to_dict()) == RuntimeConfig()


def test_config_is_frozen():
    with pytest.raises(AttributeError):
        RuntimeConfig().motion.slide_speed = 1.0


def test_the_users_file_is_never_modified(tmp_path):
    path = _write(tmp_path, "motion:\n  slide_speed: 0.04   # mine\n")
    os.utime(path, (1_000_000_000, 1_000_000_000))
    before = (path.read_bytes(), path.stat().st_mtime_ns)
    load_config(path)
    bad = _write(tmp_path, "motion:\n  slide_speed: fast\n", "bad.yaml")
    os.utime(bad, (1_000_000_000, 1_000_000_000))
    bad_before = (bad.read_bytes(), bad.stat().st_mtime_ns)
    _error(bad)
    assert (path.read_bytes(), path.stat().st_mtime_ns) == before
    assert (bad.read_bytes(), bad.stat().st_mtime_ns) == bad_before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bad.yaml", "x.yaml"]


BAD = [
    # (file text, the dotted key the message names, a phrase of the message)
    ("planner:\n  nam: mcts\n", "planner.nam", "unknown key (known: budget_seconds, k, name, seed)"),
    ("simm:\n  realtime: true\n", "simm", "unknown key (known: backend, cycle, motion, perception, planner, safety, sim)"),
    ("source: here\n", "source", "unknown key"),
    ("safety:\n  max_speed: 0.1\n", "safety.max_speed", "unknown key"),
    ("planner: mcts\n", "planner", "expected a mapping"),
    ("motion:\n  slide_speed: fast\n", "motion.slide_speed", "expected a number > 0, got 'fast'"),
    ("motion:\n  slide_speed: -0.01\n", "motion.slide_speed", "expected a number > 0, got -0.01"),
    ("motion:\n  slide_speed: 0\n", "motion.slide_speed", "> 0"),
    ("motion:\n  slide_speed: .nan\n", "motion.slide_speed", "got nan"),
    ("motion:\n  travel_height_m: .inf\n", "motion.travel_height_m", "got inf"),
    ("motion:\n  acceleration: true\n", "motion.acceleration", "expected a number"),
    ("motion:\n  press_depth_m: 0.02\n", "motion.press_depth_m", "in (0, 0.01]"),
    ("motion:\n  home_yaw_rad: 90\n", "motion.home_yaw_rad", "in [-6.28319, 6.28319]"),
    ("motion:\n  slide_blend_m: -0.001\n", "motion.slide_blend_m", ">= 0"),
    ("motion:\n  waypoint_spacing_cells: 0\n", "motion.waypoint_spacing_cells", "an integer >= 1, got 0"),
    ("motion:\n  waypoint_spacing_cells: 2.5\n", "motion.waypoint_spacing_cells", "an integer >= 1, got 2.5"),
    ("motion:\n  home_position_m: [0.3, 0.0]\n", "motion.home_position_m", "a list of 3 numbers"),
    ("motion:\n  home_position_m: [0.3, 0.0, 0.2, 0.1]\n", "motion.home_position_m", "a list of 3 numbers"),
    ("motion:\n  home_position_m: [0.3, x, 0.2]\n", "motion.home_position_m", "a list of 3 numbers"),
    ("motion:\n  home_position_m: [0.3, .nan, 0.2]\n", "motion.home_position_m", "a list of 3 numbers"),
    ("motion:\n  home_position_m: 0.3\n", "motion.home_position_m", "a list of 3 numbers"),
    ("planner:\n  k: true\n", "planner.k", "an integer >= 1, got True"),
    ("planner:\n  k: 0\n", "planner.k", "an integer >= 1"),
    ("planner:\n  seed: -1\n", "planner.seed", "an integer >= 0"),
    ("planner:\n  seed: '3'\n", "planner.seed", "an integer"),
    ("planner:\n  budget_seconds: 0\n", "planner.budget_seconds", "a number > 0 or null, got 0"),
    ("planner:\n  budget_seconds: soon\n", "planner.budget_seconds", "a number > 0 or null"),
    ("planner:\n  name: mctx\n", "planner.name", "unknown planner 'mctx' (known: greedy, greedy-k, mcts,"),
    ("planner:\n  name: 3\n", "planner.name", "a non-empty string"),
    ("planner:\n  name: ''\n", "planner.name", "a non-empty string"),
    ("perception:\n  min_confidence: 1.5\n", "perception.min_confidence", "in [0, 1]"),
    ("perception:\n  max_attempts: 0\n", "perception.max_attempts", ">= 1"),
    ("cycle:\n  max_cycles: 0\n", "cycle.max_cycles", ">= 1"),
    ("cycle:\n  max_recoveries: -1\n", "cycle.max_recoveries", ">= 0"),
    ("cycle:\n  max_consecutive_mismatches: 1.0e9999\n", "cycle.max_consecutive_mismatches", "an integer"),
    ("sim:\n  realtime: 1\n", "sim.realtime", "expected true or false, got 1"),
    ("sim:\n  depth_noise: 'yes'\n", "sim.depth_noise", "expected true or false, got 'yes'"),
    ("sim:\n  camera_seed: 1.5\n", "sim.camera_seed", "an integer"),
    ("backend: ur3\n", "backend", "unknown backend 'ur3' (known: sim)"),
    ("backend: [sim]\n", "backend", "unknown backend"),
    ("motion:\n  travel_speed: 0.3\n", "motion.travel_speed", "above safety.max_tcp_speed (0.25 m/s)"),
    ("motion:\n  lift_speed: 0.2\nsafety:\n  max_tcp_speed: 0.18\n", "motion.lift_speed", "above safety.max_tcp_speed"),
    ("motion:\n  acceleration: 2.0\n", "motion.acceleration", "above safety.max_tcp_acceleration"),
    ("motion:\n  slide_blend_m: 0.03\n", "motion.slide_blend_m", "above safety.max_blend"),
    ("motion:\n  home_position_m: [0.31, 0.0, 0.5]\n", "motion.home_position_m", "outside the safety workspace box"),
    ("safety:\n  workspace_max: [0.58, 0.30, 0.25]\n", "motion.home_position_m", "outside the safety workspace box"),
    ("safety:\n  workspace_min: [0.6, -0.3, 0.0]\n", "safety", "workspace_min must be below workspace_max"),
    ("safety:\n  max_tcp_speed: 0\n", "safety.max_tcp_speed", "> 0"),
    ("safety:\n  max_joint_torque_fraction: 1.2\n", "safety.max_joint_torque_fraction", "in (0, 1]"),
    ("safety:\n  workspace_min: [0.1, 0.2]\n", "safety.workspace_min", "a list of 3 numbers"),
    ("motion:\n  slide_speed: 0.05\n  slide_speed: 0.06\n", "line 3", "duplicate key 'slide_speed'"),
    ("motion:\n  slide_speed: [0.05\n", "line 3", "not valid YAML"),
    ("- planner\n- motion\n", "top level", "expected a mapping of sections, got a list"),
    ("just words\n", "top level", "expected a mapping"),
]


@pytest.mark.parametrize("text, key, phrase", BAD, ids=[f"{i}-{b[1]}" for i, b in enumerate(BAD)])
def test_bad_input_is_one_line_naming_file_and_key(tmp_path, text, key, phrase):
    path = _write(tmp_path, text)
    message = _error(path)
    assert message.startswith(f"{path}: {key}") and phrase in message, message


def test_the_message_format(tmp_path):
    path = _write(tmp_path, "motion:\n  slide_speed: fast\n")
    assert _error(path) == f"{path}: motion.slide_speed: expected a number > 0, got 'fast'"


def test_missing_file_names_it(tmp_path):
    path = tmp_path / "nowhere.yaml"
    assert "no such file" in _error(path)
    assert not path.exists()


def test_a_directory_is_not_a_config(tmp_path):
    assert "cannot read" in _error(tmp_path)


def test_parse_config_names_its_source():
    with pytest.raises(ConfigError, match=r"^override: motion\.lift_speed: "):
        parse_config({"motion": {"lift_speed": math.nan}}, "override")


def test_safety_section_builds_the_drivers_limits(tmp_path):
    config = load_config(_write(tmp_path, "safety:\n  max_contact_force: 40\n  max_step_m: 0.25\n"))
    assert config.safety == SafetyLimits(max_contact_force=40.0, max_step_m=0.25)
