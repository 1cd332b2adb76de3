"""The cycle's parts, assembled once for every backend.

The MuJoCo dry run (:mod:`~npmo.runtime.sim_session`) and the real workcell
(:mod:`~npmo.runtime.workcell_session`) differ only in their backends: the arm, the depth camera,
where the grid lies, the camera's mount on the tool and the tool the path checks use. Everything
else the cycle works with (the perceiver, the planner from the config, the camera's pose from the
arm's joints) is built here from those, so both run one loop. This module imports no simulator:
the real-robot path goes through it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from npmo.calibration.workspace import Workspace
from npmo.drivers.interfaces import Arm, DepthCamera
from npmo.perception.camera_pose import CameraPoseFromArm
from npmo.perception.pipeline import Perceiver
from npmo.policies.grid_world import GridWorld
from npmo.policies.planners import Budget, make_planner
from npmo.policies.planners.base import Planner
from npmo.policies.problem import Problem

from .config import PlannerSettings, RuntimeConfig
from .cycle import CycleParts
from .path_check import PathChecker
from .perception_overrides import perception_config

if TYPE_CHECKING:  # rerun is imported only where a session is recorded
    from .recording import SessionRecorder


def make_config_planner(config: RuntimeConfig) -> Planner:
    """The planner the config names, with its per-decision budget (and greedy-k's k)."""
    options = {"k": config.planner.k} if config.planner.name == "greedy-k" else {}
    return make_planner(config.planner.name, planner_budget(config.planner), **options)


def planner_budget(settings: PlannerSettings) -> Budget:
    """The per-decision budget of ``settings``: with nodes and no seconds, no clock at all (a decision
    then does not depend on how fast or loaded the machine is)."""
    seconds = settings.budget_seconds
    if seconds is None and settings.budget_nodes is not None:
        seconds = math.inf
    return Budget(seconds=seconds, nodes=settings.budget_nodes)


@dataclass(frozen=True)
class Backends:
    """What a backend brings to the cycle: the devices, where the grid lies, the camera's mount
    (``T_tool0_camera``: calibrated at a workcell, the scene's own in MuJoCo), the path checker
    for its tool, and the heights perception expects."""

    arm: Arm
    camera: DepthCamera
    workspace: Workspace
    T_tool0_camera: np.ndarray
    checker: PathChecker
    object_height: float
    wall_height: float


def assemble_cycle(problem: Problem, backends: Backends, config: RuntimeConfig,
                   recorder: SessionRecorder | None = None, seed: int = 0) -> CycleParts:
    """The cycle's parts on ``backends``: the config's planner reset on ``problem`` (seeded with
    the config's seed plus ``seed``), a perceiver for the scene's heights (with the config's
    perception overrides), the camera's pose from the arm's joints through the mount, and the
    camera's place beside the pad."""
    b = backends
    planner = make_config_planner(config)
    planner.reset(GridWorld(problem), seed=config.planner.seed + seed)
    perception = perception_config(config, b.object_height, b.wall_height)
    return CycleParts(
        problem=problem, workspace=b.workspace, arm=b.arm, camera=b.camera,
        camera_pose=CameraPoseFromArm(b.T_tool0_camera), perceiver=Perceiver(problem, b.workspace, perception),
        planner=planner, object_height=b.object_height, checker=b.checker, recorder=recorder,
        camera_in_pad_xy=tuple(b.T_tool0_camera[:2, 3]),
    )
