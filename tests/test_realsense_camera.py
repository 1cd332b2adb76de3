"""The RealSense backend against a fake ``pyrealsense2`` whose pipeline serves a recording's raw
z16 frames with its depth scale and intrinsics: conversion, intrinsics, timestamps, timeouts and
the error paths (no device, wrong serial, unsupported mode, the extra missing)."""

from __future__ import annotations

import sys
from types import SimpleNamespace

import numpy as np
import pytest

from npmo.drivers import CameraIntrinsics, DepthFrame, DriverError, NotConnectedError
from npmo.drivers.frame_file import Distortion, FrameFileReader, FrameFileWriter, RecordingDepthCamera
from npmo.drivers.realsense_camera import CameraTimeout, RealSenseDepthCamera, RealSenseDevice

K = CameraIntrinsics(48, 36, 40.5, 40.25, 23.75, 17.5)
SCALE = 0.001  # a D4xx's default depth unit
COEFFS = (0.0, 0.0, 0.0, 0.0, 0.0)


class _Enum:
    """What a pybind11 enum value offers: a name, and equality."""

    def __init__(self, kind: str, name: str):
        self.kind, self.name = kind, name

    def __eq__(self, other):
        return isinstance(other, _Enum) and (self.kind, self.name) == (other.kind, other.name)

    def __hash__(self):
        return hash((self.kind, self.name))

    def __repr__(self):
        return f"<{self.kind}.{self.name}>"


def _enums(kind: str, *names: str) -> SimpleNamespace:
    return SimpleNamespace(**{n: _Enum(kind, n) for n in names})


class FakeDevice:
    def __init__(self, rs: "FakeRS", serial: str, name: str, modes: list[tuple[int, int, int]]):
        self.rs, self.modes = rs, modes
        self.info = {rs.camera_info.serial_number: serial, rs.camera_info.name: name,
                     rs.camera_info.firmware_version: "5.16.0.1", rs.camera_info.usb_type_descriptor: rs.usb}

    def supports(self, field):
        return field in self.info

    def get_info(self, field):
        return self.info[field]

    def first_depth_sensor(self):
        rs = self.rs

        def profile(w, h, fps, fmt):
            video = SimpleNamespace(width=lambda: w, height=lambda: h)
            return SimpleNamespace(stream_type=lambda: rs.stream.depth, format=lambda: fmt, fps=lambda: fps,
                                   as_video_stream_profile=lambda: video)

        profiles = [profile(w, h, f, rs.format.z16) for w, h, f in self.modes] + [profile(9, 9, 9, rs.format.y8)]
        return SimpleNamespace(get_depth_scale=lambda: rs.reader.depth_scale, get_stream_profiles=lambda: profiles)


class FakeConfig:
    def __init__(self, rs):
        self.rs, self.serial, self.streams = rs, None, []

    def enable_device(self, serial):
        self.serial = serial

    def enable_stream(self, stream, width, height, fmt, fps):
        self.streams.append((stream, width, height, fmt, fps))

    def resolve(self) -> FakeDevice:
        devices = [d for d in self.rs.devices if self.serial in (None, d.get_info(self.rs.camera_info.serial_number))]
        if not devices:
            raise RuntimeError("No device connected")
        for stream, w, h, fmt, fps in self.streams:
            if stream != self.rs.stream.depth or fmt != self.rs.format.z16 or (w, h, fps) not in devices[0].modes:
                raise RuntimeError("Couldn't resolve requests")
        return devices[0]

    def can_resolve(self, wrapper) -> bool:
        try:
            self.resolve()
        except RuntimeError:
            return False
        return True


class FakeDepthFrame:
    def __init__(self, rs, i: int):
        self.rs, self.i = rs, i

    def __bool__(self):
        return True

    def get_data(self):
        return memoryview(self.rs.reader.raw(self.i))  # a buffer, as librealsense hands out

    def get_timestamp(self):
        return self.rs.reader.timestamp(self.i) * 1000.0  # ms

    def get_frame_number(self):
        return 1000 + self.i

    def get_frame_timestamp_domain(self):
        return self.rs.timestamp_domain.global_time


class FakePipeline:
    def __init__(self, rs):
        self.rs, self.started, self.next = rs, False, 0
        rs.pipelines.append(self)

    def start(self, config: FakeConfig):
        if self.rs.start_error:
            raise RuntimeError(self.rs.start_error)
        device = config.resolve()
        self.started, self.config = True, config
        k = self.rs.reader.intrinsics
        intr = SimpleNamespace(width=k.width, height=k.height, fx=k.fx, fy=k.fy, ppx=k.cx, ppy=k.cy,
                               model=self.rs.distortion.brown_conrady, coeffs=list(COEFFS))
        video = SimpleNamespace(get_intrinsics=lambda: intr)
        return SimpleNamespace(get_device=lambda: device, get_stream=lambda s: SimpleNamespace(as_video_stream_profile=lambda: video))

    def wait_for_frames(self, timeout_ms: int = 5000):
        self.rs.waits.append(timeout_ms)
        if not self.started:
            raise RuntimeError("wait_for_frames cannot be called before start()")
        if self.rs.stalled or self.next >= len(self.rs.reader):
            raise RuntimeError(f"Frame didn't arrive within {timeout_ms}")
        frame = FakeDepthFrame(self.rs, self.next)
        self.next += 1
        return SimpleNamespace(get_depth_frame=lambda: frame)

    def stop(self):
        if not self.started:
            raise RuntimeError("stop() cannot be called before start()")
        self.started = False
        self.rs.stops += 1


class FakeRS:
    """The part of pyrealsense2 the backend uses, serving ``recording``'s frames."""

    stream = _enums("stream", "depth", "color", "infrared")
    format = _enums("format", "z16", "y8", "rgb8")
    camera_info = _enums("camera_info", "serial_number", "name", "firmware_version", "usb_type_descriptor")
    distortion = _enums("distortion", "none", "brown_conrady", "inverse_brown_conrady")
    timestamp_domain = _enums("timestamp_domain", "hardware_clock", "system_time", "global_time")

    def __init__(self, recording, devices=(("123456", "Intel RealSense D435"),), modes=((48, 36, 30), (48, 36, 60), (24, 18, 30)),
                 usb: str = "3.2"):
        self.reader = FrameFileReader(recording)
        self.usb = usb
        self.devices = [FakeDevice(self, s, n, list(modes)) for s, n in devices]
        self.pipelines: list[FakePipeline] = []
        self.waits: list[int] = []
        self.stops = 0
        self.stalled = False
        self.start_error = ""

    def context(self):
        return SimpleNamespace(query_devices=lambda: list(self.devices))

    def pipeline(self):
        return FakePipeline(self)

    def config(self):
        return FakeConfig(self)

    def pipeline_wrapper(self, pipeline):
        return pipeline


@pytest.fixture
def recording(tmp_path):
    """Four z16 frames: a table at 0.6 m, a box at 0.55 m, a row of holes; 30 fps stamps (s)."""
    path = tmp_path / "d435.frames"
    rng = np.random.default_rng(7)
    with FrameFileWriter(path, K, SCALE, {"model": "Intel RealSense D435", "serial": "123456", "source": "realsense"},
                         Distortion("brown_conrady", COEFFS)) as w:
        for i in range(4):
            units = rng.integers(595, 605, (K.height, K.width)).astype(np.uint16)
            units[10:20, 10:30] = 550 + i
            units[0, :] = 0
            w.append_units(units, 0, 1_700_000_000.0 + i / 30)
    return path


def test_reads_z16_as_float32_metres_with_the_profile_intrinsics_and_frame_timestamps(recording):
    rs = FakeRS(recording)
    source = FrameFileReader(recording)
    cam = RealSenseDepthCamera("123456", 48, 36, 30, frame_timeout_s=0.25, rs=rs)
    with cam:
        assert cam.intrinsics == K and cam.depth_scale == SCALE
        assert cam.distortion == Distortion("brown_conrady", COEFFS)
        assert rs.pipelines[0].config.serial == "123456"
        assert rs.pipelines[0].config.streams == [(rs.stream.depth, 48, 36, rs.format.z16, 30)]
        frames = [cam.read() for _ in range(3)]  # connect waited for (and dropped) frame 0
        info = cam.camera_info
    assert rs.waits == [5000, 250, 250, 250] and rs.stops == 1 and not cam.is_connected
    for n, f in enumerate(frames, start=1):
        units = source.raw(n)
        assert isinstance(f, DepthFrame) and f.depth.dtype == np.float32 and f.intrinsics == K and f.T_base_camera is None
        np.testing.assert_allclose(f.depth, units * SCALE, rtol=0, atol=1e-7)
        assert np.all(f.depth[0] == 0) and np.all(f.depth[1:] > 0)  # holes stay 0, nothing filled in
        assert f.timestamp == pytest.approx(source.timestamp(n), abs=1e-6)
    np.testing.assert_array_equal(cam.last_units, source.raw(3))
    assert cam.last_frame_number == 1003
    assert info == {"model": "Intel RealSense D435", "serial": "123456", "source": "realsense", "firmware": "5.16.0.1",
                    "usb": "3.2", "mode": "48x36@30", "timestamp_domain": "global_time"}


def test_a_late_frame_is_a_one_line_camera_timeout_and_the_camera_stays_usable(recording):
    rs = FakeRS(recording)
    cam = RealSenseDepthCamera(frame_timeout_s=0.25, width=48, height=36, rs=rs)
    cam.connect()
    rs.stalled = True
    with pytest.raises(CameraTimeout) as err:
        cam.read()
    msg = str(err.value)
    assert "no depth frame within 0.25 s" in msg and "Frame didn't arrive within 250" in msg and "\n" not in msg
    rs.stalled = False
    assert cam.is_connected and cam.read().depth.shape == (36, 48)
    cam.close()
    cam.close()  # idempotent
    assert rs.stops == 1
    with pytest.raises(NotConnectedError):
        cam.read()
    with pytest.raises(NotConnectedError):
        cam.intrinsics


def test_a_camera_that_never_sends_a_frame_fails_connect_and_is_stopped(recording):
    rs = FakeRS(recording)
    rs.stalled = True
    cam = RealSenseDepthCamera(width=48, height=36, start_timeout_s=2.0, rs=rs)
    with pytest.raises(DriverError, match=r"started but sent no depth frame within 2 s .*within 2000"):
        cam.connect()
    assert not cam.is_connected and rs.stops == 1 and not rs.pipelines[0].started


@pytest.mark.parametrize("devices, serial, message", [
    ((), None, "no RealSense camera connected"),
    ((), "999", "RealSense 999: no RealSense camera connected"),
    ((("123456", "Intel RealSense D435"),), "999", "RealSense 999 is not connected; connected: 123456 (Intel RealSense D435)"),
    ((("1", "Intel RealSense D415"), ("2", "Intel RealSense D435")), None,
     "2 RealSense cameras connected (1 (Intel RealSense D415), 2 (Intel RealSense D435)); name one by its serial"),
])
def test_a_missing_or_ambiguous_device_is_one_line_naming_serials(recording, devices, serial, message):
    rs = FakeRS(recording, devices=devices)
    with pytest.raises(DriverError) as err:
        RealSenseDepthCamera(serial, 48, 36, rs=rs).connect()
    assert message in str(err.value) and "\n" not in str(err.value)
    assert not rs.pipelines  # nothing was started


def test_the_serial_picks_one_of_several(recording):
    rs = FakeRS(recording, devices=(("1", "Intel RealSense D415"), ("2", "Intel RealSense D435")))
    with RealSenseDepthCamera("2", 48, 36, rs=rs) as cam:
        assert rs.pipelines[0].config.serial == "2" and cam.device == RealSenseDevice("2", "Intel RealSense D435", "5.16.0.1", "3.2")


def test_an_unsupported_mode_lists_the_modes_the_device_has(recording):
    rs = FakeRS(recording, usb="2.1")
    with pytest.raises(DriverError) as err:
        RealSenseDepthCamera("123456", 1280, 720, 90, rs=rs).connect()
    msg = str(err.value)
    assert msg.startswith("RealSense 123456 (Intel RealSense D435) cannot stream depth 1280 x 720 z16 at 90 fps")
    assert "its depth modes: 48 x 36 @ 30/60, 24 x 18 @ 30" in msg and "USB 2.1" in msg and not rs.pipelines[0].started


def test_a_start_failure_is_one_line(recording):
    rs = FakeRS(recording)
    rs.start_error = "xioctl(VIDIOC_S_FMT) failed\n Last Error: Device or resource busy"
    with pytest.raises(DriverError) as err:
        RealSenseDepthCamera(None, 48, 36, rs=rs).connect()
    assert str(err.value) == ("RealSense 123456 (Intel RealSense D435): could not start depth 48 x 36 z16 at 30 fps: "
                              "xioctl(VIDIOC_S_FMT) failed Last Error: Device or resource busy")


def test_list_devices(recording):
    rs = FakeRS(recording, devices=(("1", "Intel RealSense D415"), ("2", "Intel RealSense SR300")))
    assert [str(d) for d in RealSenseDepthCamera.list_devices(rs)] == ["1 (Intel RealSense D415)", "2 (Intel RealSense SR300)"]
    assert RealSenseDepthCamera.list_devices(FakeRS(recording, devices=())) == []


def test_without_pyrealsense2_connect_says_how_to_install_it(monkeypatch):
    monkeypatch.setitem(sys.modules, "pyrealsense2", None)  # import fails as if not installed
    cam = RealSenseDepthCamera()
    for call in (cam.connect, RealSenseDepthCamera.list_devices):
        with pytest.raises(DriverError) as err:
            call()
        msg = str(err.value)
        assert "pip install -e .[realsense]" in msg and "SR300" in msg and "2.50" in msg and "\n" not in msg
    assert not cam.is_connected


def test_recording_a_realsense_is_bit_exact(recording, tmp_path):
    rs = FakeRS(recording)
    copy = tmp_path / "copy.frames"
    with RecordingDepthCamera.to_path(RealSenseDepthCamera("123456", 48, 36, rs=rs), copy) as cam:
        cam.read(), cam.read()
    back, source = FrameFileReader(copy), FrameFileReader(recording)
    assert back.depth_scale == SCALE and back.intrinsics == K and back.info.distortion.model == "brown_conrady"
    assert back.info.camera["serial"] == "123456" and back.info.camera["source"] == "realsense"
    for i in range(2):
        np.testing.assert_array_equal(back.raw(i), source.raw(i + 1))
        assert back.timestamp(i) == pytest.approx(source.timestamp(i + 1), abs=1e-6)


# ---------------------------------------------------------------------------------------------
# Colour and aligned depth from one device (the calibration's camera)

from npmo.drivers import ColorCamera, ColorFrame, DepthCamera  # noqa: E402
from npmo.drivers.realsense_camera import RealSenseColorDepthCamera, opencv_distortion  # noqa: E402

CK = CameraIntrinsics(48, 36, 44.0, 44.5, 24.1, 17.9)  # the colour stream's: the aligned depth's too
CCOEFFS = (0.12, -0.25, 0.001, -0.002, 0.1)


class FakeRGBDConfig(FakeConfig):
    def resolve(self) -> FakeDevice:
        devices = [d for d in self.rs.devices if self.serial in (None, d.get_info(self.rs.camera_info.serial_number))]
        if not devices:
            raise RuntimeError("No device connected")
        for stream, w, h, fmt, fps in self.streams:
            want = self.rs.format.z16 if stream == self.rs.stream.depth else self.rs.format.rgb8
            if fmt != want or (w, h, fps) not in devices[0].modes:
                raise RuntimeError("Couldn't resolve requests")
        return devices[0]


class FakeFrameset:
    def __init__(self, rs, i: int, aligned: bool = False):
        self.rs, self.i, self.aligned = rs, i, aligned

    def get_color_frame(self):
        image = self.rs.colour(self.i)
        return SimpleNamespace(get_data=lambda: memoryview(image), get_timestamp=lambda: 2000.0 + self.i)

    def get_depth_frame(self):
        if not self.aligned:
            raise AssertionError("the depth must be read from the aligned frameset")
        return FakeDepthFrame(self.rs, self.i)


class FakeRGBDPipeline(FakePipeline):
    def start(self, config):
        profile = super().start(config)
        rs = self.rs
        kc = SimpleNamespace(width=CK.width, height=CK.height, fx=CK.fx, fy=CK.fy, ppx=CK.cx, ppy=CK.cy,
                             model=rs.color_model, coeffs=list(rs.color_coeffs))
        kd = profile.get_stream(rs.stream.depth).as_video_stream_profile().get_intrinsics()
        streams = {rs.stream.color: kc, rs.stream.depth: kd}
        return SimpleNamespace(get_device=profile.get_device, get_stream=lambda s: SimpleNamespace(
            as_video_stream_profile=lambda: SimpleNamespace(get_intrinsics=lambda: streams[s])))

    def wait_for_frames(self, timeout_ms: int = 5000):
        self.rs.waits.append(timeout_ms)
        if self.rs.stalled or self.next >= len(self.rs.reader):
            raise RuntimeError(f"Frame didn't arrive within {timeout_ms}")
        self.next += 1
        return FakeFrameset(self.rs, self.next - 1)


class FakeRGBDRS(FakeRS):
    def __init__(self, recording, **kw):
        super().__init__(recording, **kw)
        self.color_model, self.color_coeffs = self.distortion.brown_conrady, CCOEFFS
        self.aligned_to: list = []

    def colour(self, i: int) -> np.ndarray:
        return np.full((CK.height, CK.width, 3), (10 * i, 100, 200), dtype=np.uint8)

    def pipeline(self):
        return FakeRGBDPipeline(self)

    def config(self):
        return FakeRGBDConfig(self)

    def align(self, to):
        self.aligned_to.append(to)
        return SimpleNamespace(process=lambda frames: FakeFrameset(self, frames.i, aligned=True))


def test_colour_and_aligned_depth_share_one_pipeline_and_the_colour_intrinsics(recording):
    rs = FakeRGBDRS(recording)
    source = FrameFileReader(recording)
    dev = RealSenseColorDepthCamera("123456", 48, 36, 30, frame_timeout_s=0.25, rs=rs)
    assert isinstance(dev.color, ColorCamera) and isinstance(dev.depth, DepthCamera)
    with dev.color:  # either stream connects the device
        assert rs.pipelines[0].config.streams == [(rs.stream.color, 48, 36, rs.format.rgb8, 30),
                                                  (rs.stream.depth, 48, 36, rs.format.z16, 30)]
        assert rs.aligned_to == [rs.stream.color] and len(rs.pipelines) == 1
        c = dev.color.read()
        assert isinstance(c, ColorFrame) and c.image.dtype == np.uint8 and c.image.shape == (36, 48, 3)
        assert c.intrinsics == CK and c.distortion == CCOEFFS and c.timestamp == pytest.approx(2.001)
        assert c.image[0, 0].tolist() == [10, 100, 200]
        d = dev.depth.read()
        assert d.intrinsics == CK == dev.depth.intrinsics  # depth in the colour optical frame
        np.testing.assert_allclose(d.depth, source.raw(2) * SCALE, atol=1e-7)
        assert dev.depth.depth_scale == SCALE and dev.camera_info["depth"] == "aligned to color"
    assert not dev.is_connected and rs.stops == 1
    with pytest.raises(NotConnectedError):
        dev.color.read()


def test_aligned_depth_frames_carry_their_framesets_colour(recording):
    """The runtime's depth camera is the device's aligned depth: each frame an RGB-D frame, the
    colour of the same frameset (pixel for pixel, the same intrinsics) and its own timestamp."""
    rs = FakeRGBDRS(recording)
    source = FrameFileReader(recording)
    with RealSenseColorDepthCamera(None, 48, 36, rs=rs) as dev:
        for i in (1, 2):  # frameset 0 is the connect's first frame
            d = dev.depth.read()
            assert d.color is not None and d.color.dtype == np.uint8 and d.color.shape == (36, 48, 3)
            assert np.array_equal(d.color, rs.colour(i)) and d.color.flags.owndata  # copied out of the pool
            assert d.color_timestamp == pytest.approx(2.0 + i / 1000.0)
            assert d.timestamp == pytest.approx(source.timestamp(i))
        no_colour = FakeFrameset(rs, 3, aligned=True)
        no_colour.get_color_frame = lambda: None
        dev._align = SimpleNamespace(process=lambda frames: no_colour)
        d = dev.depth.read()
        assert d.color is None and d.color_timestamp is None and d.depth.shape == (36, 48)


def test_a_malformed_colour_frame_with_depth_is_one_line(recording):
    rs = FakeRGBDRS(recording)
    rs.colour = lambda i: np.zeros((36, 48), dtype=np.uint8)
    with RealSenseColorDepthCamera(None, 48, 36, rs=rs) as dev:
        with pytest.raises(DriverError, match=r"colour frame is uint8 \(36, 48\), expected uint8 \(36, 48, 3\)"):
            dev.depth.read()


@pytest.mark.parametrize("model, coeffs, expected", [
    ("brown_conrady", CCOEFFS, CCOEFFS),
    ("inverse_brown_conrady", (0.0,) * 5, ()),
    ("none", (), ()),
    ("inverse_brown_conrady", CCOEFFS, None),
    ("modified_brown_conrady", CCOEFFS, None),
])
def test_only_opencv_compatible_distortion_is_passed_on(model, coeffs, expected):
    assert opencv_distortion(model, coeffs) == expected


def test_a_colour_distortion_opencv_cannot_use_reports_no_intrinsics(recording):
    rs = FakeRGBDRS(recording)
    rs.color_model = rs.distortion.inverse_brown_conrady
    with RealSenseColorDepthCamera(None, 48, 36, rs=rs) as dev:
        f = dev.color.read()
        assert f.intrinsics is None and f.distortion == ()
        assert "inverse_brown_conrady" in dev.intrinsics_note and "calibrate" in dev.intrinsics_note


def test_colour_errors_are_one_line(recording):
    rs = FakeRGBDRS(recording, usb="2.1")
    with pytest.raises(DriverError) as err:
        RealSenseColorDepthCamera("123456", 1280, 720, 30, rs=rs).connect()
    assert str(err.value).startswith("RealSense 123456 (Intel RealSense D435) cannot stream colour 1280 x 720 rgb8 and "
                                     "depth z16 at 30 fps") and "USB 2.1" in str(err.value)
    rs = FakeRGBDRS(recording)
    dev = RealSenseColorDepthCamera(None, 48, 36, frame_timeout_s=0.25, rs=rs)
    dev.connect()
    rs.stalled = True
    with pytest.raises(CameraTimeout, match=r"no colour frame within 0.25 s") as e:
        dev.color.read()
    assert "\n" not in str(e.value)
    dev.close()
    with pytest.raises(DriverError, match="2 RealSense cameras connected"):
        RealSenseColorDepthCamera(rs=FakeRGBDRS(recording, devices=(("1", "D415"), ("2", "D435")))).connect()


def test_colour_only_has_no_depth(recording):
    rs = FakeRGBDRS(recording)
    with RealSenseColorDepthCamera(None, 48, 36, with_depth=False, rs=rs) as dev:
        assert rs.pipelines[0].config.streams == [(rs.stream.color, 48, 36, rs.format.rgb8, 30)]
        with pytest.raises(DriverError, match="connected without depth"):
            dev.depth.read()
