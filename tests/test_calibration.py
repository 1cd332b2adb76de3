"""Hand-eye calibration in the simulated workcell: the procedure recovers the true mount and the grid,
and refuses (with a clear error) when the board is not where the configuration says."""

from __future__ import annotations

import copy
import math
import os
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np  # noqa: E402
import pytest  # noqa: E402
import yaml  # noqa: E402

from npmo.calibration.calibration_file import load_calibration, require_calibration, write_calibration  # noqa: E402
from npmo.calibration.detection import CameraModel, detect_board  # noqa: E402
from npmo.calibration.errors import CalibrationError  # noqa: E402
from npmo.calibration.handeye_config import load_config, parse_config  # noqa: E402
from npmo.calibration.procedure import outcome_to_calibration, run_handeye  # noqa: E402
from npmo.calibration.transforms import invert  # noqa: E402
from npmo.runtime.commands.bench_calibration import bench_figures  # noqa: E402
from npmo.sim_backend.rgb_noise import RGBNoise  # noqa: E402
from npmo.sim_backend.sim_arm import SimArm  # noqa: E402
from npmo.sim_backend.sim_calibration import (SimCalibrationRig, build_calibration_workcell,  # noqa: E402
                                              run_sim_calibration)
from npmo.sim_backend.sim_camera import SimRGBCamera  # noqa: E402

CONFIG = Path(__file__).resolve().parents[1] / "configs" / "calibration-sim.yaml"


@pytest.fixture(scope="module")
def config():
    return load_config(str(CONFIG))


@pytest.fixture(scope="module")
def run(config):
    return run_sim_calibration(config)


def test_recovers_the_simulated_mount_with_noise_on(run, config):
    assert config.simulation.pixel_noise_levels > 0 and config.simulation.joint_noise_rad > 0 and config.simulation.depth_noise
    # the nominal mount the views were planned with was several mm and degrees off: the result is measured
    assert run.nominal_mount_error_mm > 3.0 and run.nominal_mount_error_deg > 1.0
    assert run.translation_error_mm <= 1.0
    assert run.rotation_error_deg <= 0.2
    s = run.outcome.solution
    assert s.views <= 15
    assert run.outcome.motion_seconds <= 120.0
    assert s.reprojection_px_median < 0.5
    assert len(s.per_view) == s.views and all(v.rms_px < 1.0 and v.corners >= 30 for v in s.per_view)
    assert {m.name for m in s.methods} == {"tsai", "park", "horaud", "andreff", "daniilidis"}
    assert 0 < s.translation_std_mm < 0.5 and 0 < s.rotation_std_deg < 0.1


def test_locates_the_grid_from_the_board_and_the_table_from_depth(run):
    # the board was placed 5 mm and 1.5 degrees away from where the configuration expects it
    assert run.workspace_origin_error_mm < 0.5
    assert run.workspace_yaw_error_deg < 0.05
    assert abs(run.workspace_height_error_mm) < 0.5
    ws = run.outcome.workspace
    assert ws.table is not None and ws.table.inliers > 1000
    assert abs(ws.board_above_table_mm) < 0.5
    nominal = run.true_workspace.T_base_grid  # differs from the nominal grid by the board's offset
    assert np.linalg.norm(nominal[:2, 3] - ws.workspace.T_base_grid[:2, 3]) < 5e-4


def test_views_are_diverse_in_view_and_collision_free(run, config):
    from npmo.calibration.robot_model import UR3Kinematics

    kin = UR3Kinematics()
    planned = run.outcome.planned
    assert len(planned) == config.views.count
    assert all(not kin.collisions(v.q) for v in planned)
    assert all(c.dropped is None and c.detection.count == config.board.num_corners for c in run.outcome.captured)
    assert run.outcome.solution.rotation_span_deg > 30 and run.outcome.solution.axis_spread > 0.1


def test_calibration_file_round_trip_and_never_overwritten(run, config, tmp_path):
    cal = outcome_to_calibration(run.outcome, config, "simulation", "test renders")
    path = str(tmp_path / "cal.yaml")
    write_calibration(path, cal)
    back = load_calibration(path)
    assert np.allclose(back.T_tool0_camera, cal.T_tool0_camera)
    assert np.allclose(back.workspace.T_base_grid, cal.workspace.T_base_grid)
    assert back.camera == cal.camera and back.workspace.grid_size == 64
    assert back.source["images"] == "test renders" and back.created.tzinfo is not None
    assert len(back.residuals["per_view"]) == run.outcome.solution.views
    with pytest.raises(CalibrationError, match="never overwritten"):
        write_calibration(path, cal)
    assert require_calibration(path).path == path
    with pytest.raises(CalibrationError, match="needs a calibration file"):
        require_calibration(None)

    data = yaml.safe_load(open(path))

    def broken(mutate) -> str:
        d = copy.deepcopy(data)
        mutate(d)
        p = tmp_path / f"bad{len(list(tmp_path.iterdir()))}.yaml"
        p.write_text(yaml.safe_dump(d))
        with pytest.raises(CalibrationError) as info:
            load_calibration(str(p))
        msg = str(info.value)
        assert "\n" not in msg and str(p) in msg
        return msg

    assert "camera.T_tool0_camera: missing" in broken(lambda d: d["camera"].pop("T_tool0_camera"))
    assert "rigid" in broken(lambda d: d["camera"]["T_tool0_camera"][0].__setitem__(0, 2.0))
    assert "implausible" in broken(lambda d: d["camera"]["T_tool0_camera"][0].__setitem__(3, 0.9))
    assert "median" in broken(lambda d: d["residuals"]["reprojection_px"].__setitem__("median", 4.0))
    assert "camera.intrinsics.cx" in broken(lambda d: d["camera"]["intrinsics"].__setitem__("cx", 2000.0))
    assert "workspace: missing" in broken(lambda d: d.pop("workspace"))
    assert "created" in broken(lambda d: d.__setitem__("created", "yesterday"))
    assert "format" in broken(lambda d: d.__setitem__("format", "other"))
    with pytest.raises(CalibrationError, match="no such calibration file"):
        load_calibration(str(tmp_path / "absent.yaml"))


def test_bench_figures_have_the_issue_keys(run, config):
    r = bench_figures(run, config)
    for key in ("translation_error_mm", "rotation_error_deg", "reprojection_px_median", "views", "seconds"):
        assert isinstance(r[key], (int, float)) and math.isfinite(r[key])
    assert r["goals_met"]


def test_simulated_board_renders_where_it_lies(config):
    """The textured board's corners, rendered, land where the board's pose projects them."""
    cell = build_calibration_workcell(config)
    assert cell.index.board_geom_id >= 0
    with SimRGBCamera(cell, RGBNoise(enabled=False)) as cam:
        frame = cam.read()
    det = detect_board(frame.image, config.board)
    assert det.count == config.board.num_corners
    T_cb = invert(frame.T_base_camera) @ cell.config.T_base_board
    k = CameraModel.from_intrinsics(frame.intrinsics)
    uv = k.project(det.object_points @ T_cb[:3, :3].T + T_cb[:3, 3])
    assert np.sqrt(np.mean(np.sum((uv - det.image_points) ** 2, axis=1))) < 0.3


def test_board_out_of_view_is_a_clear_error(config):
    """The board lies elsewhere than the configuration says: the first view sees none of it."""
    raw = copy.deepcopy(config.raw)
    raw["workspace"]["nominal_origin_m"] = [0.226, -0.02, 0.0]  # 12 cm beside the real board
    raw["views"]["count"] = 6
    wrong = parse_config(raw, "shifted.yaml")
    cell = build_calibration_workcell(config)  # the real board, where the true config puts it
    with SimArm(cell) as arm, SimRGBCamera(cell) as rgb:
        rig = SimCalibrationRig(cell, arm, rgb, None, 0.0, 0, "test")
        q_start = arm.state().q
        with pytest.raises(CalibrationError, match="board was not found from the first view"):
            run_handeye(wrong, rig)
        # the arm went back where it started
        assert np.max(np.abs(arm.state().q - q_start)) < 0.01


def test_operator_refusal_moves_nothing(config):
    cell = build_calibration_workcell(config)
    with SimArm(cell) as arm, SimRGBCamera(cell) as rgb:
        rig = SimCalibrationRig(cell, arm, rgb, None, 0.0, 0, "test")
        t0 = cell.time
        with pytest.raises(CalibrationError, match="cancelled by the operator"):
            run_handeye(config, rig, confirm=lambda planned: False)
        assert cell.time == t0
