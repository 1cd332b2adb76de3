"""npmo.sim_backend: the MuJoCo workcell behind the drivers' interfaces.

Headless rendering needs a GL backend chosen before MuJoCo is imported: with no display and no
``MUJOCO_GL`` set, EGL (Mesa) is selected here.
"""

import os

if not os.environ.get("MUJOCO_GL") and not os.environ.get("DISPLAY"):
    os.environ["MUJOCO_GL"] = "egl"
