"""The simulated depth camera's aligned colour: one RGB-D frame per read, the colour of the same
camera at the same physics state, seeded noise on a stream of its own (the depth of a seed is what
it was without colour), and depth-only frames on request."""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np  # noqa: E402
import pytest  # noqa: E402

from npmo.calibration.workspace import object_pose_in_base  # noqa: E402
from npmo.policies.colors import DEFAULT_PALETTE  # noqa: E402
from npmo.policies.problem import Problem  # noqa: E402
from npmo.sim_backend.depth_noise import DepthNoise  # noqa: E402
from npmo.sim_backend.rgb_noise import RGBNoise  # noqa: E402
from npmo.sim_backend.sim_camera import SimDepthCamera, SimRGBCamera  # noqa: E402
from npmo.sim_backend.workcell import SimWorkcell  # noqa: E402

SQUARE = [(a, b) for a in range(4) for b in range(4)]
POSES = [(20, 20, 0), (40, 30, 0), (28, 44, 0)]


@pytest.fixture(scope="module")
def cell() -> SimWorkcell:
    problem = Problem(shapes=[SQUARE] * 3, initial=POSES, target=POSES, walls=[(62, j) for j in range(64)])
    return SimWorkcell.build(problem)


def _read(cell: SimWorkcell, **kw):
    with SimDepthCamera(cell, **kw) as cam:
        return cam.read()


def test_frames_carry_colour_aligned_to_depth(cell):
    frame = _read(cell, noise=DepthNoise(enabled=False), rgb_noise=RGBNoise(enabled=False))
    k = frame.intrinsics
    assert frame.color is not None and frame.color.dtype == np.uint8 and frame.color.shape == (k.height, k.width, 3)
    assert frame.color_timestamp == frame.timestamp == cell.time
    t_cam_base = np.linalg.inv(frame.T_base_camera)
    for i, pose in enumerate(POSES):
        top = object_pose_in_base(cell.workspace, SQUARE, pose)[:3, 3] + (0, 0, cell.config.object_height)
        p = t_cam_base[:3, :3] @ top + t_cam_base[:3, 3]
        u, v = int(round(k.fx * p[0] / p[2] + k.cx)), int(round(k.fy * p[1] / p[2] + k.cy))
        assert abs(frame.depth[v, u] - p[2]) < 0.001  # the depth pixel is the top's ...
        seen = frame.color[v, u].astype(float)  # ... and so is the colour pixel there
        nominal = np.asarray(DEFAULT_PALETTE[i], dtype=float)
        assert np.abs(seen - 0.93 * nominal).max() < 16, (i, seen, nominal)


def test_colour_is_the_colour_cameras_image(cell):
    """With the noise off, the same image the colour camera renders (the same renderer setup)."""
    frame = _read(cell, rgb_noise=RGBNoise(enabled=False))
    with SimRGBCamera(cell, RGBNoise(enabled=False)) as rgb:
        image = rgb.read().image
    assert frame.color is not None and np.array_equal(frame.color, image)


def test_depth_only_frames(cell):
    frame = _read(cell, color=False)
    assert frame.color is None and frame.color_timestamp is None


def _depths(cell: SimWorkcell, n: int, **kw) -> list[np.ndarray]:
    with SimDepthCamera(cell, **kw) as cam:
        return [cam.read().depth for _ in range(n)]


def test_depth_of_a_seed_is_unchanged_by_colour(cell):
    """The depth noise still draws from default_rng(seed) alone: colour or none, frame after frame
    the depth is the noise-free render with DepthNoise applied from that stream, bit for bit."""
    clean = _read(cell, noise=DepthNoise(enabled=False), color=False).depth
    for seed in (0, 5):
        rng = np.random.default_rng(seed)
        expected = [DepthNoise().apply(clean, rng) for _ in range(3)]
        with_colour = _depths(cell, 3, seed=seed)
        without = _depths(cell, 3, seed=seed, color=False)
        for e, a, b in zip(expected, with_colour, without):
            assert a.tobytes() == e.tobytes() and b.tobytes() == e.tobytes()


def test_colour_noise_is_seeded_and_switchable(cell):
    a, b, c = (_read(cell, seed=s).color for s in (3, 3, 4))
    assert a is not None and b is not None and c is not None
    assert np.array_equal(a, b) and not np.array_equal(a, c)
    clean = _read(cell, rgb_noise=RGBNoise(enabled=False)).color
    assert clean is not None
    assert 1.0 < np.std(a.astype(float) - clean.astype(float)) < 8.0
    with SimDepthCamera(cell, seed=3) as cam:  # successive frames draw new noise
        first, second = cam.read().color, cam.read().color
    assert first is not None and second is not None and not np.array_equal(first, second)
