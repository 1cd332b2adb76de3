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

import numpy as np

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

    def intrinsics_fields(self) -> dict:
        """width, height, fx, fy, cx, cy: keyword arguments for the drivers' CameraIntrinsics."""
        c = self.camera
        return {"width": c.width, "height": c.height, "fx": c.fx, "fy": c.fy, "cx": c.cx, "cy": c.cy}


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
    try:
        with open(path, "x") as f:
            f.write("# npmo hand-eye calibration: the camera on the flange and the grid on the table.\n")
            yaml.safe_dump(data, f, sort_keys=False, default_flow_style=None, width=120)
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
# Reading and checking


class _Checker:
    def __init__(self, path: str):
        self.path = path

    def fail(self, key: str, message: str) -> CalibrationError:
        return CalibrationError(f"{self.path}: {key}: {message}")

    def section(self, data, key: str) -> dict:
        v = data.get(key) if isinstance(data, dict) else None
        if not isinstance(v, dict):
            raise self.fail(key, "missing" if v is None else "expected a mapping")
        return v

    def number(self, data: dict, key: str, name: str, lo=-math.inf, hi=math.inf, integer=False):
        if key not in data or data[key] is None:
            raise self.fail(name, "missing")
        v = data[key]
        if isinstance(v, bool) or not isinstance(v, (int, float)) or (integer and not isinstance(v, int)):
            raise self.fail(name, f"expected {'an integer' if integer else 'a number'}, got {v!r}")
        if not math.isfinite(v) or not lo <= v <= hi:
            raise self.fail(name, f"{v!r} is implausible (expected within [{lo:g}, {hi:g}])")
        return v

    def pose(self, data: dict, key: str, name: str) -> np.ndarray:
        v = data.get(key)
        if v is None:
            raise self.fail(name, "missing")
        try:
            t = np.asarray(v, dtype=float)
        except (TypeError, ValueError):
            raise self.fail(name, "expected a 4 x 4 matrix of numbers") from None
        if t.shape != (4, 4) or not is_rigid(t, atol=1e-5):
            raise self.fail(name, "not a 4 x 4 rigid transform")
        return t


def load_calibration(path: str) -> Calibration:
    """Read a calibration file and check it is complete and plausible."""
    import yaml

    ck = _Checker(path)
    try:
        with open(path) as f:
            data = yaml.load(f, Loader=getattr(yaml, "CSafeLoader", yaml.SafeLoader))
    except FileNotFoundError:
        raise CalibrationError(f"{path}: no such calibration file") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise CalibrationError(f"{path}: cannot be read ({type(exc).__name__})") from None
    except yaml.YAMLError:
        raise CalibrationError(f"{path}: not valid YAML") from None
    if not isinstance(data, dict):
        raise CalibrationError(f"{path}: not a calibration file (expected a mapping)")
    if data.get("format") != FORMAT:
        raise ck.fail("format", f"expected {FORMAT!r}, got {data.get('format')!r}")
    created_text = data.get("created")
    try:
        created = _dt.datetime.fromisoformat(str(created_text))
    except ValueError:
        raise ck.fail("created", f"not an ISO 8601 date: {created_text!r}") from None
    if created.tzinfo is None:
        raise ck.fail("created", "needs a time zone (UTC)")
    if created > _dt.datetime.now(_dt.timezone.utc) + _dt.timedelta(days=1):
        raise ck.fail("created", f"{created_text} lies in the future")
    source = data.get("source")
    if not isinstance(source, dict) or not source.get("kind") or not source.get("images"):
        raise ck.fail("source", "missing its kind or where the images came from")

    cam = ck.section(data, "camera")
    X = ck.pose(cam, "T_tool0_camera", "camera.T_tool0_camera")
    if np.linalg.norm(X[:3, 3]) > MAX_MOUNT_OFFSET_M:
        raise ck.fail("camera.T_tool0_camera", f"the camera is {np.linalg.norm(X[:3, 3]):.3f} m from the flange; implausible "
                      f"(more than {MAX_MOUNT_OFFSET_M} m)")
    intr = cam.get("intrinsics")
    if not isinstance(intr, dict):
        raise ck.fail("camera.intrinsics", "missing")
    w = ck.number(intr, "width", "camera.intrinsics.width", 16, 20000, integer=True)
    h = ck.number(intr, "height", "camera.intrinsics.height", 16, 20000, integer=True)
    fx = ck.number(intr, "fx", "camera.intrinsics.fx", 0.1 * w, 20.0 * w)
    fy = ck.number(intr, "fy", "camera.intrinsics.fy", 0.1 * h, 20.0 * h)
    if not 0.8 < fx / fy < 1.25:
        raise ck.fail("camera.intrinsics.fy", f"fx / fy = {fx / fy:.3f}: implausible pixels")
    cx = ck.number(intr, "cx", "camera.intrinsics.cx", 0.0, float(w))
    cy = ck.number(intr, "cy", "camera.intrinsics.cy", 0.0, float(h))
    dist = intr.get("distortion", [])
    if not isinstance(dist, list) or len(dist) not in (0, 4, 5, 8) or not all(
            isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) and abs(v) < 50 for v in dist):
        raise ck.fail("camera.intrinsics.distortion", "expected 0, 4, 5 or 8 finite coefficients")
    source_kind = cam.get("intrinsics_source")
    if source_kind not in ("camera", "calibrate"):
        raise ck.fail("camera.intrinsics_source", f"expected camera or calibrate, got {source_kind!r}")
    camera = CameraModel(int(w), int(h), float(fx), float(fy), float(cx), float(cy), tuple(float(v) for v in dist))

    wsd = ck.section(data, "workspace")
    T_bg = ck.pose(wsd, "T_base_grid", "workspace.T_base_grid")
    cell = ck.number(wsd, "cell_size_m", "workspace.cell_size_m", 1e-4, 0.05)
    grid = ck.number(wsd, "grid_size", "workspace.grid_size", 2, 1024, integer=True)
    tilt = math.degrees(math.acos(max(-1.0, min(1.0, T_bg[2, 2]))))
    if tilt > MAX_GRID_TILT_DEG:
        raise ck.fail("workspace.T_base_grid", f"the grid is tilted {tilt:.1f} degrees from the base's xy plane (at most "
                      f"{MAX_GRID_TILT_DEG:g})")
    if abs(T_bg[2, 3]) > MAX_TABLE_HEIGHT_M:
        raise ck.fail("workspace.T_base_grid", f"the grid lies {T_bg[2, 3]:.3f} m from the base's z = 0 (at most {MAX_TABLE_HEIGHT_M})")
    workspace = Workspace(T_bg, float(cell), int(grid))
    centre = workspace.grid_to_base(np.array([workspace.side_m / 2, workspace.side_m / 2, 0.0]))
    if np.linalg.norm(centre[:2]) > MAX_GRID_DISTANCE_M:
        raise ck.fail("workspace.T_base_grid", f"the grid's centre is {np.linalg.norm(centre[:2]):.2f} m from the base: out of reach")
    T_bb = ck.pose(wsd, "T_base_board", "workspace.T_base_board")
    normal = wsd.get("table_normal")
    table_h = wsd.get("table_height_m")
    if normal is not None:
        n = np.asarray(normal, dtype=float) if isinstance(normal, list) and len(normal) == 3 else None
        if n is None or not np.all(np.isfinite(n)) or abs(np.linalg.norm(n) - 1) > 1e-3 or n[2] < math.cos(math.radians(MAX_GRID_TILT_DEG)):
            raise ck.fail("workspace.table_normal", "expected a unit vector within a few degrees of vertical")
        table_h = ck.number(wsd, "table_height_m", "workspace.table_height_m", -MAX_TABLE_HEIGHT_M, MAX_TABLE_HEIGHT_M)
        normal = n
    elif table_h is not None:
        raise ck.fail("workspace.table_height_m", "given without workspace.table_normal")

    res = ck.section(data, "residuals")
    rp = res.get("reprojection_px")
    if not isinstance(rp, dict):
        raise ck.fail("residuals.reprojection_px", "missing")
    median = ck.number(rp, "median", "residuals.reprojection_px.median", 0.0, math.inf)
    if median > MAX_MEDIAN_REPROJECTION_PX:
        raise ck.fail("residuals.reprojection_px.median", f"{median:.2f} px: too large for a trustworthy calibration "
                      f"(at most {MAX_MEDIAN_REPROJECTION_PX})")
    per_view = res.get("per_view")
    if not isinstance(per_view, list) or len(per_view) < MIN_VIEWS:
        raise ck.fail("residuals.per_view", f"expected at least {MIN_VIEWS} views' residuals")
    for k, v in enumerate(per_view):
        if not isinstance(v, dict) or not isinstance(v.get("rms_px"), (int, float)):
            raise ck.fail(f"residuals.per_view[{k}]", "expected a mapping with rms_px")
    return Calibration(X, camera, source_kind, workspace, T_bb, normal, None if table_h is None else float(table_h), res, created,
                       source, path)


def require_calibration(path: str | None) -> Calibration:
    """What a real-hardware launch calls before any motion: a missing or invalid file is an error."""
    if not path:
        raise CalibrationError("moving real hardware needs a calibration file (run `npmo calibrate handeye --config FILE` "
                               "on the workcell and pass the file it writes)")
    return load_calibration(path)
