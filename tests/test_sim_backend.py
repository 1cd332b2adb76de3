"""The simulated arm and camera: pushes that really move objects, protective stops, depth, contracts."""

from __future__ import annotations

import math
import os

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np  # noqa: E402
import pytest  # noqa: E402

from arm_contract import run_arm_contract  # noqa: E402
from npmo.calibration.robot_model import pad_target  # noqa: E402
from npmo.calibration.workspace import object_pose_in_base  # noqa: E402
from npmo.drivers import MoveOutcome, PathRejected, Waypoint  # noqa: E402
from npmo.policies.problem import Problem  # noqa: E402
from npmo.sim_backend.depth_noise import DepthNoise  # noqa: E402
from npmo.sim_backend.sim_arm import SimArm  # noqa: E402
from npmo.sim_backend.sim_camera import SimDepthCamera  # noqa: E402
from npmo.sim_backend.workcell import SimWorkcell  # noqa: E402

BOX = tuple((a, b) for a in range(8) for b in range(8))  # 36 mm square
PRESS_DEPTH = 0.002
LIFT = 0.05


def _cell(shapes, initial, walls=()):
    problem = Problem(shapes=shapes, initial=initial, target=initial, walls=walls)
    return SimWorkcell.build(problem)


PRESS_FORCE = 3.0  # N, the runtime's default (motion.press_force_n)


def _press_path(cell, centre, moves, yaw0=0.0, depth=PRESS_DEPTH, force: float | None = PRESS_FORCE):
    """Approach above ``centre``, press (compliant, ``force`` N), then slide/turn through ``moves``
    [(dx, dy, yaw)], lift."""
    h = cell.config.object_height
    press = h - depth
    c = np.asarray(centre, dtype=float)
    path = [Waypoint(pad_target(c + (0, 0, h + LIFT), yaw0), 0.1, 0.5),
            Waypoint(pad_target(c + (0, 0, press), yaw0), 0.03, 0.3, press_force=force)]
    for dx, dy, yaw in moves:
        path.append(Waypoint(pad_target(c + (dx, dy, press), yaw), 0.05, 0.3, press_force=force))
    last = path[-1].T_base_tcp[:3, 3]
    path.append(Waypoint(pad_target((last[0], last[1], h + LIFT), moves[-1][2] if moves else yaw0), 0.05, 0.3))
    return path


def _object_xy_yaw(cell, i):
    t = cell.index.object_pose(cell.data, i)
    return t[:2, 3].copy(), math.atan2(t[1, 0], t[0, 0])


def test_press_and_slide_10cm_ends_within_2mm_and_2deg():
    cell = _cell([BOX], [(20, 20, 0)])
    arm = SimArm(cell)
    with arm:
        start, yaw0 = _object_xy_yaw(cell, 0)
        centre = object_pose_in_base(cell.workspace, BOX, (20, 20, 0))[:3, 3]
        result = arm.move_path(_press_path(cell, centre, [(0.10, 0.0, 0.0)]))
        assert result.outcome is MoveOutcome.REACHED, result.reason
        cell.settle(0.2)
        end, yaw1 = _object_xy_yaw(cell, 0)
    assert np.linalg.norm(end - (start + (0.10, 0.0))) < 0.002
    assert abs(math.degrees(yaw1 - yaw0)) < 2.0


def test_l_shaped_path_and_a_quarter_turn():
    cell = _cell([BOX], [(20, 20, 0)])
    with SimArm(cell) as arm:
        start, yaw0 = _object_xy_yaw(cell, 0)
        centre = object_pose_in_base(cell.workspace, BOX, (20, 20, 0))[:3, 3]
        moves = [(0.06, 0.0, 0.0), (0.06, 0.05, 0.0), (0.06, 0.05, math.pi / 2)]
        result = arm.move_path(_press_path(cell, centre, moves))
        assert result.outcome is MoveOutcome.REACHED, result.reason
        cell.settle(0.2)
        end, yaw1 = _object_xy_yaw(cell, 0)
    assert np.linalg.norm(end - (start + (0.06, 0.05))) < 0.002
    turned = math.degrees((yaw1 - yaw0 + math.pi) % (2 * math.pi) - math.pi)
    assert abs(turned - 90.0) < 2.0
    truth = cell.ground_truth().objects[0]
    assert truth.on_table and truth.pose[2] == 6  # a quarter turn is 6 rotation bins


def _pressed_forces(arm, path) -> tuple[MoveOutcome, np.ndarray]:
    """The move's outcome and the pad's vertical contact force sampled while it ran (N)."""
    import threading

    forces: list[float] = []
    done = threading.Event()

    def watch() -> None:
        while not done.is_set():
            forces.append(float(arm.state().tcp_force[2]))
            done.wait(0.002)

    watcher = threading.Thread(target=watch)
    watcher.start()
    try:
        outcome = arm.move_path(path).outcome
    finally:
        done.set()
        watcher.join()
    return outcome, np.abs(np.array(forces))


@pytest.mark.parametrize("depth", [0.001, 0.004])
def test_the_press_force_is_the_commanded_one_whatever_the_depth(depth):
    """Force-bounded pressing: commanded 1 mm or 4 mm into the top (a position error of 3 mm), the
    pad presses with the waypoints' force, not with what a stiff position servo would give."""
    cell = _cell([BOX], [(20, 20, 0)])
    arm = SimArm(cell)
    with arm:
        centre = object_pose_in_base(cell.workspace, BOX, (20, 20, 0))[:3, 3]
        outcome, forces = _pressed_forces(arm, _press_path(cell, centre, [(0.03, 0.0, 0.0)], depth=depth))
        assert outcome is MoveOutcome.REACHED
        pressed = forces[forces > 0.5]
        assert len(pressed) > 20
        assert abs(np.median(pressed) - PRESS_FORCE) < 0.5 and pressed.max() < 2 * PRESS_FORCE, (np.median(pressed), pressed.max())
        cell.settle(0.2)
        moved, _ = _object_xy_yaw(cell, 0)
        assert moved[0] - centre[0] == pytest.approx(0.03, abs=0.002)


def test_a_press_force_at_the_contact_limit_is_rejected_before_motion():
    cell = _cell([BOX], [(20, 20, 0)])
    arm = SimArm(cell)
    with arm:
        centre = object_pose_in_base(cell.workspace, BOX, (20, 20, 0))[:3, 3]
        before = cell.data.qpos.copy()
        with pytest.raises(PathRejected, match="press force 60.0 N"):
            arm.move_path(_press_path(cell, centre, [(0.03, 0.0, 0.0)], force=60.0))
        np.testing.assert_array_equal(cell.data.qpos, before)


def test_push_into_a_wall_at_speed_is_a_protective_stop_not_a_tunnel():
    walls = [(30, j) for j in range(10, 40)]  # a wall row across the push
    cell = _cell([BOX], [(20, 20, 0)], walls)
    with SimArm(cell) as arm:
        centre = object_pose_in_base(cell.workspace, BOX, (20, 20, 0))[:3, 3]
        path = _press_path(cell, centre, [(0.10, 0.0, 0.0)])
        for k in range(2, len(path)):
            path[k] = Waypoint(path[k].T_base_tcp, 0.2, 1.0)
        result = arm.move_path(path)
        assert result.outcome is MoveOutcome.PROTECTIVE_STOP, result.reason
        assert arm.state().safety.protective_stop
        # the arm refuses to move until the stop is cleared
        again = arm.move_path(path[:1])
        assert again.outcome is MoveOutcome.PROTECTIVE_STOP
        arm.clear_protective_stop()
        assert arm.state().safety.ok
    wall_x = cell.workspace.grid_to_base(np.array([30 * cell.workspace.cell_size, 0, 0]))[0]
    t = cell.index.object_pose(cell.data, 0)
    half = 4 * cell.workspace.cell_size - cell.config.object_clearance_m  # the colliding box's half width
    assert t[0, 3] + half <= wall_x + 0.0015, "the object went into or through the wall (beyond soft-contact give)"


def test_a_stop_mid_turn_brakes_the_wrist_within_its_torque_and_the_next_move_runs():
    """A pad turning at full speed (0.8 rad/s) when stopped: held at once, the wrist's servo took
    12 Nm in the next move's first tick (a protective stop, seen going home after a lost press);
    braked as stopL does, the wrist stays within its torque and the next move runs."""
    cell = _cell([BOX], [(20, 20, 0)])
    d, i = cell.data, cell.index
    with SimArm(cell) as arm:
        above = object_pose_in_base(cell.workspace, BOX, (20, 20, 0))[:3, 3] + (0, 0, 0.01)
        assert arm.move_path([Waypoint(pad_target(above, 0.0), 0.1, 0.5)]).outcome is MoveOutcome.REACHED
        ticks, wrist = {"n": 0}, {"speed": 0.0, "torque": 0.0}
        pad_force = arm._pad_force

        def watch():
            ticks["n"] += 1
            if ticks["n"] == 1000:  # 2 s into a 3 rad turn: at full speed
                wrist["speed"] = abs(float(d.qvel[i.arm_dof_adr][5]))
                arm.stop()
            wrist["torque"] = max(wrist["torque"], abs(float(d.actuator_force[i.actuator_ids][5])))
            return pad_force()

        arm._pad_force = watch
        assert arm.move_path([Waypoint(pad_target(above, 3.0), 0.1, 0.5)]).outcome is MoveOutcome.STOPPED
        lift = arm.move_path([Waypoint(pad_target(above + (0, 0, 0.04), 3.0), 0.1, 0.5)])
        assert wrist["speed"] > 0.7
        assert lift.outcome is MoveOutcome.REACHED and arm.state().safety.ok, lift.reason
        assert wrist["torque"] < 5.0, wrist


def test_unreachable_or_unsafe_paths_are_rejected_before_motion():
    cell = _cell([BOX], [(20, 20, 0)])
    with SimArm(cell) as arm:
        q0 = arm.state().q
        low = pad_target((0.37, 0.0, -0.02))  # below the table: outside the workspace box
        with pytest.raises(PathRejected, match="workspace box"):
            arm.move_path([Waypoint(low)])
        tilted = pad_target((0.37, 0.0, 0.1))
        tilted[:3, :3] = np.eye(3)  # tool pointing up: IK cannot reach it
        with pytest.raises(PathRejected, match="not reachable"):
            arm.move_path([Waypoint(tilted)])
        assert np.allclose(arm.state().q, q0, atol=1e-6)


def test_depth_pixel_over_a_box_top_matches_the_analytic_depth():
    cell = _cell([BOX], [(32, 32, 0)])
    cam = SimDepthCamera(cell, noise=DepthNoise(enabled=False))
    with cam:
        frame = cam.read()
    k = frame.intrinsics
    top = object_pose_in_base(cell.workspace, BOX, (32, 32, 0))[:3, 3] + (0, 0, cell.config.object_height)
    t_cam_base = np.linalg.inv(frame.T_base_camera)
    p = t_cam_base[:3, :3] @ top + t_cam_base[:3, 3]
    u, v = k.fx * p[0] / p[2] + k.cx, k.fy * p[1] / p[2] + k.cy
    assert 0 <= u < k.width and 0 <= v < k.height
    assert frame.depth.dtype == np.float32 and frame.depth.shape == (k.height, k.width)
    assert abs(frame.depth[int(round(v)), int(round(u))] - p[2]) < 0.001


def test_noise_is_seeded_and_switchable():
    cell = _cell([BOX], [(32, 32, 0)])
    frames = []
    for seed in (1, 1, 2):
        with SimDepthCamera(cell, seed=seed) as cam:
            frames.append(cam.read().depth)
    assert np.array_equal(frames[0], frames[1]) and not np.array_equal(frames[0], frames[2])
    with SimDepthCamera(cell, noise=DepthNoise(enabled=False)) as cam:
        clean = cam.read().depth
    valid = (frames[0] > 0) & (clean > 0)
    assert 0.0003 < np.std(frames[0][valid] - clean[valid]) < 0.003
    assert (frames[0] == 0).mean() > (clean == 0).mean()  # edge and random dropouts


def test_sim_arm_passes_the_arm_contract():
    cell = _cell([BOX], [(10, 10, 0)])

    def reachable_path(state):
        p = state.T_base_tcp[:3, 3]
        return [Waypoint(pad_target(p + (0.03, 0.0, 0.0)), 0.05, 0.5), Waypoint(pad_target(p + (0.03, 0.03, 0.0)), 0.05, 0.5)]

    run_arm_contract(lambda: SimArm(cell), reachable_path)


def test_a_corrective_push_moves_a_body_by_its_continuous_error():
    """2 mm along x and 6 deg: the pressed point slides straight while the pad turns, so the body
    turns about that point and its centre lands on the goal's (the low-level policy's correction)."""
    from dataclasses import replace

    from npmo.runtime.config import MotionSettings
    from npmo.runtime.push_path import plan_correction

    shape = tuple((a, b) for a in range(6) for b in range(2))  # 27 x 9 mm: the turn moves its centre
    cell = _cell([shape], [(20, 20, 0)])
    arm = SimArm(cell)
    with arm:
        start = cell.ground_truth().objects[0].continuous
        goal = replace(start, x_m=start.x_m + 0.002, yaw_deg=(start.yaw_deg + 6.0) % 360)
        push = plan_correction(cell.workspace, shape, start, goal, cell.config.object_height, MotionSettings())
        assert push.phases == ["travel", "descend", "slide", "slide", "lift", "home"]  # 6 deg: two steps of 3
        assert arm.move_path(push.waypoints).outcome is MoveOutcome.REACHED
        cell.settle(0.2)
        end = cell.ground_truth().objects[0].continuous
    assert math.hypot(end.x_m - goal.x_m, end.y_m - goal.y_m) < 0.0004
    assert abs((end.yaw_deg - goal.yaw_deg + 180) % 360 - 180) < 0.5
