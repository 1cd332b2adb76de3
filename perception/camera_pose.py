"""Where the wrist camera was when it took a frame: ``T_base_cam`` from the arm's joints and the mount.

A real depth camera does not know its pose; the arm does. ``T_base_cam = FK(q) @ T_tool0_camera``,
with ``T_tool0_camera`` the optical frame (x right, y down, z along the view) on the flange, from
the hand-eye calibration (in simulation: the scene's mount).
"""

from __future__ import annotations

import numpy as np

from npmo.calibration.robot_model import UR3Kinematics


class CameraPoseFromArm:
    """``T_base_cam`` for joint angles ``q``; builds the (capsule-collision) UR3 model once."""

    def __init__(self, T_tool0_camera: np.ndarray, kinematics: UR3Kinematics | None = None) -> None:
        t = np.asarray(T_tool0_camera, dtype=float)
        if t.shape != (4, 4) or not np.allclose(t[3], (0, 0, 0, 1)):
            raise ValueError("T_tool0_camera must be a 4 x 4 homogeneous transform")
        if not np.allclose(t[:3, :3] @ t[:3, :3].T, np.eye(3), atol=1e-6):
            raise ValueError("T_tool0_camera's rotation must be orthonormal")
        self.T_tool0_camera = t
        self.kinematics = kinematics if kinematics is not None else UR3Kinematics(collision="capsules")

    def __call__(self, q) -> np.ndarray:
        return self.kinematics.fk(np.asarray(q, dtype=float)) @ self.T_tool0_camera
