"""The perception bench's frames and looks: RGB-D renders of a simulated workcell from home and from
straight above the points perception asks about, fused into one look.

A view from above a grid point is where the cycle would put the camera (``push_path.look_above_path``:
the tool vertical at looking height, the camera over the point, the yaw nearest home in reach), the
joints from the tool-down IK (``ToolDownIK``, seeded at home). The bench does not move the arm
there: it **teleports** it (sets the arm's joints in the MuJoCo state, renders, and restores them;
no physics step runs meanwhile, so nothing else moves). The camera pose perception gets is the one
the cycle computes, from the joints by FK and the mount, never the simulator's.

Each view is rendered once without noise; the SR300-like depth noise is applied per use (seeded), so
a noise sweep re-uses the renders. Colour: from the depth camera itself where it renders colour
(``SimDepthCamera(color=True)``), else from :class:`SimRGBCamera` at the same state, attached to the
frame. A look (``take_look``): the home frame, then, while perception's result names points to look
at (``PerceptionResult.look_at``) and ``Perceiver.perceive`` takes ``extra_views``, those views
fused with home's into one result; both are probed, so the bench runs before and after they exist.
"""

from __future__ import annotations

import inspect
import math
import time
from collections.abc import Sequence
from dataclasses import dataclass, replace
from typing import Any

import mujoco
import numpy as np

from npmo.calibration.robot_model import ToolDownIK
from npmo.drivers.types import DepthFrame
from npmo.perception.camera_pose import CameraPoseFromArm
from npmo.perception.pipeline import Perceiver
from npmo.perception.result import PerceptionResult
from npmo.sim_backend.depth_noise import DepthNoise
from npmo.sim_backend.sim_camera import SimDepthCamera
from npmo.sim_backend.workcell import SimWorkcell

from .config import MotionSettings
from .push_path import look_above_path

MAX_EXTRA_VIEWS = 4  # views from above per look, at most (each costs the cycle a move of the arm)
MAX_ROUNDS = 2  # times perception may ask again after a fused look
SAME_VIEW_M = 0.01  # a point this near one already looked at is seen from that view


def scaled_noise(scale: float) -> DepthNoise:
    """The SR300-like depth noise with its sigmas and random dropout times ``scale`` (0: none)."""
    base = DepthNoise()
    if scale == 0:
        return DepthNoise(enabled=False)
    return replace(base, sigma_base_m=base.sigma_base_m * scale, sigma_per_m2=base.sigma_per_m2 * scale,
                   random_dropout=min(0.5, base.random_dropout * scale))


@dataclass(frozen=True)
class View:
    frame: DepthFrame  # clean depth (and noisy colour, where rendered)
    T_base_cam: np.ndarray  # from the joints by FK and the mount, as the cycle computes it
    q: np.ndarray  # the arm's joints it was taken at

    def noisy(self, noise: DepthNoise, rng: np.random.Generator) -> DepthFrame:
        return replace(self.frame, depth=noise.apply(self.frame.depth, rng))


class BenchViews:
    """Views of one workcell (its cameras open inside ``with``): ``home()`` and ``above(x, y)``."""

    def __init__(self, cell: SimWorkcell, camera_pose: CameraPoseFromArm, ik: ToolDownIK, color: bool = True,
                 seed: int = 0, motion: MotionSettings | None = None):
        self.cell, self.camera_pose, self.ik, self.color = cell, camera_pose, ik, color
        self.motion = motion or MotionSettings()
        self.camera_in_pad_xy = (float(cell.config.T_tool0_camera[0, 3]), float(cell.config.T_tool0_camera[1, 3]))
        self._camera = SimDepthCamera(cell, noise=DepthNoise(enabled=False), seed=seed, color=color)
        self._cache: dict[tuple[float, float], View | None] = {}
        self._home: View | None = None

    def __enter__(self) -> "BenchViews":
        self._camera.connect()
        return self

    def __exit__(self, *exc) -> None:
        self._camera.close()

    def _render(self) -> View:
        frame = self._camera.read()
        q = self.cell.index.arm_q(self.cell.data)
        return View(frame, self.camera_pose(q), q)

    def home(self) -> View:
        """From where the arm is (the bench leaves it at home), rendered once."""
        if self._home is None:
            self._home = self._render()
        return self._home

    def above(self, x_m: float, y_m: float) -> View | None:
        """From straight above grid point ``(x_m, y_m)`` (metres, grid frame), the arm teleported
        there and back; None when the IK finds no joints for it."""
        key = (round(x_m, 4), round(y_m, 4))
        if key not in self._cache:
            self._cache[key] = self._render_above(x_m, y_m)
        return self._cache[key]

    def _render_above(self, x_m: float, y_m: float) -> View | None:
        cell = self.cell
        xy = cell.workspace.grid_to_base(np.array([x_m, y_m, 0.0]))[:2]
        target = look_above_path(self.motion, xy, self.camera_in_pad_xy)[0].T_base_tcp
        solved = self.ik.solve(target, cell.index.home_q, max_iterations=200)
        if not solved.converged:
            return None
        adr = cell.index.arm_qpos_adr
        with cell.lock:
            q0 = cell.data.qpos[adr].copy()
            cell.data.qpos[adr] = solved.q
            try:
                return self._render()
            finally:
                cell.data.qpos[adr] = q0
                mujoco.mj_forward(cell.model, cell.data)


@dataclass(frozen=True)
class Look:
    result: PerceptionResult  # the last (fused) result
    views: int  # frames fused, home's included
    latency_ms: float  # perception's time for the whole look (every perceive call; no rendering)
    frame_latency_ms: float  # the home frame's perceive alone
    unreachable: int  # points perception asked about that no view could be taken from


def fuses_views(perceiver: Perceiver) -> bool:
    return "extra_views" in inspect.signature(perceiver.perceive).parameters


def _new_points(result: PerceptionResult, asked: Sequence[tuple[float, float]]) -> list[tuple[float, float]]:
    points = [(float(x), float(y)) for x, y in getattr(result, "look_at", ()) or ()]
    return [p for p in points if all(math.dist(p, q) > SAME_VIEW_M for q in asked)]


def take_look(perceiver: Perceiver, views: BenchViews, noise: DepthNoise, rng: np.random.Generator,
              max_views: int = MAX_EXTRA_VIEWS) -> Look:
    """Home's frame perceived; then the views perception asks for, fused with it (see the module)."""
    home = views.home()
    frame = home.noisy(noise, rng)
    t0 = time.perf_counter()
    result = perceiver.perceive(frame, home.T_base_cam)
    first = total = (time.perf_counter() - t0) * 1e3
    extra: list[tuple[DepthFrame, np.ndarray]] = []
    asked: list[tuple[float, float]] = []
    unreachable = 0
    fuses = fuses_views(perceiver)
    for _ in range(MAX_ROUNDS if fuses else 0):
        points = _new_points(result, asked)[: max(0, max_views - len(asked))]
        if not points:
            break
        taken = len(extra)
        for x, y in points:
            asked.append((x, y))
            view = views.above(x, y)
            if view is None:
                unreachable += 1
                continue
            extra.append((view.noisy(noise, rng), view.T_base_cam))
        if len(extra) == taken:
            break
        fused: dict[str, Any] = {"extra_views": tuple(extra)}  # a keyword not every Perceiver has (fuses_views)
        t0 = time.perf_counter()
        result = perceiver.perceive(frame, home.T_base_cam, **fused)
        total += (time.perf_counter() - t0) * 1e3
    return Look(result, 1 + len(extra), total, first, unreachable)
