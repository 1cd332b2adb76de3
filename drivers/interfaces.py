"""The arm and depth-camera interfaces every backend implements (MuJoCo now, ur-rtde next).

Small on purpose (LeRobot's Robot/Camera, ur_rtde's control/receive split): connect, close,
state, a blocking Cartesian path move that reports how it ended, stop, and a depth read. Used as
context managers they always stop the arm and disconnect, whatever happened inside.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from typing import TYPE_CHECKING, Any, Self

import numpy as np

from .types import ArmState, CameraIntrinsics, ColorFrame, DepthFrame, MoveResult, Waypoint

if TYPE_CHECKING:  # frame_file imports this module
    from .frame_file import Distortion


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

    def __enter__(self) -> Self:
        self.connect()
        return self

    def __exit__(self, *exc: object) -> None:
        try:
            if self.is_connected:
                self.stop()
        finally:
            self.close()


class Camera(ABC):
    """What every camera backend shares: connect, close, and a context manager that always closes.

    Optional capability, with its default: :attr:`camera_info`."""

    @abstractmethod
    def connect(self) -> None: ...

    @abstractmethod
    def close(self) -> None: ...

    @property
    @abstractmethod
    def is_connected(self) -> bool: ...

    @property
    def camera_info(self) -> dict[str, Any] | None:
        """What a recording's meta.json says of this camera (model, serial, source, ...); None
        (the default) for a camera that says nothing of itself."""
        return None

    def __enter__(self) -> Self:
        self.connect()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class DepthCamera(Camera):
    """A depth camera. Optional capabilities, each with a default a camera without it keeps:
    :meth:`peek`, :attr:`depth_scale`, :attr:`distortion`, :attr:`last_units`."""

    @property
    @abstractmethod
    def intrinsics(self) -> CameraIntrinsics: ...

    @abstractmethod
    def read(self) -> DepthFrame:
        """One depth frame (float32 metres, 0 = invalid) with intrinsics and timestamp."""

    def peek(self) -> DepthFrame | None:
        """The frame :meth:`read` would return next, without using it up (a report that must not
        shift a recording's playback); None (the default) where the camera cannot (a live one)."""
        return None

    @property
    def depth_scale(self) -> float | None:
        """Metres per raw depth unit, where the camera delivers units (a RealSense's z16, a
        recording's PNGs); None (the default) for a camera that delivers metres only."""
        return None

    @property
    def distortion(self) -> Distortion | None:
        """The lens distortion as the camera states it; None (the default): not stated."""
        return None

    @property
    def last_units(self) -> np.ndarray | None:
        """The raw units (in :attr:`depth_scale`) of the last frame read, so a recording can keep
        them exactly; None (the default) for a camera that keeps none."""
        return None


class ColorCamera(Camera):
    """An RGB camera (the wrist camera's colour stream; in simulation, the same optical frame as depth)."""

    @abstractmethod
    def read(self) -> ColorFrame:
        """One RGB frame (uint8), with intrinsics where the camera knows them."""
