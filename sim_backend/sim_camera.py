"""The simulated wrist camera: depth behind :class:`~npmo.drivers.DepthCamera`, colour behind
:class:`~npmo.drivers.ColorCamera` (the same optical frame, as a depth-aligned colour stream).

Renders metric planar depth headless from the scene's ``wrist_camera`` (``MUJOCO_GL=egl`` is set
by the package when unset and no display is present), then applies the SR300-like noise model (seeded,
switchable off). Frames carry the camera's optical-frame pose at capture (x right, y down,
z forward), which a real camera does not know; the runtime computes it from the arm's pose and
the calibrated mount instead. The colour camera renders with shadows and reflections off (they
cost most of an RGB render on llvmpipe) and adds :class:`RGBNoise`.
"""

from __future__ import annotations

import mujoco
import numpy as np

from npmo.drivers.errors import NotConnectedError
from npmo.drivers.interfaces import ColorCamera, DepthCamera
from npmo.drivers.types import CameraIntrinsics, ColorFrame, DepthFrame

from .depth_noise import DepthNoise
from .rgb_noise import RGBNoise
from .workcell import SimWorkcell


class _RenderedCamera:
    """What both simulated cameras share: one offscreen renderer of the scene's ``wrist_camera``,
    opened by ``connect()``, and a capture of the image with the camera's pose and the sim time."""

    def __init__(self, workcell: SimWorkcell, seed: int):
        self.cell = workcell
        self.rng = np.random.default_rng(seed)
        self._renderer: mujoco.Renderer | None = None

    def _configure(self, renderer: mujoco.Renderer) -> None:
        """Set the renderer up for this camera's kind of image."""

    def connect(self) -> None:
        if self._renderer is None:
            k = self.cell.index.intrinsics
            self._renderer = mujoco.Renderer(self.cell.model, k.height, k.width)
            self._configure(self._renderer)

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

    def _capture(self) -> tuple[np.ndarray, np.ndarray, float]:
        """(image, T_base_camera, sim time), rendered with physics held still."""
        if self._renderer is None:
            raise NotConnectedError("the simulated camera is not connected; call connect() first")
        with self.cell.lock:
            mujoco.mj_forward(self.cell.model, self.cell.data)
            self._renderer.update_scene(self.cell.data, camera=self.cell.index.camera_id)
            image = self._renderer.render()
            pose = self.cell.index.T_base_camera(self.cell.data)
            stamp = self.cell.time
        return image, pose, stamp


class SimDepthCamera(_RenderedCamera, DepthCamera):
    def __init__(self, workcell: SimWorkcell, noise: DepthNoise = DepthNoise(), seed: int = 0):
        super().__init__(workcell, seed)
        self.noise = noise

    def _configure(self, renderer: mujoco.Renderer) -> None:
        renderer.enable_depth_rendering()

    def read(self) -> DepthFrame:
        depth, pose, stamp = self._capture()
        return DepthFrame(self.noise.apply(depth, self.rng), self.intrinsics, stamp, pose)


class SimRGBCamera(_RenderedCamera, ColorCamera):
    """RGB from the scene's ``wrist_camera`` (640 x 480 by default), shadows off, seeded noise.

    ``report_intrinsics`` False makes it behave like a camera that reports none (calibration then
    measures them from the board views)."""

    def __init__(self, workcell: SimWorkcell, noise: RGBNoise = RGBNoise(), seed: int = 0, report_intrinsics: bool = True):
        super().__init__(workcell, seed)
        self.noise = noise
        self.report_intrinsics = report_intrinsics

    def _configure(self, renderer: mujoco.Renderer) -> None:
        flags = renderer.scene.flags
        flags[mujoco.mjtRndFlag.mjRND_SHADOW] = 0
        flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = 0
        flags[mujoco.mjtRndFlag.mjRND_SKYBOX] = 0

    def read(self) -> ColorFrame:
        rgb, pose, stamp = self._capture()
        return ColorFrame(self.noise.apply(rgb, self.rng), stamp, self.intrinsics if self.report_intrinsics else None, (), pose)
