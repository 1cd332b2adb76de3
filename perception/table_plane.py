"""The table plane, fitted robustly to a subsample of the frame's points, used as the height reference.

Points near the calibrated table (``|z| < window`` in the grid frame) go to open3d's RANSAC plane
fit; its inliers are refitted by least squares (SVD). The plane is ``n . p + d = 0`` in the grid
frame with ``n`` pointing up, so ``n . p + d`` is a point's height above the table. Where too few
points are left (the table covered, the camera blind) the calibrated plane ``z = 0`` is returned,
marked as not fitted, so callers can say so.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class TablePlane:
    normal: np.ndarray  # (3,) unit, grid frame, z > 0
    offset: float  # d in n . p + d = 0 (metres)
    inliers: int
    points: int
    fitted: bool  # False: the calibrated z = 0 plane, because the fit had too little to go on
    rms_m: float

    @property
    def tilt_rad(self) -> float:
        """Angle between the fitted normal and the grid's z axis."""
        return math.acos(max(-1.0, min(1.0, float(self.normal[2]))))

    @property
    def height_at_origin_m(self) -> float:
        """The plane's z at the grid origin (calibration says 0)."""
        return -self.offset / float(self.normal[2])

    @classmethod
    def calibrated(cls, points: int = 0) -> "TablePlane":
        return cls(np.array([0.0, 0.0, 1.0]), 0.0, 0, points, False, float("nan"))


@dataclass(frozen=True)
class PlaneFitConfig:
    window_m: float = 0.012  # only points this near the calibrated table are fitted (PerceptionConfig: half an object)
    distance_threshold_m: float = 0.0025  # RANSAC inlier distance (noise is ~0.7 mm at 0.42 m)
    iterations: int = 60
    min_points: int = 200
    seed: int = 0


def fit_table_plane(points_grid: np.ndarray, cfg: PlaneFitConfig = PlaneFitConfig()) -> TablePlane:
    """Fit the table to ``points_grid`` ((N, 3), grid frame, metres)."""
    p = np.asarray(points_grid, dtype=np.float64)
    near = p[np.abs(p[:, 2]) < cfg.window_m]
    if len(near) < cfg.min_points:
        return TablePlane.calibrated(len(near))
    import open3d as o3d

    o3d.utility.random.seed(cfg.seed)
    cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(near))
    _model, idx = cloud.segment_plane(cfg.distance_threshold_m, 3, cfg.iterations)
    inl = near[np.asarray(idx, dtype=np.int64)]
    if len(inl) < cfg.min_points // 2:
        return TablePlane.calibrated(len(near))
    centre = inl.mean(axis=0)
    _u, _s, vt = np.linalg.svd(inl - centre, full_matrices=False)
    n = vt[2]
    if n[2] < 0:
        n = -n
    d = -float(n @ centre)
    rms = float(np.sqrt(np.mean((inl @ n + d) ** 2)))
    return TablePlane(n, d, len(inl), len(near), True, rms)
