"""Small rigid-transform helpers for calibration (4 x 4 homogeneous poses, rotation vectors, RPY).

Conventions as elsewhere: ``T_a_b`` is frame b's pose in frame a; RPY angles are fixed-axis
roll (x), pitch (y), yaw (z): ``R = Rz(yaw) Ry(pitch) Rx(roll)``.
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt
from scipy.spatial.transform import Rotation


def make_pose(rotation: npt.ArrayLike, translation: npt.ArrayLike) -> np.ndarray:
    t = np.eye(4)
    t[:3, :3] = np.asarray(rotation, dtype=float)
    t[:3, 3] = np.asarray(translation, dtype=float).reshape(3)
    return t


def invert(t: np.ndarray) -> np.ndarray:
    """The inverse of a rigid transform (no general matrix inverse)."""
    t = np.asarray(t, dtype=float)
    out = np.eye(4)
    out[:3, :3] = t[:3, :3].T
    out[:3, 3] = -t[:3, :3].T @ t[:3, 3]
    return out


def pose_from_xyz_rpy(xyz, rpy_rad) -> np.ndarray:
    return make_pose(Rotation.from_euler("xyz", np.asarray(rpy_rad, dtype=float)).as_matrix(), xyz)


def pose_from_vec(v) -> np.ndarray:
    """(rx, ry, rz, tx, ty, tz): a rotation vector then a translation."""
    v = np.asarray(v, dtype=float)
    return make_pose(Rotation.from_rotvec(v[:3]).as_matrix(), v[3:6])


def rotation_angle(r: np.ndarray) -> float:
    """The angle (rad) of a rotation matrix."""
    c = (np.trace(np.asarray(r, dtype=float)[:3, :3]) - 1.0) / 2.0
    return float(np.linalg.norm(Rotation.from_matrix(np.asarray(r, dtype=float)[:3, :3]).as_rotvec())) if c > 0.99 else math.acos(max(-1.0, min(1.0, c)))


def pose_difference(t_a: np.ndarray, t_b: np.ndarray) -> tuple[float, float]:
    """(translation distance in m, rotation angle in rad) between two poses."""
    dp = float(np.linalg.norm(np.asarray(t_a)[:3, 3] - np.asarray(t_b)[:3, 3]))
    return dp, rotation_angle(np.asarray(t_a)[:3, :3].T @ np.asarray(t_b)[:3, :3])


def mean_pose(poses) -> np.ndarray:
    """Chordal mean of the rotations (projected back onto SO(3)) and mean of the translations."""
    poses = np.asarray(list(poses), dtype=float)
    r = Rotation.from_matrix(poses[:, :3, :3]).mean().as_matrix()
    return make_pose(r, poses[:, :3, 3].mean(axis=0))


def is_rigid(t, atol: float = 1e-6) -> bool:
    t = np.asarray(t, dtype=float)
    if t.shape != (4, 4) or not np.all(np.isfinite(t)) or not np.allclose(t[3], (0, 0, 0, 1), atol=atol):
        return False
    r = t[:3, :3]
    return bool(np.allclose(r @ r.T, np.eye(3), atol=atol) and np.linalg.det(r) > 0)


def look_at(eye, target, x_hint) -> np.ndarray:
    """Rotation of an optical frame (x right, y down, z forward) at ``eye`` looking at ``target``,
    its x axis the direction ``x_hint`` projected onto the image plane."""
    z = np.asarray(target, dtype=float) - np.asarray(eye, dtype=float)
    z /= np.linalg.norm(z)
    x = np.asarray(x_hint, dtype=float) - np.dot(x_hint, z) * z
    n = np.linalg.norm(x)
    if n < 1e-9:
        raise ValueError("the hint is parallel to the viewing direction")
    x /= n
    y = np.cross(z, x)
    return np.column_stack([x, y, z])
