"""The runtime's configuration (YAML), validated into frozen dataclasses at load time.

Two backends share the planner, perception, motion, safety and cycle sections: ``sim`` (MuJoCo, its
own ``sim`` section; ``configs/sim.yaml`` shows every key with its default and unit) and ``ur3``
(the real workcell: ``robot``, ``camera``, ``calibration_file``, ``mount``, ``workspace`` and
``scene``; ``configs/ur3_sr300.yaml``). A backend's own sections are refused for the other one
(a ``sim`` section in a real-workcell file means a copied sim file, not a setting the arm obeys).
Every key is optional except ``robot.host`` and ``calibration_file`` for ``ur3``; what is left out
takes the default below. Relative paths are relative to the config file's directory and are
stored absolute. The calibration file itself is read by
:func:`npmo.runtime.workcell_config.load_workcell_calibration`, not here: loading a configuration
touches no other file and no network. An unknown key, a wrong type, an
out-of-range value or a setting the safety limits forbid is a :class:`ConfigError` whose message
is one line naming the file and the key::

    configs/x.yaml: motion.slide_speed: expected a number > 0, got 'fast'

Types are strict: a bool key takes only ``true``/``false``, an int key no bool and no fraction, a
float key any finite number, a position exactly three numbers. The loader reads ``1e-3`` as a
number (plain PyYAML would read it as a string) and refuses a key given twice in one mapping.
"""

from __future__ import annotations

import collections.abc
import ipaddress
import math
import os
import re
import types
import typing
from dataclasses import dataclass, field, fields, is_dataclass, replace
from pathlib import Path

import numpy as np
import yaml

from ..calibration.tool import ToolSpec
from ..calibration.workspace import DEFAULT_CELL_SIZE_M, DEFAULT_CENTRE_X_M, DEFAULT_GRID_SIZE
from ..drivers.limits import SafetyLimits

# The repository's configs/sim.yaml. Resolved from this file, so it holds for the editable
# install pyproject.toml makes (``pip install -e .``); a non-editable install does not ship configs/.
DEFAULT_CONFIG_PATH = Path(__file__).resolve().parents[1] / "configs" / "sim.yaml"

BACKENDS = ("sim", "ur3")
# The top-level keys only one backend takes; the other keys are shared.
BACKEND_KEYS: dict[str, tuple[str, ...]] = {
    "sim": ("sim",),
    "ur3": ("robot", "camera", "calibration_file", "mount", "workspace", "scene"),
}
# Keys without a default, by backend: what they are (for the error when left out).
_REQUIRED: dict[str, dict[str, str]] = {
    "ur3": {"robot.host": "the UR controller's IPv4 address or hostname",
            "calibration_file": "the hand-eye calibration (npmo calibrate handeye writes it)"},
}
# Keys holding a file or directory path: resolved against the config file's directory.
_PATH_KEYS = ("calibration_file", "camera.recording")
# RTDE runs at 125 Hz on a CB3 and 500 Hz on an e-Series; unknown (null): assume the slower.
_SLOWEST_RTDE_HZ = 125


class ConfigError(ValueError):
    """A bad runtime configuration; the message is one line: ``{file}: {dotted.key}: {what is wrong}``."""


@dataclass(frozen=True)
class PlannerSettings:
    name: str = "mcts"  # a key of npmo.policies.planners.PLANNERS
    budget_seconds: float | None = 1.0  # per decision; None (YAML null): the planner's own default
    seed: int = 0
    k: int = 10  # greedy-k's randomized runs per plan


@dataclass(frozen=True)
class PerceptionSettings:
    max_attempts: int = 3  # consecutive perception failures (blocking diagnostics) before FAULT
    # An object estimate below this counts as a failed perception. Perception's confidence is low
    # also for a perfect fit whose next-best pose is close (thin bars), so keep this small.
    min_confidence: float = 0.05


@dataclass(frozen=True)
class MotionSettings:
    home_position_m: tuple[float, float, float] = (0.31, 0.0, 0.30)  # pad position for looking (camera sees the grid)
    home_yaw_rad: float = 0.0
    travel_height_m: float = 0.05  # pad this far above object tops while travelling
    press_depth_m: float = 0.001  # pad this far into the object's top while sliding
    travel_speed: float = 0.15  # m/s
    descend_speed: float = 0.03  # m/s
    slide_speed: float = 0.05  # m/s
    lift_speed: float = 0.05  # m/s
    acceleration: float = 0.5  # m/s^2
    slide_blend_m: float = 0.001  # blend between slide waypoints
    waypoint_spacing_cells: int = 4  # the slide keeps every k-th grid pose of the path (and every corner/rotation change)
    relook_offset_m: float = 0.05  # a failed look is retried from home moved this far (toward what it missed, else 8 directions in turn)


@dataclass(frozen=True)
class CycleSettings:
    max_cycles: int = 100
    max_consecutive_mismatches: int = 5  # VERIFY mismatches in a row before FAULT
    max_recoveries: int = 3  # RECOVER attempts in a session before FAULT


@dataclass(frozen=True)
class SimSettings:
    realtime: bool = False  # pace the simulation to the wall clock
    depth_noise: bool = True
    camera_seed: int = 0


def _pad_in_tool0() -> tuple[float, float, float]:
    """The simulated tool's pad face in tool0 (``ToolSpec().T_tool0_pad()``): the real tool's default."""
    x, y, z = ToolSpec().T_tool0_pad()[:3, 3]
    return (float(x), float(y), float(z))


def _default_grid_origin() -> tuple[float, float, float]:
    """The origin of calibration.workspace's default grid (0.288 m square centred 0.37 m ahead)."""
    half = DEFAULT_GRID_SIZE * DEFAULT_CELL_SIZE_M / 2
    return (round(DEFAULT_CENTRE_X_M - half, 9), round(-half, 9), 0.0)


@dataclass(frozen=True)
class RobotSettings:
    """The UR3 over ur-rtde (backend ur3)."""

    host: str  # required: the controller's IPv4 address or hostname
    rtde_frequency_hz: int | None = None  # 125 (CB3) or 500 (e-Series); None: the controller's own rate
    connect_timeout_s: float = 5.0  # building the RTDE receive/control and dashboard connections
    command_timeout_s: float = 2.0  # any single call to the controller (the watchdog)
    move_timeout_margin_s: float = 5.0  # a path move may take its planned duration plus this
    stale_state_s: float = 0.1  # a state whose controller timestamp has not advanced for this long is a fault
    # stopL's deceleration: at least motion.acceleration (a stop never takes longer than the planned
    # ramp-down) and at most safety.max_tcp_acceleration (no commanded motion exceeds the limits).
    stop_deceleration: float = 1.0
    tcp_offset_m: tuple[float, float, float] = field(default_factory=_pad_in_tool0)  # the pad tip in tool0: the controller's TCP


@dataclass(frozen=True)
class CameraSettings:
    """The wrist depth camera (backend ur3)."""

    driver: str = "realsense"  # realsense | recorded (frames in the project's depth-frame format)
    serial: str | None = None  # realsense: the camera's serial; None: the only camera attached
    width: int = 640
    height: int = 480
    fps: int = 30
    frame_timeout_s: float = 1.0  # waiting for one frame
    recording: str | None = None  # recorded: the frames directory (required then, refused otherwise)


@dataclass(frozen=True)
class MountSettings:
    """The camera mount's drawing values (``T_tool0_camera``, optical frame): the calibration must agree."""

    nominal_xyz_m: tuple[float, float, float] = (0.06, 0.0, 0.0)
    nominal_rpy_deg: tuple[float, float, float] = (0.0, 0.0, 0.0)  # fixed-axis roll, pitch, yaw (calibration.transforms)
    tolerance_m: float = 0.02
    tolerance_deg: float = 5.0


@dataclass(frozen=True)
class WorkspaceSettings:
    """Where the grid should lie and what grid it is: the calibration's T_base_grid must agree."""

    nominal_grid_origin_m: tuple[float, float, float] = field(default_factory=_default_grid_origin)
    tolerance_m: float = 0.02
    cell_size_m: float = DEFAULT_CELL_SIZE_M  # the scenarios' grid: the calibration's must be the same
    grid_size: int = DEFAULT_GRID_SIZE


@dataclass(frozen=True)
class SceneSettings:
    """The real objects and walls (the simulation's are sim_backend.scene.SceneConfig's)."""

    object_height_m: float = 0.015
    wall_height_m: float = 0.05


@dataclass(frozen=True)
class RuntimeConfig:
    backend: str = "sim"
    planner: PlannerSettings = PlannerSettings()
    perception: PerceptionSettings = PerceptionSettings()
    motion: MotionSettings = MotionSettings()
    safety: SafetyLimits = SafetyLimits()
    cycle: CycleSettings = CycleSettings()
    # Backend sim only (None for ur3).
    sim: SimSettings | None = SimSettings()
    # Backend ur3 only (None for sim); parse_config fills them for ur3.
    robot: RobotSettings | None = None
    camera: CameraSettings | None = None
    calibration_file: str | None = None  # absolute
    mount: MountSettings | None = None
    workspace: WorkspaceSettings | None = None
    scene: SceneSettings | None = None
    # The file it came from; not a YAML key, and not part of equality (two files that say the same are equal).
    source: str = field(default="<defaults>", compare=False)

    def to_dict(self) -> dict:
        """Every setting of the backend as plain YAML-able values (lists for tuples), without
        ``source`` and the other backend's sections: ``parse_config(config.to_dict()) == config``."""
        return {f.name: _plain(getattr(self, f.name)) for f in fields(self)
                if f.name != "source" and getattr(self, f.name) is not None}


@dataclass(frozen=True)
class _Range:
    gt: float | None = None
    ge: float | None = None
    le: float | None = None

    def holds(self, v: float) -> bool:
        return ((self.gt is None or v > self.gt) and (self.ge is None or v >= self.ge)
                and (self.le is None or v <= self.le))

    def __str__(self) -> str:  # " > 0", " >= 1", " in (0, 0.01]", or "" without bounds
        lo = "(" if self.gt is not None else "[" if self.ge is not None else None
        low = self.gt if self.gt is not None else self.ge
        if lo and self.le is not None:
            return f" in {lo}{low:g}, {self.le:g}]"
        if lo:
            return f" {'>' if lo == '(' else '>='} {low:g}"
        return f" <= {self.le:g}" if self.le is not None else ""


# Allowed ranges by dotted key; a key not listed takes any finite value of its type.
_RANGES: dict[str, _Range] = {
    "planner.budget_seconds": _Range(gt=0),
    "planner.seed": _Range(ge=0),
    "planner.k": _Range(ge=1),
    "perception.max_attempts": _Range(ge=1),
    "perception.min_confidence": _Range(ge=0, le=1),
    "motion.home_yaw_rad": _Range(ge=-2 * math.pi, le=2 * math.pi),  # catches degrees given for radians
    "motion.travel_height_m": _Range(gt=0),
    "motion.press_depth_m": _Range(gt=0, le=0.01),
    "motion.travel_speed": _Range(gt=0),
    "motion.descend_speed": _Range(gt=0),
    "motion.slide_speed": _Range(gt=0),
    "motion.lift_speed": _Range(gt=0),
    "motion.acceleration": _Range(gt=0),
    "motion.slide_blend_m": _Range(ge=0),
    "motion.waypoint_spacing_cells": _Range(ge=1),
    "motion.relook_offset_m": _Range(ge=0, le=0.1),
    "safety.max_tcp_speed": _Range(gt=0),
    "safety.max_tcp_acceleration": _Range(gt=0),
    "safety.max_blend": _Range(ge=0),
    "safety.max_contact_force": _Range(gt=0),
    "safety.max_joint_torque_fraction": _Range(gt=0, le=1),
    "safety.max_step_m": _Range(gt=0),
    "cycle.max_cycles": _Range(ge=1),
    "cycle.max_consecutive_mismatches": _Range(ge=1),
    "cycle.max_recoveries": _Range(ge=0),
    "sim.camera_seed": _Range(ge=0),
    "robot.connect_timeout_s": _Range(gt=0, le=60),
    "robot.command_timeout_s": _Range(gt=0, le=30),
    "robot.move_timeout_margin_s": _Range(ge=0, le=60),
    "robot.stale_state_s": _Range(gt=0, le=1),  # at 0.25 m/s the arm moves 25 cm in a second: no longer live
    "robot.stop_deceleration": _Range(gt=0),
    "robot.tcp_offset_m": _Range(ge=-0.3, le=0.3),  # per coordinate: a UR3 tool, not a typo in mm
    "camera.width": _Range(ge=16, le=4096),
    "camera.height": _Range(ge=16, le=4096),
    "camera.fps": _Range(ge=1, le=300),
    "camera.frame_timeout_s": _Range(gt=0, le=30),
    "mount.nominal_xyz_m": _Range(ge=-0.25, le=0.25),  # the calibration file's MAX_MOUNT_OFFSET_M
    "mount.nominal_rpy_deg": _Range(ge=-180, le=180),
    "mount.tolerance_m": _Range(gt=0, le=0.1),
    "mount.tolerance_deg": _Range(gt=0, le=45),
    "workspace.nominal_grid_origin_m": _Range(ge=-1, le=1),
    "workspace.tolerance_m": _Range(gt=0, le=0.1),
    "workspace.cell_size_m": _Range(gt=0, le=0.05),
    "workspace.grid_size": _Range(ge=2, le=1024),
    "scene.object_height_m": _Range(gt=0, le=0.1),
    "scene.wall_height_m": _Range(gt=0, le=0.2),
}

# Keys taking one of a few values (after their type is checked).
_CHOICES: dict[str, tuple] = {
    "robot.rtde_frequency_hz": (125, 500),
    "camera.driver": ("realsense", "recorded"),
}

_MOTION_SPEEDS = ("travel_speed", "descend_speed", "slide_speed", "lift_speed")


def load_config(path: str | os.PathLike) -> RuntimeConfig:
    """Read and validate a runtime configuration file; an empty file gives the defaults."""
    source = str(path)
    try:
        text = Path(path).read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ConfigError(f"{source}: no such file") from None
    except UnicodeDecodeError:
        raise ConfigError(f"{source}: not UTF-8 text") from None
    except OSError as exc:
        raise ConfigError(f"{source}: cannot read: {exc.strerror or exc}") from None
    try:
        data = yaml.load(text, Loader=_Loader)
    except yaml.YAMLError as exc:
        raise ConfigError(f"{source}: {_yaml_problem(exc)}") from None
    return parse_config({} if data is None else data, source)


def parse_config(data, source: str = "<dict>", base_dir: str | os.PathLike | None = None) -> RuntimeConfig:
    """Validate already-parsed YAML (a mapping, as :meth:`RuntimeConfig.to_dict` gives) into a config.

    Relative paths resolve against ``base_dir``, by default the directory of ``source`` (the
    current directory for a ``source`` that names no file's place, like ``<dict>``)."""
    if not isinstance(data, dict):
        raise ConfigError(f"{source}: top level: expected a mapping of sections, got {_kind(data)}")
    keys = [f.name for f in fields(RuntimeConfig) if f.name not in ("backend", "source")]
    _refuse_unknown(data, ["backend", *keys], "", source)

    backend = data.get("backend", RuntimeConfig.backend)
    if not isinstance(backend, str) or backend not in BACKENDS:
        raise ConfigError(f"{source}: backend: unknown backend {backend!r} (known: {', '.join(BACKENDS)})")
    for other, its_keys in BACKEND_KEYS.items():
        for key in its_keys:
            if other != backend and key in data:
                raise ConfigError(f"{source}: {key}: only for backend {other} (this configuration's backend is {backend})")
    _require(data, backend, source)

    foreign = {k for other, ks in BACKEND_KEYS.items() if other != backend for k in ks}
    hints = typing.get_type_hints(RuntimeConfig)
    parsed = {name: _parse_top(hints[name], data.get(name), name, source) for name in keys if name not in foreign}
    parsed.update({name: None for name in foreign})
    config = RuntimeConfig(backend=backend, source=source, **parsed)
    config = _resolve_paths(config, Path(source).parent if base_dir is None else Path(base_dir))
    _cross_check(config, source)
    return config


def _require(data: dict, backend: str, source: str) -> None:
    for key, what in _REQUIRED.get(backend, {}).items():
        section, _, name = key.rpartition(".")
        holder = data.get(section) if section else data
        if not isinstance(holder, dict) or holder.get(name) is None:
            if section and holder is not None and not isinstance(holder, dict):
                return  # _parse_section names the section that is not a mapping
            raise ConfigError(f"{source}: {key}: required for backend {backend} ({what})")


def _parse_top(hint, value, name: str, source: str):
    """A section (a dataclass, filled with its defaults) or a top-level value such as ``calibration_file``."""
    cls = _non_optional(hint)
    if is_dataclass(cls):
        return _parse_section(cls, value, name, source)
    return _parse_value(hint, value, name, source)


def _non_optional(hint):
    args = typing.get_args(hint)
    if typing.get_origin(hint) in (typing.Union, types.UnionType) and type(None) in args:
        (hint,) = [a for a in args if a is not type(None)]
    return hint


def _parse_section(cls: type, data, section: str, source: str):
    if data is None:  # left out, or written as an empty `section:`
        data = {}
    if not isinstance(data, dict):
        raise ConfigError(f"{source}: {section}: expected a mapping of keys, got {_kind(data)}")
    hints = typing.get_type_hints(cls)
    _refuse_unknown(data, list(hints), f"{section}.", source)
    values = {key: _parse_value(hints[key], value, f"{section}.{key}", source) for key, value in data.items()}
    try:
        return cls(**values)
    except ValueError as exc:  # the class's own checks (SafetyLimits: workspace_min below workspace_max)
        raise ConfigError(f"{source}: {section}: {exc}") from None


def _parse_value(hint, value, key: str, source: str):
    """``value`` as type ``hint`` (bool, int, float, str, tuple[float, ...], each optionally ``| None``)
    within the key's range and among its choices."""
    bound = _RANGES.get(key, _Range())
    optional = _non_optional(hint) is not hint
    if optional:
        if value is None:
            return None
        hint = _non_optional(hint)

    def bad(expected: str) -> ConfigError:
        return ConfigError(f"{source}: {key}: expected {expected}{' or null' if optional else ''}, got {value!r}")

    if hint is bool:
        if not isinstance(value, bool):
            raise bad("true or false")
        parsed = value
    elif hint is str:
        if not isinstance(value, str) or not value.strip():
            raise bad("a non-empty string" + (" (quote a number meant as text)" if _is_number(value) else ""))
        parsed = value
    elif hint is int:
        if not _is_number(value) or not float(value).is_integer() or not bound.holds(value):
            raise bad(f"an integer{bound}")
        parsed = int(value)
    elif hint is float:
        if not _is_number(value) or not bound.holds(value):
            raise bad(f"a number{bound}")
        parsed = float(value)
    elif typing.get_origin(hint) is tuple:
        n = len(typing.get_args(hint))
        if (not isinstance(value, list) or len(value) != n
                or not all(_is_number(v) and bound.holds(v) for v in value)):
            raise bad(f"a list of {n} numbers{bound}")
        parsed = tuple(float(v) for v in value)
    else:
        raise TypeError(f"{key}: no parser for {hint!r}")  # a new field type: teach _parse_value
    choices = _CHOICES.get(key)
    if choices is not None and parsed not in choices:
        raise bad(f"one of {', '.join(map(str, choices))}")
    return parsed


def _resolve_paths(config: RuntimeConfig, base_dir: Path) -> RuntimeConfig:
    """Each path key made absolute: ``~`` expanded, a relative path joined to ``base_dir``."""

    def absolute(path: str | None) -> str | None:
        return None if path is None else os.path.abspath(base_dir / os.path.expanduser(path))

    changes = {}
    for key in _PATH_KEYS:
        section, _, name = key.rpartition(".")
        if not section:
            changes[name] = absolute(getattr(config, name))
        elif getattr(config, section) is not None:
            holder = getattr(config, section)
            changes[section] = replace(holder, **{name: absolute(getattr(holder, name))})
    return replace(config, **changes)


def _cross_check(config: RuntimeConfig, source: str) -> None:
    """Settings that must agree with the safety limits (checked again per path by check_waypoints)
    and with each other."""
    m, s = config.motion, config.safety
    for name in _MOTION_SPEEDS:
        if getattr(m, name) > s.max_tcp_speed:
            raise ConfigError(f"{source}: motion.{name}: {getattr(m, name):g} m/s is above "
                              f"safety.max_tcp_speed ({s.max_tcp_speed:g} m/s)")
    if m.acceleration > s.max_tcp_acceleration:
        raise ConfigError(f"{source}: motion.acceleration: {m.acceleration:g} m/s^2 is above "
                          f"safety.max_tcp_acceleration ({s.max_tcp_acceleration:g} m/s^2)")
    if m.slide_blend_m > s.max_blend:
        raise ConfigError(f"{source}: motion.slide_blend_m: {m.slide_blend_m:g} m is above "
                          f"safety.max_blend ({s.max_blend:g} m)")
    if not s.inside_box(np.array(m.home_position_m)):
        raise ConfigError(f"{source}: motion.home_position_m: {list(m.home_position_m)} is outside the safety workspace box "
                          f"{list(s.workspace_min)}..{list(s.workspace_max)}")
    if config.backend == "ur3":
        _cross_check_ur3(config, source)
    from ..policies.planners import PLANNERS  # here, not at the top: it loads the compiled grid kernels

    if config.planner.name not in PLANNERS:
        raise ConfigError(f"{source}: planner.name: unknown planner {config.planner.name!r} "
                          f"(known: {', '.join(sorted(PLANNERS))})")


def _cross_check_ur3(config: RuntimeConfig, source: str) -> None:
    r, c, m, s = config.robot, config.camera, config.motion, config.safety

    def fail(key: str, message: str) -> ConfigError:
        return ConfigError(f"{source}: {key}: {message}")

    problem = _host_problem(r.host)
    if problem:
        raise fail("robot.host", f"{problem}, got {r.host!r}")
    if r.stop_deceleration < m.acceleration:
        raise fail("robot.stop_deceleration", f"{r.stop_deceleration:g} m/s^2 is below motion.acceleration "
                   f"({m.acceleration:g} m/s^2): a stop would take longer than the planned ramp-down")
    if r.stop_deceleration > s.max_tcp_acceleration:
        raise fail("robot.stop_deceleration", f"{r.stop_deceleration:g} m/s^2 is above safety.max_tcp_acceleration "
                   f"({s.max_tcp_acceleration:g} m/s^2)")
    rate = r.rtde_frequency_hz or _SLOWEST_RTDE_HZ
    if r.stale_state_s < 2.0 / rate:
        raise fail("robot.stale_state_s", f"{r.stale_state_s:g} s is under two RTDE periods at {rate} Hz "
                   f"({2.0 / rate:g} s): every state would look stale")
    if math.hypot(*r.tcp_offset_m) == 0.0:
        raise fail("robot.tcp_offset_m", "the pad tip cannot be at the flange (expected the tool's offset, e.g. [0, 0, 0.12])")
    if c.driver == "recorded" and c.recording is None:
        raise fail("camera.recording", "required for driver recorded (the frames directory)")
    if c.driver != "recorded" and c.recording is not None:
        raise fail("camera.recording", f"only for driver recorded (this camera's driver is {c.driver})")
    if c.frame_timeout_s < 2.0 / c.fps:
        raise fail("camera.frame_timeout_s", f"{c.frame_timeout_s:g} s is under two frame periods at {c.fps} fps "
                   f"({2.0 / c.fps:g} s)")
    sc = config.scene
    if sc.object_height_m + m.travel_height_m <= sc.wall_height_m:
        raise fail("scene.wall_height_m", f"{sc.wall_height_m:g} m walls are not below the travelling pad "
                   f"(scene.object_height_m + motion.travel_height_m = {sc.object_height_m + m.travel_height_m:g} m)")


_HOST_LABEL = re.compile(r"^(?!-)[A-Za-z0-9-]{1,63}(?<!-)$")


def _host_problem(host: str) -> str | None:
    """Why ``host`` is neither an IPv4 dotted quad nor a hostname (RFC 1123), or None."""
    if host != host.strip() or any(ch.isspace() for ch in host):
        return "expected an IPv4 address or a hostname without spaces"
    labels = host.rstrip(".").split(".") if host != "." else []
    if labels and all(label.isdigit() for label in labels):  # meant as an address
        try:
            ipaddress.IPv4Address(host)
        except ValueError:
            return "expected an IPv4 address as four numbers 0-255 (a.b.c.d)"
        return None
    if ":" in host:
        return "expected an IPv4 address or a hostname (not IPv6)"
    if len(host) > 253 or not labels or not all(_HOST_LABEL.match(label) for label in labels):
        return "expected an IPv4 address or a hostname (letters, digits and '-' between dots)"
    return None


def _refuse_unknown(data: dict, known: list[str], prefix: str, source: str) -> None:
    unknown = [k for k in data if k not in known]
    if unknown:
        raise ConfigError(f"{source}: {prefix}{unknown[0]}: unknown key (known: {', '.join(sorted(known))})")


def _is_number(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def _kind(value) -> str:
    return {list: "a list", str: "a string"}.get(type(value), repr(value))


def _plain(value):
    if is_dataclass(value):
        return {f.name: _plain(getattr(value, f.name)) for f in fields(value)}
    if isinstance(value, tuple):
        return [_plain(v) for v in value]
    return value


def _yaml_problem(exc: yaml.YAMLError) -> str:
    """``line 3: not valid YAML (expected ',' or ']')``; a duplicate key reads ``line 3: duplicate key 'x'``."""
    mark = getattr(exc, "problem_mark", None) or getattr(exc, "context_mark", None)
    where = f"line {mark.line + 1}: " if mark is not None else ""
    problem = getattr(exc, "problem", None) or ""
    if problem.startswith("duplicate key"):
        return where + problem
    return f"{where}not valid YAML" + (f" ({problem})" if problem else "")


class _Loader(yaml.SafeLoader):
    """SafeLoader that reads ``1e-3`` as a float (YAML 1.2) and refuses a key given twice in one mapping."""

    def construct_mapping(self, node, deep=False):
        seen = set()
        for key_node, _ in node.value:
            key = self.construct_object(key_node, deep=True)
            if not isinstance(key, collections.abc.Hashable):
                continue  # the base class refuses it ("found unhashable key")
            if key in seen:
                raise yaml.constructor.ConstructorError(None, None, f"duplicate key {key!r}", key_node.start_mark)
            seen.add(key)
        return super().construct_mapping(node, deep)


_Loader.add_implicit_resolver(
    "tag:yaml.org,2002:float", re.compile(r"^[-+]?(?:[0-9][0-9_]*)(?:\.[0-9_]*)?[eE][-+]?[0-9]+$"), list("-+0123456789"))
