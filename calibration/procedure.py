"""The hand-eye calibration procedure, from planned views to a located workspace, over a ``Rig``.

The rig is whatever moves the arm and reads the camera: the simulated workcell or the real one
(adapters live with their backends; this module imports no driver). The procedure:

1. read where the arm is, plan the views (``view_planning``) from the nominal board pose and
   nominal mount, and ask ``confirm`` (the operator, on hardware) before any motion;
2. at each view: move, read the flange pose at rest, capture an RGB image, detect the board; a
   view that sees less than ``min_corner_fraction`` of the corners is dropped (the first view
   failing stops the procedure at once: the board is not where the configuration says); at the
   first view also read a depth frame for the table;
3. intrinsics from the camera, or calibrated from the same detections; PnP per view;
4. hand-eye solve and refinement (``handeye``); the table plane from the depth frame around the
   board, and the grid located from the board's pose (``table_plane``);
5. return to the start pose, whatever happened.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Callable, Protocol

import numpy as np

from .detection import BoardDetection, CameraModel, board_pose, calibrate_intrinsics, detect_board
from .errors import CalibrationError
from .handeye import HandEyeSolution, View, solve_hand_eye
from .handeye_config import HandEyeConfig
from .table_plane import TablePlane, WorkspaceFit, fit_table_plane, locate_workspace
from .transforms import invert
from .view_planning import PlannedView, ViewPlanner


class Rig(Protocol):
    source: str  # where the images come from, for the calibration file

    def joint_positions(self) -> np.ndarray: ...

    def pad_pose(self) -> np.ndarray:
        """``T_base_pad`` now."""

    def flange_pose(self) -> np.ndarray:
        """``T_base_tool0`` as measured (at rest)."""

    def move_pad(self, T_base_pad: np.ndarray, speed: float) -> float:
        """Move the pad there in a straight line; block; return the motion's duration (s). Raise
        CalibrationError when it did not arrive."""

    def capture(self) -> tuple[np.ndarray, CameraModel | None]:
        """An RGB uint8 image and the camera's intrinsics (None where it reports none)."""

    def capture_depth(self) -> tuple[np.ndarray, CameraModel] | None:
        """A depth frame (float32 m, 0 invalid) in the same optical frame, or None."""


@dataclass
class CapturedView:
    plan: PlannedView
    T_base_tool0: np.ndarray
    image: np.ndarray
    detection: BoardDetection
    dropped: str | None = None


@dataclass
class HandEyeOutcome:
    solution: HandEyeSolution
    workspace: WorkspaceFit
    table: TablePlane | None
    camera_source: str  # "camera" | "calibrate"
    planned: list[PlannedView]
    captured: list[CapturedView]
    motion_seconds: float
    wall_seconds: float
    intrinsics_rms_px: float | None = None
    notes: list[str] = field(default_factory=list)
    source: str = ""  # the rig's: where the images came from


def _camera_for_planning(config: HandEyeConfig, image: np.ndarray, k: CameraModel | None) -> CameraModel:
    if k is not None:
        return k
    h, w = image.shape[:2]
    f = (h / 2.0) / math.tan(math.radians(config.nominal_fovy_deg) / 2.0)
    return CameraModel(w, h, f, f, (w - 1) / 2.0, (h - 1) / 2.0)


def run_handeye(config: HandEyeConfig, rig: Rig, confirm: Callable[[list[PlannedView]], bool] | None = None,
                progress: Callable[[int, int, str], None] | None = None, planner: ViewPlanner | None = None) -> HandEyeOutcome:
    """Run the whole procedure on ``rig``; raises :class:`CalibrationError` with the reason when
    the data cannot give a trustworthy calibration."""
    t_wall = time.perf_counter()
    q0 = rig.joint_positions()
    T_pad0 = rig.pad_pose()
    image0, k0 = rig.capture()
    plan_camera = _camera_for_planning(config, image0, k0)
    planner = planner or ViewPlanner(config.board, plan_camera, config.nominal_mount, settings=config.views)
    planned = planner.plan(config.T_base_board_nominal(), q0, T_pad0, config.solver)
    if confirm is not None and not confirm(planned):
        raise CalibrationError("cancelled by the operator; the arm did not move")

    need = max(6, int(math.ceil(config.min_corner_fraction * config.board.num_corners)))
    captured: list[CapturedView] = []
    depth = None
    camera_reported: CameraModel | None = k0
    motion = 0.0
    moved = False
    try:
        for n, view in enumerate(planned):
            if progress:
                progress(n, len(planned), "moving")
            motion += rig.move_pad(view.T_base_pad, config.views.speed_m_s)
            moved = True
            A = rig.flange_pose()
            image, k = rig.capture()
            camera_reported = k if k is not None else camera_reported
            det = detect_board(image, config.board)
            cv = CapturedView(view, A, image, det)
            if det.count < need:
                cv.dropped = f"{det.count} of {config.board.num_corners} corners found (at least {need} needed)"
                if n == 0:
                    raise CalibrationError(f"the board was not found from the first view ({cv.dropped}): is it at "
                                           "board.origin_in_grid_m on the nominal workspace, and the nominal mount right?")
            if n == 0:
                depth = rig.capture_depth()
            captured.append(cv)
            if progress:
                progress(n + 1, len(planned), "captured" if cv.dropped is None else "dropped")
    finally:
        if moved:
            try:
                motion += rig.move_pad(T_pad0, config.views.speed_m_s)
            except CalibrationError:
                pass  # the original error matters more; the operator sees where the arm stopped

    usable = [c for c in captured if c.dropped is None]
    notes: list[str] = []
    intr_rms = None
    if config.intrinsics == "camera":
        if camera_reported is None:
            raise CalibrationError("camera.intrinsics is 'camera' but the camera reports none; set it to 'calibrate'")
        camera = camera_reported
    else:
        h, w = image0.shape[:2]
        camera, intr_rms = calibrate_intrinsics([c.detection for c in usable], w, h, config.distortion_terms)
    views = []
    for c in usable:
        try:
            T_cb, err = board_pose(c.detection, camera)
        except CalibrationError as exc:
            c.dropped = f"no board pose: {exc}"
            continue
        views.append(View(c.T_base_tool0, c.detection, T_cb, c.plan.index))
    solution = solve_hand_eye(views, camera, config.solver, refine_intrinsics=config.intrinsics == "calibrate")

    table = None
    if depth is not None:
        depth_image, depth_camera = depth
        A0 = captured[0].T_base_tool0
        T_bc = A0 @ solution.T_tool0_camera
        T_cb = invert(T_bc) @ solution.T_base_board
        b = config.board
        margin = 0.02  # the plate's border and a little more
        outline = np.array([[-margin, -margin, 0], [b.width_m + margin, -margin, 0], [b.width_m + margin, b.height_m + margin, 0],
                            [-margin, b.height_m + margin, 0]])
        poly = depth_camera.project(outline @ T_cb[:3, :3].T + T_cb[:3, 3])
        table = fit_table_plane(depth_image, depth_camera, T_bc, exclude_polygon_px=poly)
    else:
        notes.append("no depth frame: the grid's plane is the board's")
    ws = locate_workspace(solution.T_base_board, config.placement, config.board, config.nominal_workspace.cell_size,
                          config.nominal_workspace.grid_size, table)
    if table is not None and (abs(ws.board_above_table_mm) > 5.0 or ws.board_table_angle_deg > 2.0):
        raise CalibrationError(f"the board and the table disagree: the board lies {ws.board_above_table_mm:.1f} mm above the "
                               f"depth plane and {ws.board_table_angle_deg:.2f} degrees from it (is board.thickness_m right, "
                               "the board flat on the table?)")
    return HandEyeOutcome(solution, ws, table, config.intrinsics, planned, captured, motion, time.perf_counter() - t_wall,
                          intr_rms, notes, rig.source)


def outcome_to_calibration(outcome: HandEyeOutcome, config: HandEyeConfig, kind: str, images: str,
                           now=None):
    """The :class:`~npmo.calibration.calibration_file.Calibration` recording ``outcome``."""
    import datetime as dt

    from .calibration_file import Calibration

    s = outcome.solution
    ws = outcome.workspace
    table = outcome.table
    centre = ws.workspace.grid_to_base(np.array([ws.workspace.side_m / 2, ws.workspace.side_m / 2, 0.0]))
    residuals = {
        "reprojection_px": {"median": s.reprojection_px_median, "rms": s.reprojection_px_rms, "max": s.reprojection_px_max},
        "mount_std": {"translation_mm": s.translation_std_mm, "rotation_deg": s.rotation_std_deg},
        "method": s.method,
        "methods": {m.name: (None if m.T_tool0_camera is None else float(m.reprojection_rms_px)) for m in s.methods},
        "rotation_span_deg": s.rotation_span_deg,
        "axis_spread": s.axis_spread,
        "per_view": [{"view": v.index, "corners": v.corners, "rms_px": v.rms_px, "max_px": v.max_px,
                      "board_offset_mm": v.board_offset_mm, "board_offset_deg": v.board_offset_deg} for v in s.per_view],
        "dropped_views": [{"view": c.plan.index, "reason": c.dropped} for c in outcome.captured if c.dropped]
        + [{"view": i, "reason": r} for i, r in s.dropped_views],
        "board_above_table_mm": None if table is None else ws.board_above_table_mm,
        "board_table_angle_deg": None if table is None else ws.board_table_angle_deg,
        "table_fit_rms_mm": None if table is None else table.rms_m * 1000.0,
        "intrinsics_rms_px": outcome.intrinsics_rms_px,
        "motion_seconds": outcome.motion_seconds,
    }
    residuals = _plain(residuals)
    source = {"kind": kind, "images": images, "config": config.path, "views": s.views, "backend": config.backend,
              "board": config.board.key()}
    return Calibration(
        T_tool0_camera=s.T_tool0_camera, camera=s.camera, intrinsics_source=outcome.camera_source, workspace=ws.workspace,
        T_base_board=s.T_base_board, table_normal=None if table is None else table.normal,
        table_height_m=None if table is None else table.height_at(centre[0], centre[1]), residuals=residuals,
        created=now or dt.datetime.now(dt.timezone.utc), source=source)


def _plain(v):
    """numpy scalars to Python ones, recursively (for YAML)."""
    if isinstance(v, dict):
        return {k: _plain(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_plain(x) for x in v]
    if isinstance(v, np.generic):
        return v.item()
    return v
