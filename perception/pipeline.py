"""One depth frame to the planner's layout, as stages with typed products:

1. ``evidence``: the frame's flat points binned on the extended grid (``HeightMap``), and what the
   camera saw where the map saw nothing (``FrameEvidence``);
2. ``segmentation``: the cells on top of something, cut into segments (``Segmentation``);
3. ``fitting``: template matches of the objects to the segments (alone, touching, in what is left:
   ``single_fits``, ``touching`` + ``joint_fit``, ``residual_search``) -> ``FittedPoses``;
4. ``report``: grid poses, confidences, the layout and diagnostics -> ``PerceptionResult``.

``Perceiver(problem, workspace)`` holds what does not change between frames (``SceneModel``: the
scenario's shapes and walls, their coverage templates, the grid's placement); ``perceive(frame,
T_base_cam)`` runs the stages on one thread. ``problem`` is the scenario perception is told about:
its objects (shapes, names), its walls and its target poses (the preferred one among rotation bins
that look the same, so an object sitting at its target reads as at its target).
"""

from __future__ import annotations

import math
import time
from dataclasses import replace

import numpy as np

from npmo.calibration.workspace import Workspace
from npmo.drivers.types import DepthFrame
from npmo.policies.problem import Pose, Problem

from .config import PerceptionConfig
from .evidence import frame_height_map, seen_at_top_height
from .fit_context import FitContext
from .fitting import fit_poses
from .height_map import camera_to_grid
from .kernels import warm_up
from .matching import MatchConfig
from .report import report
from .result import Diagnostic, DiagnosticKind, ObjectEstimate, PerceptionResult
from .scene_model import SceneModel
from .segmentation import dominant_classes, segment
from .subcell import body_model, refine_poses
from .view_evidence import stack_views, view_evidence

__all__ = ["Diagnostic", "DiagnosticKind", "MatchConfig", "ObjectEstimate", "PerceptionConfig", "PerceptionResult",
           "Perceiver"]


class Perceiver:
    def __init__(self, problem: Problem, workspace: Workspace | None = None, config: PerceptionConfig = PerceptionConfig()):
        self.problem = problem
        self.workspace = workspace or Workspace(cell_size=problem.cell_size, grid_size=problem.grid_size)
        if self.workspace.grid_size != problem.grid_size or not math.isclose(self.workspace.cell_size, problem.cell_size):
            raise ValueError(f"workspace grid ({self.workspace.grid_size} cells of {self.workspace.cell_size} m) does not match "
                             f"the scenario's ({problem.grid_size} cells of {problem.cell_size} m)")
        self.config = config
        warm_up()
        self.scene = SceneModel.build(problem, config)
        self.bodies = [body_model(shape, problem.cell_size) for shape in problem.shapes]

    def perceive(self, frame: DepthFrame, T_base_cam: np.ndarray, prior: list[Pose | None] | None = None) -> PerceptionResult:
        """Perceive ``frame`` taken from ``T_base_cam``; ``prior`` (optional) is where the objects are
        expected (e.g. the plan's prediction), used only to break ties between equal fits."""
        cfg, scene, cell_size = self.config, self.scene, self.workspace.cell_size
        clock = _StageClock()
        T_grid_cam = camera_to_grid(self.workspace.T_base_grid, T_base_cam)
        height_map = frame_height_map(frame, T_grid_cam, scene, cell_size, cfg)
        clock.lap("height_map")
        evidence = seen_at_top_height(frame, T_grid_cam, height_map, scene, cell_size, cfg)
        views = [view_evidence(frame, T_grid_cam, height_map.plane, scene.problem.grid_size, cell_size,
                               cfg.object_height_m, cfg.height, scene.colors)]
        clock.lap("pixels")
        segmentation = segment(height_map, scene.walls, cfg.top_fraction, cfg.min_top_points, evidence.hidden,
                               dominant_classes(sum(v.class_votes for v in views)))
        clock.lap("segmentation")
        expectation = scene.expectation(prior, cfg.match.rotation_weight, cfg.match.rotation_cap_bins)
        fitted = fit_poses(FitContext.build(scene, evidence, segmentation, expectation, cfg.match))
        clock.lap("matching")
        subcell = refine_poses(scene, self.bodies, fitted, stack_views(views, cfg.object_height_m), scene.colors, cell_size)
        clock.lap("subcell")
        result = report(scene, evidence, segmentation, fitted, expectation, cfg, cell_size, subcell,
                        with_color=any(v.has_color for v in views))
        clock.lap("result")
        return replace(result, timings_ms=clock.timings())


class _StageClock:
    """Wall time per stage (ms), and the total."""

    def __init__(self) -> None:
        self.start = self.last = time.perf_counter()
        self.laps: dict[str, float] = {}

    def lap(self, stage: str) -> None:
        now = time.perf_counter()
        self.laps[stage] = (now - self.last) * 1e3
        self.last = now

    def timings(self) -> dict[str, float]:
        return {**self.laps, "total": (time.perf_counter() - self.start) * 1e3}
