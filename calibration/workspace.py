"""Where the planner's grid lies on the table, and the map between grid poses and metric poses.

Frames (REP 103): the robot base frame ``base`` has x forward, y left, z up, with z = 0 on the
table top the UR3 stands on. The grid frame ``grid`` lies on the table: its origin is the outer
corner of cell (0, 0), its x axis runs along rows (the grid's first index), its y axis along
columns, z up. Cell (i, j) covers [i, i + 1) x [j, j + 1) cells of the grid frame.

An object at grid pose (x, y, r) has its metric centre where its footprint at r = 0 has its
centroid: ``x + 0.5 - frac(ca)`` cells along x (ca: the middle of the shape's local bounding box,
see grid-world.md), likewise along y, and yaw ``2 pi r / 24`` about z. Rotated footprints are
the grid world's discretisation of that rigid body (within half a cell).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from npmo.policies.footprint import ROTATION_BINS

# The UR3's vertical-tool reach is a ring of about 0.22-0.55 m around its base axis; a 64-cell
# grid of 4.5 mm cells (0.288 m) centred 0.37 m in front of the base lies inside it.
DEFAULT_GRID_SIZE = 64
DEFAULT_CELL_SIZE_M = 0.0045
DEFAULT_CENTRE_X_M = 0.37


def _default_origin() -> np.ndarray:
    half = DEFAULT_GRID_SIZE * DEFAULT_CELL_SIZE_M / 2
    t = np.eye(4)
    t[:3, 3] = (DEFAULT_CENTRE_X_M - half, -half, 0.0)
    return t


@dataclass(frozen=True)
class Workspace:
    """The grid's placement: ``T_base_grid`` (4 x 4), cell size in metres, grid size in cells."""

    T_base_grid: np.ndarray = field(default_factory=_default_origin)
    cell_size: float = DEFAULT_CELL_SIZE_M
    grid_size: int = DEFAULT_GRID_SIZE

    def __post_init__(self) -> None:
        t = np.asarray(self.T_base_grid, dtype=float)
        if t.shape != (4, 4) or not np.allclose(t[3], (0, 0, 0, 1)):
            raise ValueError("T_base_grid must be a 4 x 4 homogeneous transform")
        if not np.allclose(t[:3, :3] @ t[:3, :3].T, np.eye(3), atol=1e-6) or np.linalg.det(t[:3, :3]) < 0:
            raise ValueError("T_base_grid's rotation must be a proper rotation")
        if not self.cell_size > 0 or self.grid_size < 2:
            raise ValueError("cell size must be positive and the grid at least 2 cells")
        object.__setattr__(self, "T_base_grid", t)

    @property
    def side_m(self) -> float:
        return self.grid_size * self.cell_size

    def grid_to_base(self, points_grid_m: np.ndarray) -> np.ndarray:
        """(..., 3) points in the grid frame (metres) to the base frame."""
        p = np.asarray(points_grid_m, dtype=float)
        return p @ self.T_base_grid[:3, :3].T + self.T_base_grid[:3, 3]

    def base_to_grid(self, points_base: np.ndarray) -> np.ndarray:
        """(..., 3) points in the base frame to the grid frame (metres)."""
        p = np.asarray(points_base, dtype=float) - self.T_base_grid[:3, 3]
        return p @ self.T_base_grid[:3, :3]

    def cell_centre_base(self, i: float, j: float, z: float = 0.0) -> np.ndarray:
        """Base-frame point at the centre of cell (i, j), ``z`` metres above the table."""
        return self.grid_to_base(np.array([(i + 0.5) * self.cell_size, (j + 0.5) * self.cell_size, z]))

    def yaw_of_grid(self) -> float:
        """The grid x axis' angle about base z."""
        return math.atan2(self.T_base_grid[1, 0], self.T_base_grid[0, 0])


def shape_centre_offset(shape) -> tuple[float, float]:
    """(0.5 - frac(ca), 0.5 - frac(cb)): from a pose's cell index to the body centre, in cells."""
    a = [c[0] for c in shape]
    b = [c[1] for c in shape]
    ca = (min(a) + max(a)) / 2.0
    cb = (min(b) + max(b)) / 2.0
    return 0.5 - (ca - math.floor(ca)), 0.5 - (cb - math.floor(cb))


def object_pose_in_base(workspace: Workspace, shape, pose, height: float = 0.0) -> np.ndarray:
    """``T_base_obj`` of the rigid body for a grid pose; its origin at the body centre, ``height``
    above the table (pass half the object's height for its geometric centre)."""
    x, y, r = pose
    du, dv = shape_centre_offset(shape)
    c = workspace.cell_size
    yaw = 2.0 * math.pi * r / ROTATION_BINS
    t_grid_obj = np.eye(4)
    t_grid_obj[:3, :3] = np.array([[math.cos(yaw), -math.sin(yaw), 0.0], [math.sin(yaw), math.cos(yaw), 0.0], [0.0, 0.0, 1.0]])
    t_grid_obj[:3, 3] = ((x + du) * c, (y + dv) * c, height)
    return workspace.T_base_grid @ t_grid_obj


def nearest_grid_pose(workspace: Workspace, shape, T_base_obj: np.ndarray) -> tuple[tuple[int, int, int], float, float]:
    """The grid pose nearest a body pose: ((x, y, r), position error in m, yaw error in rad)."""
    t_grid_obj = np.linalg.inv(workspace.T_base_grid) @ np.asarray(T_base_obj, dtype=float)
    du, dv = shape_centre_offset(shape)
    c = workspace.cell_size
    fx = t_grid_obj[0, 3] / c - du
    fy = t_grid_obj[1, 3] / c - dv
    x, y = int(round(fx)), int(round(fy))
    yaw = math.atan2(t_grid_obj[1, 0], t_grid_obj[0, 0])
    bins = yaw / (2.0 * math.pi / ROTATION_BINS)
    r = int(round(bins)) % ROTATION_BINS
    yaw_error = (bins - round(bins)) * (2.0 * math.pi / ROTATION_BINS)
    pos_error = math.hypot(fx - x, fy - y) * c
    return (x, y, r), pos_error, abs(yaw_error)
