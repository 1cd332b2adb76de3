"""The table's plane from a depth frame, and the grid located on the table from the board's pose.

The board is placed on the table at a known place of the grid (``BoardPlacement``: where its
origin corner lies in the grid frame and how it is turned); its measured pose in the base frame
then gives the grid's origin and axes. The table's plane, fitted to depth points around the board
(RANSAC, then least squares on the inliers), gives the grid's plane: its z axis is the table's
normal, its x axis the board-derived one projected onto the table, its origin the board-derived
one projected onto the table.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .board import BoardSpec
from .detection import CameraModel
from .errors import CalibrationError
from .transforms import invert, make_pose
from .workspace import Workspace


@dataclass(frozen=True)
class TablePlane:
    normal: np.ndarray  # (3,) unit, base frame, pointing up
    offset: float  # n . p = offset on the plane
    inliers: int
    rms_m: float

    def height_at(self, x: float, y: float) -> float:
        n = self.normal
        return float((self.offset - n[0] * x - n[1] * y) / n[2])

    def distance(self, p) -> np.ndarray:
        return np.asarray(p, dtype=float) @ self.normal - self.offset


def _plane_of(p: np.ndarray) -> tuple[np.ndarray, float]:
    c = p.mean(axis=0)
    _, _, vt = np.linalg.svd(p - c, full_matrices=False)
    n = vt[2]
    if n[2] < 0:
        n = -n
    return n, float(n @ c)


def fit_table_plane(depth: np.ndarray, camera: CameraModel, T_base_camera: np.ndarray, exclude_polygon_px=None,
                    stride: int = 4, threshold_m: float = 0.002, iterations: int = 300, seed: int = 0,
                    min_points: int = 500) -> TablePlane:
    """The dominant plane of a depth frame (metres, 0 invalid), in the base frame; pixels inside
    ``exclude_polygon_px`` ((k, 2) pixel polygon, e.g. the board) are left out."""
    import cv2

    d = np.asarray(depth, dtype=np.float32)
    h, w = d.shape
    mask = d > 0
    if exclude_polygon_px is not None:
        poly = np.zeros((h, w), dtype=np.uint8)
        cv2.fillPoly(poly, [np.round(np.asarray(exclude_polygon_px)).astype(np.int32).reshape(-1, 1, 2)], 1)
        mask &= poly == 0
    vs, us = np.mgrid[0:h:stride, 0:w:stride]
    keep = mask[vs, us]
    u, v, z = us[keep].astype(float), vs[keep].astype(float), d[vs, us][keep].astype(float)
    if z.size < min_points:
        raise CalibrationError(f"only {z.size} valid depth points around the board; the table plane needs {min_points}")
    x = (u - camera.cx) / camera.fx * z
    y = (v - camera.cy) / camera.fy * z
    pts = np.column_stack([x, y, z]) @ T_base_camera[:3, :3].T + T_base_camera[:3, 3]
    rng = np.random.default_rng(seed)
    best, best_count = None, -1
    for _ in range(iterations):
        s = pts[rng.choice(len(pts), 3, replace=False)]
        n = np.cross(s[1] - s[0], s[2] - s[0])
        norm = np.linalg.norm(n)
        if norm < 1e-9:
            continue
        n /= norm
        count = int(np.sum(np.abs((pts - s[0]) @ n) < threshold_m))
        if count > best_count:
            best, best_count = (n, float(n @ s[0])), count
    if best is None:
        raise CalibrationError("no plane found in the depth frame")
    n, off = best
    for _ in range(2):
        inl = np.abs(pts @ n - off) < threshold_m
        n, off = _plane_of(pts[inl])
    inl = np.abs(pts @ n - off) < threshold_m
    if inl.sum() < min_points:
        raise CalibrationError(f"the table plane has only {int(inl.sum())} depth points within {threshold_m * 1000:g} mm")
    rms = float(np.sqrt(np.mean((pts[inl] @ n - off) ** 2)))
    return TablePlane(n, off, int(inl.sum()), rms)


@dataclass(frozen=True)
class BoardPlacement:
    """Where the board lies in the grid frame: its origin corner at (x, y), its x axis turned
    ``yaw`` from the grid's x axis, its face ``thickness`` above the table (face up)."""

    x_m: float
    y_m: float
    yaw_rad: float = 0.0

    def T_grid_board(self, board: BoardSpec) -> np.ndarray:
        c, s = math.cos(self.yaw_rad), math.sin(self.yaw_rad)
        rz = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
        return make_pose(rz @ np.diag([1.0, -1.0, -1.0]), (self.x_m, self.y_m, board.thickness_m))


@dataclass(frozen=True)
class WorkspaceFit:
    workspace: Workspace
    T_base_grid_board: np.ndarray  # the grid from the board alone
    board_above_table_mm: float  # the board-derived grid origin's height over the depth plane
    board_table_angle_deg: float  # between the board's normal and the table's
    table: TablePlane | None


def locate_workspace(T_base_board: np.ndarray, placement: BoardPlacement, board: BoardSpec, cell_size: float,
                     grid_size: int, table: TablePlane | None = None) -> WorkspaceFit:
    """The grid's placement from the board's measured pose (and the table's plane, when given)."""
    t_bg = np.asarray(T_base_board, dtype=float) @ invert(placement.T_grid_board(board))
    if table is None:
        return WorkspaceFit(Workspace(t_bg, cell_size, grid_size), t_bg, math.nan, math.nan, None)
    n = table.normal
    o = t_bg[:3, 3]
    height = float(o @ n - table.offset)
    x = t_bg[:3, 0] - (t_bg[:3, 0] @ n) * n
    x /= np.linalg.norm(x)
    y = np.cross(n, x)
    t = make_pose(np.column_stack([x, y, n]), o - height * n)
    angle = math.degrees(math.acos(max(-1.0, min(1.0, float(t_bg[:3, 2] @ n)))))
    return WorkspaceFit(Workspace(t, cell_size, grid_size), t_bg, height * 1000.0, angle, table)
