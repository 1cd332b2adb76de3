"""npmo.drivers: the arm and camera interfaces, their value types, safety limits, backends."""

from .errors import ControllerTimeout, DriverError, NotConnectedError, PathRejected
from .interfaces import Arm, ColorCamera, DepthCamera
from .limits import SafetyLimits, check_waypoints
from .types import (ArmMode, ArmState, CameraIntrinsics, ColorFrame, DepthFrame, MotionTrace, MoveOutcome, MoveResult,
                    SafetyFlags, Waypoint)

__all__ = [
    "Arm", "ArmMode", "ArmState", "CameraIntrinsics", "ColorCamera", "ColorFrame", "ControllerTimeout", "DepthCamera", "DepthFrame",
    "DriverError", "MotionTrace", "MoveOutcome", "MoveResult", "NotConnectedError", "PathRejected", "SafetyFlags",
    "SafetyLimits", "Waypoint", "check_waypoints",
]
