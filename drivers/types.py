"""Value types of the arm and camera interfaces (SI units, 4 x 4 poses ``T_<parent>_<child>``)."""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import Enum

import numpy as np


class ArmMode(Enum):
    DISCONNECTED = "disconnected"
    IDLE = "idle"  # powered, brakes released, not moving
    MOVING = "moving"
    STOPPED = "stopped"  # halted by a stop, a protective stop or a fault; see SafetyFlags


@dataclass(frozen=True)
class SafetyFlags:
    protective_stop: bool = False
    emergency_stop: bool = False
    fault: bool = False

    @property
    def ok(self) -> bool:
        return not (self.protective_stop or self.emergency_stop or self.fault)


@dataclass(frozen=True)
class ArmState:
    """What the controller reports: TCP (pad) pose, joints, mode, safety flags, its timestamp."""

    T_base_tcp: np.ndarray  # (4, 4)
    q: np.ndarray  # (6,) rad
    qd: np.ndarray  # (6,) rad/s
    mode: ArmMode
    safety: SafetyFlags
    timestamp: float  # s, controller clock
    tcp_force: np.ndarray = field(default_factory=lambda: np.zeros(3))  # N, contact force at the TCP


@dataclass(frozen=True)
class Waypoint:
    """A Cartesian target for the TCP, reached at ``speed`` (m/s) with ``acceleration`` (m/s^2);
    ``blend`` (m) lets the path round this corner instead of stopping at it. ``press_force`` (N):
    on the way to this waypoint the tool is compliant along its axis and presses with this force
    (the UR's force mode; the sim's plunger), None: position control only."""

    T_base_tcp: np.ndarray
    speed: float = 0.05
    acceleration: float = 0.5
    blend: float = 0.0
    press_force: float | None = None


class MoveOutcome(Enum):
    REACHED = "reached"
    STOPPED = "stopped"  # stop() was called
    PROTECTIVE_STOP = "protective_stop"  # a contact force, joint torque or workspace limit tripped
    FAULT = "fault"  # the controller failed (lost connection, IK failure mid-path, ...)
    # A force-mode press lost the surface it pressed (the pad dropped past the press's travel: it
    # slid off the top of a part that stopped): the arm stopped, still low, and is otherwise fine.
    PRESS_LOST = "press_lost"


@dataclass(frozen=True)
class MotionTrace:
    """What the arm did during a move, sampled at a fixed rate (for recordings and tracking checks)."""

    t: np.ndarray  # (m,) s, controller clock
    tcp_commanded: np.ndarray  # (m, 3) m, base frame
    tcp_measured: np.ndarray  # (m, 3) m, base frame
    q: np.ndarray  # (m, 6) rad

    @classmethod
    def empty(cls) -> "MotionTrace":
        return cls(np.zeros(0), np.zeros((0, 3)), np.zeros((0, 3)), np.zeros((0, 6)))


@dataclass(frozen=True)
class MoveResult:
    outcome: MoveOutcome
    reason: str
    duration_s: float
    waypoints_done: int
    final_state: ArmState | None = None
    tracking_rms_m: float | None = None  # commanded vs measured TCP position, where measured
    trace: MotionTrace | None = None  # where the backend samples the motion

    @property
    def reached(self) -> bool:
        return self.outcome is MoveOutcome.REACHED


@dataclass(frozen=True)
class CameraIntrinsics:
    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float

    def matrix(self) -> np.ndarray:
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    @classmethod
    def from_fov(cls, width: int, height: int, fovy_deg: float) -> "CameraIntrinsics":
        """Square pixels, principal point at the centre, vertical field of view ``fovy_deg``."""
        fy = (height / 2.0) / np.tan(np.deg2rad(fovy_deg) / 2.0)
        return cls(width, height, float(fy), float(fy), (width - 1) / 2.0, (height - 1) / 2.0)


@dataclass(frozen=True)
class DepthFrame:
    """Planar depth (z along the optical axis) in metres, float32, 0 where invalid; with the colour
    aligned to it where the camera gives colour (an RGB-D frame)."""

    depth: np.ndarray  # (H, W) float32
    intrinsics: CameraIntrinsics
    timestamp: float
    T_base_camera: np.ndarray | None = None  # where the backend knows it (simulation); else from arm + mount
    # Colour aligned to the depth (an RGB-D camera's colour stream registered to the depth pixels:
    # the same intrinsics, one optical frame): (H, W, 3) uint8 RGB, and when it was exposed. None: the
    # camera gives no colour (perception then works on depth alone).
    color: np.ndarray | None = None
    color_timestamp: float | None = None


@dataclass(frozen=True)
class ColorFrame:
    """An RGB image (H, W, 3) uint8 with its timestamp; ``intrinsics`` (and ``distortion``, OpenCV
    order) where the camera reports them, None where it does not (then calibration measures them)."""

    image: np.ndarray  # (H, W, 3) uint8, RGB
    timestamp: float
    intrinsics: CameraIntrinsics | None = None
    distortion: tuple[float, ...] = ()
    T_base_camera: np.ndarray | None = None  # where the backend knows it (simulation)
