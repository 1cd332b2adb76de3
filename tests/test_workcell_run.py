"""``npmo run``, ``npmo check-hardware`` and ``npmo capture-target --config`` end to end: the real
command in its own process, the real ur-rtde clients against the loopback UR controller
emulator, and depth frames recorded from a MuJoCo dry run of the same scene played back as the
wrist camera. The operator is a test that reads the command's output and types at its prompts.

The emulator moves the arm but not the objects; the recorded frames show what the objects did in
the dry run. Replaying them in order is faithful because the cycle is deterministic given its
frames (same looks, same plans, same pushes) and the camera pose comes from the emulated joints,
which follow the same poses the simulated arm took.
"""

from __future__ import annotations

import datetime as dt
import json
import os
import time

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np  # noqa: E402
import pytest  # noqa: E402
import yaml  # noqa: E402

from npmo.calibration.calibration_file import Calibration, write_calibration  # noqa: E402
from npmo.calibration.detection import CameraModel  # noqa: E402
from npmo.calibration.tool import tool_down_rotation  # noqa: E402
from npmo.drivers.frame_file import FrameFileReader  # noqa: E402
from npmo.policies.instance_files import write_instances  # noqa: E402
from npmo.policies.problem import Problem  # noqa: E402
from npmo.runtime.config import load_config, parse_config  # noqa: E402
from npmo.runtime.replay import read_session  # noqa: E402
from cli_operator import Operator  # noqa: E402
from no_simulator import run_npmo, simulator_imports  # noqa: E402
from ur_emulator import EmulatedController  # noqa: E402

SQUARE = tuple((a, b) for a in range(4) for b in range(4))
SCENE = Problem(shapes=[SQUARE], initial=[(20, 20, 0)], target=[(30, 24, 0)])
PAD_OFFSET_M = 0.12
CB3 = (3, 15, 7, 106331)  # the workcell's controller (configs/ur3_sr300.yaml): 125 Hz RTDE, lighter to emulate


@pytest.fixture(scope="module")
def dry_run(tmp_path_factory):
    """A MuJoCo dry run of SCENE with its depth frames recorded, and the workcell files to replay it."""
    from npmo.runtime.sim_session import run_sim_session, scene_config
    from npmo.sim_backend.workcell import SimWorkcell

    root = tmp_path_factory.mktemp("workcell")
    config = parse_config({"planner": {"name": "greedy"}})
    frames = root / "dry.frames"
    result = run_sim_session(SCENE, config, record_frames=str(frames))
    assert result.at_target and result.session.outcome.value == "solved"
    cell = SimWorkcell.build(SCENE, config=scene_config(config.sim_section()))  # the table the frames show
    meta = FrameFileReader(frames).info.intrinsics
    calibration = Calibration(
        T_tool0_camera=cell.config.T_tool0_camera,
        camera=CameraModel(meta.width, meta.height, meta.fx, meta.fy, meta.cx, meta.cy),
        intrinsics_source="camera", workspace=cell.workspace, T_base_board=cell.workspace.T_base_grid.copy(),
        table_normal=None, table_height_m=None,
        residuals={"reprojection_px": {"median": 0.2, "rms": 0.25, "max": 0.9},
                   "per_view": [{"view": k, "corners": 40, "rms_px": 0.25, "max_px": 0.8} for k in range(8)]},
        created=dt.datetime(2026, 12, 1, tzinfo=dt.timezone.utc), source={"kind": "simulation", "images": "test"})
    write_calibration(str(root / "handeye.yaml"), calibration)
    write_instances(str(root / "target.yaml"), [SCENE])
    return {"root": root, "frames": frames, "pushes": result.session.pushes, "cell": cell}


def write_config(dry_run, host: str, name: str, **changes) -> str:
    cell = dry_run["cell"]
    mount = cell.config.T_tool0_camera[:3, 3]
    data = {
        "backend": "ur3",
        "robot": {"host": host, "connect_timeout_s": 10.0, "command_timeout_s": 2.0, "stale_state_s": 0.3,
                  "tcp_offset_m": [0.0, 0.0, PAD_OFFSET_M]},
        "camera": {"driver": "recorded", "recording": str(dry_run["frames"])},
        "calibration_file": "handeye.yaml",
        "mount": {"nominal_xyz_m": [float(v) for v in mount]},
        "workspace": {"nominal_grid_origin_m": [float(v) for v in cell.workspace.T_base_grid[:3, 3]]},
        "planner": {"name": "greedy"},
        # the parts and walls of the table the frames were recorded on
        "scene": {"object_height_m": cell.config.object_height, "wall_height_m": cell.config.wall_height},
    }
    for key, value in changes.items():
        data.setdefault(key, {}).update(value)
    path = dry_run["root"] / name
    path.write_text(yaml.safe_dump(data))
    load_config(path)  # the file the command gets is valid
    return str(path)


def start_pose(offset_xy=(-0.03, 0.02)) -> np.ndarray:
    """The flange a few cm from home (home: the pad at (0.31, 0, 0.30), tool down)."""
    t = np.eye(4)
    t[:3, :3] = tool_down_rotation(0.0)
    t[:3, 3] = (0.31 + offset_xy[0], offset_xy[1], 0.28 + PAD_OFFSET_M)
    return t


def motions(emu) -> list[dict]:
    return [e for e in emu.events(kind="motion") if e.get("state") == "start"]


def test_run_shows_what_it_will_do_and_moves_nothing_without_the_word(dry_run):
    with EmulatedController(controller_version=CB3, initial_pose=start_pose()) as emu:
        config = write_config(dry_run, emu.host, "refuse.yaml")
        op = Operator("run", "--config", config, "--target", str(dry_run["root"] / "target.yaml"), "--no-record")
        op.expect("Type 'move'", 60)
        for fact in ("controller 127.", "PolyScope", "pad inside the workspace box", "camera recorded",
                     "first motion:", "checked against the box"):
            assert fact in op.output, op.output
        op.type("yes")
        assert op.finish() == 1
        assert "nothing moved" in op.output
        assert motions(emu) == []


def test_run_solves_the_scene_over_the_emulator_with_recorded_frames(dry_run, tmp_path):
    with EmulatedController(controller_version=CB3, initial_pose=start_pose()) as emu:
        config = write_config(dry_run, emu.host, "solve.yaml", motion={"travel_speed": 0.25})
        record, summary = tmp_path / "run.rrd", tmp_path / "run.json"
        op = Operator("run", "--config", config, "--target", str(dry_run["root"] / "target.yaml"),
                      "--record", str(record), "--json", str(summary))
        op.expect("Type 'move'", 60)
        op.type("move")
        code = op.finish()
        assert code == 0, op.output
        assert "solved" in op.output
        assert len(motions(emu)) >= 1 + dry_run["pushes"], op.output  # home, then each push (with its way home)
    session = read_session(str(record))
    assert session.complete and session.outcome == "solved" and session.session_info["backend"] == "ur3"
    assert session.summary["pushes"] == dry_run["pushes"]
    assert json.loads(summary.read_text())["sessions"][0]["outcome"] == "solved"


def test_keyboard_pause_resume_and_abort(dry_run):
    with EmulatedController(controller_version=CB3, initial_pose=start_pose()) as emu:
        config = write_config(dry_run, emu.host, "keys.yaml")
        op = Operator("run", "--config", config, "--target", str(dry_run["root"] / "target.yaml"), "--no-record")
        op.expect("Type 'move'", 60)
        op.type("move")
        time.sleep(0.5)
        op.type("p")
        op.expect("PAUSED: paused by the operator", 30)  # at the next phase boundary
        n = len(motions(emu))
        time.sleep(1.0)
        assert len(motions(emu)) == n and not emu.state()["moving"]  # held while paused
        op.type("r")
        op.expect("HOME: resumed by the operator", 10)
        emu.wait_for(lambda s: s["moving"], timeout_s=20.0)
        op.type("a")  # mid-motion: the arm stops at once
        code = op.finish()
        assert code == 130, op.output
        assert "aborted by the operator" in op.output
        stops = [e for e in emu.events(kind="command") if e.get("name") == "stopl"]
        assert stops, "abort did not stop the arm"
        emu.wait_for(lambda s: not s["moving"], timeout_s=3.0)


def test_ctrl_c_at_the_terminal_stops_the_arm_and_keeps_the_record(dry_run, tmp_path):
    import signal

    with EmulatedController(controller_version=CB3, initial_pose=start_pose()) as emu:
        config = write_config(dry_run, emu.host, "ctrlc.yaml")
        record = tmp_path / "ctrlc.rrd"
        op = Operator("run", "--config", config, "--target", str(dry_run["root"] / "target.yaml"), "--record", str(record))
        op.expect("Type 'move'", 60)
        op.type("move")
        emu.wait_for(lambda s: s["moving"], timeout_s=20.0)
        os.killpg(op.proc.pid, signal.SIGINT)  # the whole foreground group, the ur_rtde clients' processes too
        assert op.finish() == 130, op.output
        assert "Traceback" not in op.output
        emu.wait_for(lambda s: not s["moving"], timeout_s=2.0)
        assert any(e.get("name") == "stopl" for e in emu.events(kind="command"))  # stopped through the client
    session = read_session(str(record))
    assert session.complete and "interrupted" in (session.outcome or "")


def test_a_protective_stop_is_unlocked_only_after_the_operator_says_so(dry_run, tmp_path):
    with EmulatedController(controller_version=CB3, initial_pose=start_pose(), unlock_delay_s=0.0) as emu:
        config = write_config(dry_run, emu.host, "stop.yaml")
        record = tmp_path / "stop.rrd"
        op = Operator("run", "--config", config, "--target", str(dry_run["root"] / "target.yaml"), "--record", str(record))
        op.expect("Type 'move'", 60)
        emu.inject_protective_stop(at_fraction=0.5)  # during the first motion, home
        op.type("move")
        op.expect("Type 'unlock'", 60)
        assert emu.state()["safety_status_bits"] & 4  # still stopped: nothing unlocked it yet
        unlocks = [e for e in emu.events(kind="dashboard") if "unlock" in e.get("line", "")]
        assert unlocks == []
        op.type("unlock")
        code = op.finish()
        assert code == 0, op.output
        assert "the control script runs again" in op.output and "solved" in op.output
        assert [e for e in emu.events(kind="dashboard") if "unlock" in e.get("line", "")]
    session = read_session(str(record))  # both sessions in one recording: the fault, then the solve
    faults = [t for t in session.transitions if t[2] == "FAULT"]
    assert faults and "protective_stop" in faults[0][3]
    assert session.complete and session.outcome == "solved"
    assert os.path.getsize(str(record) + ".ur_rtde.log") >= 0


def test_a_dropped_connection_ends_the_session_and_goes_on_only_on_retry(dry_run, tmp_path):
    with EmulatedController(controller_version=CB3, initial_pose=start_pose()) as emu:
        config = write_config(dry_run, emu.host, "drop.yaml")
        record = tmp_path / "drop.rrd"
        op = Operator("run", "--config", config, "--target", str(dry_run["root"] / "target.yaml"), "--record", str(record))
        op.expect("Type 'move'", 60)
        op.type("move")
        emu.wait_for(lambda s: s["moving"], timeout_s=20.0)  # the first motion, home
        emu.inject_drop(services=("rtde",))
        op.expect("Type 'retry'", 30)  # nothing reconnects or moves before the operator says so
        n = len(motions(emu))
        time.sleep(0.5)
        assert len(motions(emu)) == n and not emu.state()["moving"]
        op.type("retry")
        code = op.finish()
        assert code == 0, op.output
        assert "dropped" in op.output and "solved" in op.output
    session = read_session(str(record))
    faults = [t for t in session.transitions if t[2] == "FAULT"]
    assert faults and "dropped" in faults[0][3] and session.outcome == "solved"


def test_check_hardware_reports_without_moving(dry_run, tmp_path):
    with EmulatedController(controller_version=CB3, initial_pose=start_pose()) as emu:
        config = write_config(dry_run, emu.host, "check.yaml")
        op = Operator("check-hardware", "--config", config, "--json", str(tmp_path / "hw.json"))
        assert op.finish() == 0, op.output
        assert "ready" in op.output and "state read: median" in op.output
        assert motions(emu) == []


def test_check_hardware_on_a_silent_controller_is_one_line_and_bounded(dry_run):
    with EmulatedController(controller_version=CB3, initial_pose=start_pose(), silent=True) as emu:
        config = write_config(dry_run, emu.host, "silent.yaml", robot={"connect_timeout_s": 1.0, "command_timeout_s": 0.5})
        t0 = time.perf_counter()
        op = Operator("check-hardware", "--config", config)
        assert op.finish(30) == 2, op.output
        assert time.perf_counter() - t0 < 20
        assert "could not connect" in op.output and "Traceback" not in op.output


def test_capture_target_at_the_workcell_asks_before_going_home(dry_run, tmp_path):
    with EmulatedController(controller_version=CB3, initial_pose=start_pose()) as emu:
        config = write_config(dry_run, emu.host, "capture.yaml")
        out = tmp_path / "captured.yaml"
        op = Operator("capture-target", "--config", config, "--scenario", str(dry_run["root"] / "target.yaml"),
                      "-o", str(out))
        op.expect("Type 'move'", 60)
        op.type("move")
        assert op.finish() == 0, op.output
        assert out.exists() and len(motions(emu)) == 1


def test_the_workcell_commands_run_without_the_simulator(dry_run, tmp_path):
    """``check-hardware`` and a whole ``npmo run`` at the emulated workcell, in a process where
    ``mujoco`` and ``npmo.sim_backend`` cannot be imported."""
    with EmulatedController(controller_version=CB3, initial_pose=start_pose()) as emu:
        config = write_config(dry_run, emu.host, "nosim.yaml")
        done = run_npmo("check-hardware", "--config", config, timeout_s=120)
        assert done.returncode == 0 and "ready" in done.stdout, done.stdout + done.stderr
        assert simulator_imports(done.stderr) == [], done.stderr
        done = run_npmo("run", "--config", config, "--target", str(dry_run["root"] / "target.yaml"),
                        "--record", str(tmp_path / "nosim.rrd"), input="move\n", timeout_s=180)
        assert done.returncode == 0 and "solved" in done.stdout, done.stdout + done.stderr
        assert simulator_imports(done.stderr) == [], done.stderr


def test_run_viewer_without_a_recording_or_a_display_is_refused_before_connecting(dry_run, tmp_path, monkeypatch, capsys):
    from npmo.runtime.cli import main

    config = write_config(dry_run, "127.0.0.1", "viewer.yaml")  # nothing listens there: refused before connecting
    target = str(dry_run["root"] / "target.yaml")
    assert main(["run", "--config", config, "--target", target, "--no-record", "--viewer"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--record" in err[0]
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    record = tmp_path / "live.rrd"
    assert main(["run", "--config", config, "--target", target, "--record", str(record), "--viewer"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "no display" in err[0] and not record.exists()
