"""``npmo calibrate handeye --workcell`` end to end: the real command in its own process under a
pseudo-terminal (the operator types at it), the real ur-rtde clients against the loopback UR
controller emulator, and the colour (and first depth) frames recorded from the MuJoCo calibration
of the same calibration config played back as the wrist camera.

Why the replay is faithful: the views depend only on the config (its seed), the start pose, the
joints read there (IK seeds) and the first image's intrinsics; the emulated arm starts where the
simulated one did and moves the pad exactly to each planned pose, so it visits the poses the
frames were rendered at, in the same order. The solved mount must then be the simulation's true
one, to the simulation's accuracy. Only loopback addresses are contacted.
"""

from __future__ import annotations

import os
import time

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np  # noqa: E402
import pytest  # noqa: E402
import yaml  # noqa: E402

from npmo.calibration.calibration_file import load_calibration  # noqa: E402
from npmo.calibration.handeye_config import parse_config  # noqa: E402
from npmo.calibration.transforms import pose_difference  # noqa: E402
from npmo.drivers.frame_file import ColorFrameReader, FrameFileReader, RecordingColorCamera, RecordingDepthCamera  # noqa: E402
from npmo.runtime.config import load_config as load_runtime_config  # noqa: E402
from cli_operator import Operator  # noqa: E402
from ur_emulator import EmulatedController  # noqa: E402

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
CONFIG = os.path.join(REPO, "configs", "calibration-workcell.yaml")
SIM_CONFIG = os.path.join(REPO, "configs", "calibration-sim.yaml")
PAD_OFFSET_M = 0.12
DEPTH_SCALE = 0.0001  # 0.1 mm units for the recorded simulated depth
CB3 = (3, 15, 7, 106331)  # the workcell's controller (configs/ur3_sr300.yaml): 125 Hz RTDE, lighter to emulate


@pytest.fixture(scope="module")
def sim(tmp_path_factory):
    """The MuJoCo calibration of configs/calibration-workcell.yaml (as backend mujoco, with the
    simulated truth of calibration-sim.yaml), its colour and depth frames recorded."""
    import npmo.sim_backend.sim_calibration as sc
    from npmo.sim_backend.sim_arm import SimArm

    root = tmp_path_factory.mktemp("calibration")
    with open(CONFIG) as f:
        data = yaml.safe_load(f)
    with open(SIM_CONFIG) as f:
        data["simulation"] = yaml.safe_load(f)["simulation"]
    data["backend"] = "mujoco"
    twin = parse_config(data, str(root / "twin.yaml"))
    color_path, depth_path = root / "views.color.frames", root / "views.depth.frames"
    cameras = {}

    def rgb(*a, **kw):
        cameras["color"] = RecordingColorCamera(SimRGBCamera(*a, **kw), color_path)
        return cameras["color"]

    def depth(*a, **kw):
        cameras["depth"] = RecordingDepthCamera.to_path(SimDepthCamera(*a, **kw), depth_path, depth_scale=DEPTH_SCALE)
        return cameras["depth"]

    SimRGBCamera, SimDepthCamera = sc.SimRGBCamera, sc.SimDepthCamera
    mp = pytest.MonkeyPatch()
    try:
        mp.setattr(sc, "SimRGBCamera", rgb)
        mp.setattr(sc, "SimDepthCamera", depth)
        run = sc.run_sim_calibration(twin)
    finally:
        mp.undo()
    with SimArm(sc.build_calibration_workcell(twin)) as arm:
        start = arm.state()
    assert len(ColorFrameReader(color_path)) == 1 + len(run.outcome.planned)  # the start image, then each view
    assert len(FrameFileReader(depth_path)) == 1  # the first view's
    return {"root": root, "run": run, "color": color_path, "depth": depth_path, "T_pad_start": start.T_base_tcp,
            "q_start": start.q}


def flange_of(T_base_pad: np.ndarray) -> np.ndarray:
    offset = np.eye(4)
    offset[2, 3] = PAD_OFFSET_M
    return T_base_pad @ np.linalg.inv(offset)


def write_workcell(sim, host: str, name: str, **changes) -> str:
    data = {
        "backend": "ur3",
        "robot": {"host": host, "rtde_frequency_hz": 125, "connect_timeout_s": 10.0, "command_timeout_s": 2.0, "stale_state_s": 0.3,
                  "tcp_offset_m": [0.0, 0.0, PAD_OFFSET_M]},
        "camera": {"driver": "recorded", "recording": str(sim["depth"])},
        "calibration_file": "handeye.yaml",  # what npmo run will read: not needed to calibrate
        "mount": {"nominal_xyz_m": [0.06, 0.0, 0.0]},
        "workspace": {"nominal_grid_origin_m": [0.226, -0.144, 0.0]},
    }
    for key, value in changes.items():
        data.setdefault(key, {}).update(value)
    path = sim["root"] / name
    path.write_text(yaml.safe_dump(data))
    load_runtime_config(path)
    return str(path)


def Terminal(*args: str, tty: bool = True) -> Operator:
    """The command with a pseudo-terminal as stdin (the calibration confirms only at a terminal)."""
    return Operator(*args, tty=tty)


def motions(emu, state: str = "start") -> list[dict]:
    return [e for e in emu.events(kind="motion") if e.get("state") == state]


def calibrate(*extra: str, tty: bool = True) -> Terminal:
    return Terminal("calibrate", "handeye", "--config", CONFIG, *extra, tty=tty)


def test_workcell_calibration_over_the_emulator_finds_the_simulated_mount(sim, tmp_path):
    run = sim["run"]
    with EmulatedController(initial_pose=flange_of(sim["T_pad_start"]), controller_version=CB3) as emu:
        workcell = write_workcell(sim, emu.host, "ur3.yaml")
        out = tmp_path / "handeye-ur3.yaml"
        op = calibrate("--workcell", workcell, "--color-recording", str(sim["color"]), "-o", str(out))
        op.expect("Type yes to move")
        assert motions(emu) == []  # listed, not moved
        assert f"The arm will move through {len(run.outcome.planned)} views" in op.output
        q_emu = np.asarray(emu.state()["q"], dtype=float)
        op.type("yes")
        code = op.finish()
        assert code == 0, op.output
        assert "Traceback" not in op.output
        moves = motions(emu)
        final = np.asarray(emu.state()["tcp_pose"][:3])
    # the joints the planner was seeded with were the simulated arm's (same IK branch)
    assert np.max(np.abs(np.remainder(q_emu - sim["q_start"] + np.pi, 2 * np.pi) - np.pi)) < 0.05
    # the emulated arm visited the planned views in order, then went back to the start
    planned = [v.T_base_pad[:3, 3] for v in run.outcome.planned] + [sim["T_pad_start"][:3, 3]]
    assert len(moves) == len(planned), op.output
    for m, p in zip(moves, planned):  # one straight segment each, to the planned pad pose
        assert m["segments"] == 1
        np.testing.assert_allclose(m["targets"][-1][:3], p, atol=1e-5)
    np.testing.assert_allclose(final, sim["T_pad_start"][:3, 3], atol=2e-4)
    # the mount found is the simulated camera's true one, to the simulation's own accuracy
    cal = load_calibration(str(out))
    dp, dr = pose_difference(cal.T_tool0_camera, run.true_mount)
    assert dp * 1000 < max(0.3, 3 * run.translation_error_mm) and np.degrees(dr) < max(0.03, 3 * run.rotation_error_deg), \
        (dp * 1000, np.degrees(dr), run.translation_error_mm, run.rotation_error_deg)
    d = cal.workspace.T_base_grid[:3, 3] - run.true_workspace.T_base_grid[:3, 3]
    assert np.linalg.norm(d[:2]) * 1000 < 0.5 and abs(d[2]) * 1000 < 1.0
    assert cal.source["kind"] == "workcell" and "colour frames replayed" in cal.source["images"]
    assert cal.table_normal is not None  # the depth frame was used for the table
    assert "npmo run with" in op.output and "accepts it" in op.output


def test_not_confirmed_at_the_terminal_nothing_moves(sim, tmp_path):
    with EmulatedController(initial_pose=flange_of(sim["T_pad_start"]), controller_version=CB3) as emu:
        workcell = write_workcell(sim, emu.host, "refuse.yaml")
        out = tmp_path / "never.yaml"
        op = calibrate("--workcell", workcell, "--color-recording", str(sim["color"]), "-o", str(out))
        op.expect("Type yes to move")
        op.type("no")
        assert op.finish() == 2, op.output
        assert "cancelled by the operator; the arm did not move" in op.output
        time.sleep(0.3)
        assert motions(emu) == [] and not emu.state()["moving"]
    assert not out.exists()


def test_without_a_terminal_it_does_not_move_even_if_yes_is_piped(sim, tmp_path):
    with EmulatedController(initial_pose=flange_of(sim["T_pad_start"]), controller_version=CB3) as emu:
        workcell = write_workcell(sim, emu.host, "pipe.yaml")
        op = calibrate("--workcell", workcell, "--color-recording", str(sim["color"]), "-o", str(tmp_path / "x.yaml"),
                       tty=False)
        op.type("yes")
        assert op.finish() == 2, op.output
        assert "no terminal to confirm on: not moving" in op.output
        assert motions(emu) == []


def test_refusals_are_one_line_and_contact_nothing(sim, tmp_path):
    op = calibrate(tty=False)
    assert op.finish() == 2
    assert "backend: workcell needs --workcell FILE" in op.output and "Traceback" not in op.output
    assert len(op.output.strip().splitlines()) == 1

    sim_runtime = tmp_path / "sim.yaml"
    sim_runtime.write_text("backend: sim\n")
    op = calibrate("--workcell", str(sim_runtime), tty=False)
    assert op.finish() == 2
    assert "is not a real workcell" in op.output and len(op.output.strip().splitlines()) == 1

    no_color = write_workcell(sim, "127.0.0.1", "nocolor.yaml")
    op = calibrate("--workcell", no_color, tty=False)
    assert op.finish() == 2
    assert "--color-recording" in op.output and "Traceback" not in op.output

    op = Terminal("calibrate", "handeye", "--config", SIM_CONFIG, "--workcell", no_color, tty=False)
    assert op.finish() == 2
    assert "backend: mujoco calibrates in simulation" in op.output
