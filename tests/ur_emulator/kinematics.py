"""Pose helpers (UR pose vectors, axis-angle) and a cheap joint tracker for actual_q.

The joint tracker keeps ``q`` consistent with the flange pose by a few damped-least-squares
steps per control tick on the UR3 model of ``npmo.calibration.robot_model`` (about 20 us per
step). Without pinocchio / the URDF, ``q`` is simply held.
"""

from __future__ import annotations

import math

import numpy as np

from npmo.calibration.robot_model import HOME_SEED  # the elbow-up, wrist-down seed near home; re-exported


# Axis-angle by hand, not scipy's Rotation: these run several times per control tick (500 Hz),
# and measured here Rotation.from_matrix(...).as_rotvec() takes about 115 us against 24 us.
def rotvec_to_matrix(r) -> np.ndarray:
    r = np.asarray(r, dtype=float)
    th = float(np.linalg.norm(r))
    if th < 1e-12:
        return np.eye(3)
    k = r / th
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + math.sin(th) * K + (1 - math.cos(th)) * K @ K


def matrix_to_rotvec(R) -> np.ndarray:
    """Axis-angle (angle in [0, pi]) by way of a unit quaternion: accurate near a half turn too."""
    R = np.asarray(R, dtype=float)
    tr = float(np.trace(R))
    if tr > max(R[0, 0], R[1, 1], R[2, 2]):
        w = math.sqrt(max(0.0, 1.0 + tr)) / 2.0
        v = np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]]) / (4.0 * w)
    else:
        i = int(np.argmax(np.diag(R)))
        j, k = (i + 1) % 3, (i + 2) % 3
        vi = math.sqrt(max(0.0, 1.0 + R[i, i] - R[j, j] - R[k, k])) / 2.0
        v = np.empty(3)
        v[i] = vi
        v[j] = (R[j, i] + R[i, j]) / (4.0 * vi)
        v[k] = (R[k, i] + R[i, k]) / (4.0 * vi)
        w = (R[k, j] - R[j, k]) / (4.0 * vi)
    if w < 0:
        w, v = -w, -v
    n = float(np.linalg.norm(v))
    if n < 1e-15:
        return np.zeros(3)
    return v / n * (2.0 * math.atan2(n, w))


def pose_to_matrix(p) -> np.ndarray:
    p = np.asarray(p, dtype=float).reshape(-1)
    T = np.eye(4)
    T[:3, :3] = rotvec_to_matrix(p[3:6])
    T[:3, 3] = p[:3]
    return T


def matrix_to_pose(T) -> np.ndarray:
    T = np.asarray(T, dtype=float)
    return np.concatenate([T[:3, 3], matrix_to_rotvec(T[:3, :3])])


def as_pose(p) -> np.ndarray:
    """A UR pose vector from a 6-vector or a 4 x 4 matrix."""
    a = np.asarray(p, dtype=float)
    if a.shape == (4, 4):
        return matrix_to_pose(a)
    a = a.reshape(-1)
    if a.shape != (6,):
        raise ValueError("a pose is a 6-vector [x, y, z, rx, ry, rz] or a 4 x 4 matrix")
    return a.copy()


class JointTracker:
    """UR3 joints following a flange pose: damped least squares on the project's own UR3 model
    (``UR3Kinematics``: tool0 in the controller's base frame, as the backend and perception use)."""

    def __init__(self) -> None:
        from npmo.calibration.robot_model import UR3Kinematics

        self._kin = UR3Kinematics(collision="capsules")  # no collision queries here: the cheapest model
        self.fk = self._kin.fk

    def step(self, q, T_target, iterations: int = 1, damping: float = 1e-3) -> tuple[np.ndarray, float]:
        """``iterations`` DLS steps from ``q`` toward ``T_target`` (flange); returns (q, position error)."""
        q = np.asarray(q, dtype=float).copy()
        err = float("inf")
        for _ in range(iterations):
            T = self.fk(q)
            dp = T_target[:3, 3] - T[:3, 3]
            dr = T[:3, :3] @ matrix_to_rotvec(T[:3, :3].T @ T_target[:3, :3])
            e = np.concatenate([dp, dr])
            err = float(np.linalg.norm(dp))
            if err < 1e-7 and np.linalg.norm(dr) < 1e-6:
                break
            J = self._kin.jacobian(q)
            dq = J.T @ np.linalg.solve(J @ J.T + damping * np.eye(6), e)
            q += dq
        return q, err

    def solve(self, T_target, seed=HOME_SEED, iterations: int = 200) -> tuple[np.ndarray, float]:
        return self.step(np.asarray(seed, dtype=float), T_target, iterations=iterations)
