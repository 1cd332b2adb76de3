"""The simulated wrist camera: depth behind :class:`~npmo.drivers.DepthCamera`, colour behind
:class:`~npmo.drivers.ColorCamera` (the same optical frame, as a depth-aligned colour stream).

Renders metric planar depth headless from the scene's ``wrist_camera`` (``MUJOCO_GL=egl`` is set
by the package when unset and no display is present), then applies the SR300-like noise model (seeded,
switchable off). Frames carry the camera's optical-frame pose at capture (x right, y down,
z forward), which a real camera does not know; the runtime computes it from the arm's pose and
the calibrated mount instead. The colour camera renders with shadows and reflections off (they
cost most of an RGB render on llvmpipe) and adds :class:`RGBNoise`.

The depth camera also renders colour (``color=True``, the default): the same camera at the same
physics state, under the same lock, with a second renderer set up as the colour camera's, so each
:class:`DepthFrame` carries its aligned colour (one optical frame, the depth's intrinsics and
timestamp), as an RGB-D camera's colour stream registered to depth does. The colour noise draws
from a stream of its own (the seed's spawned child), so the depth of a seed is what it was
without colour, bit for bit.
"""

from __future__ import annotations

from collections.abc import Callable

import mujoco
import numpy as np

from npmo.drivers.errors import NotConnectedError
from npmo.drivers.interfaces import ColorCamera, DepthCamera
from npmo.drivers.types import CameraIntrinsics, ColorFrame, DepthFrame

from .depth_noise import DepthNoise
from .rgb_noise import RGBNoise
from .workcell import SimWorkcell


def _configure_depth(renderer: mujoco.Renderer) -> None:
    renderer.enable_depth_rendering()


def _configure_color(renderer: mujoco.Renderer) -> None:
    """Shadows, reflections and the skybox off: they cost most of an RGB render on llvmpipe (the
    scene's light casts no shadows and its materials reflect nothing anyway)."""
    flags = renderer.scene.flags
    flags[mujoco.mjtRndFlag.mjRND_SHADOW] = 0
    flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = 0
    flags[mujoco.mjtRndFlag.mjRND_SKYBOX] = 0


class _RenderedCamera:
    """What both simulated cameras share: offscreen renderers of the scene's ``wrist_camera`` (one
    per kind of image, each set up by one of ``_setups``), opened by ``connect()``, and a capture of
    their images with the camera's pose and the sim time."""

    _setups: tuple[Callable[[mujoco.Renderer], None], ...] = ()

    def __init__(self, workcell: SimWorkcell, seed: int):
        self.cell = workcell
        self.rng = np.random.default_rng(seed)
        self._renderers: list[mujoco.Renderer] = []

    def connect(self) -> None:
        if not self._renderers:
            k = self.cell.index.intrinsics
            for setup in self._setups:
                renderer = mujoco.Renderer(self.cell.model, k.height, k.width)
                setup(renderer)
                self._renderers.append(renderer)

    def close(self) -> None:
        renderers, self._renderers = self._renderers, []
        for renderer in renderers:
            renderer.close()

    @property
    def is_connected(self) -> bool:
        return bool(self._renderers)

    @property
    def intrinsics(self) -> CameraIntrinsics:
        return self.cell.index.intrinsics

    def _capture(self) -> tuple[list[np.ndarray], np.ndarray, float]:
        """(one image per renderer, T_base_camera, sim time), all rendered at one physics state
        (the lock holds physics still from the forward pass to the last render)."""
        if not self._renderers:
            raise NotConnectedError("the simulated camera is not connected; call connect() first")
        with self.cell.lock:
            mujoco.mj_forward(self.cell.model, self.cell.data)
            images = []
            for renderer in self._renderers:
                renderer.update_scene(self.cell.data, camera=self.cell.index.camera_id)
                images.append(renderer.render())
            pose = self.cell.index.T_base_camera(self.cell.data)
            stamp = self.cell.time
        return images, pose, stamp


# The colour noise's stream: the seed's child with this spawn key (independent of the depth's
# stream, default_rng(seed), which stays what it was before frames carried colour).
COLOR_SPAWN_KEY = (1,)


class SimDepthCamera(_RenderedCamera, DepthCamera):
    """Depth (``noise``: SR300-like) and, with ``color`` (the default), the colour aligned to it
    (``rgb_noise``), both from one seed: the depth noise from ``default_rng(seed)``, the colour's
    from a stream of its own. ``color=False``: depth-only frames (``color`` None)."""

    def __init__(self, workcell: SimWorkcell, noise: DepthNoise = DepthNoise(), seed: int = 0, color: bool = True,
                 rgb_noise: RGBNoise = RGBNoise()):
        super().__init__(workcell, seed)
        self.noise = noise
        self.with_color = bool(color)
        self.rgb_noise = rgb_noise
        self.color_rng = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=COLOR_SPAWN_KEY))
        self._setups = (_configure_depth, _configure_color) if self.with_color else (_configure_depth,)

    def read(self) -> DepthFrame:
        images, pose, stamp = self._capture()
        depth = self.noise.apply(images[0], self.rng)
        if not self.with_color:
            return DepthFrame(depth, self.intrinsics, stamp, pose)
        color = self.rgb_noise.apply(images[1], self.color_rng)
        return DepthFrame(depth, self.intrinsics, stamp, pose, color=color, color_timestamp=stamp)


class SimRGBCamera(_RenderedCamera, ColorCamera):
    """RGB from the scene's ``wrist_camera`` (640 x 480 by default), shadows off, seeded noise.

    ``report_intrinsics`` False makes it behave like a camera that reports none (calibration then
    measures them from the board views)."""

    _setups = (_configure_color,)

    def __init__(self, workcell: SimWorkcell, noise: RGBNoise = RGBNoise(), seed: int = 0, report_intrinsics: bool = True):
        super().__init__(workcell, seed)
        self.noise = noise
        self.report_intrinsics = report_intrinsics

    def read(self) -> ColorFrame:
        (rgb,), pose, stamp = self._capture()
        return ColorFrame(self.noise.apply(rgb, self.rng), stamp, self.intrinsics if self.report_intrinsics else None, (), pose)
