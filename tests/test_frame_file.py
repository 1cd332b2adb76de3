"""Depth-frame recordings: the format's round trip, its one-line errors, crash tolerance, the
playback camera, the recording wrapper, and ``npmo sim --record-frames``."""

from __future__ import annotations

import json
import os

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np  # noqa: E402
import pytest  # noqa: E402

from npmo.drivers import CameraIntrinsics, DepthFrame, DriverError  # noqa: E402
from npmo.drivers.frame_file import (FORMAT, Distortion, FrameFileError, FrameFileReader, FrameFileWriter,  # noqa: E402
                                     RecordingDepthCamera, read_frame_file)
from npmo.drivers.interfaces import ColorCamera, DepthCamera  # noqa: E402
from npmo.drivers.recorded_camera import RecordedDepthCamera  # noqa: E402

K = CameraIntrinsics(32, 24, 30.0, 31.0, 15.5, 11.5)
SCALE = 0.000125
INFO = {"model": "test pattern", "serial": "0042", "source": "test"}


def pattern(i: int, rng: np.random.Generator) -> np.ndarray:
    """A table at ~0.45 m with a box, some holes, and one pixel beyond the z16 range."""
    z = np.full((K.height, K.width), 0.45 + 0.001 * i, dtype=np.float32)
    z[8:16, 10:20] = 0.40
    z += rng.uniform(-0.002, 0.002, z.shape).astype(np.float32)
    z[0, :5] = 0.0
    z[1, 1] = np.nan
    z[2, 2] = 9.0  # > 65535 units of 1/8 mm
    return z


def write(path, n: int = 3, **kwargs) -> list[DepthFrame]:
    rng = np.random.default_rng(0)
    frames = []
    with FrameFileWriter(path, K, SCALE, INFO, Distortion("brown_conrady", (0.1, -0.2, 0.0, 0.0, 0.01)), **kwargs) as w:
        for i in range(n):
            pose = np.eye(4)
            pose[:3, 3] = (0.1 * i, 0.2, 0.5)
            frame = DepthFrame(pattern(i, rng), K, 10.0 + i / 30.0, pose)
            w.append(frame, T_base_tcp=pose @ np.diag([1.0, -1.0, -1.0, 1.0]))
            frames.append(frame)
    return frames


def test_round_trip_metres_units_metres_within_half_a_unit(tmp_path):
    path = tmp_path / "a.frames"
    written = write(path)
    reader = FrameFileReader(path)
    assert len(reader) == 3 and reader.intrinsics == K and reader.depth_scale == SCALE
    assert reader.info.camera == INFO and reader.info.distortion == Distortion("brown_conrady", (0.1, -0.2, 0.0, 0.0, 0.01))
    assert reader.info.created_utc.endswith("Z") and not reader.partial_tail
    for i, (w, r) in enumerate(zip(written, read_frame_file(path))):
        assert r.depth.dtype == np.float32 and r.intrinsics == K and r.timestamp == w.timestamp
        np.testing.assert_array_equal(r.T_base_camera, w.T_base_camera)
        np.testing.assert_array_equal(reader.T_base_tcp(i), w.T_base_camera @ np.diag([1.0, -1.0, -1.0, 1.0]))
        valid = np.isfinite(w.depth) & (w.depth > 0) & (w.depth < 8.0)
        assert np.max(np.abs(r.depth[valid] - w.depth[valid])) <= SCALE / 2 + 1e-6
        assert np.all(r.depth[~valid] == 0)  # 0, NaN and out of range are all written invalid
    lines = (path / "frames.jsonl").read_text().splitlines()
    first = json.loads(lines[0])
    assert first["file"] == "depth_000000.png" and first["invalid_written"] == 2  # the NaN and the 9 m pixel
    meta = json.loads((path / "meta.json").read_text())
    assert meta["format"] == FORMAT and meta["intrinsics"]["fx"] == 30.0 and meta["depth_scale"] == SCALE
    assert reader.raw(0).dtype == np.uint16 and sorted(os.listdir(path))[-1] == "meta.json"  # no temporary files left


def test_units_are_recorded_exactly(tmp_path):
    units = np.random.default_rng(1).integers(0, 65536, (K.height, K.width), dtype=np.uint16)
    with FrameFileWriter(tmp_path / "u.frames", K, 0.001) as w:
        w.append_units(units, 0, 1.5)
        w.append(DepthFrame(units.astype(np.float32) * np.float32(0.001), K, 1.6))  # metres from the same scale
    r = FrameFileReader(tmp_path / "u.frames")
    np.testing.assert_array_equal(r.raw(0), units)
    np.testing.assert_array_equal(r.raw(1), units)
    assert r[0].T_base_camera is None and r.T_base_tcp(0) is None


def test_the_writer_never_overwrites_and_checks_what_it_is_given(tmp_path):
    (tmp_path / "taken.frames").mkdir()
    (tmp_path / "taken.frames" / "mine.txt").write_text("keep")
    with pytest.raises(FrameFileError, match="exists"):
        FrameFileWriter(tmp_path / "taken.frames", K, SCALE)
    assert os.listdir(tmp_path / "taken.frames") == ["mine.txt"]
    with pytest.raises(FrameFileError, match="depth_scale"):
        FrameFileWriter(tmp_path / "b.frames", K, 0.0)
    with pytest.raises(FrameFileError, match="fx"):
        FrameFileWriter(tmp_path / "b.frames", CameraIntrinsics(32, 24, -1.0, 1.0, 0, 0), SCALE)
    with pytest.raises(FrameFileError, match="cannot create"):
        FrameFileWriter(tmp_path / "no" / "such" / "c.frames", K, SCALE)
    w = FrameFileWriter(tmp_path / "b.frames", K, SCALE)
    with pytest.raises(FrameFileError, match="frame 0 is 10 x 5"):
        w.append(DepthFrame(np.zeros((5, 10), np.float32), K, 0.0))
    with pytest.raises(FrameFileError, match="T_base_camera"):
        w.append(DepthFrame(np.zeros((24, 32), np.float32), K, 0.0, np.eye(3)))
    w.close()
    with pytest.raises(FrameFileError, match="closed"):
        w.append(DepthFrame(np.zeros((24, 32), np.float32), K, 0.0))
    assert len(FrameFileReader(tmp_path / "b.frames")) == 0  # the refused frames left nothing behind


def test_a_killed_writer_leaves_every_complete_frame_readable(tmp_path):
    path = tmp_path / "k.frames"
    write(path, n=3)
    index = path / "frames.jsonl"
    text = index.read_text()
    index.write_text(text + text.splitlines()[0][:25])  # killed mid-line
    (path / "depth_000003.png.tmp.png").write_bytes(b"\x89PNG half")  # and mid-PNG
    r = FrameFileReader(path)
    assert len(r) == 3 and r.partial_tail and len(list(r.validate())) == 3
    (path / "frames.jsonl").unlink()  # killed right after meta.json
    assert len(FrameFileReader(path)) == 0


@pytest.mark.parametrize("damage, message", [
    (lambda p: (p / "meta.json").unlink(), "meta.json: missing"),
    (lambda p: (p / "meta.json").write_text("{"), "meta.json: not readable JSON"),
    (lambda p: _edit_meta(p, format="npmo-depth-frames/2"), "format is 'npmo-depth-frames/2'"),
    (lambda p: _edit_meta(p, intrinsics={"width": 32, "height": 24, "fx": "big", "fy": 1, "cx": 0, "cy": 0}), "intrinsics: fx"),
    (lambda p: _edit_meta(p, intrinsics={"width": 0, "height": 24, "fx": 1, "fy": 1, "cx": 0, "cy": 0}), "intrinsics: width"),
    (lambda p: _edit_meta(p, depth_scale=-1), "depth_scale must be a positive number"),
    (lambda p: _edit_meta(p, distortion={"model": "x"}), "distortion"),
    (lambda p: _edit_line(p, 1, index=5), "line 2: index is 5, expected 1"),
    (lambda p: _edit_line(p, 1, timestamp=None), "frame 1: timestamp"),
    (lambda p: _edit_line(p, 2, file="../meta.json"), "frame 2: file"),
    (lambda p: _edit_line(p, 0, T_base_tcp=[[1, 2]]), "frame 0: T_base_tcp must be a 4 x 4"),
    (lambda p: (p / "frames.jsonl").write_text("not json\n"), "line 1: not JSON"),
    (lambda p: (p / "frames.jsonl").write_text("[" * 100_000 + "]" * 100_000 + "\n"), "line 1: nested too deeply"),
    (lambda p: (p / "meta.json").write_text("[" * 100_000 + "]" * 100_000), "meta.json: nested too deeply"),
])
def test_a_bad_recording_is_one_line_naming_the_file_and_key(tmp_path, damage, message):
    path = tmp_path / "bad.frames"
    write(path)
    damage(path)
    with pytest.raises(FrameFileError) as err:
        read_frame_file(path)
    assert message in str(err.value) and str(path) in str(err.value) and "\n" not in str(err.value)


@pytest.mark.parametrize("damage, message", [
    (lambda p: (p / "depth_000001.png").unlink(), "depth_000001.png: missing (frame 1"),
    (lambda p: _png(p / "depth_000002.png", np.zeros((10, 32), np.uint16)), "frame 2 is 32 x 10, the intrinsics in meta.json say 32 x 24"),
    (lambda p: _png(p / "depth_000000.png", np.zeros((24, 32), np.uint8)), "16-bit grayscale"),
    (lambda p: (p / "depth_000000.png").write_text("hello"), "not a readable PNG"),
])
def test_a_bad_frame_names_its_png(tmp_path, damage, message):
    path = tmp_path / "bad.frames"
    write(path)
    damage(path)
    reader = FrameFileReader(path)  # meta and index are fine: each PNG is checked when read
    with pytest.raises(FrameFileError) as err:
        reader.validate()
    assert message in str(err.value) and "\n" not in str(err.value)
    with pytest.raises(FrameFileError):
        list(reader)
    with pytest.raises(FrameFileError, match="no frame 7"):
        reader.frame(7)


def test_not_a_recording(tmp_path):
    with pytest.raises(FrameFileError, match="no such depth-frame recording"):
        FrameFileReader(tmp_path / "nothing.frames")
    with pytest.raises(DriverError, match="missing"):
        RecordedDepthCamera(tmp_path).connect()


def _edit_meta(path, **changes):
    meta = json.loads((path / "meta.json").read_text())
    meta.update(changes)
    (path / "meta.json").write_text(json.dumps(meta))


def _edit_line(path, n, **changes):
    lines = (path / "frames.jsonl").read_text().splitlines()
    d = json.loads(lines[n])
    d.update(changes)
    lines[n] = json.dumps(d)
    (path / "frames.jsonl").write_text("\n".join(lines) + "\n")


def _png(path, image):
    import cv2

    assert cv2.imwrite(str(path), image)


# --- playback ---------------------------------------------------------------------------------

def test_recorded_camera_plays_the_frames_in_order_then_holds_or_errors(tmp_path):
    path = tmp_path / "p.frames"
    write(path, n=2)
    expected = read_frame_file(path)
    with RecordedDepthCamera(path) as cam:
        assert cam.is_connected and cam.intrinsics == K and cam.depth_scale == SCALE and len(cam) == 2
        got = [cam.read() for _ in range(4)]
        assert [f.timestamp for f in got] == [expected[0].timestamp] + [expected[1].timestamp] * 3
        np.testing.assert_array_equal(got[3].depth, expected[1].depth)
    assert not cam.is_connected
    cam = RecordedDepthCamera(path, at_end="error")
    with pytest.raises(DriverError, match="not connected"):
        cam.read()
    cam.connect()
    cam.read(), cam.read()
    with pytest.raises(DriverError, match=r"recording .*p.frames has no more frames \(2 read\)"):
        cam.read()
    with pytest.raises(ValueError, match="at_end"):
        RecordedDepthCamera(path, at_end="loop")


def test_peek_shows_the_next_frame_without_using_it_up(tmp_path):
    path = tmp_path / "p.frames"
    write(path, n=2)
    expected = read_frame_file(path)
    with RecordedDepthCamera(path) as cam:
        assert cam.peek().timestamp == expected[0].timestamp and cam.frames_read == 0
        assert cam.read().timestamp == expected[0].timestamp
        cam.read()
        assert cam.peek().timestamp == expected[1].timestamp  # held at the end
    cam = RecordedDepthCamera(path, at_end="error")
    cam.connect()
    cam.read(), cam.read()
    with pytest.raises(DriverError, match="no more frames"):
        cam.peek()


def test_recorded_camera_refuses_a_recording_with_a_broken_frame_at_connect(tmp_path):
    path = tmp_path / "p.frames"
    write(path, n=2)
    (path / "depth_000001.png").unlink()
    with pytest.raises(FrameFileError, match="depth_000001.png: missing"):
        RecordedDepthCamera(path).connect()
    empty = tmp_path / "e.frames"
    FrameFileWriter(empty, K, SCALE).close()
    with pytest.raises(DriverError, match="holds no frames"):
        RecordedDepthCamera(empty).connect()


def test_recording_camera_passes_frames_on_and_records_them(tmp_path):
    source = tmp_path / "src.frames"
    write(source, n=3)
    copy = tmp_path / "copy.frames"
    inner = RecordedDepthCamera(source, at_end="error")
    cam = RecordingDepthCamera.to_path(inner, copy, pose_of_tcp=lambda: np.eye(4))
    with pytest.raises(FrameFileError, match="exists"):
        RecordingDepthCamera.to_path(inner, source)
    with pytest.raises(DriverError, match="not connected"):
        cam.read()
    with cam:
        passed = [cam.read() for _ in range(3)]
    back = FrameFileReader(copy)
    assert back.info.camera["played_from"] == str(source) and back.info.distortion.model == "brown_conrady"
    for a, b, i in zip(passed, back, range(3)):
        np.testing.assert_array_equal(a.depth, b.depth)
        assert a.timestamp == b.timestamp
        np.testing.assert_array_equal(back.T_base_tcp(i), np.eye(4))
        np.testing.assert_array_equal(back.raw(i), FrameFileReader(source).raw(i))  # re-recording is lossless



class _Connection:
    """A fake camera's connection: a flag that connect and close set."""

    connected = False

    def connect(self):
        self.connected = True

    def close(self):
        self.connected = False

    @property
    def is_connected(self):
        return self.connected


class _MetresOnly(_Connection, DepthCamera):
    """A depth camera declaring none of the optional capabilities (metres only, nothing to say of itself)."""

    def __init__(self, frames):
        self.frames = list(frames)

    @property
    def intrinsics(self):
        return K

    def read(self):
        return self.frames.pop(0)


def test_a_camera_without_the_optional_capabilities_has_their_defaults(tmp_path):
    frame = DepthFrame(np.full((K.height, K.width), 0.5, np.float32), K, 1.0)
    cam = _MetresOnly([frame])
    assert cam.peek() is None and cam.depth_scale is None and cam.distortion is None and cam.last_units is None
    assert cam.camera_info is None
    with pytest.raises(FrameFileError, match="reports no depth_scale"):
        RecordingDepthCamera.to_path(cam, tmp_path / "a.frames").connect()
    with RecordingDepthCamera.to_path(_MetresOnly([frame]), tmp_path / "b.frames", depth_scale=SCALE) as rec:
        assert rec.peek() is None  # a recording wrapper never peeks: every frame it passes on is recorded
        rec.read()
    back = FrameFileReader(tmp_path / "b.frames")
    assert back.info.distortion == Distortion() and len(back) == 1


# --- the dry run ------------------------------------------------------------------------------

def test_sim_camera_frames_record_exactly(tmp_path):
    from npmo.policies.problem import Problem
    from npmo.sim_backend.depth_noise import DepthNoise
    from npmo.sim_backend.sim_camera import SimDepthCamera
    from npmo.sim_backend.workcell import SimWorkcell

    scene = Problem(shapes=[tuple((a, b) for a in range(4) for b in range(4))], initial=[(20, 20, 0)], target=[(30, 24, 0)])
    cell = SimWorkcell.build(scene)
    sim = SimDepthCamera(cell, DepthNoise(), seed=3)
    with RecordingDepthCamera(sim, FrameFileWriter(tmp_path / "s.frames", sim.intrinsics, DepthNoise().depth_unit_m)) as cam:
        seen = [cam.read() for _ in range(2)]
    for a, b in zip(seen, read_frame_file(tmp_path / "s.frames")):
        # the noise model quantises to the unit recorded: equal but for float32 rounding (1e-7 m << 1/8 mm)
        np.testing.assert_allclose(a.depth, b.depth, rtol=0, atol=1e-7)
        assert np.array_equal(a.depth == 0, b.depth == 0)
        np.testing.assert_array_equal(a.T_base_camera, b.T_base_camera)
        assert a.timestamp == b.timestamp


def test_npmo_sim_records_frames_and_refuses_an_existing_path(tmp_path, capsys):
    from npmo.policies.instance_files import write_instances
    from npmo.policies.problem import Problem
    from npmo.runtime.cli import main

    scenario = tmp_path / "scene.yaml"
    write_instances(str(scenario), [Problem(shapes=[tuple((a, b) for a in range(4) for b in range(4))],
                                            initial=[(20, 20, 0)], target=[(30, 24, 0)])])
    frames, out = tmp_path / "run.frames", tmp_path / "run.json"
    code = main(["sim", "--scenario", str(scenario), "--planner", "greedy", "--quiet", "--record-frames", str(frames),
                 "--json", str(out)])
    text = capsys.readouterr().out
    assert code == 0, text
    assert f"depth frames: {frames}" in text
    session = json.loads(out.read_text())
    reader = FrameFileReader(frames).validate()
    assert reader.info.camera["source"] == "sim" and reader.depth_scale == 0.000125
    assert len(reader) >= len(session["cycles"]) + 1  # at least one look per cycle, and the first
    stamps = [reader.timestamp(i) for i in range(len(reader))]
    assert stamps == sorted(stamps)
    first = reader[0]
    assert first.T_base_camera is not None and reader.T_base_tcp(0) is not None
    valid = first.depth[first.depth > 0]
    assert valid.size > 0.5 * first.depth.size and 0.2 <= valid.min() and valid.max() <= 1.5

    before = sorted(os.listdir(frames))
    assert main(["sim", "--scenario", str(scenario), "--record-frames", str(frames)]) == 2
    assert "exists" in capsys.readouterr().err and sorted(os.listdir(frames)) == before
    assert main(["sim", "--scenario", str(scenario), "--record-frames", str(tmp_path / "run.rrd")]) == 2
    assert "NAME.frames" in capsys.readouterr().err
    assert main(["sim", "--scenario", str(scenario), "--record-frames", str(tmp_path / "no" / "x.frames")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "x.frames" in err


# ---------------------------------------------------------------------------------------------
# Colour recordings


def _rgb(i: int) -> np.ndarray:
    rng = np.random.default_rng(i)
    return rng.integers(0, 256, (K.height, K.width, 3)).astype(np.uint8)


class _FakeColor(_Connection, ColorCamera):
    """A ColorCamera serving generated frames (no recording of its own, no camera_info)."""

    def __init__(self, intrinsics=K, distortion=(0.1, -0.05, 0.001, 0.002, 0.01)):
        from npmo.drivers import ColorFrame

        self.k, self.d, self.n, self._frame = intrinsics, distortion, 0, ColorFrame

    def read(self):
        self.n += 1
        return self._frame(_rgb(self.n), 100.0 + self.n, self.k, self.d, np.eye(4) * 1.0)


def test_colour_recording_round_trip_is_bit_exact_with_intrinsics_and_poses(tmp_path):
    from npmo.drivers.frame_file import COLOR_FORMAT, ColorFrameReader, RecordingColorCamera
    from npmo.drivers.recorded_camera import RecordedColorCamera

    path = tmp_path / "views.color.frames"
    source = _FakeColor()
    tcp = np.eye(4)
    tcp[:3, 3] = (0.3, 0.0, 0.2)
    with RecordingColorCamera(source, path, camera_info=INFO, pose_of_tcp=lambda: tcp) as cam:
        sent = [cam.read() for _ in range(3)]
    meta = json.loads((path / "meta.json").read_text())
    assert meta["format"] == COLOR_FORMAT and meta["kind"] == "color" and meta["size"] == [K.width, K.height]
    assert meta["distortion"] == {"model": "opencv", "coeffs": list(source.d)} and meta["camera"]["serial"] == "0042"
    back = ColorFrameReader(path).validate()
    assert len(back) == 3 and back.info.intrinsics == K
    np.testing.assert_array_equal(back.T_base_tcp(1), tcp)
    with RecordedColorCamera(path, at_end="error") as play:
        for f in sent:
            g = play.read()
            np.testing.assert_array_equal(g.image, f.image)  # RGB order kept, lossless
            assert g.image.dtype == np.uint8 and g.intrinsics == K and g.distortion == source.d
            assert g.timestamp == f.timestamp
            np.testing.assert_array_equal(g.T_base_camera, f.T_base_camera)
        with pytest.raises(DriverError, match="has no more frames"):
            play.read()
    import cv2

    on_disk = cv2.imread(str(path / "color_000000.png"), cv2.IMREAD_COLOR)
    np.testing.assert_array_equal(on_disk[:, :, ::-1], sent[0].image)  # an ordinary RGB PNG


def test_a_colour_camera_without_intrinsics_records_null_and_plays_back_none(tmp_path):
    from npmo.drivers.frame_file import RecordingColorCamera
    from npmo.drivers.recorded_camera import RecordedColorCamera

    path = tmp_path / "nok.frames"
    with RecordingColorCamera(_FakeColor(intrinsics=None, distortion=()), path) as cam:
        cam.read()
    assert json.loads((path / "meta.json").read_text())["intrinsics"] is None
    with RecordedColorCamera(path) as play:
        f = play.read()
        assert f.intrinsics is None and f.distortion == () and play.read() is f  # hold at the end


def test_depth_and_colour_readers_refuse_each_other_in_one_line(tmp_path):
    from npmo.drivers.frame_file import ColorFrameReader, ColorFrameWriter

    depth = tmp_path / "d.frames"
    FrameFileWriter(depth, K, SCALE, INFO).close()
    colour = tmp_path / "c.frames"
    ColorFrameWriter(colour, K.width, K.height, K).close()
    with pytest.raises(FrameFileError, match="a colour recording .*not depth frames"):
        FrameFileReader(colour)
    with pytest.raises(FrameFileError, match="a depth recording .*not colour frames"):
        ColorFrameReader(depth)
    with pytest.raises(FrameFileError, match="exists; choose another recording"):
        ColorFrameWriter(colour, K.width, K.height)


def test_colour_writer_refuses_a_wrong_frame_and_a_changed_camera(tmp_path):
    from npmo.drivers import ColorFrame
    from npmo.drivers.frame_file import ColorFrameReader, ColorFrameWriter

    path = tmp_path / "w.frames"
    with ColorFrameWriter(path, K.width, K.height, K) as w:
        w.append(ColorFrame(_rgb(0), 1.0, K))
        with pytest.raises(FrameFileError, match="must be RGB uint8"):
            w.append(ColorFrame(_rgb(0)[:, :, 0], 2.0, K))
        with pytest.raises(FrameFileError, match="intrinsics or distortion differ"):
            w.append(ColorFrame(_rgb(0), 2.0, None))
    with open(path / "frames.jsonl", "a") as f:
        f.write('{"index": 1, "timest')  # a writer killed mid-line
    r = ColorFrameReader(path)
    assert len(r) == 1 and r.partial_tail
    (path / "color_000000.png").write_bytes(b"not a png")
    with pytest.raises(FrameFileError, match="not a readable PNG"):
        r.frame(0)
