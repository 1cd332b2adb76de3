"""What the cycle works with: the scenario, the workspace, the backends behind the drivers'
interfaces, perception, the planner and the recorder. Built for either backend by the session
that runs the cycle."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

from npmo.calibration.workspace import Workspace
from npmo.drivers.interfaces import Arm, DepthCamera
from npmo.perception.pipeline import Perceiver
from npmo.policies.planners.base import Planner
from npmo.policies.problem import Problem

from .path_check import PathChecker
from .session_log import Recorder


@dataclass
class CycleParts:
    """Everything the cycle works with; backends are behind the drivers' interfaces."""

    problem: Problem  # the scenario: shapes, walls and targets (its initial poses are never used: they are seen)
    workspace: Workspace
    arm: Arm
    camera: DepthCamera
    camera_pose: Callable[[np.ndarray], np.ndarray]  # joints -> T_base_cam
    perceiver: Perceiver
    planner: Planner
    object_height: float
    checker: PathChecker
    camera_in_pad_xy: tuple[float, float]  # the camera beside the pad axis, tool frame (the mount's calibration)
    recorder: Recorder | None = None  # None: nothing recorded
