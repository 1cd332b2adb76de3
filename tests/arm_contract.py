"""Contract tests every Arm backend passes (MuJoCo now, ur-rtde against its emulator later).

A backend's test module calls ``run_arm_contract(make_arm, reachable_path)`` where
``make_arm()`` returns a fresh, unconnected arm and ``reachable_path(state)`` returns a short
safe path (a list of Waypoint) starting near the arm's current TCP pose.
"""

from __future__ import annotations

import threading
import time

import numpy as np
import pytest

from npmo.drivers import Arm, ArmMode, MoveOutcome, NotConnectedError, PathRejected, Waypoint


def check_not_connected(make_arm) -> None:
    arm = make_arm()
    assert not arm.is_connected
    with pytest.raises(NotConnectedError):
        arm.state()
    with pytest.raises(NotConnectedError):
        arm.move_path([])
    arm.close()  # closing an unconnected arm is harmless


def check_connect_state_close(make_arm) -> None:
    arm = make_arm()
    arm.connect()
    arm.connect()  # idempotent
    s = arm.state()
    assert s.T_base_tcp.shape == (4, 4) and s.q.shape == (6,) and s.qd.shape == (6,)
    assert s.mode in (ArmMode.IDLE, ArmMode.STOPPED) and s.safety.ok
    t0 = s.timestamp
    time.sleep(0.01)
    assert arm.state().timestamp >= t0
    arm.close()
    arm.close()
    assert not arm.is_connected


def check_context_manager_closes_on_error(make_arm) -> None:
    arm = make_arm()
    with pytest.raises(ZeroDivisionError):
        with arm:
            assert arm.is_connected
            1 / 0
    assert not arm.is_connected


def check_rejected_paths_do_not_move(make_arm) -> None:
    with make_arm() as arm:
        before = arm.state()
        far = before.T_base_tcp.copy()
        far[:3, 3] = (2.0, 0.0, 0.1)  # far outside the workspace box
        with pytest.raises(PathRejected):
            arm.move_path([Waypoint(far)])
        fast = before.T_base_tcp.copy()
        with pytest.raises(PathRejected):
            arm.move_path([Waypoint(fast, speed=100.0)])
        with pytest.raises(PathRejected):
            arm.move_path([])
        after = arm.state()
        assert np.allclose(before.q, after.q, atol=1e-4)


def check_reaches_a_path(make_arm, reachable_path) -> None:
    with make_arm() as arm:
        path = reachable_path(arm.state())
        result = arm.move_path(path)
        assert result.outcome is MoveOutcome.REACHED, result.reason
        assert result.waypoints_done == len(path)
        end = arm.state().T_base_tcp
        assert np.linalg.norm(end[:3, 3] - path[-1].T_base_tcp[:3, 3]) < 0.002


def check_stop_from_another_thread(make_arm, reachable_path) -> None:
    with make_arm() as arm:
        path = reachable_path(arm.state())
        timer = threading.Timer(0.05, arm.stop)
        timer.start()
        result = arm.move_path(path)
        timer.join()
        assert result.outcome in (MoveOutcome.STOPPED, MoveOutcome.REACHED), f"{result.outcome}: {result.reason}"
        if result.outcome is MoveOutcome.STOPPED:
            assert result.waypoints_done <= len(path)


def run_arm_contract(make_arm, reachable_path) -> None:
    check_not_connected(make_arm)
    check_connect_state_close(make_arm)
    check_context_manager_closes_on_error(make_arm)
    check_rejected_paths_do_not_move(make_arm)
    check_reaches_a_path(make_arm, reachable_path)
    check_stop_from_another_thread(make_arm, reachable_path)
