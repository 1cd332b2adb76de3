"""The calibration file (YAML): what the runtime trusts about the camera and the grid.

Written once (never over an older file), read back by :func:`load_calibration`, which checks it is
complete and plausible and raises a one-line :class:`CalibrationError` otherwise. The real-hardware
launch calls :func:`require_calibration`, which also refuses a missing file: hardware is never
moved without a valid calibration.

Layout (format ``npmo-handeye/1``; poses are 4 x 4 row lists, metres)::

    format: npmo-handeye/1
    created: '2025-01-01T12:00:00+00:00'      # UTC, ISO 8601
    source: {kind: simulation | workcell, images: ..., config: ..., views: 12}
    camera:
      T_tool0_camera: [[...], [...], [...], [0, 0, 0, 1]]
      intrinsics: {width, height, fx, fy, cx, cy, distortion: [...]}
      intrinsics_source: camera | calibrate
    workspace:
      T_base_grid: [[...]]
      cell_size_m: 0.0045
      grid_size: 64
      T_base_board: [[...]]
      table_normal: [nx, ny, nz]                # null without depth
      table_height_m: 0.0                       # at the grid's centre
    residuals:
      reprojection_px: {median, rms, max}
      mount_std: {translation_mm, rotation_deg}
      method: park                              # the calibrateHandEye method the refinement started from
      methods: {tsai: 0.105, ...}               # their reprojection RMS (px)
      per_view: [{view, corners, rms_px, max_px, board_offset_mm, board_offset_deg}, ...]
      dropped_views: [{view, reason}, ...]
"""

from __future__ import annotations

import datetime as _dt
import math
import os
from dataclasses import dataclass, field
from typing import Annotated, Any, Literal

import numpy as np
from pydantic import AfterValidator, ConfigDict, Field, field_validator, model_validator

from npmo.atomic import write_new_text
from npmo.schema import Int, Schema, SchemaError, Text, problem, read_yaml, shown, validate, vector

from .detection import CameraModel
from .errors import CalibrationError
from .transforms import is_rigid
from .workspace import Workspace

FORMAT = "npmo-handeye/1"
# Plausibility bounds: a camera on a UR3's flange, a grid on its table.
MAX_MOUNT_OFFSET_M = 0.25
MAX_MEDIAN_REPROJECTION_PX = 1.5
MAX_GRID_TILT_DEG = 5.0
MAX_TABLE_HEIGHT_M = 0.1
MAX_GRID_DISTANCE_M = 1.0
MIN_VIEWS = 6


@dataclass(frozen=True)
class Calibration:
    T_tool0_camera: np.ndarray
    camera: CameraModel
    intrinsics_source: str
    workspace: Workspace
    T_base_board: np.ndarray
    table_normal: np.ndarray | None
    table_height_m: float | None
    residuals: dict
    created: _dt.datetime
    source: dict
    path: str | None = None
    extra: dict = field(default_factory=dict)


def _matrix(t) -> list[list[float]]:
    return [[float(v) for v in row] for row in np.asarray(t, dtype=float)]


def calibration_to_dict(cal: Calibration) -> dict:
    c = cal.camera
    ws = cal.workspace
    return {
        "format": FORMAT,
        "created": cal.created.astimezone(_dt.timezone.utc).isoformat(timespec="seconds"),
        "source": dict(cal.source),
        "camera": {
            "T_tool0_camera": _matrix(cal.T_tool0_camera),
            "intrinsics": {"width": int(c.width), "height": int(c.height), "fx": float(c.fx), "fy": float(c.fy),
                           "cx": float(c.cx), "cy": float(c.cy), "distortion": [float(v) for v in c.distortion]},
            "intrinsics_source": cal.intrinsics_source,
        },
        "workspace": {
            "T_base_grid": _matrix(ws.T_base_grid),
            "cell_size_m": float(ws.cell_size),
            "grid_size": int(ws.grid_size),
            "T_base_board": _matrix(cal.T_base_board),
            "table_normal": None if cal.table_normal is None else [float(v) for v in cal.table_normal],
            "table_height_m": None if cal.table_height_m is None else float(cal.table_height_m),
        },
        "residuals": cal.residuals,
    }


def write_calibration(path: str, cal: Calibration) -> str:
    """Write ``cal`` to ``path``; an existing file is never overwritten (CalibrationError)."""
    import yaml

    data = calibration_to_dict(cal)
    parent = os.path.dirname(os.path.abspath(path))
    os.makedirs(parent, exist_ok=True)
    text = ("# npmo hand-eye calibration: the camera on the flange and the grid on the table.\n"
            + yaml.safe_dump(data, sort_keys=False, default_flow_style=None, width=120))
    try:
        write_new_text(path, text)
    except FileExistsError:
        raise CalibrationError(f"{path} exists; a calibration file is never overwritten") from None
    return path


def default_output_path(output_dir: str, now: _dt.datetime | None = None) -> str:
    """``<output_dir>/handeye-YYYYmmdd-HHMMSS.yaml`` (UTC), with a counter if that name exists."""
    now = now or _dt.datetime.now(_dt.timezone.utc)
    base = os.path.join(output_dir, f"handeye-{now.strftime('%Y%m%d-%H%M%S')}")
    path, k = base + ".yaml", 1
    while os.path.exists(path):
        path, k = f"{base}-{k}.yaml", k + 1
    return path


# ---------------------------------------------------------------------------------------------
# Reading and checking: the file's schema (npmo.schema), every mistake reported at once


def _pose(value) -> np.ndarray:
    try:
        t = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise problem("expected a 4 x 4 matrix of numbers") from None
    if t.shape != (4, 4) or not is_rigid(t, atol=1e-5):
        raise problem("not a 4 x 4 rigid transform")
    return t


Pose = Annotated[Any, AfterValidator(_pose)]
_FINITE_COEFFICIENT = 50.0


class IntrinsicsSection(Schema):
    width: Int = Field(ge=16, le=20000, description="px")
    height: Int = Field(ge=16, le=20000, description="px")
    fx: float = Field(description="px, within [0.1, 20] x width")
    fy: float = Field(description="px, within [0.1, 20] x height, fx / fy in (0.8, 1.25)")
    cx: float = Field(description="px, within [0, width]")
    cy: float = Field(description="px, within [0, height]")
    distortion: list[Annotated[float, Field(gt=-_FINITE_COEFFICIENT, lt=_FINITE_COEFFICIENT)]] = Field(
        [], description="0, 4, 5 or 8 coefficients")

    @model_validator(mode="after")
    def _plausible(self) -> "IntrinsicsSection":
        w, h = self.width, self.height
        for key, v, lo, hi in (("fx", self.fx, 0.1 * w, 20.0 * w), ("fy", self.fy, 0.1 * h, 20.0 * h),
                               ("cx", self.cx, 0.0, float(w)), ("cy", self.cy, 0.0, float(h))):
            if not lo <= v <= hi:
                raise problem(f"{v!r} is implausible (expected within [{lo:g}, {hi:g}])", key)
        if not 0.8 < self.fx / self.fy < 1.25:
            raise problem(f"fx / fy = {self.fx / self.fy:.3f}: implausible pixels", "fy")
        if len(self.distortion) not in (0, 4, 5, 8):
            raise problem("expected 0, 4, 5 or 8 finite coefficients", "distortion")
        return self


class CameraSection(Schema):
    T_tool0_camera: Pose = Field(description="the camera's pose in the flange frame")
    intrinsics: IntrinsicsSection
    intrinsics_source: Literal["camera", "calibrate"]

    @field_validator("T_tool0_camera")
    @classmethod
    def _on_the_flange(cls, X: np.ndarray) -> np.ndarray:
        if np.linalg.norm(X[:3, 3]) > MAX_MOUNT_OFFSET_M:
            raise problem(f"the camera is {np.linalg.norm(X[:3, 3]):.3f} m from the flange; implausible "
                          f"(more than {MAX_MOUNT_OFFSET_M} m)")
        return X


class WorkspaceSection(Schema):
    T_base_grid: Pose = Field(description="the grid's pose in the base frame")
    cell_size_m: float = Field(ge=1e-4, le=0.05, description="m")
    grid_size: Int = Field(ge=2, le=1024, description="cells per side")
    T_base_board: Pose = Field(description="the board's pose in the base frame")
    table_normal: vector(3) | None = Field(None, description="unit vector, base frame; null without depth")  # type: ignore[valid-type]
    table_height_m: float | None = Field(None, ge=-MAX_TABLE_HEIGHT_M, le=MAX_TABLE_HEIGHT_M, description="m")

    @model_validator(mode="after")
    def _plausible(self) -> "WorkspaceSection":
        T = self.T_base_grid
        tilt = math.degrees(math.acos(max(-1.0, min(1.0, T[2, 2]))))
        if tilt > MAX_GRID_TILT_DEG:
            raise problem(f"the grid is tilted {tilt:.1f} degrees from the base's xy plane (at most {MAX_GRID_TILT_DEG:g})",
                          "T_base_grid")
        if abs(T[2, 3]) > MAX_TABLE_HEIGHT_M:
            raise problem(f"the grid lies {T[2, 3]:.3f} m from the base's z = 0 (at most {MAX_TABLE_HEIGHT_M})", "T_base_grid")
        centre = self.workspace().grid_to_base(np.array([self.workspace().side_m / 2, self.workspace().side_m / 2, 0.0]))
        if np.linalg.norm(centre[:2]) > MAX_GRID_DISTANCE_M:
            raise problem(f"the grid's centre is {np.linalg.norm(centre[:2]):.2f} m from the base: out of reach", "T_base_grid")
        n = self.table_normal
        if n is not None:
            if abs(np.linalg.norm(n) - 1) > 1e-3 or n[2] < math.cos(math.radians(MAX_GRID_TILT_DEG)):
                raise problem("expected a unit vector within a few degrees of vertical", "table_normal")
            if self.table_height_m is None:
                raise problem("missing", "table_height_m")
        elif self.table_height_m is not None:
            raise problem("given without workspace.table_normal", "table_height_m")
        return self

    def workspace(self) -> Workspace:
        return Workspace(self.T_base_grid, float(self.cell_size_m), int(self.grid_size))


class ReprojectionSection(Schema):
    model_config = ConfigDict(extra="allow")  # rms, max: diagnostics
    median: float = Field(ge=0, description=f"px, at most {MAX_MEDIAN_REPROJECTION_PX} for a trustworthy calibration")

    @field_validator("median")
    @classmethod
    def _trustworthy(cls, median: float) -> float:
        if median > MAX_MEDIAN_REPROJECTION_PX:
            raise problem(f"{median:.2f} px: too large for a trustworthy calibration (at most {MAX_MEDIAN_REPROJECTION_PX})")
        return median


class ViewResidual(Schema):
    model_config = ConfigDict(extra="allow")  # view, corners, max_px, board offsets: diagnostics
    rms_px: float = Field(ge=0, description="px")


class ResidualsSection(Schema):
    model_config = ConfigDict(extra="allow")  # mount_std, method, methods, dropped_views: diagnostics
    reprojection_px: ReprojectionSection
    per_view: list[ViewResidual] = Field(min_length=MIN_VIEWS, description=f"at least {MIN_VIEWS} views' residuals")


class CalibrationFile(Schema):
    """A calibration file (format npmo-handeye/1)."""

    format: Literal["npmo-handeye/1"]
    created: Text = Field(description="UTC, ISO 8601")
    source: dict = Field(description="kind, images (where the images came from), config, views")
    camera: CameraSection
    workspace: WorkspaceSection
    residuals: ResidualsSection

    @field_validator("created")
    @classmethod
    def _a_past_time(cls, text: str) -> str:
        try:
            created = _dt.datetime.fromisoformat(text)
        except ValueError:
            raise problem(f"not an ISO 8601 date: {shown(text)}") from None
        if created.tzinfo is None:
            raise problem("needs a time zone (UTC)")
        if created > _dt.datetime.now(_dt.timezone.utc) + _dt.timedelta(days=1):
            raise problem(f"{text} lies in the future")
        return text

    @field_validator("source")
    @classmethod
    def _says_where(cls, source: dict) -> dict:
        if not source.get("kind") or not source.get("images"):
            raise problem("missing its kind or where the images came from")
        return source


def load_calibration(path: str) -> Calibration:
    """Read a calibration file and check it is complete and plausible (every problem at once)."""
    if not os.path.exists(path):
        raise CalibrationError(f"{path}: no such calibration file")
    try:
        data = read_yaml(path)
        if not isinstance(data, dict):
            raise SchemaError(f"{path}: not a calibration file (expected a mapping)")
        f = validate(CalibrationFile, data, path)
    except SchemaError as exc:
        raise CalibrationError(str(exc)) from None
    intr, ws = f.camera.intrinsics, f.workspace
    camera = CameraModel(intr.width, intr.height, intr.fx, intr.fy, intr.cx, intr.cy, tuple(intr.distortion))
    normal = None if ws.table_normal is None else np.asarray(ws.table_normal, dtype=float)
    return Calibration(f.camera.T_tool0_camera, camera, f.camera.intrinsics_source, ws.workspace(), ws.T_base_board, normal,
                       ws.table_height_m, data["residuals"], _dt.datetime.fromisoformat(f.created), f.source, path)


def require_calibration(path: str | None) -> Calibration:
    """What a real-hardware launch calls before any motion: a missing or invalid file is an error."""
    if not path:
        raise CalibrationError("moving real hardware needs a calibration file (run `npmo calibrate handeye --config FILE` "
                               "on the workcell and pass the file it writes)")
    return load_calibration(path)
