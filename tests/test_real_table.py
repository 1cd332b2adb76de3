"""The laminate table (``sim.table: laminate``, ``SceneConfig.laminate_tiles``): 5 mm ABS tiles at
their density, friction 0.3. Pressed with the runtime's force and slid, or turned about the pressed
point, a tile follows the pad without tipping: with MuJoCo's default contacts, a rounded tip or a
2 ms step it did not (``tests/bench_press_trials.py`` prints every trial)."""

from __future__ import annotations

import math
import os
import sys

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np  # noqa: E402
import pytest  # noqa: E402

sys.path.insert(0, os.path.dirname(__file__))

from bench_press_trials import SHAPES, trial  # noqa: E402

from npmo.runtime.config import SimSettings  # noqa: E402
from npmo.runtime.sim_session import scene_config  # noqa: E402
from npmo.sim_backend.scene import SceneConfig  # noqa: E402
from npmo.sim_backend.workcell import off_table_reason  # noqa: E402

PRESS_N = 3.0  # the runtime's motion.press_force_n
DEPTH_M = 0.003  # its motion.press_depth_m


@pytest.mark.parametrize("shape, move", [("bar 1x2", "slide"), ("square 3x3", "slide"), ("L", "turn"),
                                         ("bar 2x8", "slide"), ("tile 6x4", "long"), ("bar 2x13", "long")])
def test_a_pressed_tile_follows_the_pad_without_tipping(shape, move):
    row = trial(SceneConfig.laminate_tiles(), SHAPES[shape], move, PRESS_N, DEPTH_M)
    assert row["outcome"] == "reached"
    assert row["max_tilt_deg"] < 5.0, row
    assert row["error_mm"] < 1.0 and abs(row["yaw_error_deg"]) < 1.0, row


def test_a_coarser_physics_step_lets_a_pressed_tile_creep_behind_the_pad():
    """The control for the long slides above: at 0.5 ms the same 6 x 4 tile ends mm behind the pad
    (MuJoCo's numerical slip, which walked the pad off long bars in the loop)."""
    import dataclasses
    row = trial(dataclasses.replace(SceneConfig.laminate_tiles(), timestep=0.0005), SHAPES["tile 6x4"], "long",
                PRESS_N, DEPTH_M)
    assert row["error_mm"] > 2.0, row


def test_the_laminate_preset_is_a_real_table():
    cfg = SceneConfig.laminate_tiles()
    assert min(cfg.object_friction[0], cfg.table_friction[0], cfg.wall_friction[0]) >= 0.25
    # a tile stays up under a press-slide when height < width / (2 friction): 4.5 mm wide at 0.3
    assert cfg.object_height < 0.0045 / (2 * cfg.table_friction[0])
    assert cfg.object_mass is None and 1000 <= cfg.object_density <= 1100  # ABS, not a chosen mass
    assert cfg.pad_face_half_m is not None  # a flat rubber face, not a rounded tip


def test_the_config_chooses_the_table():
    assert scene_config(SimSettings(table="laminate")).object_height == SceneConfig.laminate_tiles().object_height
    slick = scene_config(SimSettings(table="slick"))
    assert (slick.object_height, slick.table_friction) == (SceneConfig().object_height, SceneConfig().table_friction)


def test_why_a_body_is_off_the_table():
    side, h = 0.3, 0.005
    assert off_table_reason(0.0, np.array([0.1, 0.1, h / 2]), side, h) == ""
    assert off_table_reason(math.radians(90), np.array([0.1, 0.1, h / 2]), side, h).startswith("tipped 90")
    assert off_table_reason(0.0, np.array([0.31, 0.1, h / 2]), side, h).startswith("outside the grid")
    assert off_table_reason(0.0, np.array([0.1, 0.1, 1.5 * h]), side, h).startswith("lifted")


def test_the_tools_rod_clears_the_walls_while_pressing():
    from npmo.calibration.tool import ToolSpec
    for cfg in (SceneConfig(), SceneConfig.laminate_tiles()):
        assert cfg.rod_clearance_problem(ToolSpec(), DEPTH_M) == ""
    tall_walls = SceneConfig.laminate_tiles(wall_height=0.05)  # the rod 47 mm up hit them (a protective stop)
    assert "walls" in tall_walls.rod_clearance_problem(ToolSpec(), DEPTH_M)


@pytest.mark.parametrize("from_where_it_is", [True, False])
def test_a_push_from_a_body_off_its_cell_ends_on_the_goal(from_where_it_is):
    """A 3 x 3 tile 1.8 mm and 4 deg off its cell, pushed 20 cells along x and 10 along y: pressed
    where it is, with the offset faded out along the path, it ends on the goal; pressed where its
    cell says, it keeps the offset (the control case, so the test can tell them apart)."""
    from npmo.calibration.continuous_pose import ContinuousPose, of_grid_pose, pose_error
    from npmo.policies.problem import Problem
    from npmo.runtime.config import MotionSettings
    from npmo.runtime.push_path import plan_push
    from npmo.sim_backend.sim_arm import SimArm
    from npmo.sim_backend.workcell import SimWorkcell

    shape = SHAPES["square 3x3"]
    cell = SimWorkcell.build(Problem(shapes=[shape], initial=[(15, 15, 0)], target=[(35, 25, 0)]),
                             config=SceneConfig.laminate_tiles())
    c = cell.workspace.cell_size
    nominal = of_grid_pose(shape, (15, 15, 0), c)
    start = ContinuousPose(nominal.x_m + 0.0015, nominal.y_m - 0.001, 4.0, 0.0002, 0.3)
    cell.place_objects([start])
    path = np.array([(15 + k, 15, 0) for k in range(21)] + [(35, 15 + k, 0) for k in range(1, 11)])
    push = plan_push(cell.workspace, shape, path, cell.config.object_height, MotionSettings(),
                     start=start if from_where_it_is else None)
    with SimArm(cell) as arm:
        assert arm.move_path(push.waypoints).outcome.value == "reached"
    cell.settle(0.2)
    truth = cell.ground_truth().objects[0].continuous
    error_m, yaw_deg = pose_error(shape, truth, of_grid_pose(shape, (35, 25, 0), c))
    if from_where_it_is:
        assert error_m < 0.0007 and yaw_deg < 1.0, (error_m, yaw_deg, truth)
    else:
        assert error_m > 0.0012 or yaw_deg > 3.0, (error_m, yaw_deg)


@pytest.mark.parametrize("slip_check", [True, False])
def test_a_press_on_a_jammed_tile_stops_as_press_lost_before_the_pad_slides_off_it(slip_check):
    """A 3 x 3 tile pushed into a wall jams. The pad's sideways force reaches its grip on the top: the
    arm stops there (PRESS_LOST), the pad still near where it pressed (1.2 mm on), not at an edge
    where a press flips a tile. Without that check (the control), the pad slides 5 mm over the top
    toward its far edge, until it meets more than 10 N sideways."""
    import dataclasses
    from npmo.calibration.robot_model import pad_target
    from npmo.calibration.workspace import object_pose_in_base
    from npmo.drivers import Waypoint
    from npmo.drivers.types import MoveOutcome
    from npmo.policies.problem import Problem
    from npmo.runtime.push_path import press_point
    from npmo.sim_backend.sim_arm import SimArm, SimArmConfig
    from npmo.sim_backend.workcell import SimWorkcell

    shape = SHAPES["square 3x3"]
    walls = tuple((23, y) for y in range(14, 28))
    cell = SimWorkcell.build(Problem(shapes=[shape], initial=[(20, 20, 0)], target=[(20, 20, 0)], walls=walls),
                             config=SceneConfig.laminate_tiles())
    cell.settle(0.2)
    u, v = press_point(shape, cell.workspace.cell_size)
    pressed = (object_pose_in_base(cell.workspace, shape, (20, 20, 0)) @ np.array([u, v, 0.0, 1.0]))[:3]
    h = cell.config.object_height
    toward_wall = cell.workspace.T_base_grid[:3, 0] * 0.03  # grid +x, 3 cm: through the wall's cells

    def at(offset, press: bool) -> Waypoint:
        return Waypoint(pad_target(pressed + offset, 0.0), 0.03, 0.3, press_force=PRESS_N if press else None)

    path = [at((0, 0, h + 0.02), False), at((0, 0, h - DEPTH_M - h + h), True), at(toward_wall + (0, 0, h - DEPTH_M - h + h), True)]
    config = SimArmConfig() if slip_check else dataclasses.replace(SimArmConfig(), press_slip_fraction=1e9)
    with SimArm(cell, config=config) as arm:
        result = arm.move_path(path)
    assert result.outcome is MoveOutcome.PRESS_LOST, result.reason
    body = cell.index.object_body_ids[0]
    pad_in_body = cell.data.xmat[body].reshape(3, 3).T @ (cell.data.site_xpos[cell.index.pad_site_id] - cell.data.xpos[body])
    if slip_check:
        assert "pressed part stopped" in result.reason, result.reason
        # still on the top, further from its edges than friction x height (0.3 x 5 mm), the tile flat
        assert np.all(np.abs(pad_in_body[:2]) < 1.5 * cell.workspace.cell_size - 0.0015), pad_in_body
        assert cell.ground_truth().objects[0].tilt_rad < math.radians(3)
    else:
        assert "pressed part stopped" not in result.reason, result.reason
        assert abs(pad_in_body[0]) > 0.003, pad_in_body  # it slid over the top, toward the far edge
