"""The press-slip tool on the UR3's flange (``tool0``): one description for IK and simulation.

The tool is a rigid rod along tool0's z axis ending in a round, high-friction pad. Pressing the
pad a millimetre or two into an object's top makes the object follow the pad as it slides (the
paper's press-slip end effector). The IK tool frame ``T_tool0_pad`` sits on the pad's face,
z along the rod (pointing down when the tool is vertical).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


# The wrist camera's mount by drawing: its optical frame 6 cm beside the pad axis along tool0 x, at
# the flange, looking along tool0 z (the simulated mount, and the nominal value a workcell's
# hand-eye calibration is checked against). The one place this number lives.
CAMERA_OFFSET_XYZ_M: tuple[float, float, float] = (0.06, 0.0, 0.0)


def nominal_camera_mount() -> np.ndarray:
    """``T_tool0_camera`` by drawing (see :data:`CAMERA_OFFSET_XYZ_M`)."""
    t = np.eye(4)
    t[:3, 3] = CAMERA_OFFSET_XYZ_M
    return t


@dataclass(frozen=True)
class ToolSpec:
    rod_length: float = 0.12  # m, flange to pad face
    rod_radius: float = 0.008
    pad_radius: float = 0.002  # a rounded 4 mm tip: it presses inside one 4.5 mm cell, never a touching neighbour
    pad_thickness: float = 0.045  # the tip's length: pressing a 1.5 cm top, the 16 mm rod clears 5 cm walls
    # The pad's friction: sliding, torsional, rolling. Sliding 1.0: rubber on ABS. Torsional >= ~0.02
    # lets it turn objects in MuJoCo; that is high for a 4 mm tip (a flat 4 mm rubber tip's patch
    # gives about 2/3 x 1.0 x 2 mm = 1.3 mm): a known gap of the model, see the README's "Simulation".
    pad_friction: tuple[float, float, float] = (1.0, 0.02, 0.0001)

    def T_tool0_pad(self) -> np.ndarray:
        t = np.eye(4)
        t[2, 3] = self.rod_length
        return t


def tool_down_rotation(yaw: float = 0.0) -> np.ndarray:
    """Rotation of a tool frame whose z points down (base -z), turned ``yaw`` about base z."""
    c, s = np.cos(yaw), np.sin(yaw)
    # x = (c, s, 0), y = (s, -c, 0), z = (0, 0, -1): a proper rotation with z down.
    return np.array([[c, s, 0.0], [s, -c, 0.0], [0.0, 0.0, -1.0]])
