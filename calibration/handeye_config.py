"""The hand-eye calibration's configuration file (YAML), validated into typed settings at load time.

An unknown key, a wrong type or an out-of-range value is a :class:`ConfigError` whose one-line
message names the file and the key (``configs/calibration-sim.yaml: views.count: ...``).
See ``configs/calibration-sim.yaml`` for every key with its meaning.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .board import DICTIONARIES, BoardSpec
from .handeye import MIN_VIEWS, SolverSettings
from .table_plane import BoardPlacement
from .transforms import make_pose, pose_from_xyz_rpy
from .view_planning import ViewPlanSettings
from .workspace import Workspace


class ConfigError(ValueError):
    """A bad calibration configuration; the message is one line naming the file and the key."""


@dataclass(frozen=True)
class SimulationSettings:
    true_mount: np.ndarray  # T_tool0_camera of the simulated camera (what calibration must find)
    board_offset_m: tuple[float, float] = (0.0, 0.0)  # the board's real place vs its configured one
    board_yaw_offset_rad: float = 0.0
    pixel_noise_levels: float = 2.0
    joint_noise_rad: float = 5e-5
    depth_noise: bool = True
    seed: int = 0


@dataclass(frozen=True)
class HandEyeConfig:
    path: str
    backend: str  # "mujoco" | "workcell"
    output_dir: str
    board: BoardSpec
    placement: BoardPlacement
    nominal_workspace: Workspace
    nominal_mount: np.ndarray  # T_tool0_camera, the CAD guess
    intrinsics: str  # "camera" | "calibrate"
    distortion_terms: int
    nominal_fovy_deg: float
    views: ViewPlanSettings
    min_corner_fraction: float
    solver: SolverSettings
    simulation: SimulationSettings | None = None
    raw: dict = field(default_factory=dict)

    def T_base_board_nominal(self) -> np.ndarray:
        return self.nominal_workspace.T_base_grid @ self.placement.T_grid_board(self.board)


class _Section:
    def __init__(self, data, path: str, prefix: str):
        self.path, self.prefix = path, prefix
        if not isinstance(data, dict):
            raise self.error("", f"expected a mapping, got {type(data).__name__}")
        self.data = data
        self.used: set[str] = set()

    def error(self, key: str, message: str) -> ConfigError:
        name = f"{self.prefix}{key}" if key else (self.prefix.rstrip(".") or "top level")
        return ConfigError(f"{self.path}: {name}: {message}")

    def has(self, key: str) -> bool:
        return key in self.data

    def section(self, key: str, required: bool = True) -> "_Section | None":
        self.used.add(key)
        if key not in self.data:
            if required:
                raise self.error(key, "missing")
            return None
        return _Section(self.data[key], self.path, f"{self.prefix}{key}.")

    def _get(self, key, default):
        self.used.add(key)
        if key not in self.data:
            if default is _REQUIRED:
                raise self.error(key, "missing")
            return default, False
        return self.data[key], True

    def number(self, key, default=None, lo=-math.inf, hi=math.inf, lo_open=False, integer=False):
        value, given = self._get(key, default)
        if not given:
            return value
        if isinstance(value, bool) or not isinstance(value, (int, float)) or (integer and not isinstance(value, int)):
            raise self.error(key, f"expected {'an integer' if integer else 'a number'}, got {value!r}")
        if not math.isfinite(value) or value < lo or value > hi or (lo_open and value == lo):
            bound = f"({lo:g}, {hi:g}]" if lo_open else f"[{lo:g}, {hi:g}]"
            raise self.error(key, f"{value!r} is outside {bound}")
        return int(value) if integer else float(value)

    def vector(self, key, n, default=None, lo=-math.inf, hi=math.inf, integer=False, increasing=False):
        value, given = self._get(key, default)
        if not given:
            return value
        if not isinstance(value, (list, tuple)) or len(value) != n:
            raise self.error(key, f"expected a list of {n} numbers, got {value!r}")
        out = []
        for v in value:
            if isinstance(v, bool) or not isinstance(v, (int, float)) or (integer and not isinstance(v, int)):
                raise self.error(key, f"expected a list of {n} {'integers' if integer else 'numbers'}, got {value!r}")
            if not math.isfinite(v) or v < lo or v > hi:
                raise self.error(key, f"{v!r} is outside [{lo:g}, {hi:g}]")
            out.append(int(v) if integer else float(v))
        if increasing and any(b < a for a, b in zip(out, out[1:])):
            raise self.error(key, f"expected [low, high], got {value!r}")
        return tuple(out)

    def choice(self, key, options, default=None):
        value, given = self._get(key, default)
        if given and value not in options:
            raise self.error(key, f"{value!r} is not one of {', '.join(map(str, options))}")
        return value

    def flag(self, key, default=None):
        value, given = self._get(key, default)
        if given and not isinstance(value, bool):
            raise self.error(key, f"expected true or false, got {value!r}")
        return value

    def text(self, key, default=None):
        value, given = self._get(key, default)
        if given and (not isinstance(value, str) or not value.strip()):
            raise self.error(key, f"expected a non-empty string, got {value!r}")
        return value

    def finish(self) -> None:
        unknown = sorted(set(map(str, self.data)) - self.used)
        if unknown:
            raise self.error(unknown[0], f"unknown key (known: {', '.join(sorted(self.used))})")


_REQUIRED = object()


def load_config(path: str) -> HandEyeConfig:
    """Read and validate a calibration configuration file."""
    import yaml

    try:
        with open(path) as f:
            data = yaml.load(f, Loader=getattr(yaml, "CSafeLoader", yaml.SafeLoader))
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" at line {mark.line + 1}" if mark is not None else ""
        raise ConfigError(f"{path}: not valid YAML{where}") from None
    if data is None:
        raise ConfigError(f"{path}: the file is empty")
    return parse_config(data, path)


def parse_config(data, path: str = "<config>") -> HandEyeConfig:
    top = _Section(data, path, "")
    backend = top.choice("backend", ("mujoco", "workcell"), _REQUIRED)
    output_dir = top.text("output_dir", "calibrations")

    b = top.section("board")
    squares = b.vector("squares", 2, _REQUIRED, lo=3, hi=40, integer=True)
    square = b.number("square_length_m", _REQUIRED, lo=0.005, hi=0.2)
    marker = b.number("marker_length_m", _REQUIRED, lo=0.002, hi=0.2)
    if marker >= square:
        raise b.error("marker_length_m", f"{marker} must be smaller than square_length_m ({square})")
    dictionary = b.choice("dictionary", DICTIONARIES, "DICT_4X4_50")
    thickness = b.number("thickness_m", 0.003, lo=0.0, hi=0.05)
    try:
        board = BoardSpec(squares[0], squares[1], square, marker, dictionary, thickness)
    except ValueError as exc:
        raise b.error("squares", str(exc)) from None
    origin = b.vector("origin_in_grid_m", 2, _REQUIRED, lo=-1.0, hi=1.0)
    yaw = math.radians(b.number("yaw_in_grid_deg", 0.0, lo=-180.0, hi=180.0))
    b.finish()
    placement = BoardPlacement(origin[0], origin[1], yaw)

    w = top.section("workspace")
    cell = w.number("cell_size_m", _REQUIRED, lo=0.0, hi=0.05, lo_open=True)
    grid = w.number("grid_size", _REQUIRED, lo=2, hi=1024, integer=True)
    w_origin = w.vector("nominal_origin_m", 3, _REQUIRED, lo=-1.5, hi=1.5)
    w_yaw = math.radians(w.number("nominal_yaw_deg", 0.0, lo=-180.0, hi=180.0))
    w.finish()
    c, s = math.cos(w_yaw), math.sin(w_yaw)
    nominal_ws = Workspace(make_pose([[c, -s, 0], [s, c, 0], [0, 0, 1]], w_origin), cell, grid)

    cam = top.section("camera")
    mount = pose_from_xyz_rpy(cam.vector("nominal_mount_xyz_m", 3, _REQUIRED, lo=-0.3, hi=0.3),
                              np.radians(cam.vector("nominal_mount_rpy_deg", 3, (0.0, 0.0, 0.0), lo=-180, hi=180)))
    intrinsics = cam.choice("intrinsics", ("camera", "calibrate"), "camera")
    distortion_terms = cam.choice("distortion_terms", (0, 4, 5), 5)
    fovy = cam.number("nominal_fovy_deg", 54.0, lo=10.0, hi=150.0)
    cam.finish()

    v = top.section("views")
    vs = ViewPlanSettings(
        count=v.number("count", 12, lo=MIN_VIEWS, hi=60, integer=True),
        distance_m=v.vector("distance_m", 2, (0.28, 0.40), lo=0.1, hi=1.5, increasing=True),
        tilt_deg=v.vector("tilt_deg", 2, (12.0, 32.0), lo=0.0, hi=60.0, increasing=True),
        roll_deg=v.number("roll_deg", 50.0, lo=0.0, hi=180.0),
        look_at_jitter_m=v.number("look_at_jitter_m", 0.025, lo=0.0, hi=0.2),
        margin_px=v.number("margin_px", 35.0, lo=0.0, hi=200.0),
        pad_clearance_m=v.number("pad_clearance_m", 0.08, lo=0.02, hi=0.5),
        candidates=v.number("candidates", 400, lo=20, hi=20000, integer=True),
        speed_m_s=v.number("speed_m_s", 0.15, lo=0.0, hi=0.25, lo_open=True),
        seed=v.number("seed", 0, lo=0, hi=2**31, integer=True),
    )
    min_corner_fraction = v.number("min_corner_fraction", 0.9, lo=0.1, hi=1.0)
    v.finish()

    so = top.section("solver", required=False)
    if so is not None:
        solver = SolverSettings(
            min_views=so.number("min_views", MIN_VIEWS, lo=MIN_VIEWS, hi=60, integer=True),
            min_rotation_deg=so.number("min_rotation_deg", 10.0, lo=1.0, hi=90.0),
            min_axis_spread=so.number("min_axis_spread", 0.05, lo=0.001, hi=0.5),
            outlier_px=so.number("outlier_px", 2.0, lo=0.1, hi=50.0),
            max_median_px=so.number("max_median_px", 1.0, lo=0.05, hi=10.0),
            max_translation_std_mm=so.number("max_translation_std_mm", 0.5, lo=0.01, hi=20.0),
            max_rotation_std_deg=so.number("max_rotation_std_deg", 0.1, lo=0.001, hi=5.0),
        )
        so.finish()
    else:
        solver = SolverSettings()
    if vs.count < solver.min_views:
        raise top.error("views.count", f"{vs.count} is below solver.min_views ({solver.min_views})")

    sim = None
    si = top.section("simulation", required=False)
    if si is not None:
        if backend != "mujoco":
            raise si.error("", "only for backend: mujoco")
        true_mount = pose_from_xyz_rpy(si.vector("true_mount_xyz_m", 3, _REQUIRED, lo=-0.3, hi=0.3),
                                       np.radians(si.vector("true_mount_rpy_deg", 3, (0.0, 0.0, 0.0), lo=-180, hi=180)))
        sim = SimulationSettings(
            true_mount=true_mount,
            board_offset_m=si.vector("board_offset_m", 2, (0.0, 0.0), lo=-0.05, hi=0.05),
            board_yaw_offset_rad=math.radians(si.number("board_yaw_offset_deg", 0.0, lo=-10.0, hi=10.0)),
            pixel_noise_levels=si.number("pixel_noise_levels", 2.0, lo=0.0, hi=30.0),
            joint_noise_rad=si.number("joint_noise_rad", 5e-5, lo=0.0, hi=0.01),
            depth_noise=si.flag("depth_noise", True),
            seed=si.number("seed", 0, lo=0, hi=2**31, integer=True),
        )
        si.finish()
    elif backend == "mujoco":
        raise top.error("simulation", "missing (backend: mujoco needs the simulated camera's true mount)")
    top.finish()
    return HandEyeConfig(path, backend, output_dir, board, placement, nominal_ws, mount, intrinsics, distortion_terms, fovy, vs,
                         min_corner_fraction, solver, sim, dict(data))
