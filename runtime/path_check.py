"""The runtime's own check of a path before any arm is asked to move it.

Backends check too (the simulated arm and the UR controller both refuse), but the runtime never
relies on that: every waypoint must pass the safety limits (workspace box, speed, acceleration,
blend, jump length; :func:`npmo.drivers.limits.check_waypoints`), and inverse kinematics with the
tool must reach every point along the path, sampled every ``step_m``, from the arm's current
joints. A failure raises :class:`~npmo.drivers.errors.PathRejected` naming the waypoint.
"""

from __future__ import annotations

import math

import numpy as np

from npmo.calibration.robot_model import ToolDownIK, pad_target
from npmo.calibration.tool import ToolSpec
from npmo.drivers.errors import PathRejected
from npmo.drivers.limits import SafetyLimits, check_waypoints
from npmo.drivers.types import Waypoint


def _yaw_of(t: np.ndarray) -> float:
    # pad_target's rotation has x = (cos yaw, sin yaw, 0)
    return math.atan2(t[1, 0], t[0, 0])


def densify(start: np.ndarray, waypoints: list[Waypoint], step_m: float) -> list[tuple[int, np.ndarray]]:
    """(waypoint index, tool-down pad pose) every ``step_m`` along the straight segments from ``start``."""
    out: list[tuple[int, np.ndarray]] = []
    p0, yaw0 = np.asarray(start, dtype=float)[:3, 3], _yaw_of(start)
    for k, wp in enumerate(waypoints):
        p1, yaw1 = wp.T_base_tcp[:3, 3], _yaw_of(wp.T_base_tcp)
        turn = (yaw1 - yaw0 + math.pi) % (2 * math.pi) - math.pi
        n = max(1, int(math.ceil(max(float(np.linalg.norm(p1 - p0)) / step_m, abs(turn) / 0.2))))
        for s in np.linspace(1.0 / n, 1.0, n):
            out.append((k, pad_target(p0 + s * (p1 - p0), yaw0 + s * turn)))
        p0, yaw0 = p1, yaw1
    return out


class PathChecker:
    def __init__(self, limits: SafetyLimits, tool: ToolSpec | None = None, step_m: float = 0.01):
        self.limits = limits
        self.step_m = step_m
        self._ik = ToolDownIK(tool)

    def check(self, waypoints: list[Waypoint], T_base_tcp_start: np.ndarray, q_start: np.ndarray) -> None:
        """Raise PathRejected at the first waypoint that breaks a limit or cannot be reached."""
        check_waypoints(waypoints, self.limits, start_position=np.asarray(T_base_tcp_start)[:3, 3])
        for k, wp in enumerate(waypoints):
            r = wp.T_base_tcp[:3, :3]
            if abs(r[2, 2] + 1.0) > 1e-6:
                raise PathRejected(f"waypoint {k}: the tool must point straight down")
        samples = densify(T_base_tcp_start, waypoints, self.step_m)
        failure = self._ik.first_unreachable([pose for _, pose in samples], q_start)
        if failure is not None:
            i, result = failure
            k, pose = samples[i]
            raise PathRejected(f"waypoint {k}: {np.round(pose[:3, 3], 4).tolist()} m is not reachable with the tool "
                               f"(IK error {result.position_error_m * 1000:.1f} mm)")
