"""The perception bench's looks (:mod:`npmo.runtime.bench_views`): a view from straight above the
point perception asks about, fused into the look, the arm put back; and a perceiver that takes no
extra views gets none."""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np  # noqa: E402

from npmo.calibration.robot_model import ToolDownIK  # noqa: E402
from npmo.perception.camera_pose import CameraPoseFromArm  # noqa: E402
from npmo.policies.problem import Problem  # noqa: E402
from npmo.runtime.bench_views import BenchViews, take_look  # noqa: E402
from npmo.sim_backend.depth_noise import DepthNoise  # noqa: E402
from npmo.sim_backend.workcell import SimWorkcell  # noqa: E402

SQUARE = tuple((a, b) for a in range(4) for b in range(4))
POINT = (0.05, 0.22)  # grid frame, m: a corner region of the 0.288 m grid


class _AsksOnce:
    """A perceiver double: asks to look at ``POINT`` after the home frame, records what it gets."""

    def __init__(self) -> None:
        self.calls: list[tuple] = []

    def perceive(self, frame, T_base_cam, prior=None, extra_views=()):
        self.calls.append((frame, T_base_cam, tuple(extra_views)))
        return _Result(() if extra_views else (POINT,))


class _NoFusion:
    def __init__(self) -> None:
        self.calls = 0

    def perceive(self, frame, T_base_cam, prior=None):
        self.calls += 1
        return _Result((POINT,))


class _Result:
    def __init__(self, look_at) -> None:
        self.look_at = look_at


def _views():
    problem = Problem(shapes=(SQUARE,), initial=((10, 45, 0),), target=((30, 30, 0),))
    cell = SimWorkcell.build(problem)
    return cell, BenchViews(cell, CameraPoseFromArm(cell.config.T_tool0_camera), ToolDownIK(cell.tool), seed=1)


def test_a_look_takes_the_view_from_above_and_puts_the_arm_back():
    cell, views = _views()
    home_q = cell.index.arm_q(cell.data)
    perceiver = _AsksOnce()
    with views:
        look = take_look(perceiver, views, DepthNoise(), np.random.default_rng(0))
    assert look.views == 2 and look.unreachable == 0 and len(perceiver.calls) == 2
    frame, t_home, extra = perceiver.calls[1]
    assert len(extra) == 1 and frame.color is not None and extra[0][0].color is not None
    t_above = extra[0][1]
    point = cell.workspace.grid_to_base(np.array([*POINT, 0.0]))
    assert np.linalg.norm(t_above[:2, 3] - point[:2]) < 2e-3  # the camera straight above the point
    assert t_above[2, 2] < -0.999 and t_above[2, 3] > 0.3  # looking down, from looking height
    assert np.linalg.norm(t_home[:2, 3] - t_above[:2, 3]) > 0.05  # not from home
    np.testing.assert_allclose(cell.index.arm_q(cell.data), home_q)  # teleported back


def test_a_perceiver_without_extra_views_gets_one_frame():
    _, views = _views()
    perceiver = _NoFusion()
    with views:
        look = take_look(perceiver, views, DepthNoise(), np.random.default_rng(0))
    assert look.views == 1 and perceiver.calls == 1
