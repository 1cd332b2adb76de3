"""Colour beside depth in depth-frame recordings: RGB-D frames record their colour (a PNG per
frame, bit for bit), frames without colour and recordings from before colour read as depth only,
the recorded camera replays the colour (or not, on request), and a bad colour is one line."""

from __future__ import annotations

import json
import os

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np  # noqa: E402
import pytest  # noqa: E402

from npmo.drivers import CameraIntrinsics, DepthFrame  # noqa: E402
from npmo.drivers.frame_file import (COLOR_BESIDE_DEPTH, INDEX, META, FrameFileError, FrameFileReader,  # noqa: E402
                                     FrameFileWriter, RecordingDepthCamera, read_frame_file)
from npmo.drivers.recorded_camera import RecordedDepthCamera  # noqa: E402

K = CameraIntrinsics(32, 24, 30.0, 31.0, 15.5, 11.5)
SCALE = 0.000125


def _frame(i: int, with_color: bool) -> DepthFrame:
    rng = np.random.default_rng(i)
    z = np.full((K.height, K.width), 0.45, dtype=np.float32)
    z[5:9, 5:12] = 0.4
    color = rng.integers(0, 256, (K.height, K.width, 3), dtype=np.uint8) if with_color else None
    return DepthFrame(z, K, 1.0 + i, np.eye(4), color=color, color_timestamp=1.0 + i + 0.004 if with_color else None)


def _write(path, colours=(True, False, True)) -> list[DepthFrame]:
    frames = [_frame(i, c) for i, c in enumerate(colours)]
    with FrameFileWriter(path, K, SCALE) as w:
        for f in frames:
            w.append(f)
    return frames


def test_colour_is_recorded_beside_depth_bit_for_bit(tmp_path):
    path = tmp_path / "rgbd.frames"
    written = _write(path)
    meta = json.loads((path / META).read_text())
    assert meta["color"] == COLOR_BESIDE_DEPTH
    lines = [json.loads(line) for line in (path / INDEX).read_text().splitlines()]
    assert [line.get("color_file") for line in lines] == ["color_000000.png", None, "color_000002.png"]
    assert sorted(p.name for p in path.glob("color_*.png")) == ["color_000000.png", "color_000002.png"]
    reader = FrameFileReader(path).validate()
    assert [reader.has_color(i) for i in range(3)] == [True, False, True]
    for w, r in zip(written, read_frame_file(path)):
        if w.color is None:
            assert r.color is None and r.color_timestamp is None
        else:
            assert r.color is not None and r.color.dtype == np.uint8 and np.array_equal(r.color, w.color)
            assert r.color_timestamp == w.color_timestamp
        np.testing.assert_allclose(r.depth, w.depth, atol=SCALE / 2)
    assert reader.frame(0, color=False).color is None


def test_a_recording_from_before_colour_reads_as_depth_only(tmp_path):
    path = tmp_path / "old.frames"
    _write(path, (False, False))
    meta = json.loads((path / META).read_text())
    del meta["color"]  # what a writer from before colour wrote
    (path / META).write_text(json.dumps(meta))
    frames = read_frame_file(path)
    assert len(frames) == 2 and all(f.color is None for f in frames)
    with RecordedDepthCamera(path) as cam:
        assert cam.read().color is None


def test_the_recorded_camera_replays_colour_or_depth_alone(tmp_path):
    path = tmp_path / "rgbd.frames"
    written = _write(path)
    with RecordedDepthCamera(path, at_end="error") as cam:
        peeked = cam.peek()
        seen = [cam.read() for _ in range(3)]
    assert peeked.color is not None and np.array_equal(peeked.color, written[0].color)
    assert [f.color is not None for f in seen] == [True, False, True]
    assert np.array_equal(seen[2].color, written[2].color) and seen[2].color_timestamp == written[2].color_timestamp
    with RecordedDepthCamera(path, color=False) as cam:
        assert all(cam.read().color is None for _ in range(3))


def test_a_wrong_colour_is_refused_in_one_line(tmp_path):
    with FrameFileWriter(tmp_path / "w.frames", K, SCALE) as w:
        bad = DepthFrame(_frame(0, False).depth, K, 1.0, color=np.zeros((K.height, K.width), np.uint8))
        with pytest.raises(FrameFileError, match=r"frame 0's colour must be RGB uint8 24 x 32 x 3 .*got uint8 \(24, 32\)"):
            w.append(bad)
        assert w.count == 0 and not list((tmp_path / "w.frames").glob("*.png"))


@pytest.mark.parametrize("damage, message", [
    ("delete", "color_000000.png: missing (frame 0"),
    ("grey", "frame 0's colour must be an 8-bit RGB PNG"),
    ("small", "frame 0's colour is 16 x 12, the depth's intrinsics"),
])
def test_a_broken_colour_png_names_it(tmp_path, damage, message):
    import cv2

    path = tmp_path / "rgbd.frames"
    _write(path)
    png = path / "color_000000.png"
    if damage == "delete":
        png.unlink()
    elif damage == "grey":
        cv2.imwrite(str(png), np.zeros((K.height, K.width), np.uint8))
    else:
        cv2.imwrite(str(png), np.zeros((12, 16, 3), np.uint8))
    with pytest.raises(FrameFileError) as err:
        FrameFileReader(path).validate()
    assert message in str(err.value) and "\n" not in str(err.value)


def test_a_line_naming_a_colour_outside_the_recording_is_refused(tmp_path):
    path = tmp_path / "rgbd.frames"
    _write(path, (True,))
    line = json.loads((path / INDEX).read_text())
    line["color_file"] = "../elsewhere.png"
    (path / INDEX).write_text(json.dumps(line) + "\n")
    with pytest.raises(FrameFileError, match="frame 0: color_file must be a PNG name inside the recording"):
        FrameFileReader(path)


def test_a_simulated_rgbd_camera_records_and_replays_its_colour(tmp_path):
    from npmo.policies.problem import Problem
    from npmo.sim_backend.depth_noise import DepthNoise
    from npmo.sim_backend.sim_camera import SimDepthCamera
    from npmo.sim_backend.workcell import SimWorkcell

    scene = Problem(shapes=[tuple((a, b) for a in range(4) for b in range(4))], initial=[(20, 20, 0)], target=[(30, 24, 0)])
    cell = SimWorkcell.build(scene)
    sim = SimDepthCamera(cell, DepthNoise(), seed=3)
    path = tmp_path / "s.frames"
    with RecordingDepthCamera.to_path(sim, path, depth_scale=DepthNoise().depth_unit_m) as cam:
        seen = [cam.read() for _ in range(2)]
    with RecordedDepthCamera(path) as replay:
        back = [replay.read() for _ in range(2)]
    for a, b in zip(seen, back):
        assert a.color is not None and b.color is not None and np.array_equal(a.color, b.color)
        assert a.color_timestamp == b.color_timestamp == a.timestamp
