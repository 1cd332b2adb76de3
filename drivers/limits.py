"""Safety limits in one place (SI units), and the checks every path passes before the arm moves."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .errors import PathRejected
from .types import Waypoint


@dataclass(frozen=True)
class SafetyLimits:
    # The box the TCP must stay in, base frame (m): above the table, inside the reach ring's box.
    workspace_min: tuple[float, float, float] = (0.15, -0.30, -0.005)
    workspace_max: tuple[float, float, float] = (0.58, 0.30, 0.40)
    max_tcp_speed: float = 0.25  # m/s; UR's own cap is far above safe use beside objects
    max_tcp_acceleration: float = 1.5  # m/s^2
    max_blend: float = 0.02  # m
    max_contact_force: float = 60.0  # N at the pad; more is a collision, not a push
    max_joint_torque_fraction: float = 0.9  # of the UR3's rated joint torques
    max_step_m: float = 0.5  # a single waypoint-to-waypoint jump longer than this is refused

    def __post_init__(self) -> None:
        lo, hi = np.array(self.workspace_min), np.array(self.workspace_max)
        if lo.shape != (3,) or hi.shape != (3,) or np.any(lo >= hi):
            raise ValueError("workspace_min must be below workspace_max on every axis")
        for name in ("max_tcp_speed", "max_tcp_acceleration", "max_contact_force", "max_step_m"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be positive")

    def inside_box(self, p: np.ndarray) -> bool:
        return bool(np.all(p >= np.array(self.workspace_min)) and np.all(p <= np.array(self.workspace_max)))


def check_waypoints(waypoints: list[Waypoint], limits: SafetyLimits, start_position: np.ndarray | None = None) -> None:
    """Raise :class:`PathRejected` naming the first waypoint that breaks a limit; else return."""
    if not waypoints:
        raise PathRejected("empty path")
    previous = None if start_position is None else np.asarray(start_position, dtype=float)
    for k, wp in enumerate(waypoints):
        t = np.asarray(wp.T_base_tcp, dtype=float)
        if t.shape != (4, 4) or not np.all(np.isfinite(t)):
            raise PathRejected(f"waypoint {k}: pose is not a finite 4 x 4 transform")
        r = t[:3, :3]
        if not np.allclose(r @ r.T, np.eye(3), atol=1e-6) or np.linalg.det(r) < 0:
            raise PathRejected(f"waypoint {k}: rotation is not a proper rotation")
        p = t[:3, 3]
        if not limits.inside_box(p):
            raise PathRejected(f"waypoint {k}: position {np.round(p, 4).tolist()} m leaves the workspace box "
                               f"{list(limits.workspace_min)}..{list(limits.workspace_max)}")
        if not 0 < wp.speed <= limits.max_tcp_speed:
            raise PathRejected(f"waypoint {k}: speed {wp.speed} m/s outside (0, {limits.max_tcp_speed}]")
        if not 0 < wp.acceleration <= limits.max_tcp_acceleration:
            raise PathRejected(f"waypoint {k}: acceleration {wp.acceleration} m/s^2 outside (0, {limits.max_tcp_acceleration}]")
        if not 0 <= wp.blend <= limits.max_blend:
            raise PathRejected(f"waypoint {k}: blend {wp.blend} m outside [0, {limits.max_blend}]")
        if wp.press_force is not None and not 0 < wp.press_force < limits.max_contact_force:
            raise PathRejected(f"waypoint {k}: press force {wp.press_force} N outside (0, {limits.max_contact_force}) "
                               "(the contact limit)")
        if previous is not None and np.linalg.norm(p - previous) > limits.max_step_m:
            raise PathRejected(f"waypoint {k}: a jump of {np.linalg.norm(p - previous):.3f} m exceeds {limits.max_step_m} m")
        previous = p
