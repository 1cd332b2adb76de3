"""The runtime configuration: the shipped files (sim and the UR3 workcell), round trips, one-line errors
naming file and key, backend/section mismatches, and the workcell calibration's cross-check."""

import copy
import datetime as dt
import math
import os
import re
from pathlib import Path

import numpy as np
import pytest
import yaml
from pydantic import ValidationError

from npmo.calibration.calibration_file import Calibration, write_calibration
from npmo.calibration.detection import CameraModel
from npmo.calibration.errors import CalibrationError
from npmo.calibration.tool import ToolSpec
from npmo.calibration.transforms import pose_from_xyz_rpy
from npmo.calibration.workspace import Workspace
from npmo.drivers.limits import SafetyLimits
from npmo.runtime.config import (BACKEND_KEYS, DEFAULT_CONFIG_PATH, CameraSettings, ConfigError, MotionSettings,
                                 PlannerSettings, RobotSettings, RuntimeConfig, load_config, parse_config)
from npmo.schema import Schema
from npmo.runtime.workcell_config import check_calibration_fits, load_workcell_calibration

UR3_CONFIG_PATH = Path(__file__).resolve().parents[1] / "configs" / "ur3_sr300.yaml"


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
    assert config == RuntimeConfig()
    assert config.source == str(DEFAULT_CONFIG_PATH)


@pytest.mark.parametrize("path", [DEFAULT_CONFIG_PATH, UR3_CONFIG_PATH], ids=["sim", "ur3"])
def test_shipped_file_shows_every_key_of_its_backend(path):
    data = yaml.safe_load(path.read_text())
    config = load_config(path)
    assert "source" not in data
    assert set(data) == set(config.to_dict())  # every key of the backend, none of the other's
    for name, value in config.to_dict().items():
        assert name in RuntimeConfig.model_fields
        if isinstance(value, dict):
            section = getattr(config, name)
            keys = type(section).model_fields if isinstance(section, Schema) else value
            assert set(data[name]) == set(keys), name


def test_every_setting_says_what_it_is():
    """Each field of every section carries a description (its unit, its meaning): the JSON schema shows it."""
    config = load_config(UR3_CONFIG_PATH)
    for name in ("planner", "perception", "motion", "cycle", "robot", "camera", "mount", "workspace", "scene"):
        for key, field in type(getattr(config, name)).model_fields.items():
            assert field.description, f"{name}.{key}"


@pytest.mark.parametrize("path", [DEFAULT_CONFIG_PATH, UR3_CONFIG_PATH], ids=["sim", "ur3"])
def test_shipped_file_comments_every_key(path):
    for line in path.read_text().splitlines():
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
    with pytest.raises(ValidationError, match="frozen"):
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
    ("planner:\n  nam: mcts\n", "planner.nam", "unknown key (known: budget_nodes, budget_seconds, k, name, seed)"),
    ("simm:\n  realtime: true\n", "simm", "unknown key (known: backend, calibration_file, camera, cycle, motion, mount, "
                                          "perception, planner, robot, safety, scene, sim, workspace)"),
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
    ("backend: ur5\n", "backend", "unknown backend 'ur5' (known: sim, ur3)"),
    ("backend: ur3\ncalibration_file: c.yaml\n", "robot.host", "required for backend ur3 (the UR controller's IPv4 address or hostname)"),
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


# ---------------------------------------------------------------------------------------------
# The real workcell (backend ur3)

UR3_MINIMAL = {"backend": "ur3", "robot": {"host": "127.0.0.1"}, "calibration_file": "cal.yaml"}


def _merged(base: dict, changes: dict) -> dict:
    """``base`` with ``changes`` merged in, section by section (a non-mapping change replaces)."""
    out = copy.deepcopy(base)
    for key, value in changes.items():
        if isinstance(value, dict) and isinstance(out.get(key), dict):
            out[key].update(value)
        else:
            out[key] = value
    return out


def _ur3(tmp_path, changes: dict | None = None, name: str = "ur3.yaml") -> Path:
    return _write(tmp_path, yaml.safe_dump(_merged(UR3_MINIMAL, changes or {})), name)


def test_ur3_file_loads_with_the_workcells_values():
    config = load_config(UR3_CONFIG_PATH)
    assert config.backend == "ur3" and config.sim is None
    assert config.robot.host == "192.168.1.10" and config.robot.rtde_frequency_hz == 125
    assert config.camera == CameraSettings(serial="617205001234")  # the SR300: VGA at 30 fps
    assert config.calibration_file == str(UR3_CONFIG_PATH.parents[1] / "calibrations" / "handeye-ur3.yaml")
    shared = ("planner", "perception", "safety", "cycle")
    assert all(getattr(config, s) == getattr(RuntimeConfig(), s) for s in shared)
    # the workcell presses by position until the ur-rtde backend drives force mode
    assert config.motion == RuntimeConfig().motion.replace(press_force_n=None, press_depth_m=0.001)
    assert parse_config(UR3_MINIMAL).motion == config.motion
    with pytest.raises(ConfigError, match=r"motion.press_force_n: 3 N needs the UR's force mode"):
        parse_config({**UR3_MINIMAL, "motion": {"press_force_n": 3.0}})


def test_ur3_file_differs_from_the_defaults_only_in_the_workcells_own_keys():
    plain = load_config(UR3_CONFIG_PATH).to_dict()
    defaults = parse_config(UR3_MINIMAL).to_dict()
    differing = {f"{s}.{k}" if isinstance(v, dict) else s
                 for s, v in plain.items() for k in (v if isinstance(v, dict) else [None])
                 if (plain[s][k] if k else plain[s]) != (defaults[s][k] if k else defaults[s])}
    assert differing == {"robot.host", "robot.rtde_frequency_hz", "camera.serial", "calibration_file"}


def test_ur3_defaults_are_the_simulations():
    config = parse_config(UR3_MINIMAL)
    pad = ToolSpec().T_tool0_pad()[:3, 3]
    assert config.robot == RobotSettings(host="127.0.0.1", tcp_offset_m=tuple(pad))
    assert config.robot.tcp_offset_m == (0.0, 0.0, 0.12)
    assert np.allclose(config.workspace.nominal_grid_origin_m, Workspace().T_base_grid[:3, 3])
    assert config.workspace.nominal_grid_origin_m == (0.226, -0.144, 0.0)
    assert (config.scene.object_height_m, config.scene.wall_height_m) == (0.015, 0.05)  # SceneConfig's


def test_a_backends_sections_are_required_from_the_config_that_has_them():
    ur3, sim = parse_config(UR3_MINIMAL, "ur3.yaml"), parse_config({}, "sim.yaml")
    assert (ur3.robot_section(), ur3.camera_section(), ur3.mount_section()) == (ur3.robot, ur3.camera, ur3.mount)
    assert (ur3.workspace_section(), ur3.scene_section(), sim.sim_section()) == (ur3.workspace, ur3.scene, sim.sim)
    with pytest.raises(ConfigError, match=r"^sim.yaml: robot: backend sim has no robot section$"):
        sim.robot_section()
    with pytest.raises(ConfigError, match=r"^ur3.yaml: sim: backend ur3 has no sim section$"):
        ur3.sim_section()


def test_ur3_round_trip_through_to_dict(tmp_path):
    config = load_config(_ur3(tmp_path, {"camera": {"driver": "recorded", "recording": "run.frames"}}))
    plain = config.to_dict()
    assert "sim" not in plain and plain["camera"]["recording"] == str(tmp_path / "run.frames")
    assert yaml.safe_load(yaml.safe_dump(plain)) == plain
    assert parse_config(plain, "elsewhere/again.yaml") == config  # absolute paths stay put
    assert load_config(_write(tmp_path, yaml.safe_dump(plain), "again.yaml")) == config
    assert not {"robot", "camera", "calibration_file", "mount", "workspace", "scene"} & set(RuntimeConfig().to_dict())


def test_relative_paths_are_relative_to_the_config_file(tmp_path, monkeypatch):
    (tmp_path / "configs").mkdir()
    monkeypatch.chdir(tmp_path / "configs")
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    path = _ur3(elsewhere, {"calibration_file": "../cal/handeye.yaml"})
    assert load_config(path).calibration_file == str(tmp_path / "cal" / "handeye.yaml")
    assert load_config(_ur3(elsewhere, {"calibration_file": "/abs/c.yaml"}, "abs.yaml")).calibration_file == "/abs/c.yaml"
    home = load_config(_ur3(elsewhere, {"calibration_file": "~/c.yaml"}, "home.yaml")).calibration_file
    assert home == os.path.expanduser("~/c.yaml")
    assert parse_config(UR3_MINIMAL).calibration_file == str(tmp_path / "configs" / "cal.yaml")  # no file: the cwd
    assert parse_config(UR3_MINIMAL, base_dir=elsewhere).calibration_file == str(elsewhere / "cal.yaml")


def test_loading_touches_no_calibration_file(tmp_path):
    config = load_config(_ur3(tmp_path, {"calibration_file": "does/not/exist.yaml"}))
    assert not Path(config.calibration_file).exists()


@pytest.mark.parametrize("host", ["127.0.0.1", "127.0.1.1", "192.168.1.10", "localhost", "ur3", "ur3-cb3.lab.example.com",
                                  "UR3.local.", "10.0.0.254"])
def test_hosts_accepted(tmp_path, host):
    assert load_config(_ur3(tmp_path, {"robot": {"host": host}})).robot.host == host


def test_stale_state_bound_follows_the_rtde_rate(tmp_path):
    fast = load_config(_ur3(tmp_path, {"robot": {"rtde_frequency_hz": 500, "stale_state_s": 0.01}}))
    assert fast.robot.stale_state_s == 0.01
    message = _error(_ur3(tmp_path, {"robot": {"stale_state_s": 0.01}}, "slow.yaml"))
    assert "robot.stale_state_s: 0.01 s is under two RTDE periods at 125 Hz (0.016 s)" in message


UR3_BAD = [
    # (changes to UR3_MINIMAL, the dotted key the message names, a phrase of the message)
    ({"robot": {"host": ""}}, "robot.host", "expected a non-empty string, got ''"),
    ({"robot": {"host": "  "}}, "robot.host", "a non-empty string"),
    ({"robot": {"host": None}}, "robot.host", "required for backend ur3"),
    ({"robot": None}, "robot.host", "required for backend ur3"),
    ({"robot": {"host": 10}}, "robot.host", "a non-empty string (quote a number meant as text), got 10"),
    ({"robot": {"host": "192.168.1.300"}}, "robot.host", "an IPv4 address as four numbers 0-255 (a.b.c.d), got '192.168.1.300'"),
    ({"robot": {"host": "192.168.1"}}, "robot.host", "four numbers"),
    ({"robot": {"host": "ur3 controller"}}, "robot.host", "without spaces"),
    ({"robot": {"host": " 127.0.0.1"}}, "robot.host", "without spaces"),
    ({"robot": {"host": "-ur3.local"}}, "robot.host", "a hostname (letters, digits and '-' between dots)"),
    ({"robot": {"host": "ur3..local"}}, "robot.host", "a hostname"),
    ({"robot": {"host": "ur3_cb3"}}, "robot.host", "a hostname"),
    ({"robot": {"host": "http://192.168.1.10"}}, "robot.host", "expected an IPv4 address or a hostname"),
    ({"robot": {"host": "fe80::1"}}, "robot.host", "(not IPv6)"),
    ({"robot": {"port": 30004}}, "robot.port", "unknown key (known: command_timeout_s, connect_timeout_s, host,"),
    ({"robot": "192.168.1.10"}, "robot", "expected a mapping of keys, got a string"),
    ({"robot": {"rtde_frequency_hz": 250}}, "robot.rtde_frequency_hz", "expected one of 125, 500 or null, got 250"),
    ({"robot": {"rtde_frequency_hz": 125.5}}, "robot.rtde_frequency_hz", "an integer"),
    ({"robot": {"connect_timeout_s": 0}}, "robot.connect_timeout_s", "expected a number in (0, 60], got 0"),
    ({"robot": {"connect_timeout_s": "5s"}}, "robot.connect_timeout_s", "a number in (0, 60]"),
    ({"robot": {"command_timeout_s": -1}}, "robot.command_timeout_s", "a number in (0, 30]"),
    ({"robot": {"move_timeout_margin_s": -0.5}}, "robot.move_timeout_margin_s", "a number in [0, 60]"),
    ({"robot": {"stale_state_s": 2}}, "robot.stale_state_s", "a number in (0, 1]"),
    ({"robot": {"stale_state_s": 0.01}}, "robot.stale_state_s", "under two RTDE periods"),
    ({"robot": {"stop_deceleration": 0}}, "robot.stop_deceleration", "a number > 0"),
    ({"robot": {"stop_deceleration": 0.3}}, "robot.stop_deceleration", "below motion.acceleration (0.5 m/s^2)"),
    ({"robot": {"stop_deceleration": 2.0}}, "robot.stop_deceleration", "above safety.max_tcp_acceleration (1.5 m/s^2)"),
    ({"robot": {"stop_deceleration": 1.2}, "safety": {"max_tcp_acceleration": 1.0}}, "robot.stop_deceleration", "above safety"),
    ({"robot": {"tcp_offset_m": [0, 0, 161]}}, "robot.tcp_offset_m", "a list of 3 numbers in [-0.3, 0.3], got [0, 0, 161]"),
    ({"robot": {"tcp_offset_m": [0, 0.12]}}, "robot.tcp_offset_m", "a list of 3 numbers"),
    ({"robot": {"tcp_offset_m": [0, 0, 0]}}, "robot.tcp_offset_m", "cannot be at the flange"),
    ({"camera": {"driver": "kinect"}}, "camera.driver", "expected one of realsense, recorded, got 'kinect'"),
    ({"camera": {"serial": 617205001234}}, "camera.serial", "(quote a number meant as text) or null, got 617205001234"),
    ({"camera": {"width": 8}}, "camera.width", "an integer in [16, 4096], got 8"),
    ({"camera": {"height": 480.5}}, "camera.height", "an integer"),
    ({"camera": {"fps": 0}}, "camera.fps", "an integer in [1, 300]"),
    ({"camera": {"fps": True}}, "camera.fps", "an integer"),
    ({"camera": {"frame_timeout_s": 0}}, "camera.frame_timeout_s", "a number in (0, 30]"),
    ({"camera": {"frame_timeout_s": 0.05}}, "camera.frame_timeout_s", "under two frame periods at 30 fps (0.0666667 s)"),
    ({"camera": {"driver": "recorded"}}, "camera.recording", "required for driver recorded"),
    ({"camera": {"recording": "run.frames"}}, "camera.recording", "only for driver recorded (this camera's driver is realsense)"),
    ({"camera": {"driver": "recorded", "recording": 3}}, "camera.recording", "a non-empty string"),
    ({"camera": {"exposure": 3}}, "camera.exposure", "unknown key"),
    ({"calibration_file": None}, "calibration_file", "required for backend ur3 (the hand-eye calibration"),
    ({"calibration_file": ""}, "calibration_file", "a non-empty string"),
    ({"calibration_file": ["a.yaml"]}, "calibration_file", "a non-empty string"),
    ({"mount": {"nominal_xyz_m": [0.06, 0, 0.3]}}, "mount.nominal_xyz_m", "a list of 3 numbers in [-0.25, 0.25]"),
    ({"mount": {"nominal_rpy_deg": [0, 0, 270]}}, "mount.nominal_rpy_deg", "in [-180, 180]"),
    ({"mount": {"tolerance_m": 0}}, "mount.tolerance_m", "a number in (0, 0.1]"),
    ({"mount": {"tolerance_deg": 90}}, "mount.tolerance_deg", "a number in (0, 45]"),
    ({"mount": {"nominal_T_tool0_camera_xyz_m": [0.06, 0, 0]}}, "mount.nominal_T_tool0_camera_xyz_m", "unknown key"),
    ({"workspace": {"nominal_grid_origin_m": [0.226, -0.144]}}, "workspace.nominal_grid_origin_m", "a list of 3 numbers"),
    ({"workspace": {"nominal_grid_origin_m": [226, -144, 0]}}, "workspace.nominal_grid_origin_m", "in [-1, 1]"),
    ({"workspace": {"tolerance_m": 0.5}}, "workspace.tolerance_m", "a number in (0, 0.1]"),
    ({"workspace": {"cell_size_m": 0}}, "workspace.cell_size_m", "a number in (0, 0.05]"),
    ({"workspace": {"grid_size": 1}}, "workspace.grid_size", "an integer in [2, 1024]"),
    ({"workspace": {"grid_size": 64.5}}, "workspace.grid_size", "an integer"),
    ({"scene": {"object_height_m": 0}}, "scene.object_height_m", "a number in (0, 0.1]"),
    ({"scene": {"wall_height_m": 0.3}}, "scene.wall_height_m", "a number in (0, 0.2]"),
    ({"scene": {"wall_height_m": 0.07}}, "scene.wall_height_m", "0.07 m walls are not below the travelling pad "
                                                                "(scene.object_height_m + motion.travel_height_m = 0.065 m)"),
    ({"scene": {"wall_height_m": 0.06}, "motion": {"travel_height_m": 0.04}}, "scene.wall_height_m", "not below"),
    ({"sim": {"realtime": True}}, "sim", "only for backend sim (this configuration's backend is ur3)"),
    ({"sim": None}, "sim", "only for backend sim"),
    ({"motion": {"slide_speed": "fast"}}, "motion.slide_speed", "expected a number > 0, got 'fast'"),  # shared sections
    ({"motion": {"travel_speed": 0.3}}, "motion.travel_speed", "above safety.max_tcp_speed"),
]


@pytest.mark.parametrize("changes, key, phrase", UR3_BAD, ids=[f"{i}-{b[1]}" for i, b in enumerate(UR3_BAD)])
def test_bad_ur3_input_is_one_line_naming_file_and_key(tmp_path, changes, key, phrase):
    path = _ur3(tmp_path, changes)
    message = _error(path)
    assert message.startswith(f"{path}: {key}: ") and phrase in message, message


@pytest.mark.parametrize("key", BACKEND_KEYS["ur3"])
def test_a_sim_file_refuses_the_workcells_keys(tmp_path, key):
    value = "c.yaml" if key == "calibration_file" else {}
    path = _write(tmp_path, yaml.safe_dump({"backend": "sim", key: value}))
    assert _error(path) == f"{path}: {key}: only for backend ur3 (this configuration's backend is sim)"
    no_backend = _write(tmp_path, yaml.safe_dump({key: value}), "default-backend.yaml")  # sim by default
    assert "only for backend ur3" in _error(no_backend)


def test_the_ur3_message_format(tmp_path):
    path = _ur3(tmp_path, {"robot": {"host": "192.168.1.256"}})
    assert _error(path) == (f"{path}: robot.host: expected an IPv4 address as four numbers 0-255 (a.b.c.d), "
                            f"got '192.168.1.256'")


# ---------------------------------------------------------------------------------------------
# The workcell calibration, checked against the config

def _calibration(mount_xyz=(0.06, 0.0, 0.0), mount_rpy_deg=(0.0, 0.0, 0.0), grid_origin=(0.226, -0.144, 0.0),
                 cell_size=0.0045, grid_size=64, width=640, height=480) -> Calibration:
    T_base_grid = np.eye(4)
    T_base_grid[:3, 3] = grid_origin
    T_base_board = T_base_grid.copy()
    T_base_board[:3, :3] = np.diag([1.0, -1.0, -1.0])  # face up: the board's z into the table
    residuals = {"reprojection_px": {"median": 0.2, "rms": 0.25, "max": 0.9},
                 "per_view": [{"view": k, "corners": 40, "rms_px": 0.25, "max_px": 0.8} for k in range(8)]}
    return Calibration(
        T_tool0_camera=pose_from_xyz_rpy(mount_xyz, np.radians(mount_rpy_deg)),
        camera=CameraModel(width, height, 0.8 * width, 0.8 * width, width / 2, height / 2),
        intrinsics_source="camera", workspace=Workspace(T_base_grid, cell_size, grid_size), T_base_board=T_base_board,
        table_normal=None, table_height_m=None, residuals=residuals,
        created=dt.datetime(2025, 1, 1, 12, tzinfo=dt.timezone.utc), source={"kind": "workcell", "images": "test"})


def _workcell(tmp_path, changes: dict | None = None, **calibration) -> RuntimeConfig:
    """A ur3 config in ``tmp_path`` whose calibration file (written there, next to it) is ``_calibration(**calibration)``."""
    name = f"handeye-{len(list(tmp_path.iterdir()))}.yaml"
    write_calibration(str(tmp_path / name), _calibration(**calibration))
    return load_config(_ur3(tmp_path, _merged({"calibration_file": name}, changes or {}), f"config-{name}"))


def _cal_error(config: RuntimeConfig) -> str:
    with pytest.raises(CalibrationError) as exc:
        load_workcell_calibration(config)
    message = str(exc.value)
    assert "\n" not in message and message.startswith(f"{config.calibration_file}: "), message
    return message


def test_a_consistent_calibration_loads(tmp_path):
    config = _workcell(tmp_path)
    cal = load_workcell_calibration(config)
    assert cal.path == config.calibration_file and cal.workspace.grid_size == 64
    within = _workcell(tmp_path, mount_xyz=(0.072, 0.005, -0.004), mount_rpy_deg=(1.0, -2.0, 3.0),
                       grid_origin=(0.236, -0.150, 0.003))  # a real mount and board placement: off by millimetres
    assert np.allclose(load_workcell_calibration(within).T_tool0_camera[:3, 3], (0.072, 0.005, -0.004))


def test_a_calibration_off_the_mount_is_refused(tmp_path):
    config = _workcell(tmp_path, mount_xyz=(0.09, 0.0, 0.0))
    message = _cal_error(config)
    assert message == (f"{config.calibration_file}: camera.T_tool0_camera: the camera is at [0.0900, 0.0000, 0.0000] m "
                       f"in tool0, 30.0 mm from {config.source}'s mount.nominal_xyz_m [0.0600, 0.0000, 0.0000] "
                       f"(tolerance 20.0 mm)")
    turned = _workcell(tmp_path, mount_rpy_deg=(0.0, 0.0, 8.0))
    assert "the camera is turned 8.0 degrees from" in _cal_error(turned) and "(tolerance 5 degrees)" in _cal_error(turned)
    loose = _workcell(tmp_path, {"mount": {"tolerance_deg": 10.0}}, mount_rpy_deg=(0.0, 0.0, 8.0))
    load_workcell_calibration(loose)
    moved = _workcell(tmp_path, {"mount": {"nominal_xyz_m": [0.0, 0.06, 0.0], "nominal_rpy_deg": [0, 0, 90]}},
                      mount_xyz=(0.0, 0.06, 0.0), mount_rpy_deg=(0.0, 0.0, 90.0))
    load_workcell_calibration(moved)  # the nominal mount is the config's, not a constant


def test_a_calibration_with_the_grid_elsewhere_is_refused(tmp_path):
    config = _workcell(tmp_path, grid_origin=(0.256, -0.144, 0.0))
    message = _cal_error(config)
    assert message == (f"{config.calibration_file}: workspace.T_base_grid: the grid's origin is at [0.2560, -0.1440, 0.0000] m, "
                       f"30.0 mm from {config.source}'s workspace.nominal_grid_origin_m [0.2260, -0.1440, 0.0000] "
                       f"(tolerance 20.0 mm)")
    assert "workspace.grid_size: 48 cells, but" in _cal_error(_workcell(tmp_path, grid_size=48))
    assert "workspace.cell_size_m: 0.005 m, but" in _cal_error(_workcell(tmp_path, cell_size=0.005))


def test_a_calibration_for_another_camera_mode_is_refused(tmp_path):
    config = _workcell(tmp_path, width=1280, height=720)
    assert "camera.intrinsics: for 1280 x 720 px, but" in _cal_error(config)
    assert "camera streams 640 x 480 px" in _cal_error(config)


def test_a_missing_or_invalid_calibration_is_refused(tmp_path):
    config = load_config(_ur3(tmp_path, {"calibration_file": "nowhere.yaml"}))
    assert "no such calibration file" in _cal_error(config)
    (tmp_path / "broken.yaml").write_text("format: other\n")
    broken = load_config(_ur3(tmp_path, {"calibration_file": "broken.yaml"}, "b.yaml"))
    with pytest.raises(CalibrationError) as exc:
        load_workcell_calibration(broken)
    lines = str(exc.value).splitlines()  # every mistake at once, one line each
    assert lines[0] == f"{broken.calibration_file}: format: expected one of npmo-handeye/1, got 'other'"
    assert [line.split(": ")[1] for line in lines[1:]] == ["created", "source", "camera", "workspace", "residuals"]
    with pytest.raises(ConfigError, match=r"^<defaults>: calibration_file: backend sim has no workcell calibration$"):
        load_workcell_calibration(RuntimeConfig())


def test_check_calibration_fits_names_the_file_it_was_given(tmp_path):
    config = load_config(_ur3(tmp_path))
    check_calibration_fits(_calibration(), config)
    with pytest.raises(CalibrationError, match=r"^<calibration>: camera.T_tool0_camera: "):
        check_calibration_fits(_calibration(mount_xyz=(0.0, 0.0, 0.0)), config)


# ---------------------------------------------------------------------------------------------
# Every error at once, --set, the JSON schema, perception's settings

def test_every_mistake_of_a_file_is_reported_at_once(tmp_path):
    path = _write(tmp_path, "planner:\n  k: 0\nmotion:\n  slide_speed: fast\ncycle:\n  max_cycles: 2.5\n  maxcycles: 3\n")
    with pytest.raises(ConfigError) as exc:
        load_config(path)
    assert str(exc.value).splitlines() == [
        f"{path}: planner.k: expected an integer >= 1, got 0",
        f"{path}: motion.slide_speed: expected a number > 0, got 'fast'",
        f"{path}: cycle.max_cycles: expected an integer >= 1, got 2.5",
        f"{path}: cycle.maxcycles: unknown key (known: max_consecutive_mismatches, max_corrections, max_cycles, max_recoveries, plan_ahead)",
    ]
    assert exc.value.lines == str(exc.value).splitlines()


def test_every_safety_disagreement_is_reported_at_once(tmp_path):
    path = _write(tmp_path, "motion:\n  travel_speed: 0.3\n  acceleration: 2.0\n  home_position_m: [0.31, 0.0, 0.5]\n")
    lines = str(pytest.raises(ConfigError, load_config, path).value).splitlines()
    assert [line.split(": ")[1] for line in lines] == ["motion.travel_speed", "motion.acceleration", "motion.home_position_m"]


def test_set_overrides_any_key_through_the_schema(tmp_path):
    from npmo.runtime.config import apply_overrides

    config = apply_overrides(RuntimeConfig(), ["planner.name=greedy-k", "planner.k=3", "motion.home_position_m=[0.3, 0, 0.2]",
                                               "sim.realtime=true", "planner.budget_seconds=null"])
    assert config.planner == PlannerSettings(name="greedy-k", k=3, budget_seconds=None) and config.sim.realtime
    assert config.motion.home_position_m == (0.3, 0.0, 0.2) and config.source == "<defaults>"
    with pytest.raises(ConfigError) as exc:
        apply_overrides(RuntimeConfig(), ["planner.nam=mcts", "motion.slide_speed=fast", "planner"])
    assert str(exc.value).splitlines() == [
        "--set: planner: expected dotted.key=value (e.g. motion.slide_speed=0.04)"]
    with pytest.raises(ConfigError, match=r"^--set: motion\.travel_speed: 0.3 m/s is above safety.max_tcp_speed"):
        apply_overrides(RuntimeConfig(), ["motion.travel_speed=0.3"])
    with pytest.raises(ConfigError) as exc:
        apply_overrides(RuntimeConfig(), ["planner.nam=mcts", "motion.slide_speed=fast"])
    assert len(str(exc.value).splitlines()) == 2 and "--set: planner.nam: unknown key" in str(exc.value)


def _sim_args(*argv):
    from npmo.runtime.cli import build_parser

    return build_parser().parse_args(["sim", "--objects", "3", *argv])


def test_sim_flags_and_set_are_validated_updates(tmp_path):
    from npmo.runtime.commands.sim import load_runtime_config

    config = load_runtime_config(_sim_args("--set", "motion.slide_speed=0.04", "--set", "cycle.max_cycles=7",
                                           "--planner", "greedy", "--budget-seconds", "2", "--realtime"))
    assert (config.motion.slide_speed, config.cycle.max_cycles) == (0.04, 7)
    assert (config.planner.name, config.planner.budget_seconds, config.sim.realtime) == ("greedy", 2.0, True)
    assert config.source == str(DEFAULT_CONFIG_PATH)


@pytest.mark.parametrize("setting, phrase", [
    ("motion.slide_sped=0.04", "--set: motion.slide_sped: unknown key"),
    ("motion.slide_speed=fast", "--set: motion.slide_speed: expected a number > 0, got 'fast'"),
    ("slide_speed", "--set: slide_speed: expected dotted.key=value"),
])
def test_a_bad_set_is_one_line_and_exit_2(capsys, setting, phrase):
    from npmo.runtime.cli import main

    assert main(["sim", "--objects", "3", "--set", setting]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and phrase in err and "Traceback" not in err, err


def test_a_bad_budget_setting_names_the_key(capsys):
    from npmo.runtime.cli import main

    assert main(["sim", "--objects", "3", "--set", "planner.budget_seconds=-1"]) == 2
    err = capsys.readouterr().err.strip()
    assert err == "npmo sim: error: --set: planner.budget_seconds: expected a number > 0 or null, got -1"


def test_config_schema_command_writes_a_json_schema_the_shipped_files_satisfy(tmp_path, capsys):
    import json

    import jsonschema

    from npmo.runtime.cli import main

    out = tmp_path / "runtime.schema.json"
    assert main(["config", "schema", "-o", str(out)]) == 0
    schema = json.loads(out.read_text())
    jsonschema.Draft202012Validator.check_schema(schema)
    for path in (DEFAULT_CONFIG_PATH, UR3_CONFIG_PATH):
        jsonschema.validate(yaml.safe_load(path.read_text()), schema)
    with pytest.raises(jsonschema.ValidationError):
        jsonschema.validate({"motion": {"slide_speed": -1}}, schema)
    assert schema["$defs"]["MotionSettings"]["properties"]["slide_speed"]["exclusiveMinimum"] == 0
    capsys.readouterr()
    before = out.read_bytes()
    assert main(["config", "schema", "-o", str(out)]) == 2
    assert "exists" in capsys.readouterr().err and out.read_bytes() == before


def test_perception_and_matching_settings_from_yaml(tmp_path):
    from npmo.perception.pipeline import PerceptionConfig
    from npmo.runtime.config import perception_config

    derived = PerceptionConfig.for_object_height(0.02, 0.05)
    assert perception_config(RuntimeConfig(), 0.02, 0.05) == derived
    path = _write(tmp_path, "perception:\n  pipeline:\n    top_fraction: 0.6\n    free_margin_m: 0.004\n"
                            "  matching:\n    joint_beam: 32\n    prior_weight: 0.1\n")
    config = load_config(path)
    got = perception_config(config, 0.02, 0.05)
    assert (got.top_fraction, got.free_margin_m, got.match.joint_beam, got.match.prior_weight) == (0.6, 0.004, 32, 0.1)
    assert got.height == derived.height and got.plane == derived.plane and got.match.subsets_tried == derived.match.subsets_tried
    assert load_config(_write(tmp_path, yaml.safe_dump(config.to_dict()), "again.yaml")) == config
    message = _error(_write(tmp_path, "perception:\n  matching:\n    joint_bem: 32\n", "bad.yaml"))
    assert "perception.matching.joint_bem: unknown key" in message
    assert "in (0, 1]" in _error(_write(tmp_path, "perception:\n  pipeline:\n    top_fraction: 2\n", "bad2.yaml"))


def test_perception_overrides_name_real_fields_and_the_documented_values_are_perceptions():
    """Each key is a field of perception's dataclasses, and configs/sim.yaml's comment shows its value."""
    from npmo.perception.pipeline import PerceptionConfig
    from npmo.runtime.config import MatchingOverrides, PipelineOverrides

    derived = PerceptionConfig.for_object_height(0.015, 0.05)
    text = DEFAULT_CONFIG_PATH.read_text()
    for model, values in ((PipelineOverrides, derived), (MatchingOverrides, derived.match)):
        for key in model.model_fields:
            assert re.search(rf"^\s+{key}: null\s+# perception's value: {re.escape(repr(getattr(values, key)))};", text, re.M), key


def test_defaults_are_the_named_constants():
    from npmo.calibration.tool import CAMERA_OFFSET_XYZ_M
    from npmo.policies.planners import DEFAULT_GREEDY_K

    assert RuntimeConfig().planner.k == DEFAULT_GREEDY_K
    assert parse_config(UR3_MINIMAL).mount.nominal_xyz_m == CAMERA_OFFSET_XYZ_M


def test_a_calibration_file_reports_every_mistake_and_refuses_a_duplicate_key(tmp_path):
    from npmo.calibration.calibration_file import load_calibration

    path = str(tmp_path / "cal.yaml")
    write_calibration(path, _calibration())
    data = yaml.safe_load(open(path))
    data["camera"]["intrinsics"]["width"] = 8
    data["residuals"]["per_view"][2]["rms_px"] = "low"
    data["workspace"]["grid_size"] = 64.5
    bad = tmp_path / "bad.yaml"
    bad.write_text(yaml.safe_dump(data))
    with pytest.raises(CalibrationError) as exc:
        load_calibration(str(bad))
    assert str(exc.value).splitlines() == [
        f"{bad}: camera.intrinsics.width: expected an integer in [16, 20000], got 8",
        f"{bad}: workspace.grid_size: expected an integer in [2, 1024], got 64.5",
        f"{bad}: residuals.per_view[2].rms_px: expected a number >= 0, got 'low'"]
    text = Path(path).read_text()
    twice = tmp_path / "twice.yaml"
    twice.write_text(text.replace("  grid_size: 64\n", "  grid_size: 64\n  grid_size: 48\n"))
    line = text[: text.index("  grid_size: 64\n")].count("\n") + 2
    with pytest.raises(CalibrationError, match=rf"^{re.escape(str(twice))}: line {line}: duplicate key 'grid_size'$"):
        load_calibration(str(twice))
    exponent = tmp_path / "exponent.yaml"
    exponent.write_text(text.replace("cell_size_m: 0.0045", "cell_size_m: 45e-4"))
    assert load_calibration(str(exponent)).workspace.cell_size == 0.0045


def test_a_duplicate_key_in_a_runtime_config_names_it_and_its_line(tmp_path):
    path = _write(tmp_path, "planner:\n  name: mcts\nmotion:\n  slide_speed: 0.05\n\n  slide_speed: 0.04\n")
    assert _error(path) == f"{path}: line 6: duplicate key 'slide_speed'"


def test_a_node_budget_without_seconds_plans_without_a_clock():
    """budget_nodes with budget_seconds null: decisions limited by simulations alone (the same seed
    plans the same whatever the machine's load); either alone keeps the other the planner's own."""
    from npmo.policies.planners import Budget
    from npmo.runtime.assembly import planner_budget

    assert planner_budget(PlannerSettings(budget_seconds=None, budget_nodes=300)) == Budget(seconds=math.inf, nodes=300)
    assert planner_budget(PlannerSettings(budget_seconds=1.0, budget_nodes=300)) == Budget(seconds=1.0, nodes=300)
    assert planner_budget(PlannerSettings(budget_seconds=None)) == Budget()
    with pytest.raises(ValidationError):
        PlannerSettings(budget_nodes=0)
