"""The hand-eye calibration at the real workcell: the procedure's :class:`~npmo.calibration.procedure.Rig`
over the UR3 (ur-rtde) and the wrist camera's colour stream (and its depth, aligned to colour).

``open_calibration_workcell(config)`` builds the backends from a validated ``backend: ur3`` runtime
config (the ``robot``, ``camera`` and ``safety`` sections) without touching the network:

- the arm is :func:`~npmo.runtime.workcell_session.make_arm`'s, so the controller's TCP is the
  pad, every path is checked against the safety limits and stopped on any fault, exactly as for
  ``npmo run``; its reachability check is :class:`ViewPathChecker`, not the runtime's
  :class:`~npmo.runtime.path_check.PathChecker`, which accepts only a tool pointing straight
  down (pushing) while calibration views tilt the camera by up to ``views.tilt_deg``;
- ``camera.driver: realsense``: one :class:`~npmo.drivers.realsense_camera.RealSenseColorDepthCamera`
  gives the colour frames and the depth frame, aligned to the colour optical frame;
  ``camera.driver: recorded``: a colour recording (``color_recording``) replayed in order, and the
  config's ``camera.recording`` as the depth (the emulator tests; re-solving a recorded session).

The rig moves only when the procedure asks (after the operator's confirmation), one straight
path per view.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from npmo.calibration.detection import CameraModel
from npmo.calibration.errors import CalibrationError
from npmo.calibration.robot_model import ToolDownIK, UR3Kinematics
from npmo.calibration.tool import ToolSpec
from npmo.calibration.transforms import invert, make_pose, pose_difference
from npmo.drivers.errors import DriverError, PathRejected
from npmo.drivers.interfaces import ColorCamera, DepthCamera
from npmo.drivers.limits import SafetyLimits, check_waypoints
from npmo.drivers.types import Waypoint
from npmo.drivers.ur_rtde_arm import URArm

from .config import ConfigError, RuntimeConfig
from .workcell_session import make_arm, tool_for

MOVE_ACCELERATION = 0.3  # m/s^2 between views (the simulated rig's)


class ViewPathChecker:
    """Reachability of a straight pad path in any orientation: inverse kinematics with the tool
    warm-started along the path (every ``step_m`` / ``step_rad``) from the arm's joints, joints
    in their limits, no collision of the arm, the tool and the table (the view planner's test).
    Same ``check`` signature as the runtime's PathChecker, so ``make_arm`` takes it."""

    def __init__(self, limits: SafetyLimits, tool: ToolSpec, step_m: float = 0.01, step_rad: float = 0.03):
        from scipy.spatial.transform import Rotation, Slerp

        self.limits, self.step_m, self.step_rad = limits, step_m, step_rad
        self._ik = ToolDownIK(tool)
        self._kin = UR3Kinematics(tool)
        self._rotation, self._slerp = Rotation, Slerp

    def check(self, waypoints: list[Waypoint], T_base_tcp_start: np.ndarray, q_start: np.ndarray) -> None:
        check_waypoints(waypoints, self.limits, start_position=np.asarray(T_base_tcp_start)[:3, 3])
        T_from, q = np.asarray(T_base_tcp_start, dtype=float), np.asarray(q_start, dtype=float)
        for k, wp in enumerate(waypoints):
            T_to = np.asarray(wp.T_base_tcp, dtype=float)
            dist, ang = pose_difference(T_from, T_to)
            n = max(1, int(math.ceil(max(dist / self.step_m, ang / self.step_rad))))
            slerp = self._slerp([0.0, 1.0], self._rotation.from_matrix(np.stack([T_from[:3, :3], T_to[:3, :3]])))
            for i in range(1, n + 1):
                u = i / n
                target = make_pose(slerp([u]).as_matrix()[0], (1 - u) * T_from[:3, 3] + u * T_to[:3, 3])
                res = self._ik.solve(target, q, max_iterations=60, tolerance=1e-4, orientation_tolerance=2e-3)
                if not res.converged:
                    raise PathRejected(f"waypoint {k}: {np.round(target[:3, 3], 4).tolist()} m is not reachable with the "
                                       f"tool (IK error {res.position_error_m * 1000:.1f} mm)")
                hits = self._kin.collisions(res.q)
                if hits:
                    raise PathRejected(f"waypoint {k}: at {np.round(target[:3, 3], 4).tolist()} m the arm would collide "
                                       f"({', '.join('-'.join(h) for h in hits[:3])})")
                q = res.q
            T_from = T_to


class WorkcellCalibrationRig:
    """The procedure's rig at the workcell. ``flange_pose`` is the controller's pad pose times the
    inverse of the tool offset (the controller's TCP), read at rest after each move; the joints
    are the controller's. Driver failures become :class:`CalibrationError` (one line), so the
    procedure still takes the arm back to its start pose."""

    def __init__(self, arm: URArm, color: ColorCamera, depth: DepthCamera | None, tool: ToolSpec, source: str = ""):
        self.arm, self.color, self.depth, self.tool = arm, color, depth, tool
        self.source = source or "workcell"
        self._T_pad_tool0 = invert(tool.T_tool0_pad())
        self._start: np.ndarray | None = None
        self._views_moved = 0

    def _state(self):
        try:
            return self.arm.state()
        except DriverError as exc:
            raise CalibrationError(f"reading the arm: {exc}") from None

    def joint_positions(self) -> np.ndarray:
        return np.asarray(self._state().q, dtype=float)

    def pad_pose(self) -> np.ndarray:
        T = np.asarray(self._state().T_base_tcp, dtype=float)
        if self._start is None:
            self._start = T.copy()
        return T

    def flange_pose(self) -> np.ndarray:
        return np.asarray(self._state().T_base_tcp, dtype=float) @ self._T_pad_tool0

    def _what(self, T_base_pad: np.ndarray) -> str:
        if self._start is not None and self._views_moved and np.allclose(T_base_pad, self._start, atol=1e-9):
            return "the way back to the start pose"
        return f"view {self._views_moved}"

    def move_pad(self, T_base_pad: np.ndarray, speed: float) -> float:
        what = self._what(T_base_pad)
        path = [Waypoint(np.asarray(T_base_pad, dtype=float), speed=speed, acceleration=MOVE_ACCELERATION)]
        try:  # a path refused at start while the script restarts is retried by URArm itself
            result = self.arm.move_path(path)
        except PathRejected as exc:
            raise CalibrationError(f"{what}: the arm refused the move: {exc}") from None
        except DriverError as exc:
            raise CalibrationError(f"{what}: {exc}") from None
        if not result.reached:
            raise CalibrationError(f"{what}: the arm did not arrive: the move ended {result.outcome.value}: {result.reason}")
        if what.startswith("view"):
            self._views_moved += 1
        return float(result.duration_s)

    def capture(self) -> tuple[np.ndarray, CameraModel | None]:
        try:
            frame = self.color.read()
        except DriverError as exc:
            raise CalibrationError(f"the colour camera: {exc}") from None
        k = None if frame.intrinsics is None else CameraModel.from_intrinsics(frame.intrinsics, frame.distortion)
        return frame.image, k

    def capture_depth(self) -> tuple[np.ndarray, CameraModel] | None:
        if self.depth is None:
            return None
        try:
            frame = self.depth.read()
        except DriverError as exc:
            raise CalibrationError(f"the depth camera: {exc}") from None
        return frame.depth, CameraModel.from_intrinsics(frame.intrinsics)


@dataclass
class CalibrationWorkcell:
    config: RuntimeConfig
    tool: ToolSpec
    arm: URArm
    color: ColorCamera
    depth: DepthCamera | None
    source: str

    def connect(self) -> None:
        """Arm first, then the cameras (each under its own timeouts); on failure all are closed."""
        try:  # BaseException: a Ctrl-C or a camera library's own error must not leave the arm connected
            self.arm.connect()
            self.color.connect()
            if self.depth is not None:
                self.depth.connect()
        except BaseException:
            self.close()
            raise

    def close(self) -> None:
        try:
            self.arm.close()
        finally:
            try:
                self.color.close()
            finally:
                if self.depth is not None:
                    self.depth.close()

    def rig(self) -> WorkcellCalibrationRig:
        return WorkcellCalibrationRig(self.arm, self.color, self.depth, self.tool, self.source)


def open_calibration_workcell(config: RuntimeConfig, color_recording: str | None = None,
                              client_log_path: str | None = None) -> CalibrationWorkcell:
    """The arm and cameras for calibrating at the workcell ``config`` describes; no connection yet.
    Raises ConfigError (one line) for a config that cannot calibrate."""
    if config.backend != "ur3":
        raise ConfigError(f"{config.source}: backend: {config.backend!r} is not a real workcell (want ur3)")
    tool = tool_for(config)
    arm = make_arm(config, ViewPathChecker(config.safety, tool), client_log_path)  # type: ignore[arg-type]
    c = config.camera_section()
    host = config.robot_section().host
    if c.driver == "recorded":
        from npmo.drivers.recorded_camera import RecordedColorCamera, RecordedDepthCamera

        if not color_recording:
            raise ConfigError(f"{config.source}: camera.driver: recorded: calibrating needs the colour frames too "
                              "(--color-recording NAME.frames)")
        color: ColorCamera = RecordedColorCamera(color_recording, at_end="error")
        depth: DepthCamera | None = RecordedDepthCamera(c.recording, at_end="error") if c.recording else None
        source = f"workcell: UR3 at {host}, colour frames replayed from {color_recording}" + (
            f", depth from {c.recording}" if c.recording else "")
    else:
        from npmo.drivers.realsense_camera import RealSenseColorDepthCamera

        if color_recording:
            raise ConfigError(f"{config.source}: camera.driver: {c.driver}: --color-recording is only for camera.driver: recorded")
        device = RealSenseColorDepthCamera(serial=c.serial, width=c.width, height=c.height, fps=c.fps,
                                           frame_timeout_s=c.frame_timeout_s)
        color, depth = device.color, device.depth
        source = (f"workcell: UR3 at {host}, RealSense {c.serial or '(the only one)'} colour {c.width} x {c.height} "
                  "with depth aligned to colour")
    return CalibrationWorkcell(config, tool, arm, color, depth, source)
