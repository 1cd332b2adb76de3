"""The simulated workcell: one MuJoCo model and state that the arm and camera backends share.

``SimWorkcell.build(problem, poses)`` compiles the scene and puts the arm at home;
``place_objects(poses)`` then puts the objects at continuous poses (off the grid poses: a fraction
of a cell off, turned, pressed against each other), refusing any that overlap. The arm
(:class:`~npmo.sim_backend.sim_arm.SimArm`) steps its physics; the camera
(:class:`~npmo.sim_backend.sim_camera.SimDepthCamera`) renders it; ``ground_truth()`` reads the
objects' grid layout back from the simulation, for tests and for measuring perception.
"""

from __future__ import annotations

import math
import threading
from collections.abc import Sequence
from dataclasses import dataclass

import mujoco
import numpy as np

from npmo.calibration.tool import ToolSpec
from npmo.calibration.workspace import Workspace, nearest_grid_pose
from npmo.calibration.continuous_pose import ContinuousPose
from npmo.policies.problem import Problem

from .placement import body_rects, overlaps, wall_rects
from .scene import SceneConfig, SceneIndex, SceneLayout, build_scene


@dataclass(frozen=True)
class ObjectTruth:
    pose: tuple[int, int, int]  # nearest grid pose (cell, rotation bin)
    position_error_m: float  # body centre to that pose's centre
    yaw_error_rad: float
    tilt_rad: float  # angle of the body's z axis from vertical
    on_table: bool  # upright, resting on the table inside the grid
    # where the body centre is and how it is turned, in the grid frame (``perception.continuous_pose``)
    continuous: ContinuousPose = ContinuousPose(0.0, 0.0, 0.0)
    why_off_table: str = ""  # what is wrong where ``on_table`` is False: tipped, outside the grid, lifted



@dataclass(frozen=True)
class GroundTruth:
    objects: tuple[ObjectTruth, ...]

    @property
    def poses(self) -> list[tuple[int, int, int]]:
        return [o.pose for o in self.objects]


def off_table_reason(tilt_rad: float, centre_grid: np.ndarray, side_m: float, object_height_m: float) -> str:
    """Why a body is not upright on the table inside the grid (empty when it is): its tilt, its
    centre ``centre_grid`` (grid frame) outside the grid, or lifted (resting on another body)."""
    if tilt_rad >= math.radians(10):
        return f"tipped {math.degrees(tilt_rad):.0f} deg"
    if not (0 <= centre_grid[0] <= side_m and 0 <= centre_grid[1] <= side_m):
        return f"outside the grid (centre at {centre_grid[0] * 1e3:.0f}, {centre_grid[1] * 1e3:.0f} mm)"
    if centre_grid[2] >= object_height_m:
        return f"lifted {centre_grid[2] * 1e3:.0f} mm (on another body)"
    return ""


class SimWorkcell:
    def __init__(self, model: mujoco.MjModel, index: SceneIndex, problem: Problem, workspace: Workspace,
                 tool: ToolSpec, config: SceneConfig):
        self.model = model
        self.data = mujoco.MjData(model)
        self.index = index
        self.problem = problem
        self.workspace = workspace
        self.tool = tool
        self.config = config
        self.lock = threading.RLock()  # physics steps and renders never interleave
        index.reset_home(model, self.data)

    @classmethod
    def build(cls, problem: Problem, poses=None, workspace: Workspace | None = None, tool: ToolSpec | None = None,
              config: SceneConfig | None = None) -> "SimWorkcell":
        workspace = workspace or Workspace(cell_size=problem.cell_size, grid_size=problem.grid_size)
        tool = tool or ToolSpec()
        config = config or SceneConfig()
        model, index = build_scene(SceneLayout(problem, poses), workspace, tool, config)
        return cls(model, index, problem, workspace, tool, config)

    @property
    def time(self) -> float:
        return float(self.data.time)

    def settle(self, seconds: float = 0.3) -> None:
        """Step physics with the arm holding still (objects come to rest)."""
        with self.lock:
            self.data.ctrl[self.index.actuator_ids] = self.index.arm_q(self.data)
            for _ in range(int(round(seconds / self.model.opt.timestep))):
                mujoco.mj_step(self.model, self.data)

    def place_objects(self, poses: Sequence[ContinuousPose], settle_s: float = 0.2) -> None:
        """Put every object at ``poses`` (grid frame: body centre, yaw; one per object) resting on the
        table, at rest, then let physics settle for ``settle_s``. Refused with a ValueError naming the
        objects when two bodies, or a body and a wall, would overlap (their collision boxes, by more
        than ``placement.OVERLAP_TOLERANCE_M``). Read where they came to rest with ``ground_truth()``."""
        names = self.problem.names
        if len(poses) != len(names):
            raise ValueError(f"{len(poses)} poses for {len(names)} objects")
        c, h = self.workspace.cell_size, self.config.object_height
        bodies = [body_rects(s, p, c, self.config.object_clearance_m) for s, p in zip(self.problem.shapes, poses)]
        clash = overlaps(bodies, wall_rects(self.problem.walls, c))
        if clash:
            i, j = clash[0]
            what = "a wall" if j < 0 else names[j]
            raise ValueError(f"{names[i]} would overlap {what} at the poses given ({len(clash)} overlap(s) in all)")
        with self.lock:
            for i, p in enumerate(poses):
                t_grid_obj = np.eye(4)
                yaw = math.radians(p.yaw_deg)
                t_grid_obj[:2, :2] = [[math.cos(yaw), -math.sin(yaw)], [math.sin(yaw), math.cos(yaw)]]
                t_grid_obj[:3, 3] = (p.x_m, p.y_m, h / 2)  # the body origin sits half the height up (scene)
                t = self.workspace.T_base_grid @ t_grid_obj
                quat = np.empty(4)
                mujoco.mju_mat2Quat(quat, t[:3, :3].ravel())
                a, d = self.index.object_qpos_adr[i], self.index.object_dof_adr[i]
                self.data.qpos[a:a + 3] = t[:3, 3]
                self.data.qpos[a + 3:a + 7] = quat
                self.data.qvel[d:d + 6] = 0.0
            mujoco.mj_forward(self.model, self.data)  # also wakes the moved bodies (island sleeping)
        if settle_s > 0:
            self.settle(settle_s)

    def ground_truth(self) -> GroundTruth:
        """Every object's nearest grid pose and how far it is from it, read from the simulation."""
        with self.lock:
            mujoco.mj_kinematics(self.model, self.data)
            out = []
            side = self.workspace.side_m
            for i, shape in enumerate(self.problem.shapes):
                t = self.index.object_pose(self.data, i)
                pose, pos_err, yaw_err = nearest_grid_pose(self.workspace, shape, t)
                tilt = math.acos(max(-1.0, min(1.0, float(t[2, 2]))))
                g = self.workspace.base_to_grid(t[:3, 3])
                why = off_table_reason(tilt, g, side, self.config.object_height)
                t_grid = np.linalg.inv(self.workspace.T_base_grid) @ t
                yaw = math.degrees(math.atan2(t_grid[1, 0], t_grid[0, 0])) % 360.0
                out.append(ObjectTruth(pose, pos_err, yaw_err, tilt, not why,
                                       ContinuousPose(float(t_grid[0, 3]), float(t_grid[1, 3]), yaw), why))
            return GroundTruth(tuple(out))
