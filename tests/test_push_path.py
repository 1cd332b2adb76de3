"""The low-level policy: grid paths to press-slip paths, and the runtime's path check."""

from __future__ import annotations

import math

import numpy as np
import pytest

from npmo.calibration.tool import CAMERA_OFFSET_XYZ_M
from npmo.calibration.workspace import Workspace, object_pose_in_base
from npmo.drivers import PathRejected, SafetyLimits, Waypoint
from npmo.runtime.config import MotionSettings
from npmo.runtime.path_check import PathChecker
from npmo.runtime.push_path import home_path, look_path, plan_push, press_point

WS = Workspace()
MOTION = MotionSettings()
MOUNT = CAMERA_OFFSET_XYZ_M[:2]  # the camera beside the pad axis, tool frame
H = 0.015


def rect(w: int, h: int):
    return tuple((a, b) for a in range(w) for b in range(h))


@pytest.mark.parametrize("shape, expected", [
    (rect(5, 5), (0.0, 0.0)),
    (rect(4, 4), (0.0, 0.0)),
    (rect(21, 2), (None, 0.0)),  # on the bar's axis across its width
    (rect(5, 1), (None, 0.0)),
])
def test_press_point_is_deep_inside_the_footprint(shape, expected):
    u, v = press_point(shape, 1.0)
    if expected[0] is not None:
        assert u == pytest.approx(expected[0], abs=1e-9)
    assert v == pytest.approx(expected[1], abs=1e-9)


def test_press_point_of_an_l_lies_on_the_material():
    ell = tuple((a, b) for a in range(6) for b in range(6) if not (a >= 2 and b >= 2))
    u, v = press_point(ell, 1.0)
    # body frame: cell (a, b) centre at (a - 2.5, b - 2.5); the point must lie over a cell of the L
    a, b = u + 2.5, v + 2.5
    assert (round(a), round(b)) in set(ell) or (math.floor(a + 0.5), math.floor(b + 0.5)) in set(ell)
    assert a < 2.0 or b < 2.0  # in an arm, not in the notch


def test_slide_follows_the_pressed_material_point_through_every_pose():
    shape = rect(6, 4)
    path = np.array([[20, 20, 0], [21, 20, 0], [22, 20, 0], [23, 20, 0], [24, 20, 0], [24, 21, 0], [24, 22, 0]])
    push = plan_push(WS, shape, path, H, MOTION)
    assert push.phases[0] == "travel" and push.phases[1] == "descend" and push.phases[-2:] == ["lift", "home"]
    slides = [w for w, ph in zip(push.waypoints, push.phases) if ph == "slide"]
    press_z = H - MOTION.press_depth_m
    u, v = push.press_point_body_m
    for k, pose in enumerate(path):
        expected = (object_pose_in_base(WS, shape, tuple(pose)) @ np.array([u, v, 0.0, 1.0]))[:3]
        np.testing.assert_allclose(push.pressed_track_base[k, :2], expected[:2], atol=1e-12)
    assert all(abs(w.T_base_tcp[2, 3] - press_z) < 1e-12 for w in slides)
    np.testing.assert_allclose(slides[-1].T_base_tcp[:2, 3], push.pressed_track_base[-1, :2], atol=1e-12)
    # the corner (24, 20) is kept and not blended; the straight run's intermediate poses are blended
    corner = push.pressed_track_base[4]
    at_corner = [w for w in slides if np.allclose(w.T_base_tcp[:2, 3], corner[:2])]
    assert len(at_corner) == 1 and at_corner[0].blend == 0.0
    assert slides[-1].blend == 0.0
    travel, descend = push.waypoints[0], push.waypoints[1]
    assert travel.T_base_tcp[2, 3] == pytest.approx(H + MOTION.travel_height_m)
    assert descend.speed == MOTION.descend_speed and travel.speed == MOTION.travel_speed
    np.testing.assert_allclose(push.waypoints[-1].T_base_tcp[:3, 3], MOTION.home_position_m)


def test_a_turn_keeps_every_pose_and_the_pad_turns_with_the_object():
    shape = rect(6, 2)  # pressed on its axis, off no centre: the point stays put while the body turns
    path = np.array([[30, 30, r] for r in range(0, 7)])  # a quarter turn, one bin at a time
    push = plan_push(WS, shape, path, H, MOTION)
    slides = [w for w, ph in zip(push.waypoints, push.phases) if ph == "slide"]
    assert len(slides) == 6 and all(w.blend == 0.0 for w in slides)
    yaws = [math.atan2(w.T_base_tcp[1, 0], w.T_base_tcp[0, 0]) for w in push.waypoints[1:8]]
    steps = np.diff(np.unwrap(yaws))
    np.testing.assert_allclose(steps, 2 * math.pi / 24, atol=1e-9)
    # the wrist's turn is centred on yaw 0 (within half a bin)
    assert abs((yaws[0] + yaws[-1]) / 2) <= math.pi / 24 + 1e-9


def test_turn_across_bin_zero_is_one_bin_not_a_full_circle():
    path = np.array([[30, 30, 23], [30, 30, 0], [30, 30, 1]])
    push = plan_push(WS, rect(4, 4), path, H, MOTION)
    yaws = np.unwrap([math.atan2(w.T_base_tcp[1, 0], w.T_base_tcp[0, 0]) for w in push.waypoints[1:4]])
    np.testing.assert_allclose(np.diff(yaws), 2 * math.pi / 24, atol=1e-9)


def test_home_path_lifts_straight_up_keeping_the_yaw_first():
    t = np.eye(4)
    t[:3, :3] = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])  # tool down, yaw 90 degrees
    t[:3, 3] = (0.4, 0.05, 0.014)
    path = home_path(MOTION, t, H)
    assert len(path) == 2
    np.testing.assert_allclose(path[0].T_base_tcp[:3, :3], t[:3, :3], atol=1e-12)
    np.testing.assert_allclose(path[0].T_base_tcp[:2, 3], t[:2, 3])
    assert path[0].T_base_tcp[2, 3] == pytest.approx(H + MOTION.travel_height_m)
    tilted = t.copy()  # a wrist tilted 0.5 deg by a press that stopped against a jammed part: lifted tool down
    c, s_ = np.cos(np.radians(0.5)), np.sin(np.radians(0.5))
    tilted[:3, :3] = t[:3, :3] @ np.array([[1, 0, 0], [0, c, -s_], [0, s_, c]])
    np.testing.assert_allclose(home_path(MOTION, tilted, H)[0].T_base_tcp[:3, :3], t[:3, :3], atol=1e-4)
    high = t.copy()
    high[2, 3] = 0.25
    assert len(home_path(MOTION, high, H)) == 1


def _camera_xy(wp, mount=MOUNT):
    r = wp.T_base_tcp[:2, :2]
    return wp.T_base_tcp[:2, 3] + r @ np.array(mount)


def test_relooks_turn_the_wrist_and_move_the_camera_around_home_or_toward_what_was_missed():
    home = look_path(MOTION, 0, camera_in_pad_xy=MOUNT)[0]
    np.testing.assert_allclose(home.T_base_tcp[:3, 3], MOTION.home_position_m)
    cam_home = _camera_xy(home)
    looks = [look_path(MOTION, k, camera_in_pad_xy=MOUNT)[0] for k in range(1, 9)]
    yaws = {round(math.degrees(math.atan2(w.T_base_tcp[1, 0], w.T_base_tcp[0, 0]))) for w in looks}
    assert yaws == {90, -90, 0}  # the tool beside the camera hides a different side each time
    moved = np.array([_camera_xy(w) - cam_home for w in looks])
    unclamped = [np.linalg.norm(w.T_base_tcp[:2, 3]) < 0.38 - 1e-9 for w in looks]
    np.testing.assert_allclose(np.linalg.norm(moved[unclamped], axis=1), MOTION.relook_offset_m, atol=1e-9)
    assert all(np.linalg.norm(w.T_base_tcp[:2, 3]) <= 0.38 + 1e-9 for w in looks)
    assert all(w.T_base_tcp[2, 3] == pytest.approx(MOTION.home_position_m[2]) for w in looks)
    target = cam_home + (0.0, -0.2)
    toward = _camera_xy(look_path(MOTION, 2, toward_xy=target, camera_in_pad_xy=MOUNT)[0]) - cam_home
    np.testing.assert_allclose(toward, (0.0, -MOTION.relook_offset_m), atol=1e-9)


def test_every_relook_is_reachable(checker):
    start, q = _home_state(checker)
    for k in range(9):
        checker.check(look_path(MOTION, k, camera_in_pad_xy=MOUNT), start, q)
    for corner in [(0.2, -0.14), (0.5, 0.14), (0.5, -0.14), (0.22, 0.14)]:
        for k in range(1, 4):
            checker.check(look_path(MOTION, k, np.array(corner), camera_in_pad_xy=MOUNT), start, q)


@pytest.fixture(scope="module")
def checker():
    return PathChecker(SafetyLimits())


def _home_state(checker):
    from npmo.sim_backend.scene import SceneConfig

    q = np.array(SceneConfig().home_q)
    return checker._ik.pad_pose(q), q


def test_checker_accepts_a_push_across_the_grid(checker):
    start, q = _home_state(checker)
    path = np.array([[5, 5, 0]] + [[5 + k, 5, 0] for k in range(1, 50)] + [[54, 5 + k, 0] for k in range(1, 50)])
    push = plan_push(WS, rect(4, 4), path, H, MOTION)
    checker.check(push.waypoints, start, q)


@pytest.mark.parametrize("change, message", [
    (lambda w: Waypoint(w.T_base_tcp, speed=1.0, acceleration=w.acceleration), "speed"),
    (lambda w: Waypoint(w.T_base_tcp, speed=w.speed, acceleration=9.0), "acceleration"),
    (lambda w: Waypoint(w.T_base_tcp, speed=w.speed, acceleration=w.acceleration, blend=0.5), "blend"),
])
def test_checker_refuses_limits_before_anything_moves(checker, change, message):
    start, q = _home_state(checker)
    push = plan_push(WS, rect(4, 4), np.array([[30, 30, 0], [31, 30, 0], [32, 30, 0]]), H, MOTION)
    bad = list(push.waypoints)
    bad[2] = change(bad[2])
    with pytest.raises(PathRejected, match=message):
        checker.check(bad, start, q)


def test_checker_refuses_a_workspace_breach_and_an_unreachable_pose(checker):
    start, q = _home_state(checker)
    outside = Workspace(T_base_grid=np.array([[1, 0, 0, -0.05], [0, 1, 0, -0.144], [0, 0, 1, 0], [0, 0, 0, 1.0]]))
    push = plan_push(outside, rect(4, 4), np.array([[5, 30, 0], [6, 30, 0]]), H, MOTION)
    with pytest.raises(PathRejected, match="workspace box"):
        checker.check(push.waypoints, start, q)
    inside_box = PathChecker(SafetyLimits(workspace_min=(-0.6, -0.6, -0.005), workspace_max=(0.6, 0.6, 0.4)))
    near_base = Workspace(T_base_grid=np.array([[1, 0, 0, -0.05], [0, 1, 0, -0.05], [0, 0, 1, 0], [0, 0, 0, 1.0]]))
    push = plan_push(near_base, rect(4, 4), np.array([[10, 10, 0], [11, 10, 0]]), H, MOTION)
    with pytest.raises(PathRejected, match="not reachable"):
        inside_box.check(push.waypoints, start, q)


def test_an_astar_push_keeps_a_margin_from_neighbours_where_it_can():
    from npmo.policies.footprint import footprint_cells
    from npmo.policies.grid_world import GridWorld, Primitive
    from npmo.policies.problem import Problem
    from npmo.runtime.push_path import path_with_margin

    box = rect(3, 3)
    problem = Problem(shapes=[box, box], initial=[(10, 10, 0), (14, 25, 0)], target=[(10, 40, 0), (14, 25, 0)])
    world = GridWorld(problem)
    state = world.initial_state()
    plain = world.path(state, 0, Primitive.ASTAR)
    kept = path_with_margin(world, state, 0, Primitive.ASTAR)
    neighbour = set(footprint_cells(box, 14, 25, 0))

    def gap(path) -> int:
        return min(max(abs(a - c), abs(b - d)) for p in path for a, b in footprint_cells(box, *p) for c, d in neighbour) - 1

    assert gap(plain) <= 1 and gap(kept) >= 2
    np.testing.assert_array_equal(kept[-1], plain[-1])
    # slides are the rules' own moves: left as they are
    np.testing.assert_array_equal(path_with_margin(world, state, 0, Primitive.RIGHT), world.path(state, 0, Primitive.RIGHT))
