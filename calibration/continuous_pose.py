"""Continuous object poses in the grid frame, and their relation to the planner's grid poses.

An object's continuous pose is where its body centre lies on the table (x, y in metres in the grid
frame: origin at the grid's corner, cell (i, j) spanning [i c, (i + 1) c) x [j c, (j + 1) c)) and how
it is turned (yaw in degrees about the table normal). A grid pose (x, y, r) is the continuous pose
``((x + du) c, (y + dv) c, 15 r)`` (``du, dv``: ``shape_centre_offset``), exactly where the simulator
places a body for that pose; a continuous pose rounds to the grid pose whose centre and turn are
nearest. Yaw differences are taken modulo the shape's rotational symmetry (a rectangle turned by 180
degrees is the same body).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .workspace import shape_centre_offset
from npmo.policies.footprint import ROTATION_BINS

Pose = tuple[int, int, int]
BIN_DEG = 360.0 / ROTATION_BINS


@dataclass(frozen=True)
class ContinuousPose:
    x_m: float  # body centre, grid frame
    y_m: float
    yaw_deg: float  # about the table normal, in [0, 360)
    sigma_xy_m: float = 0.0  # one-sigma position uncertainty of an estimate (0: exact, e.g. a target)
    sigma_yaw_deg: float = 0.0

    def to_json(self) -> dict[str, float]:
        return {"x_m": round(self.x_m, 6), "y_m": round(self.y_m, 6), "yaw_deg": round(self.yaw_deg, 3),
                "sigma_xy_m": round(self.sigma_xy_m, 6), "sigma_yaw_deg": round(self.sigma_yaw_deg, 3)}


def of_grid_pose(shape, pose: Pose, cell_size: float) -> ContinuousPose:
    """The continuous pose a grid pose stands for."""
    du, dv = shape_centre_offset(shape)
    x, y, r = pose
    return ContinuousPose((x + du) * cell_size, (y + dv) * cell_size, (r % ROTATION_BINS) * BIN_DEG)


def rounded(shape, pose: ContinuousPose, cell_size: float) -> Pose:
    """The grid pose nearest a continuous pose."""
    du, dv = shape_centre_offset(shape)
    return (int(round(pose.x_m / cell_size - du)), int(round(pose.y_m / cell_size - dv)),
            int(round(pose.yaw_deg / BIN_DEG)) % ROTATION_BINS)


def body_radius_m(shape, cell_size: float) -> float:
    """The radius of the circle about the body centre that holds its bounding box."""
    a = [c[0] for c in shape]
    b = [c[1] for c in shape]
    return math.hypot((max(a) - min(a) + 1) * cell_size / 2, (max(b) - min(b) + 1) * cell_size / 2)


def symmetry_deg(shape) -> float:
    """The smallest turn (90, 180 or 360 degrees) that maps the shape's cells onto themselves about
    their bounding box's centre."""
    cells = {(int(a), int(b)) for a, b in shape}
    a0, a1 = min(a for a, _ in cells), max(a for a, _ in cells)
    b0, b1 = min(b for _, b in cells), max(b for _, b in cells)
    half_turn = {(a0 + a1 - a, b0 + b1 - b) for a, b in cells}
    if half_turn != cells:
        return 360.0
    if a1 - a0 == b1 - b0:  # a quarter turn about the centre: (a, b) -> (ca - (b - cb), cb + (a - ca))
        quarter = {(a0 + (b - b0), b0 + (a1 - a)) for a, b in cells}
        if quarter == cells:
            return 90.0
    return 180.0


def signed_turn_deg(from_deg: float, to_deg: float) -> float:
    """The turn from one yaw to another, in (-180, 180] degrees."""
    return (to_deg - from_deg + 180.0) % 360.0 - 180.0


def rotate_xy(uv, yaw_rad: float) -> np.ndarray:
    """(2,) the body-frame point ``uv`` turned by ``yaw_rad`` (into the frame the body's yaw is in)."""
    c, s = math.cos(yaw_rad), math.sin(yaw_rad)
    return np.array([c * uv[0] - s * uv[1], s * uv[0] + c * uv[1]])


def yaw_difference_deg(a_deg: float, b_deg: float, symmetry: float = 360.0) -> float:
    """|a - b| in degrees modulo ``symmetry``, in [0, symmetry / 2]."""
    d = (a_deg - b_deg) % symmetry
    return min(d, symmetry - d)


def pose_error(shape, estimate: ContinuousPose, reference: ContinuousPose) -> tuple[float, float]:
    """(position error in metres, yaw error in degrees modulo the shape's symmetry)."""
    return (math.hypot(estimate.x_m - reference.x_m, estimate.y_m - reference.y_m),
            yaw_difference_deg(estimate.yaw_deg, reference.yaw_deg, symmetry_deg(shape)))
