"""Hand-eye calibration in the simulated workcell: the board on the table, the camera at a known
(true) mount that differs from the nominal one, noise on the images, the depth and the joint
readings; the procedure of :mod:`npmo.calibration.procedure` runs on it and its result is
measured against the truth.

``SimCalibrationRig`` is the procedure's rig over :class:`SimArm`, :class:`SimRGBCamera` and
:class:`SimDepthCamera`; ``build_calibration_workcell`` places the board where the configuration
says plus the configured offset (the procedure must find it, not be told), and
``run_sim_calibration`` runs everything and compares.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from npmo.calibration.detection import CameraModel
from npmo.calibration.errors import CalibrationError
from npmo.calibration.handeye_config import HandEyeConfig
from npmo.calibration.procedure import HandEyeOutcome, run_handeye
from npmo.calibration.robot_model import UR3Kinematics
from npmo.calibration.transforms import invert, make_pose, pose_difference
from npmo.calibration.workspace import Workspace
from npmo.drivers.types import Waypoint
from npmo.policies.problem import Problem

from .depth_noise import DepthNoise
from .rgb_noise import RGBNoise
from .scene import SceneConfig
from .sim_arm import SimArm
from .sim_camera import SimDepthCamera, SimRGBCamera
from .workcell import SimWorkcell


def true_workspace(config: HandEyeConfig) -> Workspace:
    """The grid the simulated board defines: the nominal one moved by the board's configured offset."""
    sim = config.simulation_settings()
    ws = config.nominal_workspace
    c, s = math.cos(sim.board_yaw_offset_rad), math.sin(sim.board_yaw_offset_rad)
    # turn about the board's nominal centre, then shift
    T_bb = config.T_base_board_nominal()
    centre = T_bb[:3, :3] @ config.board.centre() + T_bb[:3, 3]
    turn = make_pose([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]], [0, 0, 0])
    move = make_pose(np.eye(3), [*sim.board_offset_m, 0.0])
    about = make_pose(np.eye(3), centre) @ turn @ make_pose(np.eye(3), -centre)
    return Workspace(move @ about @ ws.T_base_grid, ws.cell_size, ws.grid_size)


def build_calibration_workcell(config: HandEyeConfig) -> SimWorkcell:
    sim = config.simulation_settings()
    ws = true_workspace(config)
    T_base_board = ws.T_base_grid @ config.placement.T_grid_board(config.board)
    scene = SceneConfig(T_tool0_camera=sim.true_mount, board=config.board, T_base_board=T_base_board)
    # one small object in a corner of the grid, away from the board (the scene needs a layout)
    m = ws.grid_size
    problem = Problem(shapes=(((0, 0), (1, 0), (0, 1), (1, 1)),), initial=((m - 4, 2, 0),), target=((m - 4, 2, 0),),
                      grid_size=m, cell_size=ws.cell_size)
    return SimWorkcell.build(problem, workspace=ws, config=scene)


class SimCalibrationRig:
    """The procedure's rig in simulation. Joint readings get Gaussian noise (``joint_noise_rad``)
    before forward kinematics; the motions' simulated time is what ``move_pad`` returns."""

    def __init__(self, cell: SimWorkcell, arm: SimArm, rgb: SimRGBCamera, depth: SimDepthCamera | None,
                 joint_noise_rad: float, seed: int, source: str):
        self.cell, self.arm, self.rgb, self.depth = cell, arm, rgb, depth
        self.kin = UR3Kinematics(cell.tool, collision="capsules")
        self.joint_noise = joint_noise_rad
        self.rng = np.random.default_rng([seed, 7])
        self.source = source
        self._T_pad_tool0 = invert(cell.tool.T_tool0_pad())

    def joint_positions(self) -> np.ndarray:
        return self.arm.state().q

    def pad_pose(self) -> np.ndarray:
        return self.arm.state().T_base_tcp

    def flange_pose(self) -> np.ndarray:
        q = self.arm.state().q + self.rng.normal(0.0, self.joint_noise, 6)
        return self.kin.fk(q)

    def move_pad(self, T_base_pad: np.ndarray, speed: float) -> float:
        from npmo.drivers.errors import PathRejected

        t0 = self.cell.time
        try:
            result = self.arm.move_path([Waypoint(np.asarray(T_base_pad, dtype=float), speed=speed, acceleration=0.3)])
        except PathRejected as exc:
            raise CalibrationError(f"the arm refused a calibration move: {exc}") from None
        if not result.reached:
            raise CalibrationError(f"a calibration move ended {result.outcome.value}: {result.reason}")
        return self.cell.time - t0

    def capture(self) -> tuple[np.ndarray, CameraModel | None]:
        frame = self.rgb.read()
        k = None if frame.intrinsics is None else CameraModel.from_intrinsics(frame.intrinsics, frame.distortion)
        return frame.image, k

    def capture_depth(self):
        if self.depth is None:
            return None
        frame = self.depth.read()
        return frame.depth, CameraModel.from_intrinsics(frame.intrinsics)


@dataclass
class SimCalibrationRun:
    outcome: HandEyeOutcome
    true_mount: np.ndarray
    true_workspace: Workspace
    translation_error_mm: float
    rotation_error_deg: float
    workspace_origin_error_mm: float
    workspace_yaw_error_deg: float
    workspace_height_error_mm: float
    nominal_mount_error_mm: float  # how far the CAD guess was (what calibration had to correct)
    nominal_mount_error_deg: float


def run_sim_calibration(config: HandEyeConfig, progress=None, confirm=None) -> SimCalibrationRun:
    """Build the simulated workcell for ``config``, calibrate, and measure against the truth."""
    sim = config.simulation_settings()
    cell = build_calibration_workcell(config)
    source = (f"simulation: MuJoCo wrist_camera renders (RGB noise {sim.pixel_noise_levels:g} levels, joint noise "
              f"{sim.joint_noise_rad:g} rad, depth noise {'on' if sim.depth_noise else 'off'}, seed {sim.seed}) from {config.path}")
    rgb = SimRGBCamera(cell, RGBNoise(enabled=sim.pixel_noise_levels > 0, sigma_levels=sim.pixel_noise_levels), seed=sim.seed,
                       report_intrinsics=config.intrinsics == "camera")
    # the calibration reads colour from its own RGB camera: its depth camera renders depth alone
    depth = SimDepthCamera(cell, DepthNoise(enabled=sim.depth_noise), seed=sim.seed + 1, color=False)
    with SimArm(cell) as arm, rgb, depth:
        rig = SimCalibrationRig(cell, arm, rgb, depth, sim.joint_noise_rad, sim.seed, source)
        outcome = run_handeye(config, rig, confirm=confirm, progress=progress)
    X = outcome.solution.T_tool0_camera
    dp, dr = pose_difference(X, sim.true_mount)
    ndp, ndr = pose_difference(config.nominal_mount, sim.true_mount)
    ws_true = true_workspace(config)
    ws = outcome.workspace.workspace
    d = ws.T_base_grid[:3, 3] - ws_true.T_base_grid[:3, 3]
    yaw = math.degrees(abs(math.remainder(ws.yaw_of_grid() - ws_true.yaw_of_grid(), 2 * math.pi)))
    return SimCalibrationRun(outcome, sim.true_mount, ws_true, dp * 1000.0, math.degrees(dr), float(np.linalg.norm(d[:2])) * 1000.0,
                             yaw, float(d[2]) * 1000.0, ndp * 1000.0, math.degrees(ndr))
