"""Cameras that play a recording back (the project's ``NAME.frames/`` formats, see
:mod:`npmo.drivers.frame_file`): depth (:class:`RecordedDepthCamera`) and colour
(:class:`RecordedColorCamera`), for tests, and for rerunning perception or a calibration's solve
on frames a workcell saw."""

from __future__ import annotations

import os

from .errors import DriverError, NotConnectedError
from .frame_file import ColorFrameReader, Distortion, FrameFileReader
from .interfaces import ColorCamera, DepthCamera
from .types import CameraIntrinsics, ColorFrame, DepthFrame

AT_END = ("hold", "error")


class RecordedDepthCamera(DepthCamera):
    """Serves a recording's frames in order, with the recorded intrinsics and timestamps.

    Past the last frame, ``at_end="hold"`` keeps returning the last one (a camera looking at a
    scene that no longer changes); ``at_end="error"`` raises a DriverError."""

    def __init__(self, path: str | os.PathLike, at_end: str = "hold"):
        if at_end not in AT_END:
            raise ValueError(f"at_end must be one of {', '.join(AT_END)}, got {at_end!r}")
        self.path = str(path)
        self.at_end = at_end
        self._reader: FrameFileReader | None = None
        self._next = 0
        self._last: DepthFrame | None = None

    def connect(self) -> None:
        """Open the recording and check every frame's PNG (idempotent; restarts nowhere)."""
        if self._reader is None:
            reader = FrameFileReader(self.path).validate()
            if len(reader) == 0:
                raise DriverError(f"recording {self.path} holds no frames")
            self._reader = reader

    def close(self) -> None:
        self._reader = None

    @property
    def is_connected(self) -> bool:
        return self._reader is not None

    def _open(self) -> FrameFileReader:
        if self._reader is None:
            raise NotConnectedError(f"the recorded camera ({self.path}) is not connected; call connect() first")
        return self._reader

    @property
    def intrinsics(self) -> CameraIntrinsics:
        return self._open().intrinsics

    @property
    def depth_scale(self) -> float:
        return self._open().depth_scale

    @property
    def distortion(self) -> Distortion:
        return self._open().info.distortion

    @property
    def camera_info(self) -> dict:
        return {**self._open().info.camera, "played_from": self.path}

    @property
    def frames_read(self) -> int:
        return self._next

    def __len__(self) -> int:
        return len(self._open())

    def rewind(self) -> None:
        self._next = 0
        self._last = None

    def peek(self) -> DepthFrame:
        """The frame ``read`` would return next, without using it up (for reports that must not
        shift the playback)."""
        reader = self._open()
        if self._next >= len(reader):
            if self._last is None or self.at_end == "error":
                raise DriverError(f"recording {self.path} has no more frames ({self._next} read)")
            return self._last
        return reader.frame(self._next)

    def read(self) -> DepthFrame:
        reader = self._open()
        if self._next >= len(reader):
            if self.at_end == "error":
                raise DriverError(f"recording {self.path} has no more frames ({self._next} read)")
            assert self._last is not None
            return self._last
        self._last = reader.frame(self._next)
        self._next += 1
        return self._last


class RecordedColorCamera(ColorCamera):
    """Serves a colour recording's frames in order, with the recorded intrinsics (None where the
    camera reported none), distortion, timestamps and poses. ``at_end`` as for depth; a calibration
    replays with ``"error"`` so a recording that does not match the views shows at once."""

    def __init__(self, path: str | os.PathLike, at_end: str = "hold"):
        if at_end not in AT_END:
            raise ValueError(f"at_end must be one of {', '.join(AT_END)}, got {at_end!r}")
        self.path = str(path)
        self.at_end = at_end
        self._reader: ColorFrameReader | None = None
        self._next = 0
        self._last: ColorFrame | None = None

    def connect(self) -> None:
        """Open the recording and check every frame's PNG header (idempotent)."""
        if self._reader is None:
            reader = ColorFrameReader(self.path).validate()
            if len(reader) == 0:
                raise DriverError(f"recording {self.path} holds no frames")
            self._reader = reader

    def close(self) -> None:
        self._reader = None

    @property
    def is_connected(self) -> bool:
        return self._reader is not None

    def _open(self) -> ColorFrameReader:
        if self._reader is None:
            raise NotConnectedError(f"the recorded camera ({self.path}) is not connected; call connect() first")
        return self._reader

    @property
    def intrinsics(self) -> CameraIntrinsics | None:
        return self._open().info.intrinsics

    @property
    def camera_info(self) -> dict:
        return {**self._open().info.camera, "played_from": self.path}

    @property
    def frames_read(self) -> int:
        return self._next

    def __len__(self) -> int:
        return len(self._open())

    def read(self) -> ColorFrame:
        reader = self._open()
        if self._next >= len(reader):
            if self.at_end == "error":
                raise DriverError(f"recording {self.path} has no more frames ({self._next} read)")
            assert self._last is not None
            return self._last
        self._last = reader.frame(self._next)
        self._next += 1
        return self._last
