"""The runtime's configuration (YAML), validated into frozen dataclasses at load time.

Every section and every key is optional; what is left out takes the default below, and
``configs/sim.yaml`` shows every key with its default and unit. An unknown key, a wrong type, an
out-of-range value or a setting the safety limits forbid is a :class:`ConfigError` whose message
is one line naming the file and the key::

    configs/x.yaml: motion.slide_speed: expected a number > 0, got 'fast'

Types are strict: a bool key takes only ``true``/``false``, an int key no bool and no fraction, a
float key any finite number, a position exactly three numbers. The loader reads ``1e-3`` as a
number (plain PyYAML would read it as a string) and refuses a key given twice in one mapping.
"""

from __future__ import annotations

import collections.abc
import math
import os
import re
import types
import typing
from dataclasses import dataclass, field, fields, is_dataclass
from pathlib import Path

import numpy as np
import yaml

from ..drivers.limits import SafetyLimits

# The repository's configs/sim.yaml. Resolved from this file, so it holds for the editable
# install pyproject.toml makes (``pip install -e .``); a non-editable install does not ship configs/.
DEFAULT_CONFIG_PATH = Path(__file__).resolve().parents[1] / "configs" / "sim.yaml"

BACKENDS = ("sim",)  # "ur3" comes with the real workcell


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


@dataclass(frozen=True)
class RuntimeConfig:
    backend: str = "sim"
    planner: PlannerSettings = PlannerSettings()
    perception: PerceptionSettings = PerceptionSettings()
    motion: MotionSettings = MotionSettings()
    safety: SafetyLimits = SafetyLimits()
    cycle: CycleSettings = CycleSettings()
    sim: SimSettings = SimSettings()
    # The file it came from; not a YAML key, and not part of equality (two files that say the same are equal).
    source: str = field(default="<defaults>", compare=False)

    def to_dict(self) -> dict:
        """Every setting as plain YAML-able values (lists for tuples), without ``source``:
        ``parse_config(config.to_dict()) == config``."""
        return {f.name: _plain(getattr(self, f.name)) for f in fields(self) if f.name != "source"}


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


def parse_config(data, source: str = "<dict>") -> RuntimeConfig:
    """Validate already-parsed YAML (a mapping, as :meth:`RuntimeConfig.to_dict` gives) into a config."""
    if not isinstance(data, dict):
        raise ConfigError(f"{source}: top level: expected a mapping of sections, got {_kind(data)}")
    sections = [f.name for f in fields(RuntimeConfig) if f.name not in ("backend", "source")]
    _refuse_unknown(data, ["backend", *sections], "", source)

    backend = data.get("backend", RuntimeConfig.backend)
    if backend not in BACKENDS:
        raise ConfigError(f"{source}: backend: unknown backend {backend!r} (known: {', '.join(BACKENDS)})")
    hints = typing.get_type_hints(RuntimeConfig)
    parsed = {name: _parse_section(hints[name], data.get(name), name, source) for name in sections}
    config = RuntimeConfig(backend=backend, source=source, **parsed)
    _cross_check(config, source)
    return config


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
    """``value`` as type ``hint`` (bool, int, float, float | None, str, tuple[float, ...]) within the key's range."""
    bound = _RANGES.get(key, _Range())
    args = typing.get_args(hint)
    optional = typing.get_origin(hint) in (typing.Union, types.UnionType) and type(None) in args
    if optional:
        if value is None:
            return None
        (hint,) = [a for a in args if a is not type(None)]

    def bad(expected: str) -> ConfigError:
        return ConfigError(f"{source}: {key}: expected {expected}{' or null' if optional else ''}, got {value!r}")

    if hint is bool:
        if not isinstance(value, bool):
            raise bad("true or false")
        return value
    if hint is str:
        if not isinstance(value, str) or not value.strip():
            raise bad("a non-empty string")
        return value
    if hint is int:
        if not _is_number(value) or not float(value).is_integer() or not bound.holds(value):
            raise bad(f"an integer{bound}")
        return int(value)
    if hint is float:
        if not _is_number(value) or not bound.holds(value):
            raise bad(f"a number{bound}")
        return float(value)
    if typing.get_origin(hint) is tuple:
        n = len(typing.get_args(hint))
        if not isinstance(value, list) or len(value) != n or not all(_is_number(v) for v in value):
            raise bad(f"a list of {n} numbers")
        return tuple(float(v) for v in value)
    raise TypeError(f"{key}: no parser for {hint!r}")  # a new field type: teach _parse_value


def _cross_check(config: RuntimeConfig, source: str) -> None:
    """Settings that must agree with the safety limits (checked again per path by check_waypoints)."""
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
    from ..policies.planners import PLANNERS  # here, not at the top: it loads the compiled grid kernels

    if config.planner.name not in PLANNERS:
        raise ConfigError(f"{source}: planner.name: unknown planner {config.planner.name!r} "
                          f"(known: {', '.join(sorted(PLANNERS))})")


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
