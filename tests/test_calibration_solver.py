"""Hand-eye solver, configuration and command line on synthetic data (no simulation, fast)."""

from __future__ import annotations

import copy
import math
import re
from pathlib import Path

import numpy as np
import pytest
import yaml

from npmo.calibration.board import BoardSpec
from npmo.calibration.detection import BoardDetection, CameraModel, board_pose, calibrate_intrinsics
from npmo.calibration.errors import CalibrationError
from npmo.calibration.handeye import View, check_motion, solve_hand_eye
from npmo.calibration.handeye_config import ConfigError, load_config, parse_config
from npmo.calibration.table_plane import BoardPlacement, fit_table_plane, locate_workspace
from npmo.calibration.transforms import invert, look_at, make_pose, pose_difference, pose_from_xyz_rpy
from npmo.runtime.cli import main

CONFIG = Path(__file__).resolve().parents[1] / "configs" / "calibration-sim.yaml"
BOARD = BoardSpec()
CAMERA = CameraModel(640, 480, 471.0, 471.0, 319.5, 239.5)
X_TRUE = pose_from_xyz_rpy([0.062, -0.002, 0.003], np.radians([1.2, -0.7, 1.5]))
Y_TRUE = make_pose(np.diag([1.0, -1.0, -1.0]), [0.25, 0.09, 0.003])


def _view(T_base_camera, rng, noise_px, index, camera=CAMERA, fit_pnp=True):
    A = T_base_camera @ invert(X_TRUE)
    T_cb = invert(X_TRUE) @ invert(A) @ Y_TRUE
    p = BOARD.corners()
    uv = camera.project(p @ T_cb[:3, :3].T + T_cb[:3, 3]) + rng.normal(0.0, noise_px, (len(p), 2))
    det = BoardDetection(np.arange(len(p)), uv, p, 24)
    T = board_pose(det, camera)[0] if fit_pnp else T_cb
    return View(A, det, T, index)


def synthetic_views(n=12, noise_px=0.3, seed=0):
    rng = np.random.default_rng(seed)
    centre = Y_TRUE[:3, :3] @ BOARD.centre() + Y_TRUE[:3, 3]
    views = []
    for i in range(n):
        tilt, azim, dist = math.radians(rng.uniform(10, 30)), rng.uniform(0, 2 * math.pi), rng.uniform(0.3, 0.42)
        eye = centre + dist * np.array([math.sin(tilt) * math.cos(azim), math.sin(tilt) * math.sin(azim), math.cos(tilt)])
        roll = rng.uniform(-0.8, 0.8)
        views.append(_view(make_pose(look_at(eye, centre, [math.cos(roll), math.sin(roll), 0.0]), eye), rng, noise_px, i))
    return views


def test_solver_recovers_the_mount_and_the_board():
    s = solve_hand_eye(synthetic_views(), CAMERA)
    dp, dr = pose_difference(s.T_tool0_camera, X_TRUE)
    assert dp < 0.5e-3 and math.degrees(dr) < 0.2
    bp, br = pose_difference(s.T_base_board, Y_TRUE)
    assert bp < 0.5e-3 and math.degrees(br) < 0.2
    assert 0.2 < s.reprojection_px_median < 0.5  # the injected 0.3 px noise, not zero
    assert s.method in {m.name for m in s.methods}
    best = min(m.reprojection_rms_px for m in s.methods if m.T_tool0_camera is not None)
    assert next(m for m in s.methods if m.name == s.method).reprojection_rms_px == best


def test_a_bad_view_is_dropped_and_reported():
    views = synthetic_views(10, noise_px=0.15)
    bad = views[4]
    shifted = BoardDetection(bad.detection.ids, bad.detection.image_points + 6.0, bad.detection.object_points, 24)
    views[4] = View(bad.T_base_tool0 @ pose_from_xyz_rpy([0.004, 0, 0], [0, 0.02, 0]), shifted, bad.T_camera_board, 4)
    s = solve_hand_eye(views, CAMERA)
    assert [i for i, _ in s.dropped_views] == [4]
    assert pose_difference(s.T_tool0_camera, X_TRUE)[0] < 1e-3


def test_too_few_views_is_an_error():
    with pytest.raises(CalibrationError, match="too few views: 4 usable, at least 6"):
        solve_hand_eye(synthetic_views(4), CAMERA)


def test_rotations_about_one_axis_are_degenerate():
    """The flange turning only about its own z (with translations): the mount's z is unobservable."""
    rng = np.random.default_rng(1)
    base = synthetic_views(1)[0].T_base_tool0
    views = []
    for i, a in enumerate(np.linspace(-0.9, 0.9, 8)):
        A = base @ make_pose([[math.cos(a), -math.sin(a), 0], [math.sin(a), math.cos(a), 0], [0, 0, 1]], rng.uniform(-0.03, 0.03, 3))
        views.append(_view(A @ X_TRUE, rng, 0.2, i))
    with pytest.raises(CalibrationError, match="all about one axis"):
        solve_hand_eye(views, CAMERA)


def test_too_little_rotation_is_degenerate():
    base = synthetic_views(1)[0].T_base_tool0
    poses = [base @ pose_from_xyz_rpy([0.01 * i, 0, 0], [0.002 * i, 0.001 * i, 0]) for i in range(8)]
    with pytest.raises(CalibrationError, match="turns at most"):
        check_motion(poses)


def test_large_noise_is_refused_not_returned():
    with pytest.raises(CalibrationError, match="not a trustworthy calibration"):
        solve_hand_eye(synthetic_views(8, noise_px=3.0), CAMERA)


def test_intrinsics_calibrated_from_the_views():
    views = synthetic_views(12, noise_px=0.1)
    k, rms = calibrate_intrinsics([v.detection for v in views], 640, 480, distortion_terms=0)
    assert abs(k.fx - CAMERA.fx) / CAMERA.fx < 0.01 and abs(k.cx - CAMERA.cx) < 3 and rms < 0.3
    s = solve_hand_eye(views, k, refine_intrinsics=True)
    assert pose_difference(s.T_tool0_camera, X_TRUE)[0] < 1e-3 and s.intrinsics_refined


def test_table_plane_from_depth_and_the_grid_on_it():
    h, w = 120, 160
    cam = CameraModel(w, h, 120.0, 120.0, (w - 1) / 2, (h - 1) / 2)
    tilt = math.radians(0.5)
    n_true = np.array([math.sin(tilt), 0.0, math.cos(tilt)])
    T_bc = make_pose(np.diag([1.0, -1.0, -1.0]), [0.35, 0.0, 0.4])  # looking straight down
    v, u = np.mgrid[0:h, 0:w]
    rays = np.stack([(u - cam.cx) / cam.fx, (v - cam.cy) / cam.fy, np.ones_like(u, dtype=float)], axis=-1) @ T_bc[:3, :3].T
    offset = 0.002  # the table 2 mm above the base's z = 0
    z = (offset - n_true @ T_bc[:3, 3]) / (rays @ n_true)  # depth along the optical axis (ray z = 1)
    depth = (z + np.random.default_rng(0).normal(0, 0.0005, z.shape)).astype(np.float32)
    depth[40:60, 60:90] -= 0.03  # an object on the table
    plane = fit_table_plane(depth, cam, T_bc, stride=2)
    assert math.degrees(math.acos(plane.normal @ n_true)) < 0.1 and abs(plane.offset - offset) < 2e-4
    placement = BoardPlacement(0.02, 0.2, 0.0)
    T_bb = make_pose(np.diag([1.0, -1.0, -1.0]), [0.25, 0.05, plane.height_at(0.25, 0.05) + BOARD.thickness_m])
    fit = locate_workspace(T_bb, placement, BOARD, 0.0045, 64, plane)
    assert abs(fit.board_above_table_mm) < 0.5
    assert np.allclose(fit.workspace.T_base_grid[:2, 3], [0.23, -0.15], atol=1e-3)


# -- configuration --------------------------------------------------------------------------------------------

def _raw():
    return yaml.safe_load(CONFIG.read_text())


@pytest.mark.parametrize("mutate, key, words", [
    (lambda d: d["views"].__setitem__("cuont", 3), "views.cuont", "unknown key (known: candidates, count,"),
    (lambda d: d["views"].__setitem__("count", "twelve"), "views.count", "expected an integer in [6, 60], got 'twelve'"),
    (lambda d: d["views"].__setitem__("count", 3), "views.count", "expected an integer in [6, 60], got 3"),
    (lambda d: d["views"].__setitem__("count", 7), "views.count", "7 is below solver.min_views (8)"),
    (lambda d: d["board"].__setitem__("marker_length_m", 0.05), "board.marker_length_m", "must be smaller than square_length_m"),
    (lambda d: d["camera"].__setitem__("intrinsics", "guess"), "camera.intrinsics", "expected one of camera, calibrate, got 'guess'"),
    (lambda d: d.pop("board"), "board", "missing (the ChArUco board)"),
    (lambda d: d["simulation"].__setitem__("pixel_noise_levels", -1), "simulation.pixel_noise_levels",
     "expected a number in [0, 30], got -1"),
    (lambda d: d["views"].__setitem__("tilt_deg", [30, 10]), "views.tilt_deg", "expected [low, high], got [30.0, 10.0]"),
    (lambda d: d.__setitem__("backend", "ur5"), "backend", "expected one of mujoco, workcell, got 'ur5'"),
    (lambda d: d.__setitem__("backend", "workcell"), "simulation", "only for backend: mujoco"),
    (lambda d: d.pop("simulation"), "simulation", "missing (backend: mujoco needs"),
    (lambda d: d["simulation"].__setitem__("depth_noise", 1), "simulation.depth_noise", "expected true or false, got 1"),
    (lambda d: d["board"].__setitem__("squares", [5, 2.5]), "board.squares", "expected a list of 2 integers in [3, 40]"),
])
def test_config_errors_name_the_file_and_the_key(mutate, key, words):
    d = _raw()
    d.setdefault("solver", {})["min_views"] = 8
    mutate(d)
    with pytest.raises(ConfigError) as info:
        parse_config(d, "cal.yaml")
    msg = str(info.value)
    assert msg.startswith(f"cal.yaml: {key}:") and words in msg and "\n" not in msg, msg


def test_every_config_error_is_reported_at_once():
    d = _raw()
    d["views"]["count"] = "twelve"
    d["camera"]["intrinsics"] = "guess"
    d["solver"] = {"outlier_px": 0}
    with pytest.raises(ConfigError) as info:
        parse_config(d, "cal.yaml")
    assert [line.split(": ")[1] for line in str(info.value).splitlines()] == [
        "camera.intrinsics", "views.count", "solver.outlier_px"]


def test_exponent_numbers_and_duplicate_keys(tmp_path):
    """``5e-5`` is a number (PyYAML alone reads it as a string); a key given twice is refused, named."""
    text = CONFIG.read_text()
    assert "joint_noise_rad:" in text
    exp = tmp_path / "exp.yaml"
    exp.write_text(re.sub(r"joint_noise_rad: \S+", "joint_noise_rad: 5e-5", text))
    assert load_config(str(exp)).simulation.joint_noise_rad == 5e-5
    twice = tmp_path / "twice.yaml"
    twice.write_text(text.replace("views:\n", "views:\n  count: 12\n  count: 13\n", 1))
    with pytest.raises(ConfigError) as info:
        load_config(str(twice))
    line = text[: text.index("views:\n")].count("\n") + 3
    assert str(info.value) == f"{twice}: line {line}: duplicate key 'count'"


def test_set_overrides_a_calibration_key(tmp_path):
    c = load_config(str(CONFIG), ["views.count=14", "simulation.seed=3", "solver.max_median_px=2e-1"])
    assert (c.views.count, c.simulation.seed, c.solver.max_median_px) == (14, 3, 0.2) and c.path == str(CONFIG)
    with pytest.raises(ConfigError, match=r"^--set: views\.count: expected an integer in \[6, 60\], got 99$"):
        load_config(str(CONFIG), ["views.count=99"])


def test_committed_config_loads():
    c = load_config(str(CONFIG))
    assert c.backend == "mujoco" and c.views.count <= 15 and c.simulation is not None
    assert pose_difference(c.nominal_mount, c.simulation.true_mount)[0] > 0.003


def test_cli_bad_config_is_one_line_exit_2(tmp_path, capsys):
    d = _raw()
    d["solver"]["max_median_px"] = "one"
    bad = tmp_path / "bad.yaml"
    bad.write_text(yaml.safe_dump(d))
    assert main(["calibrate", "handeye", "--config", str(bad), "-o", str(tmp_path / "out.yaml")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and str(bad) in err and "solver.max_median_px" in err
    (tmp_path / "exists.yaml").write_text("x")
    assert main(["calibrate", "handeye", "--config", str(CONFIG), "-o", str(tmp_path / "exists.yaml")]) == 2
    assert "nothing is overwritten" in capsys.readouterr().err
    assert main(["calibrate", "handeye", "--config", str(tmp_path / "absent.yaml")]) == 2
    capsys.readouterr()
    work = copy.deepcopy(_raw())
    work["backend"] = "workcell"
    work.pop("simulation")
    wc = tmp_path / "workcell.yaml"
    wc.write_text(yaml.safe_dump(work))
    assert main(["calibrate", "handeye", "--config", str(wc), "-o", str(tmp_path / "w.yaml")]) == 2
    assert "workcell" in capsys.readouterr().err and not (tmp_path / "w.yaml").exists()


def test_bench_calibration_is_registered(tmp_path, capsys):
    (tmp_path / "o.json").write_text("{}")
    assert main(["bench", "calibration", "--json", str(tmp_path / "o.json")]) == 2
    assert "nothing is overwritten" in capsys.readouterr().err
