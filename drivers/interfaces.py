"""The arm and depth-camera interfaces every backend implements (MuJoCo now, ur-rtde next).

Small on purpose (LeRobot's Robot/Camera, ur_rtde's control/receive split): connect, close,
state, a blocking Cartesian path move that reports how it ended, stop, and a depth read. Used as
context managers they always stop the arm and disconnect, whatever happened inside.
"""

from __future__ import annotations

from abc import ABC, abstractmethod

from .types import ArmState, CameraIntrinsics, ColorFrame, DepthFrame, MoveResult, Waypoint


class Arm(ABC):
    @abstractmethod
    def connect(self) -> None:
        """Open the connection (idempotent)."""

    @abstractmethod
    def close(self) -> None:
        """Stop any motion, then disconnect (idempotent, never raises for an unconnected arm)."""

    @property
    @abstractmethod
    def is_connected(self) -> bool: ...

    @abstractmethod
    def state(self) -> ArmState:
        """The latest state; raises NotConnectedError when not connected."""

    @abstractmethod
    def move_path(self, waypoints: list[Waypoint]) -> MoveResult:
        """Move the TCP through ``waypoints``, blocking until the path ends, however it ends.

        The path is checked against the safety limits first: a path that breaks one raises
        PathRejected and nothing moves.
        """

    @abstractmethod
    def stop(self) -> None:
        """Decelerate to a halt now (safe to call from another thread, or when idle)."""

    def clear_fault(self) -> None:
        """Clear a controller fault so the arm can move again (the cycle's RECOVER calls it after
        stopping the arm). Never unlocks a protective or emergency stop: that is the operator's.
        By default nothing to clear; a backend whose faults need clearing overrides it."""

    def __enter__(self) -> "Arm":
        self.connect()
        return self

    def __exit__(self, *exc) -> None:
        try:
            if self.is_connected:
                self.stop()
        finally:
            self.close()


class Camera(ABC):
    """What every camera backend shares: connect, close, and a context manager that always closes."""

    @abstractmethod
    def connect(self) -> None: ...

    @abstractmethod
    def close(self) -> None: ...

    @property
    @abstractmethod
    def is_connected(self) -> bool: ...

    def __enter__(self):
        self.connect()
        return self

    def __exit__(self, *exc) -> None:
        self.close()


class DepthCamera(Camera):
    @property
    @abstractmethod
    def intrinsics(self) -> CameraIntrinsics: ...

    @abstractmethod
    def read(self) -> DepthFrame:
        """One depth frame (float32 metres, 0 = invalid) with intrinsics and timestamp."""


class ColorCamera(Camera):
    """An RGB camera (the wrist camera's colour stream; in simulation, the same optical frame as depth)."""

    @abstractmethod
    def read(self) -> ColorFrame:
        """One RGB frame (uint8), with intrinsics where the camera knows them."""
