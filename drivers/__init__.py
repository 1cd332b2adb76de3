"""npmo.drivers: the arm and camera interfaces, their value types, safety limits, backends."""

from .errors import ControllerTimeout, DriverError, NotConnectedError, PathRejected
from .frame_file import FrameFileError, FrameFileReader, FrameFileWriter, RecordingDepthCamera, read_frame_file
from .interfaces import Arm, ColorCamera, DepthCamera
from .limits import SafetyLimits, check_waypoints
from .realsense_camera import CameraTimeout, RealSenseDepthCamera
from .recorded_camera import RecordedDepthCamera
from .types import (ArmMode, ArmState, CameraIntrinsics, ColorFrame, DepthFrame, MotionTrace, MoveOutcome, MoveResult,
                    SafetyFlags, Waypoint)

__all__ = [
    "Arm", "ArmMode", "ArmState", "CameraIntrinsics", "CameraTimeout", "ColorCamera", "ColorFrame", "ControllerTimeout",
    "DepthCamera", "DepthFrame", "DriverError", "FrameFileError", "FrameFileReader", "FrameFileWriter", "MotionTrace",
    "MoveOutcome", "MoveResult", "NotConnectedError", "PathRejected", "RealSenseDepthCamera", "RecordedDepthCamera",
    "RecordingDepthCamera", "SafetyFlags", "SafetyLimits", "Waypoint", "check_waypoints", "read_frame_file",
]
