"""The UR controller emulator (tests/ur_emulator) against the real ur_rtde 1.6.5 clients.

Every client is constructed against an emulator living in its own child process: ur_rtde's
constructors hold the GIL while they wait, which would freeze a server thread in this process.
"""

from __future__ import annotations

import math
import time

import numpy as np
import pytest

from ur_emulator import EmulatedController
from ur_emulator.hosts import check_loopback

rtde_receive = pytest.importorskip("rtde_receive")
rtde_control = pytest.importorskip("rtde_control")
dashboard_client = pytest.importorskip("dashboard_client")

RECEIVE_VARIABLES = ["timestamp", "actual_TCP_pose", "target_TCP_pose", "actual_q", "safety_status_bits",
                     "runtime_state", "robot_mode", "safety_mode", "output_int_register_0"]


def _wait(cond, timeout_s=5.0, interval_s=0.01):
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        value = cond()
        if value:
            return value
        time.sleep(interval_s)
    raise AssertionError("condition not reached in time")


@pytest.fixture
def emu():
    with EmulatedController(unlock_delay_s=0.3) as e:
        yield e


@pytest.fixture
def control(emu):
    c = rtde_control.RTDEControlInterface(emu.host)
    yield c
    c.disconnect()


@pytest.fixture
def receive(emu):
    r = rtde_receive.RTDEReceiveInterface(emu.host, 125.0, RECEIVE_VARIABLES)
    yield r
    r.disconnect()


# ---- receive and dashboard
def test_loopback_host_and_initial_pose():
    pose = [0.30, -0.10, 0.25, 0.0, math.pi, 0.0]
    with EmulatedController(initial_pose=pose) as e:
        assert check_loopback(e.host) == e.host and not e.host.startswith("127.0.0.")
        r = rtde_receive.RTDEReceiveInterface(e.host, 125.0, RECEIVE_VARIABLES)
        try:
            t0 = r.getTimestamp()
            _wait(lambda: r.getTimestamp() > t0 + 0.05)
            assert np.allclose(r.getActualTCPPose(), pose, atol=1e-9)
            assert np.allclose(r.getTargetTCPPose(), pose, atol=1e-9)
            q = r.getActualQ()
            assert len(q) == 6 and any(abs(v) > 0.1 for v in q)  # q from the UR3 model, not zeros
            assert r.getRobotMode() == 7 and r.getSafetyStatusBits() & 1
        finally:
            r.disconnect()
        recipes = e.events(kind="rtde_output_recipe")
        assert recipes[-1]["frequency"] == 125.0 and recipes[-1]["names"] == RECEIVE_VARIABLES
    with pytest.raises(ValueError):
        EmulatedController(host="192.168.1.10")


def test_receive_default_recipe_timestamps_advance_cb3():
    with EmulatedController(controller_version=(3, 15, 7, 106331)) as e:
        r = rtde_receive.RTDEReceiveInterface(e.host)  # every default variable
        try:
            stamps = []
            for _ in range(5):
                stamps.append(r.getTimestamp())
                time.sleep(0.05)
            assert all(b > a for a, b in zip(stamps, stamps[1:]))
            assert r.isConnected()
        finally:
            r.disconnect()
        rec = e.events(kind="rtde_output_recipe")[-1]
        assert rec["frequency"] == 125.0 and "NOT_FOUND" not in rec["types"] and len(rec["names"]) > 30


def test_dashboard_commands(emu):
    d = dashboard_client.DashboardClient(emu.host)
    d.connect()
    try:
        assert d.isConnected()
        assert d.programState().startswith("STOPPED")
        assert d.polyscopeVersion() == "5.11.1.108318"
        assert d.isInRemoteControl()
        assert "RUNNING" in d.robotmode()
        assert d.safetystatus() == "Safetystatus: NORMAL"
        d.loadURP("/programs/push.urp")
        assert d.getLoadedProgram() == "Loaded program: /programs/push.urp"
        d.play()
        assert d.programState() == "PLAYING /programs/push.urp"
        assert d.running()
        d.stop()
        assert d.programState() == "STOPPED /programs/push.urp"
        d.unlockProtectiveStop()  # not stopped: released anyway
        d.closeSafetyPopup()
        d.closePopup()
    finally:
        d.disconnect()
    lines = {e["line"]: e["reply"] for e in emu.events(kind="dashboard")}
    assert lines["play"] == "Starting program" and lines["stop"] == "Stopped"
    assert lines["close safety popup"] == "closing safety popup"
    assert emu.events(kind="dashboard_connect")


def test_dashboard_raw_protocol(emu):
    import socket

    with socket.create_connection((emu.host, 29999), timeout=5) as s:
        f = s.makefile("rw", newline="\n")
        assert f.readline().strip() == "Connected: Universal Robots Dashboard Server"
        for line, reply in [("programState", "STOPPED <unnamed>"), ("frobnicate", "could not understand: 'frobnicate'"),
                            ("safetymode", "Safetymode: NORMAL"), ("running", "Program running: false"),
                            ("load nothing.txt", "File not found: nothing.txt"), ("play", "Failed to execute: play"),
                            ("quit", "Disconnected")]:
            f.write(line + "\n")
            f.flush()
            assert f.readline().strip() == reply


# ---- control
def test_control_construction_and_movel(emu, control, receive):
    assert control.isConnected() and control.isProgramRunning()
    ups = emu.events(kind="script_upload")
    assert len(ups) == 1 and ups[0]["chars"] > 10000
    assert "def rtde_control():" in emu.scripts()[0]
    start = np.array(receive.getActualTCPPose())
    target = start + [0.05, -0.03, -0.04, 0, 0, 0]
    t = time.monotonic()
    assert control.moveL(target.tolist(), 0.25, 1.2)
    took = time.monotonic() - t
    _wait(lambda: np.allclose(receive.getActualTCPPose(), target, atol=1e-4), timeout_s=1.0)
    assert 0.2 < took < 2.0  # 7 cm at 0.25 m/s with 1.2 m/s^2 ramps: about 0.5 s
    assert control.isSteady()
    st = emu.state()
    assert not st["moving"] and np.allclose(st["tcp_pose"], target, atol=1e-6)
    cmds = emu.events(kind="command")
    assert [c["id"] for c in cmds][:1] == [3] and np.allclose(cmds[0]["doubles"][:8], list(target) + [0.25, 1.2])
    control.stopScript()
    assert not control.isProgramRunning()
    assert emu.state()["runtime_state"] == 1


def test_async_path_progress_and_stopl(emu, control, receive):
    start = np.array(receive.getActualTCPPose())
    path = [list(start + [0.03 * (i + 1), 0, 0, 0, 0, 0]) + [0.1, 1.0, 0.0] for i in range(4)]
    assert control.moveL(path, True)  # returns once the script has started the move thread
    assert control.getAsyncOperationProgressEx().isAsyncOperationRunning()
    progress = _wait(lambda: control.getAsyncOperationProgress() >= 1, timeout_s=3.0)
    assert progress in (1, 2)
    control.stopL(1.0)
    assert not control.getAsyncOperationProgressEx().isAsyncOperationRunning()
    assert control.getAsyncOperationProgress() < 0
    time.sleep(0.05)
    x = receive.getActualTCPPose()[0] - start[0]
    assert 0.03 < x < 0.115  # stopped midway, not at the end (0.12)
    st = emu.state()
    assert not st["moving"]
    upload = emu.events(kind="script_upload")[-1]
    assert upload["path_moves"] == 4 and "signal_async_progress(3)" in emu.scripts()[-1]
    ids = [c["id"] for c in emu.events(kind="command")]
    assert ids[-3:] == [255, 45, 33]  # stop_script (re-upload with the path), move_path, stopl
    assert emu.events(kind="command")[-2]["ints"][0] == 1  # asynchronous
    # the control script keeps answering after a path: a plain moveL works
    assert control.moveL(list(start), 0.25, 1.2)
    # the receive side sees it within a data package or two (under load, one may still be in flight)
    _wait(lambda: np.allclose(receive.getActualTCPPose(), start, atol=1e-5), timeout_s=1.0)


def test_set_tcp_and_joint_consistency(emu, control, receive):
    flange = np.array(receive.getActualTCPPose())
    assert control.setTcp([0, 0, 0.1, 0, 0, 0])
    st = emu.state()
    assert st["tcp_offset"] == [0, 0, 0.1, 0, 0, 0]
    _wait(lambda: abs(receive.getActualTCPPose()[2] - (flange[2] - 0.1)) < 1e-6)  # tool z points down
    assert control.getTCPOffset() == pytest.approx([0, 0, 0.1, 0, 0, 0])
    q = np.array(receive.getActualQ())
    from ur_emulator.kinematics import JointTracker, matrix_to_pose

    assert np.allclose(matrix_to_pose(JointTracker().fk(q))[:3], flange[:3], atol=1e-4)


# ---- faults
def test_protective_stop_mid_move(emu, control, receive):
    d = dashboard_client.DashboardClient(emu.host)
    d.connect()
    try:
        start = np.array(receive.getActualTCPPose())
        target = start + [0.1, 0, 0, 0, 0, 0]
        emu.inject_protective_stop(at_fraction=0.5)
        assert control.moveL(list(target), 0.25, 1.2) is False  # the pending command never completes
        _wait(lambda: receive.getSafetyStatusBits() & 0b100)  # IS_PROTECTIVE_STOPPED
        assert receive.isProtectiveStopped() and receive.getSafetyMode() == 3
        assert not control.isProgramRunning() and receive.getRuntimeState() == 1
        x = receive.getActualTCPPose()[0] - start[0]
        assert 0.045 < x < 0.06  # halted a few mm past the middle
        assert d.safetystatus() == "Safetystatus: PROTECTIVE_STOP"
        with pytest.raises(RuntimeError, match="Cannot unlock protective stop until 5s"):
            d.unlockProtectiveStop()  # too early (unlock_delay_s=0.3 here)
        time.sleep(0.35)
        d.unlockProtectiveStop()
        d.closeSafetyPopup()
        _wait(lambda: receive.getSafetyStatusBits() == 1)
        assert control.moveL(list(start), 0.25, 1.2) is False  # the program is gone
        assert control.reuploadScript()
        _wait(control.isProgramRunning)  # the client does not wait by itself
        assert control.moveL(list(start), 0.25, 1.2)
    finally:
        d.disconnect()
    faults = emu.events(kind="fault")
    assert faults[0]["fault"] == "protective_stop"


def test_dropped_connection(emu, receive):
    d = dashboard_client.DashboardClient(emu.host)
    d.connect()
    emu.inject_drop(refuse_s=0.5, after_s=0.1)
    _wait(lambda: not receive.isConnected(), timeout_s=3.0)
    frozen = receive.getTimestamp()
    time.sleep(0.1)
    assert receive.getTimestamp() == frozen
    assert d.isConnected()  # the dashboard client only notices on its next command
    with pytest.raises(RuntimeError):
        d.programState()
    d2 = dashboard_client.DashboardClient(emu.host)
    with pytest.raises(RuntimeError):
        d2.connect()  # refused for refuse_s
    time.sleep(0.5)
    assert receive.reconnect() and receive.isConnected()
    _wait(lambda: receive.getTimestamp() > frozen + 0.3)
    d2.connect()
    assert d2.programState().startswith("STOPPED")
    d2.disconnect()
    drop = emu.events(kind="fault")[-1]
    assert drop["fault"] == "drop" and drop["closed"]["rtde"] == 1 and drop["closed"]["dashboard"] == 1


def test_stalled_stream(emu, receive):
    _wait(lambda: receive.getTimestamp() > 0)
    emu.inject_stall(duration_s=0.4)
    time.sleep(0.05)
    frozen = receive.getTimestamp()
    time.sleep(0.2)
    assert receive.getTimestamp() == frozen and receive.isConnected()
    _wait(lambda: receive.getTimestamp() > frozen + 0.3, timeout_s=2.0)


_CHILD = """
import sys, time
import rtde_control
c = rtde_control.RTDEControlInterface(sys.argv[1])
print("constructed", flush=True)
if len(sys.argv) > 2:
    time.sleep(float(sys.argv[2]))
    print("moveL", c.moveL([0.3, 0.1, 0.3, 3.14, 0, 0], 0.25, 1.2), flush=True)
"""


def _client_subprocess(host, *args):
    import subprocess
    import sys

    return subprocess.Popen([sys.executable, "-c", _CHILD, host, *args], stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True)


def _finish(proc, after_s):
    import subprocess

    try:
        out, _ = proc.communicate(timeout=after_s)
        return True, out
    except subprocess.TimeoutExpired:
        proc.kill()
        out, _ = proc.communicate()
        return False, out


def test_silent_server_blocks_the_constructor():
    with EmulatedController(silent=True) as e:
        finished, out = _finish(_client_subprocess(e.host), 1.0)
        assert not finished and "constructed" not in out
        assert e.events(kind="rtde_connect")[0]["silent"]
        assert not e.events(kind="rtde_protocol_version")  # nothing was ever read


def test_script_that_never_starts():
    with EmulatedController() as e:
        e.inject_script_fault("no_start")
        finished, out = _finish(_client_subprocess(e.host), 15.0)
        assert finished and "Failed to start control script" in out
        assert e.events(kind="script_upload") and not e.state()["program_running"]


def test_script_that_stops_answering(emu):
    proc = _client_subprocess(emu.host, "0.5")
    assert proc.stdout.readline().strip() == "constructed"
    emu.inject_script_fault("no_answer")
    finished, out = _finish(proc, 1.5)
    assert not finished and "moveL" not in out  # never acknowledged: moveL blocks
    assert emu.events(kind="command_unanswered")[0]["id"] == 3
    assert emu.state()["program_running"]


def test_control_reconnects_and_reuploads_by_itself_after_a_drop(emu):
    """ur_rtde 1.6.5: after an RTDE drop the control interface reconnects on its own and uploads
    its script again, behind its user's back (the backend never relies on it: it builds new
    clients in new processes)."""
    proc = _client_subprocess(emu.host, "30")
    assert proc.stdout.readline().strip() == "constructed"
    before = len(emu.events(kind="script_upload")), len(emu.events(kind="rtde_connect"))
    emu.inject_drop(services=("rtde",))
    try:
        _wait(lambda: len(emu.events(kind="script_upload")) > before[0] and len(emu.events(kind="rtde_connect")) > before[1],
              timeout_s=6.0, interval_s=0.1)
        _wait(lambda: emu.state()["program_running"], timeout_s=3.0)
    finally:
        _finish(proc, 0.1)


def test_rtde_recipes_raw_protocol():
    import socket
    import struct

    from ur_emulator import rtde_protocol as rp

    with EmulatedController(controller_version=(3, 15, 7, 106331), in_use=["input_int_register_5"]) as e:
        with socket.create_connection((e.host, 30004), timeout=5) as s:
            reader = rp.PackageReader()

            def ask(ptype, payload=b""):
                s.sendall(rp.pack(ptype, payload))
                while True:
                    got = [g for g in reader.feed(s.recv(4096)) if g[0] != rp.DATA_PACKAGE]
                    if got:
                        return got[0]

            assert ask(rp.REQUEST_PROTOCOL_VERSION, struct.pack(">H", 3)) == (rp.REQUEST_PROTOCOL_VERSION, b"\x00")
            assert ask(rp.REQUEST_PROTOCOL_VERSION, struct.pack(">H", 2)) == (rp.REQUEST_PROTOCOL_VERSION, b"\x01")
            ptype, body = ask(rp.GET_URCONTROL_VERSION)
            assert struct.unpack(">IIII", body) == (3, 15, 7, 106331)
            ptype, body = ask(rp.CONTROL_PACKAGE_SETUP_OUTPUTS, struct.pack(">d", 125.0) + b"timestamp,bogus,")
            assert body == b"\x00DOUBLE,NOT_FOUND"
            ptype, body = ask(rp.CONTROL_PACKAGE_SETUP_OUTPUTS,
                              struct.pack(">d", 125.0) + b"timestamp,actual_q,robot_status_bits,")
            assert body == b"\x01DOUBLE,VECTOR6D,UINT32"
            ptype, body = ask(rp.CONTROL_PACKAGE_SETUP_INPUTS, b"input_int_register_5,input_double_register_0")
            assert body == b"\x00IN_USE,DOUBLE"
            ptype, body = ask(rp.CONTROL_PACKAGE_SETUP_INPUTS, b"input_int_register_0,input_double_register_0,")
            assert body == b"\x01INT32,DOUBLE"
            assert ask(rp.CONTROL_PACKAGE_START) == (rp.CONTROL_PACKAGE_START, b"\x01")
            s.sendall(rp.pack(rp.DATA_PACKAGE, b"\x01" + struct.pack(">id", 7, 0.5)))
            stamps = []
            while len(stamps) < 3:
                for ptype, body in reader.feed(s.recv(4096)):
                    if ptype == rp.DATA_PACKAGE and body[0] == 1:
                        stamps.append(struct.unpack_from(">d", body, 1)[0])
            assert stamps == sorted(stamps)
            assert ask(rp.CONTROL_PACKAGE_PAUSE) == (rp.CONTROL_PACKAGE_PAUSE, b"\x01")
        assert e.events(kind="rtde_start")
        with pytest.raises(RuntimeError, match="already in use"):
            rtde_control.RTDEControlInterface(e.host)  # its recipes use input_int_register_5
