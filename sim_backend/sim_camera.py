"""The simulated wrist depth camera behind the :class:`~npmo.drivers.DepthCamera` interface.

Renders metric planar depth headless from the scene's ``wrist_camera`` (``MUJOCO_GL=egl`` is set
by the package when unset and no display is present), then applies the SR300-like noise model (seeded,
switchable off). Frames carry the camera's optical-frame pose at capture (x right, y down,
z forward), which a real camera does not know; the runtime computes it from the arm's pose and
the calibrated mount instead.
"""

from __future__ import annotations

import mujoco
import numpy as np

from npmo.drivers.errors import NotConnectedError
from npmo.drivers.interfaces import DepthCamera
from npmo.drivers.types import CameraIntrinsics, DepthFrame

from .depth_noise import DepthNoise
from .workcell import SimWorkcell


class SimDepthCamera(DepthCamera):
    def __init__(self, workcell: SimWorkcell, noise: DepthNoise = DepthNoise(), seed: int = 0):
        self.cell = workcell
        self.noise = noise
        self.rng = np.random.default_rng(seed)
        self._renderer: mujoco.Renderer | None = None

    def connect(self) -> None:
        if self._renderer is None:
            k = self.intrinsics
            self._renderer = mujoco.Renderer(self.cell.model, k.height, k.width)
            self._renderer.enable_depth_rendering()

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    @property
    def is_connected(self) -> bool:
        return self._renderer is not None

    @property
    def intrinsics(self) -> CameraIntrinsics:
        return self.cell.index.intrinsics

    def read(self) -> DepthFrame:
        if self._renderer is None:
            raise NotConnectedError("the simulated camera is not connected; call connect() first")
        with self.cell.lock:
            mujoco.mj_forward(self.cell.model, self.cell.data)
            self._renderer.update_scene(self.cell.data, camera=self.cell.index.camera_id)
            depth = self._renderer.render()
            pose = self.cell.index.T_base_camera(self.cell.data)
            stamp = self.cell.time
        return DepthFrame(self.noise.apply(depth, self.rng), self.intrinsics, stamp, pose)
