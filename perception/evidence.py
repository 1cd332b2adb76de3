"""One depth frame as evidence on the extended grid: the height map, and for the cells it did not
observe what the camera saw where an object's top would be.

A cell the height map did not observe (a shadow beside an object, a dropout) may still say
something: the pixel looking at the cell's centre at an object top's height measured either
something farther away (``free``: the table in a shadow is hidden, a top there would not be) or
something nearer (``hidden``: behind a wall a top would be hidden too).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from npmo.drivers.types import DepthFrame

from .config import PerceptionConfig
from .height_map import HeightMap, build_height_map
from .scene_model import SceneModel

MIN_CAMERA_DEPTH_M = 1e-3  # points nearer the camera than this (or behind it) project nowhere


@dataclass(frozen=True)
class FrameEvidence:
    height_map: HeightMap
    free: np.ndarray  # (E, E) bool: unobserved cells where a top would have been seen, and was not
    hidden: np.ndarray  # (E, E) bool: unobserved cells where a top would be behind something nearer


def frame_height_map(frame: DepthFrame, T_grid_cam: np.ndarray, scene: SceneModel, cell_size: float,
                     config: PerceptionConfig) -> HeightMap:
    return build_height_map(frame.depth, frame.intrinsics, T_grid_cam, cell_size, scene.problem.grid_size,
                            config.height, config.plane, scene.near_walls)


def seen_at_top_height(frame: DepthFrame, T_grid_cam: np.ndarray, height_map: HeightMap, scene: SceneModel,
                       cell_size: float, config: PerceptionConfig) -> FrameEvidence:
    """The height map with ``free`` and ``hidden`` (module docstring) for its unobserved cells."""
    size, pad = height_map.size, scene.pad
    xs, ys = np.nonzero(~height_map.observed & ~scene.walls)
    free = np.zeros((size, size), dtype=bool)
    hidden = np.zeros((size, size), dtype=bool)
    if len(xs) == 0:
        return FrameEvidence(height_map, free, hidden)
    tops = np.stack([(xs - pad + 0.5) * cell_size, (ys - pad + 0.5) * cell_size,
                     np.full(len(xs), config.object_height_m)], 1)
    T_cam_grid = np.linalg.inv(T_grid_cam)
    in_camera = tops @ T_cam_grid[:3, :3].T + T_cam_grid[:3, 3]
    intr = frame.intrinsics
    z = in_camera[:, 2]
    ok = z > MIN_CAMERA_DEPTH_M
    u = np.round(intr.fx * in_camera[:, 0] / np.where(ok, z, 1) + intr.cx).astype(np.int64)
    v = np.round(intr.fy * in_camera[:, 1] / np.where(ok, z, 1) + intr.cy).astype(np.int64)
    ok &= (u >= 0) & (u < intr.width) & (v >= 0) & (v < intr.height)
    measured = np.zeros(len(xs))
    measured[ok] = np.asarray(frame.depth)[v[ok], u[ok]]
    beyond = ok & (measured > 0) & (measured > z + config.free_margin_m)
    free[xs[beyond], ys[beyond]] = True
    before = ok & (measured > 0) & (measured < z - config.free_margin_m)
    hidden[xs[before], ys[before]] = True
    return FrameEvidence(height_map, free, hidden)

