"""The ur-rtde arm backend against the loopback UR controller emulator: the arm contract the MuJoCo
arm passes, and every fault the workcell can throw at it, injected mid-path.

Only loopback addresses (127.0.0.0/8) are ever contacted; each test gets its own emulator.
"""

from __future__ import annotations

import time

import numpy as np
import pytest

from arm_contract import run_arm_contract
from npmo.calibration.tool import tool_down_rotation
from npmo.drivers import MoveOutcome, PathRejected, Waypoint
from npmo.drivers.errors import ControllerTimeout, DriverError, NotConnectedError
from npmo.drivers.limits import SafetyLimits
from npmo.drivers.ur_rtde_arm import URArm, URSettings, planned_duration
from ur_emulator import EmulatedController

PAD_OFFSET_M = 0.12


def flange_at(x: float, y: float, z: float) -> np.ndarray:
    t = np.eye(4)
    t[:3, :3] = tool_down_rotation(0.0)
    t[:3, 3] = (x, y, z + PAD_OFFSET_M)
    return t


START = flange_at(0.31, 0.0, 0.18)  # the pad 18 cm above the table, in the workspace box


def make_settings(host: str, **kw) -> URSettings:
    offset = np.eye(4)
    offset[2, 3] = PAD_OFFSET_M
    options = dict(host=host, T_tool0_tcp=offset, connect_timeout_s=10.0, command_timeout_s=1.0, stale_state_s=0.2)
    options.update(kw)
    return URSettings(**options)


def line_path(state, dx: float = 0.04, dy: float = 0.0, steps: int = 2, speed: float = 0.1) -> list[Waypoint]:
    out = []
    for k in range(1, steps + 1):
        t = state.T_base_tcp.copy()
        t[0, 3] += dx * k / steps
        t[1, 3] += dy * k / steps
        out.append(Waypoint(t, speed=speed, acceleration=0.5, blend=0.002 if k < steps else 0.0))
    return out


@pytest.fixture
def emulator():
    with EmulatedController(initial_pose=START, unlock_delay_s=0.3) as emu:
        yield emu


def _moves(emu) -> list[dict]:
    return [e for e in emu.events(kind="motion") if e.get("state") == "start"]


def test_the_arm_contract_holds_against_the_emulator(emulator):
    run_arm_contract(lambda: URArm(make_settings(emulator.host), SafetyLimits()), line_path)


def test_a_force_bounded_press_is_refused_before_motion_without_force_mode(emulator):
    """The backend does not drive the UR's force mode yet: a path that asks for a bounded press force
    is refused (pressing by position instead could press with tens of newtons), nothing moves."""
    with URArm(make_settings(emulator.host), SafetyLimits()) as arm:
        path = line_path(arm.state())
        path[0] = Waypoint(path[0].T_base_tcp, 0.1, 0.5, 0.002, press_force=3.0)
        with pytest.raises(PathRejected, match="waypoint 0: a force-bounded press .3 N. needs the UR's force mode"):
            arm.move_path(path)
    assert _moves(emulator) == []


def test_a_path_is_one_blended_movel_with_clamped_speeds_and_the_pad_as_tcp(emulator):
    with URArm(make_settings(emulator.host), SafetyLimits()) as arm:
        s = arm.state()
        assert np.allclose(s.T_base_tcp[:3, 3], (0.31, 0.0, 0.18), atol=1e-4)  # the controller's TCP is the pad
        path = line_path(s, dx=0.03, dy=0.02, steps=3)
        rows = arm._encode(path)
        assert rows[-1][8] == 0.0 and all(r[8] == pytest.approx(0.002) for r in rows[:-1])
        result = arm.move_path(path)
        assert result.reached and result.waypoints_done == 3
        assert result.trace is not None and len(result.trace.t) >= 5
        assert np.all(np.diff(result.trace.t) > 0)
        assert result.duration_s < planned_duration(s.T_base_tcp[:3, 3], path) + 1.0
    st = emulator.state()
    assert st["tcp_offset"][2] == pytest.approx(PAD_OFFSET_M)


def test_encoding_clamps_to_the_limits_even_if_a_caller_bypassed_the_check(emulator):
    limits = SafetyLimits(max_tcp_speed=0.1, max_tcp_acceleration=0.8, max_blend=0.001)
    arm = URArm(make_settings(emulator.host), limits)
    t = np.eye(4)
    rows = arm._encode([Waypoint(t, speed=5.0, acceleration=40.0, blend=0.05), Waypoint(t, speed=5.0, acceleration=40.0)])
    assert rows[0][6:] == [0.1, 0.8, 0.001] and rows[1][6:] == [0.1, 0.8, 0.0]


def test_refused_paths_never_reach_the_controller(emulator):
    def refuse_all(waypoints, state):
        raise PathRejected("waypoint 0: unreachable (the runtime's IK check)")

    with URArm(make_settings(emulator.host), SafetyLimits(), path_check=refuse_all) as arm:
        before = len(_moves(emulator))
        with pytest.raises(PathRejected, match="unreachable"):
            arm.move_path(line_path(arm.state()))
        far = arm.state().T_base_tcp.copy()
        far[0, 3] = 2.0
        with pytest.raises(PathRejected, match="workspace box"):
            arm.move_path([Waypoint(far)])
        assert len(_moves(emulator)) == before
        assert not emulator.state()["moving"]


def test_protective_stop_mid_path_stops_and_unlocks_only_when_asked(emulator):
    with URArm(make_settings(emulator.host), SafetyLimits()) as arm:
        emulator.inject_protective_stop(at_fraction=0.4)
        result = arm.move_path(line_path(arm.state(), dx=0.06))
        assert result.outcome is MoveOutcome.PROTECTIVE_STOP, result.reason
        assert "protective_stop=True" in result.reason
        st = emulator.wait_for(lambda st: not st["moving"], timeout_s=1.0)  # the stop decelerates
        assert not st["program_running"]
        halted = np.array(st["tcp_pose"][:3])
        assert 0.32 < halted[0] < 0.365  # stopped part-way, not at the end
        state = arm.state()
        assert state.safety.protective_stop and state.mode.value == "stopped"
        # a new path is not even started while the stop holds
        again = arm.move_path(line_path(state, dx=-0.01))
        assert again.outcome is MoveOutcome.PROTECTIVE_STOP and "not moving" in again.reason
        time.sleep(0.35)  # the controller refuses an unlock within its delay of the stop
        answer = arm.unlock_protective_stop()
        assert "releas" in answer.lower()
        assert arm.program_running() and arm.state().safety.ok
        assert len(emulator.scripts()) >= 2  # the control script was uploaded again
        assert arm.move_path(line_path(arm.state(), dx=-0.02)).reached


def test_an_unlock_too_soon_is_refused_and_says_so(emulator):
    with URArm(make_settings(emulator.host), SafetyLimits()) as arm:
        emulator.inject_protective_stop()
        emulator.wait_for(lambda st: not st["program_running"])
        with EmulatedController(initial_pose=START, unlock_delay_s=5.0) as slow:
            with URArm(make_settings(slow.host), SafetyLimits()) as slow_arm:
                slow.inject_protective_stop()
                slow.wait_for(lambda st: not st["program_running"])
                with pytest.raises(DriverError, match="did not unlock"):
                    slow_arm.unlock_protective_stop()
        assert arm.state().safety.protective_stop


def test_a_dropped_connection_mid_path_faults_stops_the_program_and_reconnects(emulator):
    with URArm(make_settings(emulator.host), SafetyLimits()) as arm:
        emulator.inject_drop(services=("rtde",), after_s=0.3)
        t0 = time.perf_counter()
        result = arm.move_path(line_path(arm.state(), dx=0.08, speed=0.05))
        assert result.outcome is MoveOutcome.FAULT
        assert "dropped" in result.reason or "stale" in result.reason or "ended" in result.reason, result.reason
        assert time.perf_counter() - t0 < 3.0
        lines = [e.get("line", "") for e in emulator.events(kind="dashboard")]
        stopl = [e for e in emulator.events(kind="command") if e.get("name") == "stopl"]
        assert stopl or any(line.strip() == "stop" for line in lines), lines  # stopL if it got through, else the dashboard
        assert "NOT CONFIRMED" not in result.reason
        assert emulator.wait_for(lambda st: not st["moving"], timeout_s=2.0)
        assert not arm.is_connected
        arm.clear_fault()  # the cycle's RECOVER: new clients in new processes
        assert arm.is_connected and arm.program_running()
        assert arm.move_path(line_path(arm.state(), dx=-0.02)).reached


def test_a_stalled_stream_is_a_stale_state_fault_and_the_arm_is_stopped(emulator):
    with URArm(make_settings(emulator.host, stale_state_s=0.15), SafetyLimits()) as arm:
        emulator.inject_stall(after_s=0.3)
        t0 = time.perf_counter()
        result = arm.move_path(line_path(arm.state(), dx=0.08, speed=0.05))
        elapsed = time.perf_counter() - t0
        assert result.outcome is MoveOutcome.FAULT and ("stale" in result.reason or "no answer" in result.reason), result.reason
        assert elapsed < 4.0
        emulator.wait_for(lambda st: not st["moving"], timeout_s=3.0)
        with pytest.raises(DriverError):
            arm.state()  # never a silent old value


def test_a_script_that_stops_answering_is_cut_off_by_the_watchdog(emulator):
    with URArm(make_settings(emulator.host, command_timeout_s=0.5, path_start_timeout_s=1.0), SafetyLimits()) as arm:
        emulator.inject_script_fault("no_answer")
        t0 = time.perf_counter()
        result = arm.move_path(line_path(arm.state()))
        elapsed = time.perf_counter() - t0
        assert result.outcome is MoveOutcome.FAULT and "no answer" in result.reason, result.reason
        assert elapsed < 2.5  # the hard timeout, not the client's own unbounded wait
        assert not arm.is_connected
        emulator.clear_faults()
        arm.clear_fault()
        assert arm.move_path(line_path(arm.state(), dx=0.01)).reached


def test_a_silent_controller_times_out_instead_of_blocking_forever():
    with EmulatedController(initial_pose=START, silent=True) as emu:
        arm = URArm(make_settings(emu.host, connect_timeout_s=1.0, command_timeout_s=0.5), SafetyLimits())
        t0 = time.perf_counter()
        with pytest.raises(ControllerTimeout):
            arm.connect()
        assert time.perf_counter() - t0 < 4.0
        assert not arm.is_connected
        with pytest.raises(NotConnectedError):
            arm.state()


def test_a_silent_rtde_port_is_cut_off_by_the_process_watchdog(emulator):
    """The dashboard answers, but RTDE accepts and never speaks: ur_rtde's constructor would block
    for minutes holding the GIL; the child process hosting it is killed at the timeout."""
    emulator.inject_silent(services=("rtde",))
    arm = URArm(make_settings(emulator.host, connect_timeout_s=1.5), SafetyLimits())
    t0 = time.perf_counter()
    with pytest.raises(ControllerTimeout, match="connecting the RTDE"):
        arm.connect()
    assert time.perf_counter() - t0 < 5.0
    assert not arm.is_connected and arm._receive is None


def test_nothing_listening_is_a_one_line_error():
    arm = URArm(make_settings("127.0.0.254", connect_timeout_s=1.0), SafetyLimits())
    with pytest.raises(DriverError) as info:
        arm.connect()
    assert "\n" not in str(info.value) and "127.0.0.254" in str(info.value)


_KILLED_MID_MOVE = """
import sys, numpy as np
sys.path.insert(0, {tests!r})
from test_ur_rtde_arm import make_settings, line_path
from npmo.drivers.ur_rtde_arm import URArm
from npmo.drivers.limits import SafetyLimits
if __name__ == "__main__":
    arm = URArm(make_settings({host!r}), SafetyLimits())
    arm.connect()
    print("moving", flush=True)
    arm.move_path(line_path(arm.state(), dx=0.1, speed=0.05))
"""


def test_the_arm_stops_when_the_runtime_process_is_killed_mid_move(emulator, tmp_path):
    """kill -9 of the runtime leaves no one to call stop: the control client's process sees its
    pipe close and stops the arm itself."""
    import os
    import signal
    import subprocess
    import sys

    script = tmp_path / "killed.py"
    script.write_text(_KILLED_MID_MOVE.format(tests=os.path.dirname(__file__), host=emulator.host))
    proc = subprocess.Popen([sys.executable, str(script)], stdout=subprocess.PIPE, text=True)
    assert proc.stdout.readline().strip() == "moving"
    emulator.wait_for(lambda st: st["moving"], timeout_s=10.0)
    time.sleep(0.3)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait(5)
    t0 = time.perf_counter()
    st = emulator.wait_for(lambda st: not st["moving"], timeout_s=3.0, interval_s=0.005)
    assert time.perf_counter() - t0 < 1.0
    assert st["tcp_pose"][0] < 0.31 + 0.09  # halted well before the path's end
    assert any(e.get("name") == "stopl" for e in emulator.events(kind="command"))


def test_a_contact_force_over_the_limit_stops_the_arm(emulator):
    """A collision shows as TCP force before the controller's own limit trips: the backend stops."""
    limits = SafetyLimits(max_contact_force=60.0)
    with URArm(make_settings(emulator.host), limits) as arm:
        emulator.inject_contact_force(80.0, after_s=0.3)
        result = arm.move_path(line_path(arm.state(), dx=0.08, speed=0.05))
        assert result.outcome is MoveOutcome.PROTECTIVE_STOP and "contact force 80 N above the 60 N limit" in result.reason
        st = emulator.wait_for(lambda s: not s["moving"], timeout_s=2.0)
        assert st["tcp_pose"][0] < 0.31 + 0.05  # stopped part-way
        assert any(e.get("name") == "stopl" for e in emulator.events(kind="command"))
