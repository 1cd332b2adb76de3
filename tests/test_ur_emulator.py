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
                     "runtime_state", "robot_mode", "output_int_register_0"]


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
    assert np.allclose(receive.getActualTCPPose(), target, atol=1e-4)
    assert 0.2 < took < 2.0  # 7 cm at 0.25 m/s with 1.2 m/s^2 ramps: about 0.5 s
    assert control.isSteady()
    st = emu.state()
    assert not st["moving"] and np.allclose(st["tcp_pose"], target, atol=1e-6)
    cmds = emu.events(kind="command")
    assert [c["id"] for c in cmds][:1] == [3] and np.allclose(cmds[0]["doubles"][:8], list(target) + [0.25, 1.2])
    control.stopScript()
    assert not control.isProgramRunning()
    assert emu.state()["runtime_state"] == 1
