"""The session recording's colour: an RGB-D frame's colour logged beside its depth, in the depth's
image plane (``world/camera/depth/color``), none for a depth-only frame, a wrong one refused."""

from __future__ import annotations

import subprocess
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest
import rerun as rr

from npmo.drivers.types import CameraIntrinsics, DepthFrame
from npmo.runtime.recording import SessionRecorder
from npmo.runtime.session_log import CycleLog

RERUN = Path(sys.executable).parent / "rerun"
H, W = 24, 32
COLOR_ENTITY = "/world/camera/depth/color"


@pytest.fixture(scope="module", autouse=True)
def strict_rerun():
    before = rr.strict_mode()
    rr.set_strict_mode(True)
    yield
    rr.set_strict_mode(before)


def _recorder(path: Path) -> SessionRecorder:
    return SessionRecorder(path, session_info={"robot": "test"}, T_base_grid=np.eye(4), cell_size=0.03, grid_size=8)


def _image(i: int) -> np.ndarray:
    image = np.zeros((H, W, 3), dtype=np.uint8)
    image[..., 0], image[..., 1], image[..., 2] = 10 * i, 100, np.arange(W, dtype=np.uint8)[None, :]
    return image


def _logged_images(path: Path) -> list[np.ndarray]:
    from rerun.chunk import RrdReader

    out = []
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for chunk in RrdReader(str(path)).stream():
            if chunk.entity_path != COLOR_ENTITY:
                continue
            column = chunk.to_record_batch().column("Image:buffer")
            for row in column.to_pylist():
                out.append(np.frombuffer(bytes(row[0]), dtype=np.uint8).reshape(H, W, 3))
    return out


def test_colour_is_logged_beside_depth_and_the_file_verifies(tmp_path):
    path = tmp_path / "s.rrd"
    with _recorder(path) as rec:
        depth = np.full((H, W), 0.5, dtype=np.float32)
        for c in (1, 2, 3):
            rec.start_cycle(c)
            rec.depth(depth, 30.0, 30.0, 16.0, 12.0, np.eye(4), color=_image(c) if c != 2 else None)
    logged = _logged_images(path)
    assert len(logged) == 2  # the depth-only frame of cycle 2 has none
    assert np.array_equal(logged[0], _image(1)) and np.array_equal(logged[1], _image(3))
    done = subprocess.run([str(RERUN), "rrd", "verify", str(path)], capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stderr + done.stdout


def test_a_colour_not_aligned_to_the_depth_is_refused(tmp_path):
    with _recorder(tmp_path / "s.rrd") as rec:
        rec.start_cycle(1)
        with pytest.raises(ValueError, match=r"colour must be \(24, 32, 3\) uint8 RGB, got uint8 \(12, 16, 3\)"):
            rec.depth(np.zeros((H, W), np.float32), 30.0, 30.0, 16.0, 12.0, np.eye(4),
                      color=np.zeros((12, 16, 3), np.uint8))


def test_the_cycle_log_passes_the_frames_colour_on(tmp_path):
    path = tmp_path / "s.rrd"
    k = CameraIntrinsics(W, H, 30.0, 30.0, 16.0, 12.0)
    with _recorder(path) as rec:
        log = CycleLog(rec)
        rec.start_cycle(1)
        log.depth(DepthFrame(np.full((H, W), 0.5, np.float32), k, 1.0, color=_image(5), color_timestamp=1.0), np.eye(4))
        log.depth(DepthFrame(np.full((H, W), 0.5, np.float32), k, 2.0), np.eye(4))
    (logged,) = _logged_images(path)
    assert np.array_equal(logged, _image(5))
