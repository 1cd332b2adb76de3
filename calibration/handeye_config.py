"""The hand-eye calibration's configuration file (YAML): its schema and the settings built from it.

The file's sections are strict models (:mod:`npmo.schema`) with ranges and units on their fields;
every mistake is reported at once, each a line naming the file and the key
(``configs/calibration-sim.yaml: views.count: expected an integer in [6, 60], got 3``).
See ``configs/calibration-sim.yaml`` for every key with its meaning.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Literal

import numpy as np
from pydantic import Field, field_validator, model_validator

from npmo.schema import Int, Schema, SchemaError, Text, parse_assignments, read_yaml, set_dotted, validate, vector

from .board import DICTIONARIES, BoardSpec
from .errors import CalibrationError
from .handeye import MIN_VIEWS, SolverSettings
from .table_plane import BoardPlacement
from .transforms import make_pose, pose_from_xyz_rpy
from .view_planning import ViewPlanSettings
from .workspace import Workspace

_SOLVER = SolverSettings()
_VIEWS = ViewPlanSettings()
_SEED_MAX = 2**31


class ConfigError(SchemaError):
    """A bad calibration configuration: one line per mistake, naming the file and the key."""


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

    def simulation_settings(self) -> SimulationSettings:
        """The simulated workcell's settings (backend mujoco); CalibrationError for a config without them."""
        if self.simulation is None:
            raise CalibrationError(f"{self.path}: simulation: missing")
        return self.simulation


# -- the file's schema ----------------------------------------------------------------------------


class BoardSection(Schema):
    """The ChArUco board and where it lies in the grid."""

    squares: vector(2, int, ge=3, le=40) = Field(description="squares along x and y")  # type: ignore[valid-type]
    square_length_m: float = Field(ge=0.005, le=0.2, description="m")
    marker_length_m: float = Field(ge=0.002, le=0.2, description="m, smaller than square_length_m")
    dictionary: Literal[*DICTIONARIES] = Field("DICT_4X4_50", description="the ArUco dictionary")  # type: ignore[valid-type]
    thickness_m: float = Field(0.003, ge=0.0, le=0.05, description="m")
    origin_in_grid_m: vector(2, ge=-1.0, le=1.0) = Field(description="m: the board's origin in the grid frame")  # type: ignore[valid-type]
    yaw_in_grid_deg: float = Field(0.0, ge=-180.0, le=180.0, description="degrees")

    @model_validator(mode="after")
    def _marker_inside_square(self) -> "BoardSection":
        if self.marker_length_m >= self.square_length_m:
            raise _problem(f"{self.marker_length_m} must be smaller than square_length_m ({self.square_length_m})",
                           "marker_length_m")
        return self


class WorkspaceSection(Schema):
    """Where the grid should lie: the calibration's starting guess."""

    cell_size_m: float = Field(gt=0.0, le=0.05, description="m")
    grid_size: Int = Field(ge=2, le=1024, description="cells per side")
    nominal_origin_m: vector(3, ge=-1.5, le=1.5) = Field(description="m, base frame")  # type: ignore[valid-type]
    nominal_yaw_deg: float = Field(0.0, ge=-180.0, le=180.0, description="degrees")


class CameraSection(Schema):
    """The camera on the flange: the drawing's mount and how intrinsics are found."""

    nominal_mount_xyz_m: vector(3, ge=-0.3, le=0.3) = Field(description="m: T_tool0_camera's translation by drawing")  # type: ignore[valid-type]
    nominal_mount_rpy_deg: vector(3, ge=-180, le=180) = Field((0.0, 0.0, 0.0), description="degrees")  # type: ignore[valid-type]
    intrinsics: Literal["camera", "calibrate"] = Field("camera", description="the camera's own, or calibrated from the views")
    distortion_terms: Literal[0, 4, 5] = Field(5, description="distortion coefficients calibrated")
    nominal_fovy_deg: float = Field(54.0, ge=10.0, le=150.0, description="degrees")


def _increasing(value: tuple[float, float]) -> tuple[float, float]:
    if value[1] < value[0]:
        raise _problem(f"expected [low, high], got {list(value)}")
    return value


class ViewsSection(Schema):
    """The planned views above the board."""

    count: Int = Field(_VIEWS.count, ge=MIN_VIEWS, le=60, description="views")
    distance_m: vector(2, ge=0.1, le=1.5) = Field(_VIEWS.distance_m, description="m, [low, high]: camera to the board's centre")  # type: ignore[valid-type]
    tilt_deg: vector(2, ge=0.0, le=60.0) = Field(_VIEWS.tilt_deg, description="degrees, [low, high]: from the board's normal")  # type: ignore[valid-type]
    roll_deg: float = Field(_VIEWS.roll_deg, ge=0.0, le=180.0, description="degrees +- about the optical axis")
    look_at_jitter_m: float = Field(_VIEWS.look_at_jitter_m, ge=0.0, le=0.2, description="m")
    margin_px: float = Field(_VIEWS.margin_px, ge=0.0, le=200.0, description="px the board keeps from the image border")
    pad_clearance_m: float = Field(_VIEWS.pad_clearance_m, ge=0.02, le=0.5, description="m the pad stays above the board")
    candidates: Int = Field(_VIEWS.candidates, ge=20, le=20000, description="candidate views drawn")
    speed_m_s: float = Field(_VIEWS.speed_m_s, gt=0.0, le=0.25, description="m/s")
    seed: Int = Field(_VIEWS.seed, ge=0, le=_SEED_MAX, description="the view plan's seed")
    min_corner_fraction: float = Field(0.9, ge=0.1, le=1.0, description="share of the board's corners a view must detect")

    _low_high = field_validator("distance_m", "tilt_deg")(_increasing)


class SolverSection(Schema):
    """The solver's acceptance thresholds (calibration.handeye.SolverSettings)."""

    min_views: Int = Field(_SOLVER.min_views, ge=MIN_VIEWS, le=60, description="views")
    min_rotation_deg: float = Field(_SOLVER.min_rotation_deg, ge=1.0, le=90.0, description="degrees")
    min_axis_spread: float = Field(_SOLVER.min_axis_spread, ge=0.001, le=0.5, description="eigenvalue ratio")
    outlier_px: float = Field(_SOLVER.outlier_px, ge=0.1, le=50.0, description="px")
    max_median_px: float = Field(_SOLVER.max_median_px, ge=0.05, le=10.0, description="px")
    max_translation_std_mm: float = Field(_SOLVER.max_translation_std_mm, ge=0.01, le=20.0, description="mm")
    max_rotation_std_deg: float = Field(_SOLVER.max_rotation_std_deg, ge=0.001, le=5.0, description="degrees")


class SimulationSection(Schema):
    """backend mujoco: the simulated truth calibration must find."""

    true_mount_xyz_m: vector(3, ge=-0.3, le=0.3) = Field(description="m")  # type: ignore[valid-type]
    true_mount_rpy_deg: vector(3, ge=-180, le=180) = Field((0.0, 0.0, 0.0), description="degrees")  # type: ignore[valid-type]
    board_offset_m: vector(2, ge=-0.05, le=0.05) = Field((0.0, 0.0), description="m: the board's real place vs its configured one")  # type: ignore[valid-type]
    board_yaw_offset_deg: float = Field(0.0, ge=-10.0, le=10.0, description="degrees")
    pixel_noise_levels: float = Field(2.0, ge=0.0, le=30.0, description="grey levels")
    joint_noise_rad: float = Field(5e-5, ge=0.0, le=0.01, description="rad")
    depth_noise: bool = Field(True, description="the depth camera's noise model")
    seed: Int = Field(0, ge=0, le=_SEED_MAX, description="the simulation's seed")


class HandEyeFile(Schema):
    """A hand-eye calibration configuration file."""

    backend: Literal["mujoco", "workcell"] = Field(description="mujoco (simulation) or workcell (the real UR3)")
    output_dir: Text = Field("calibrations", description="where calibration files are written")
    board: BoardSection = Field(description="the ChArUco board")
    workspace: WorkspaceSection = Field(description="the grid's nominal place")
    camera: CameraSection = Field(description="the camera's nominal mount")
    views: ViewsSection = Field(description="the view plan")
    solver: SolverSection = SolverSection()
    simulation: SimulationSection | None = None

    @model_validator(mode="after")
    def _consistent(self) -> "HandEyeFile":
        if self.views.count < self.solver.min_views:
            raise _problem(f"{self.views.count} is below solver.min_views ({self.solver.min_views})", "views.count")
        if self.simulation is not None and self.backend != "mujoco":
            raise _problem("only for backend: mujoco", "simulation")
        if self.simulation is None and self.backend == "mujoco":
            raise _problem("missing (backend: mujoco needs the simulated camera's true mount)", "simulation")
        return self


def _problem(message: str, key: str | None = None):
    from npmo.schema import problem

    return problem(message, key)


# -- reading --------------------------------------------------------------------------------------


def load_config(path: str, settings: Sequence[str] = ()) -> HandEyeConfig:
    """Read and validate a calibration configuration file, with ``--set``'s ``settings`` applied."""
    try:
        data = read_yaml(path)
        if data is None:
            raise SchemaError(f"{path}: the file is empty")
        config = parse_config(data, path)
        if settings:
            data = set_dotted(data, parse_assignments(list(settings), "--set"), "--set")
            config = parse_config(data, path, source="--set")
    except SchemaError as exc:
        raise ConfigError(exc.lines) from None
    return config


def parse_config(data, path: str = "<config>", source: str | None = None) -> HandEyeConfig:
    """The settings of already-parsed YAML; errors name ``source`` (by default ``path``)."""
    try:
        f = validate(HandEyeFile, data, path if source is None else source, top="keys")
    except SchemaError as exc:
        raise ConfigError(exc.lines) from None
    b, w, cam, v = f.board, f.workspace, f.camera, f.views
    try:
        board = BoardSpec(b.squares[0], b.squares[1], b.square_length_m, b.marker_length_m, b.dictionary, b.thickness_m)
    except ValueError as exc:
        raise ConfigError(f"{path if source is None else source}: board.squares: {exc}") from None
    c, s = math.cos(math.radians(w.nominal_yaw_deg)), math.sin(math.radians(w.nominal_yaw_deg))
    nominal_ws = Workspace(make_pose(np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]]), w.nominal_origin_m), w.cell_size_m, w.grid_size)
    views = ViewPlanSettings(count=v.count, distance_m=v.distance_m, tilt_deg=v.tilt_deg, roll_deg=v.roll_deg,
                             look_at_jitter_m=v.look_at_jitter_m, margin_px=v.margin_px, pad_clearance_m=v.pad_clearance_m,
                             candidates=v.candidates, speed_m_s=v.speed_m_s, seed=v.seed)
    return HandEyeConfig(
        path, f.backend, f.output_dir, board, BoardPlacement(b.origin_in_grid_m[0], b.origin_in_grid_m[1],
                                                             math.radians(b.yaw_in_grid_deg)),
        nominal_ws, pose_from_xyz_rpy(cam.nominal_mount_xyz_m, np.radians(cam.nominal_mount_rpy_deg)), cam.intrinsics,
        cam.distortion_terms, cam.nominal_fovy_deg, views, v.min_corner_fraction,
        SolverSettings(**dict(f.solver)), _simulation(f.simulation), dict(data))


def _simulation(si: SimulationSection | None) -> SimulationSettings | None:
    if si is None:
        return None
    return SimulationSettings(
        true_mount=pose_from_xyz_rpy(si.true_mount_xyz_m, np.radians(si.true_mount_rpy_deg)),
        board_offset_m=si.board_offset_m, board_yaw_offset_rad=math.radians(si.board_yaw_offset_deg),
        pixel_noise_levels=si.pixel_noise_levels, joint_noise_rad=si.joint_noise_rad, depth_noise=si.depth_noise,
        seed=si.seed)
