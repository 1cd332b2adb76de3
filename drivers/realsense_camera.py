"""The Intel RealSense wrist camera behind :class:`~npmo.drivers.DepthCamera`, through ``pyrealsense2``.

``pyrealsense2`` is the optional ``realsense`` extra (``pip install -e .[realsense]``): it is
imported when a camera connects, never at import of this module. D415/D435 work with current
librealsense releases; an SR300 needs librealsense 2.50 or older (built by hand).

Every librealsense call goes through the module object ``rs`` (the real ``pyrealsense2`` unless
one is injected), which is the seam the tests use: a fake ``rs`` serving recorded z16 frames.

Depth is delivered as the sensor gave it: z16 units times the device's depth scale, as float32
metres, 0 (no return, a hole) stays 0. No librealsense post-processing filter (hole filling,
spatial, temporal) is applied: perception sees what the camera measured, and a recording of it
(:class:`~npmo.drivers.frame_file.RecordingDepthCamera`, from ``last_units``) is bit-exact.

:class:`RealSenseColorDepthCamera` is one device streaming colour (rgb8) and, optionally, depth
in one pipeline, for the hand-eye calibration: ``.color`` is a :class:`ColorCamera` (RGB uint8,
the colour stream profile's intrinsics and distortion) and ``.depth`` a :class:`DepthCamera`
whose frames are aligned to the colour camera by librealsense's ``rs.align(rs.stream.color)``:
each depth pixel is reprojected into the colour optical frame (the factory depth-to-colour
extrinsics), so depth and colour share one optical frame and one set of intrinsics, which is what
the calibration's table fit assumes (the calibrated mount is the colour camera's). Each depth
frame carries the colour image of its frameset (``DepthFrame.color``, ``color_timestamp``): an
RGB-D frame, colour and depth pixel for pixel (the colour as the device sent it, not undistorted). Alignment
resamples, it does not fill holes: pixels no depth ray lands on are 0 (invalid).

Distortion: librealsense's ``brown_conrady`` coefficients are OpenCV's (k1, k2, p1, p2, k3) and
are passed on as they are; all-zero coefficients of any model are no distortion. Another model
with non-zero coefficients (``inverse_brown_conrady`` describes undistortion, ``modified_brown_conrady``
differs from OpenCV's) cannot be used by OpenCV as it stands: such a stream reports no intrinsics
(``intrinsics_note`` says why), and the calibration then measures them (``camera.intrinsics: calibrate``).

Both cameras are a ``_RealSensePipeline``: finding the device, starting the pipeline and its
one-line errors, waiting for framesets and checking z16 frames live there, once.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass, replace
from typing import Any, Self

import numpy as np

from .errors import DriverError, NotConnectedError
from .frame_file import Distortion, units_to_metres
from .interfaces import ColorCamera, DepthCamera
from .types import CameraIntrinsics, ColorFrame, DepthFrame

INSTALL_HINT = ("pyrealsense2 is not installed: pip install -e .[realsense] (D415/D435 work with current "
                "releases; an SR300 needs librealsense 2.50 or older, built by hand)")


class CameraTimeout(DriverError):
    """The camera sent no frame within the time allowed."""


@dataclass(frozen=True)
class RealSenseDevice:
    serial: str
    name: str
    firmware: str = ""
    usb: str = ""  # the USB type descriptor ("3.2"; "2.1" means a USB 2 port or cable: fewer modes)

    def __str__(self) -> str:
        return f"{self.serial} ({self.name})"


def load_pyrealsense2() -> Any:
    try:
        import pyrealsense2 as rs  # the optional extra
    except ImportError:
        raise DriverError(INSTALL_HINT) from None
    return rs


def _info(rs: Any, dev: Any, key: str) -> str:
    field = getattr(rs.camera_info, key, None)
    try:
        if field is not None and dev.supports(field):
            return str(dev.get_info(field))
    except RuntimeError:
        pass
    return ""


def _device(rs: Any, dev: Any) -> RealSenseDevice:
    return RealSenseDevice(_info(rs, dev, "serial_number"), _info(rs, dev, "name"), _info(rs, dev, "firmware_version"),
                           _info(rs, dev, "usb_type_descriptor"))


def _enum_name(value: Any) -> str:
    """``rs.distortion.brown_conrady`` -> "brown_conrady" (pybind11 enums print as Type.name)."""
    return str(getattr(value, "name", None) or value).split(".")[-1]


def _camera_intrinsics(k: Any) -> CameraIntrinsics:
    """A stream profile's ``rs.intrinsics`` as CameraIntrinsics."""
    return CameraIntrinsics(int(k.width), int(k.height), float(k.fx), float(k.fy), float(k.ppx), float(k.ppy))


def _distortion(k: Any) -> Distortion:
    """A stream profile's distortion as it says it (librealsense's model and coefficient order)."""
    return Distortion(_enum_name(k.model), tuple(float(c) for c in k.coeffs))


class _RealSensePipeline(ABC):
    """One RealSense device in one pipeline: what both cameras share.

    Finding the device, starting its streams and the one-line errors of that (:meth:`_start`),
    waiting for a frameset (:meth:`_frames`), the z16 depth frame checks (:meth:`_depth_frame`),
    the connection state and close. A subclass says what it streams and reads the started profile
    in :meth:`_configure`; :meth:`_first_frame` waits for the first frameset."""

    def __init__(self, serial: str | None, width: int, height: int, fps: int, frame_timeout_s: float,
                 start_timeout_s: float, rs: Any):
        if width < 1 or height < 1 or fps < 1 or frame_timeout_s <= 0 or start_timeout_s <= 0:
            raise ValueError("width, height, fps and the timeouts must be positive")
        self.serial = serial
        self.width, self.height, self.fps = int(width), int(height), int(fps)
        self.frame_timeout_s, self.start_timeout_s = float(frame_timeout_s), float(start_timeout_s)
        self._rs = rs
        self._pipeline: Any = None
        self._device: RealSenseDevice | None = None
        self._depth_scale: float | None = None
        self._last_units: np.ndarray | None = None

    @property
    def last_units(self) -> np.ndarray | None:
        """The raw z16 image of the last depth read (None before the first)."""
        return self._last_units

    def _module(self) -> Any:
        if self._rs is None:
            self._rs = load_pyrealsense2()
        return self._rs

    @property
    def _who(self) -> str:
        return f"RealSense {self.serial}" if self.serial else "RealSense camera"

    def _start(self, streams: list[tuple[str, str]], mode: str) -> None:
        """Find the camera, start ``streams`` ((``rs.stream``, ``rs.format``) names, each at the
        asked size and rate; ``mode`` describes them for the error lines), read the started profile
        (:meth:`_configure`) and wait for a first frameset (idempotent). A failure after the start
        stops the pipeline; every error is one line naming the device."""
        if self._pipeline is not None:
            return
        rs = self._module()
        device = _select_device(rs, self.serial, self._who)
        who = f"RealSense {device}"
        pipeline, config = rs.pipeline(), rs.config()
        config.enable_device(device.serial)
        for stream, fmt in streams:
            config.enable_stream(getattr(rs.stream, stream), self.width, self.height, getattr(rs.format, fmt), self.fps)
        if not config.can_resolve(rs.pipeline_wrapper(pipeline)):
            raise DriverError(f"{who} cannot stream {mode}" + self._modes_note(rs, device.serial)
                              + (f" (USB {device.usb}: a USB 2 link offers fewer modes)" if device.usb.startswith("2") else ""))
        try:
            profile = pipeline.start(config)
        except RuntimeError as exc:
            raise DriverError(f"{who}: could not start {mode}: {_one_line(exc)}") from None
        try:
            self._configure(rs, profile, who)
            self._device, self._pipeline = device, pipeline
            self._first_frame(who)
        except BaseException as exc:
            self._pipeline = None
            _stop(pipeline)
            if isinstance(exc, RuntimeError) and not isinstance(exc, DriverError):
                raise DriverError(f"{who}: {_one_line(exc)}") from None
            raise

    def _modes_note(self, rs: Any, serial: str) -> str:
        """What a "cannot stream" line adds about the modes the device does have ("" for nothing)."""
        return ""

    @abstractmethod
    def _configure(self, rs: Any, profile: Any, who: str) -> None:
        """Take what the started ``profile`` says (intrinsics, depth scale); raise to refuse it."""

    @abstractmethod
    def _first_frame(self, who: str) -> None:
        """Wait (``start_timeout_s``) for the first frameset after the start."""

    @abstractmethod
    def connect(self) -> None: ...

    def close(self) -> None:
        pipeline, self._pipeline = self._pipeline, None
        if pipeline is not None:
            _stop(pipeline)

    def __enter__(self) -> Self:
        self.connect()
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    @property
    def is_connected(self) -> bool:
        return self._pipeline is not None

    def _need(self) -> None:
        if self._pipeline is None:
            raise NotConnectedError(f"{self._who} is not connected; call connect() first")

    @property
    def device(self) -> RealSenseDevice:
        self._need()
        assert self._device is not None
        return self._device

    def _frames(self, timeout_s: float, late: str) -> Any:
        """The next frameset; ``late`` (the librealsense reason added) when none comes within ``timeout_s``."""
        try:
            return self._pipeline.wait_for_frames(max(1, int(round(timeout_s * 1000))))
        except RuntimeError as exc:
            raise CameraTimeout(f"{late} (librealsense: {_one_line(exc)})") from None

    def _depth_frame(self, depth: Any, k: CameraIntrinsics, what: str) -> DepthFrame:
        """A z16 depth frame (``what`` names it in the error line) as metres with the intrinsics
        ``k``, its units kept in ``last_units``."""
        if not depth:
            raise DriverError(f"{self._who}: a frameset without a depth frame")
        units = np.asanyarray(depth.get_data())
        assert self._depth_scale is not None
        if units.dtype != np.uint16 or units.shape != (k.height, k.width):
            raise DriverError(f"{self._who}: {what} is {units.dtype} {units.shape}, expected uint16 ({k.height}, {k.width})")
        units = np.array(units, copy=True)  # the frame's buffer returns to librealsense's pool
        self._last_units = units
        return DepthFrame(units_to_metres(units, self._depth_scale), k, float(depth.get_timestamp()) / 1000.0)


class RealSenseDepthCamera(_RealSensePipeline, DepthCamera):
    """The depth stream of one RealSense camera (``serial`` None: the only one connected).

    ``frame_timeout_s`` bounds each read; ``start_timeout_s`` bounds the wait for the first frame
    after the pipeline starts (USB enumeration and auto-exposure take a moment)."""

    def __init__(self, serial: str | None = None, width: int = 640, height: int = 480, fps: int = 30,
                 frame_timeout_s: float = 1.0, start_timeout_s: float = 5.0, rs: Any = None):
        super().__init__(serial, width, height, fps, frame_timeout_s, start_timeout_s, rs)
        self._intrinsics: CameraIntrinsics | None = None
        self._distortion = Distortion()
        self.timestamp_domain = ""
        self.last_frame_number: int | None = None

    @staticmethod
    def list_devices(rs: Any = None) -> list[RealSenseDevice]:
        """The RealSense cameras connected now (serial, name, firmware, USB type)."""
        rs = rs if rs is not None else load_pyrealsense2()
        return [_device(rs, dev) for dev in rs.context().query_devices()]

    def connect(self) -> None:
        """Find the camera, start its depth stream and wait for a first frame (idempotent)."""
        self._start([("depth", "z16")], f"depth {self.width} x {self.height} z16 at {self.fps} fps")

    def _modes_note(self, rs: Any, serial: str) -> str:
        modes = self._depth_modes(rs, serial)
        return f"; its depth modes: {modes}" if modes else ""

    def _configure(self, rs: Any, profile: Any, who: str) -> None:
        self._depth_scale = float(profile.get_device().first_depth_sensor().get_depth_scale())
        k = profile.get_stream(rs.stream.depth).as_video_stream_profile().get_intrinsics()
        self._intrinsics, self._distortion = _camera_intrinsics(k), _distortion(k)
        if (k.width, k.height) != (self.width, self.height):
            raise DriverError(f"{who} streams {k.width} x {k.height}, not the {self.width} x {self.height} asked for")

    def _first_frame(self, who: str) -> None:
        self._read(self.start_timeout_s, f"{who} started but sent no depth frame within {self.start_timeout_s:g} s")

    @staticmethod
    def _depth_modes(rs: Any, serial: str) -> str:
        """The device's z16 depth modes, "640 x 480 @ 30/60, ..." (best effort: only for an error line)."""
        try:
            dev = next(d for d in rs.context().query_devices() if _info(rs, d, "serial_number") == serial)
            modes: dict[tuple[int, int], set[int]] = {}
            for p in dev.first_depth_sensor().get_stream_profiles():
                if p.stream_type() == rs.stream.depth and p.format() == rs.format.z16:
                    v = p.as_video_stream_profile()
                    modes.setdefault((v.width(), v.height()), set()).add(p.fps())
        except (RuntimeError, StopIteration, AttributeError):
            return ""
        return ", ".join(f"{w} x {h} @ {'/'.join(map(str, sorted(f)))}" for (w, h), f in sorted(modes.items(), reverse=True))

    @property
    def intrinsics(self) -> CameraIntrinsics:
        self._need()
        assert self._intrinsics is not None
        return self._intrinsics

    @property
    def depth_scale(self) -> float:
        """Metres per z16 unit, as the device reports it (1 mm on a D4xx by default; 1/8 mm on an SR300)."""
        self._need()
        assert self._depth_scale is not None
        return self._depth_scale

    @property
    def distortion(self) -> Distortion:
        self._need()
        return self._distortion

    @property
    def camera_info(self) -> dict[str, Any]:
        """What a recording's meta.json says of this camera."""
        d = self.device
        return {"model": d.name, "serial": d.serial, "source": "realsense", "firmware": d.firmware,
                "usb": d.usb, "mode": f"{self.width}x{self.height}@{self.fps}", "timestamp_domain": self.timestamp_domain}

    def read(self) -> DepthFrame:
        self._need()
        return self._read(self.frame_timeout_s, f"{self._who}: no depth frame within {self.frame_timeout_s:g} s")

    def _read(self, timeout_s: float, late: str) -> DepthFrame:
        depth = self._frames(timeout_s, late).get_depth_frame()
        assert self._intrinsics is not None
        frame = self._depth_frame(depth, self._intrinsics, "depth frame")
        self.last_frame_number = int(depth.get_frame_number())
        try:
            self.timestamp_domain = _enum_name(depth.get_frame_timestamp_domain())
        except (AttributeError, RuntimeError):
            pass
        return frame


def _select_device(rs: Any, serial: str | None, who: str) -> RealSenseDevice:
    """The camera ``serial`` names (None: the only one connected); one-line errors naming serials."""
    found = [_device(rs, dev) for dev in rs.context().query_devices()]
    if not found:
        raise DriverError(f"{who}: no RealSense camera connected (check the USB 3 cable; rs-enumerate-devices lists them)")
    listing = ", ".join(map(str, found))
    if serial is not None and serial not in {d.serial for d in found}:
        raise DriverError(f"RealSense {serial} is not connected; connected: {listing}")
    if serial is None and len(found) > 1:
        raise DriverError(f"{len(found)} RealSense cameras connected ({listing}); name one by its serial")
    return next(d for d in found if serial in (None, d.serial))


def _stop(pipeline: Any) -> None:
    try:
        pipeline.stop()
    except RuntimeError:
        pass  # not started, or the device is gone: either way it no longer streams


def _one_line(exc: BaseException) -> str:
    return " ".join(str(exc).split()) or type(exc).__name__


def opencv_distortion(model: str, coeffs: tuple[float, ...]) -> tuple[float, ...] | None:
    """A librealsense distortion as OpenCV coefficients: () for none, None where OpenCV has no equal."""
    if not any(coeffs) or model == "none":
        return ()
    if model == "brown_conrady":
        return tuple(float(c) for c in coeffs[:5])
    return None


class RealSenseColorDepthCamera(_RealSensePipeline):
    """Colour and (``with_depth``) aligned depth from one RealSense, in one pipeline.

    ``color`` and ``depth`` are the two streams as a :class:`ColorCamera` and a
    :class:`DepthCamera`; connecting either connects the device (once), closing the device closes
    both. Each read waits for a new frameset (``frame_timeout_s``); ``start_timeout_s`` bounds the
    first. Depth is in the colour camera's optical frame (``rs.align(rs.stream.color)``), with the
    colour intrinsics, and each depth frame carries its frameset's colour image and timestamp."""

    def __init__(self, serial: str | None = None, width: int = 640, height: int = 480, fps: int = 30,
                 with_depth: bool = True, frame_timeout_s: float = 1.0, start_timeout_s: float = 5.0, rs: Any = None):
        super().__init__(serial, width, height, fps, frame_timeout_s, start_timeout_s, rs)
        self.with_depth = bool(with_depth)
        self._align: Any = None
        self._color_k: CameraIntrinsics | None = None
        self.color_distortion = Distortion()  # as the stream profile says (librealsense's model and order)
        self.intrinsics_note = ""  # why the colour frames carry no intrinsics, when they do not
        self._opencv: tuple[float, ...] | None = ()
        self.color = _ColorStream(self)
        self.depth = _AlignedDepthStream(self)

    @property
    def color_intrinsics(self) -> CameraIntrinsics:
        """The colour stream's intrinsics (also those of the aligned depth)."""
        self._need()
        assert self._color_k is not None
        return self._color_k

    @property
    def depth_scale(self) -> float:
        self._need()
        if self._depth_scale is None:
            raise DriverError(f"{self._who}: connected without depth")
        return self._depth_scale

    @property
    def camera_info(self) -> dict[str, Any]:
        d = self.device
        return {"model": d.name, "serial": d.serial, "source": "realsense", "firmware": d.firmware, "usb": d.usb,
                "mode": f"{self.width}x{self.height}@{self.fps}", "depth": "aligned to color" if self.with_depth else "off"}

    def connect(self) -> None:
        """Find the camera, start colour (and depth) and wait for a first frameset (idempotent)."""
        streams, mode = [("color", "rgb8")], f"colour {self.width} x {self.height} rgb8"
        if self.with_depth:
            streams.append(("depth", "z16"))
            mode += " and depth z16"
        self._start(streams, mode + f" at {self.fps} fps")

    def _configure(self, rs: Any, profile: Any, who: str) -> None:
        k = profile.get_stream(rs.stream.color).as_video_stream_profile().get_intrinsics()
        if (k.width, k.height) != (self.width, self.height):
            raise DriverError(f"{who} streams colour {k.width} x {k.height}, not the {self.width} x {self.height} asked for")
        self._color_k = _camera_intrinsics(k)
        self.color_distortion = _distortion(k)
        self._opencv = opencv_distortion(self.color_distortion.model, self.color_distortion.coeffs)
        self.intrinsics_note = "" if self._opencv is not None else (
            f"the colour stream's {self.color_distortion.model} distortion has no OpenCV equal: no intrinsics "
            "reported (calibrate them: camera.intrinsics: calibrate)")
        if self.with_depth:
            self._depth_scale = float(profile.get_device().first_depth_sensor().get_depth_scale())
            self._align = rs.align(rs.stream.color)

    def _first_frame(self, who: str) -> None:
        self._frames(self.start_timeout_s, f"{who} started but sent no frames within {self.start_timeout_s:g} s")

    def read_color(self) -> ColorFrame:
        self._need()
        frames = self._frames(self.frame_timeout_s, f"{self._who}: no colour frame within {self.frame_timeout_s:g} s")
        color = frames.get_color_frame()
        if not color:
            raise DriverError(f"{self._who}: a frameset without a colour frame")
        image, timestamp = self._color_image(color)
        k = self._color_k
        if self._opencv is None:  # a distortion OpenCV has no model for: no intrinsics (see intrinsics_note)
            return ColorFrame(image, timestamp, None, ())
        return ColorFrame(image, timestamp, k, self._opencv)

    def _color_image(self, color: Any) -> tuple[np.ndarray, float]:
        """A colour frame's RGB image (checked: uint8 of the stream's size, copied out of
        librealsense's pool) and its timestamp in seconds."""
        image = np.asanyarray(color.get_data())
        k = self._color_k
        assert k is not None
        if image.dtype != np.uint8 or image.shape != (k.height, k.width, 3):
            raise DriverError(f"{self._who}: colour frame is {image.dtype} {image.shape}, expected uint8 ({k.height}, {k.width}, 3)")
        image = np.array(image, copy=True)  # the frame's buffer returns to librealsense's pool
        return image, float(color.get_timestamp()) / 1000.0

    def read_depth(self) -> DepthFrame:
        self._need()
        if self._align is None:
            raise DriverError(f"{self._who}: connected without depth (with_depth=False)")
        frames = self._frames(self.frame_timeout_s, f"{self._who}: no depth frame within {self.frame_timeout_s:g} s")
        try:
            aligned = self._align.process(frames)
        except RuntimeError as exc:
            raise DriverError(f"{self._who}: aligning depth to colour failed: {_one_line(exc)}") from None
        assert self._color_k is not None
        frame = self._depth_frame(aligned.get_depth_frame(), self._color_k, "aligned depth")
        color = aligned.get_color_frame()
        if not color:  # a frameset without colour: the depth alone (perception then works on depth)
            return frame
        image, timestamp = self._color_image(color)
        return replace(frame, color=image, color_timestamp=timestamp)


class _DeviceStream:
    """One stream of a :class:`RealSenseColorDepthCamera` as a camera of its own: connect, close,
    the connection state and camera_info are the device's."""

    def __init__(self, device: RealSenseColorDepthCamera):
        self._dev = device

    def connect(self) -> None:
        self._dev.connect()

    def close(self) -> None:
        self._dev.close()

    @property
    def is_connected(self) -> bool:
        return self._dev.is_connected

    @property
    def camera_info(self) -> dict[str, Any]:
        return self._dev.camera_info


class _ColorStream(_DeviceStream, ColorCamera):
    """The device's colour stream as a ColorCamera."""

    def read(self) -> ColorFrame:
        return self._dev.read_color()


class _AlignedDepthStream(_DeviceStream, DepthCamera):
    """The device's depth, aligned to colour, as a DepthCamera (colour intrinsics); its frames
    carry the colour (RGB-D)."""

    @property
    def intrinsics(self) -> CameraIntrinsics:
        return self._dev.color_intrinsics

    @property
    def depth_scale(self) -> float:
        return self._dev.depth_scale

    @property
    def last_units(self) -> np.ndarray | None:
        return self._dev.last_units

    def read(self) -> DepthFrame:
        return self._dev.read_depth()
