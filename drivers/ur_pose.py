"""UR pose vectors ``[x, y, z, rx, ry, rz]`` (metres, axis-angle) <-> 4 x 4 transforms.

Axis-angle appears only inside the ur-rtde backend (architecture.md); everything else uses 4 x 4.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from scipy.spatial.transform import Rotation


def pose_vector(T: np.ndarray) -> list[float]:
    t = np.asarray(T, dtype=float)
    return [float(v) for v in t[:3, 3]] + [float(v) for v in Rotation.from_matrix(t[:3, :3]).as_rotvec()]


def pose_matrix(vector: Sequence[float]) -> np.ndarray:
    v = np.asarray(vector, dtype=float)
    if v.shape != (6,):
        raise ValueError(f"a UR pose has 6 numbers, got {v.shape}")
    t = np.eye(4)
    t[:3, :3] = Rotation.from_rotvec(v[3:]).as_matrix()
    t[:3, 3] = v[:3]
    return t
