"""Cameras that play a recording back (the project's ``NAME.frames/`` formats, see
:mod:`npmo.drivers.frame_file`): depth (:class:`RecordedDepthCamera`) and colour
(:class:`RecordedColorCamera`), for tests, and for rerunning perception or a calibration's solve
on frames a workcell saw. Both are a ``_RecordedCamera``: opening, playback order and the
``at_end`` rule live there, once. A depth recording made from an RGB-D camera replays its frames
with their colour (``DepthFrame.color``); ``color=False`` replays the depth alone, as a camera
without colour would give it."""

from __future__ import annotations

import os
from typing import Any

from npmo.quoting import shown

from .errors import DriverError, NotConnectedError
from .frame_file import ColorFrameReader, Distortion, FrameFileReader
from .interfaces import ColorCamera, DepthCamera
from .types import CameraIntrinsics, DepthFrame

AT_END = ("hold", "error")


class _RecordedCamera:
    """What both recorded cameras share: the recording opened (and every frame's PNG header
    checked) at connect, its frames served in order, and the ``at_end`` rule past the last one.
    A subclass names its reader (``_reader_type``) and what the recording says of the camera."""

    _reader_type: Any  # FrameFileReader or ColorFrameReader

    def __init__(self, path: str | os.PathLike, at_end: str = "hold"):
        if at_end not in AT_END:
            raise ValueError(f"at_end must be one of {', '.join(AT_END)}, got {shown(at_end)}")
        self.path = str(path)
        self.at_end = at_end
        self._reader: Any = None
        self._next = 0
        self._last: Any = None

    def connect(self) -> None:
        """Open the recording and check every frame's PNG header (idempotent; the playback does not restart)."""
        if self._reader is None:
            reader = self._reader_type(self.path).validate()
            if len(reader) == 0:
                raise DriverError(f"recording {self.path} holds no frames")
            self._reader = reader

    def close(self) -> None:
        self._reader = None

    @property
    def is_connected(self) -> bool:
        return self._reader is not None

    def _open(self) -> Any:
        if self._reader is None:
            raise NotConnectedError(f"the recorded camera ({self.path}) is not connected; call connect() first")
        return self._reader

    @property
    def camera_info(self) -> dict:
        return {**self._open().info.camera, "played_from": self.path}

    @property
    def frames_read(self) -> int:
        return self._next

    def __len__(self) -> int:
        return len(self._open())

    def _past_the_end(self) -> Any:
        """What a read past the last frame gets: the last frame again ("hold"), or a DriverError."""
        if self._last is None or self.at_end == "error":
            raise DriverError(f"recording {self.path} has no more frames ({self._next} read)")
        return self._last

    def read(self) -> Any:
        """The next frame (a DepthFrame or a ColorFrame); past the last, as ``at_end`` says."""
        reader = self._open()
        if self._next >= len(reader):
            return self._past_the_end()
        self._last = self._frame(reader, self._next)
        self._next += 1
        return self._last

    def _frame(self, reader: Any, i: int) -> Any:
        """Frame ``i`` of ``reader``, as this camera serves it."""
        return reader.frame(i)


class RecordedDepthCamera(_RecordedCamera, DepthCamera):
    """Serves a recording's frames in order, with the recorded intrinsics and timestamps.

    Past the last frame, ``at_end="hold"`` keeps returning the last one (a camera looking at a
    scene that no longer changes); ``at_end="error"`` raises a DriverError. Frames recorded with
    colour come with it; ``color=False`` serves depth only."""

    _reader_type = FrameFileReader
    _reader: FrameFileReader | None

    def __init__(self, path: str | os.PathLike, at_end: str = "hold", color: bool = True):
        super().__init__(path, at_end)
        self.with_color = bool(color)

    def _frame(self, reader: Any, i: int) -> DepthFrame:
        return reader.frame(i, color=self.with_color)

    @property
    def intrinsics(self) -> CameraIntrinsics:
        return self._open().intrinsics

    @property
    def depth_scale(self) -> float:
        return self._open().depth_scale

    @property
    def distortion(self) -> Distortion:
        return self._open().info.distortion

    def peek(self) -> DepthFrame:
        """The frame ``read`` would return next, without using it up (for reports that must not
        shift the playback)."""
        reader = self._open()
        if self._next >= len(reader):
            return self._past_the_end()
        return self._frame(reader, self._next)


class RecordedColorCamera(_RecordedCamera, ColorCamera):
    """Serves a colour recording's frames in order, with the recorded intrinsics (None where the
    camera reported none), distortion, timestamps and poses. ``at_end`` as for depth; a calibration
    replays with ``"error"`` so a recording that does not match the views shows at once."""

    _reader_type = ColorFrameReader
    _reader: ColorFrameReader | None

    @property
    def intrinsics(self) -> CameraIntrinsics | None:
        return self._open().info.intrinsics
