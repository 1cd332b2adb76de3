"""One look (an RGB-D frame, and any more views of the same look) to the planner's layout, as
stages with typed products:

0. ``frame_checks``: a frame unfit to perceive from is said so in one line, and nothing is placed;
1. ``evidence`` + ``fusion``: every view's flat points binned on the extended grid and added into one
   ``HeightMap``, and what the cameras saw where the map saw nothing (``FrameEvidence``);
   ``view_evidence``: each view's pixels as ray evidence at the top plane and colour classes;
2. ``segmentation``: the cells on top of something, cut into segments, apart where colours differ;
3. ``fitting``: template matches of the objects to the segments (alone, touching, in what is left:
   ``single_fits``, ``touching`` + ``joint_fit``, ``residual_search``) -> ``FittedPoses``;
4. ``subcell``: each found object's continuous pose fitted to every view's pixels -> ``SubcellFit``;
5. ``report``: grid poses rounded from the continuous ones, confidences, the layout and diagnostics,
   and ``view_requests``: where a closer look would help -> ``PerceptionResult``.

``Perceiver(problem, workspace)`` holds what does not change between frames (``SceneModel``: the
scenario's shapes, colours and walls, their coverage templates, the grid's placement);
``perceive(frame, T_base_cam, prior, extra_views)`` runs the stages on one thread. ``problem`` is
the scenario perception is told about: its objects (shapes, names, colours), its walls and its
target poses (the preferred one among rotation bins that look the same, so an object sitting at
its target reads as at its target).
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import replace

import numpy as np

from npmo.calibration.continuous_pose import of_grid_pose
from npmo.calibration.workspace import Workspace
from npmo.drivers.types import DepthFrame
from npmo.policies.problem import Pose, Problem

from .config import PerceptionConfig
from .evidence import frame_height_map, seen_at_top_height
from .fit_context import FitContext
from .fitting import FittedPoses, fit_poses
from .frame_checks import frame_problem
from .fusion import fuse_evidence, fuse_height_maps
from .height_map import HeightMap, camera_to_grid
from .kernels import warm_up
from .matching import MatchConfig, residual_regions
from .report import report
from .result import Diagnostic, DiagnosticKind, ObjectEstimate, PerceptionResult
from .scene_model import SceneModel
from .segmentation import Segmentation, dominant_classes, segment
from .subcell import BodyModel, SubcellFit, body_model, coverage_at, refine_poses
from .table_plane import TablePlane
from .view_evidence import stack_views, view_evidence
from .view_requests import points_to_look_at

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

    def perceive(self, frame: DepthFrame, T_base_cam: np.ndarray, prior: list[Pose | None] | None = None,
                 extra_views: Sequence[tuple[DepthFrame, np.ndarray]] = ()) -> PerceptionResult:
        """Perceive ``frame`` taken from ``T_base_cam``, fused with ``extra_views`` (more frames of the
        same look, each with its camera pose: closer views, views from above); ``prior`` (optional) is
        where the objects are expected (e.g. the plan's prediction): it breaks ties between equal fits,
        and an expected object the frame does not show clearly is kept there as long as nothing in the
        frame contradicts it (``report.kept_where_expected``), with a confidence that says so."""
        cfg, scene, cell_size = self.config, self.scene, self.workspace.cell_size
        clock = _StageClock()
        frames = [(frame, camera_to_grid(self.workspace.T_base_grid, T_base_cam))]
        frames += [(f, camera_to_grid(self.workspace.T_base_grid, t)) for f, t in extra_views]
        for k, (f, _) in enumerate(frames):
            problem = frame_problem(f)
            if problem is not None:
                return bad_frame_result(scene, ("" if k == 0 else f"view {k + 1}: ") + problem)
        maps = [frame_height_map(f, t, scene, cell_size, cfg) for f, t in frames]
        height_map = fuse_height_maps(maps)
        clock.lap("height_map")
        evidence = fuse_evidence(height_map, [seen_at_top_height(f, t, height_map, scene, cell_size, cfg) for f, t in frames])
        views = [view_evidence(f, t, m.plane, scene.problem.grid_size, cell_size, cfg.object_height_m, cfg.height, scene.colors)
                 for (f, t), m in zip(frames, maps)]
        clock.lap("pixels")
        segmentation = segment(height_map, scene.walls, cfg.top_fraction, cfg.min_top_points, evidence.hidden,
                               dominant_classes(np.add.reduce([v.class_votes for v in views])))
        clock.lap("segmentation")
        expectation = scene.expectation(prior, cfg.match.rotation_weight, cfg.match.rotation_cap_bins)
        fitted = fit_poses(FitContext.build(scene, evidence, segmentation, expectation, cfg.match))
        clock.lap("matching")
        expected = {i: of_grid_pose(scene.problem.shapes[i], q, cell_size) for i, q in enumerate(prior or ())
                    if q is not None and i not in fitted.fits}
        subcell = refine_poses(scene, self.bodies, fitted, stack_views(views, cfg.object_height_m), scene.colors, cell_size,
                               expected)
        fitted = unexplained_at_subcell_poses(fitted, self.bodies, scene, subcell, segmentation, height_map, cfg, cell_size)
        clock.lap("subcell")
        with_color = any(v.has_color for v in views)
        top_colour = (np.add.reduce([v.top_votes for v in views if v.has_color]),
                      np.add.reduce([v.hueless_votes for v in views if v.has_color])) if with_color else None
        result = report(scene, evidence, segmentation, fitted, expectation, cfg, cell_size, subcell,
                        with_color=with_color, top_colour=top_colour)
        look_at = points_to_look_at(result, scene, expectation, cell_size, cfg.low_confidence, evidence.hidden)
        clock.lap("result")
        return replace(result, timings_ms=clock.timings(), look_at=look_at, views=len(frames))


def unexplained_at_subcell_poses(fitted: FittedPoses, bodies: list[BodyModel], scene: SceneModel,
                                 subcell: dict[int, SubcellFit], segmentation: Segmentation, height_map: HeightMap,
                                 cfg: PerceptionConfig, cell_size: float) -> FittedPoses:
    """``fitted`` with its residual (what no object explains, for the report's blobs) taken against the
    bodies at their sub-cell poses: a body turned or moved a fraction of a cell covers parts of cells
    that no grid pose's template does, which are not unexplained."""
    covered = coverage_at(bodies, scene.problem.shapes, subcell, height_map.size, scene.pad, cell_size)
    residual = np.maximum(np.minimum(fitted.residual, np.where(segmentation.top_mask, height_map.top_fraction, 0.0)
                                     - covered), 0.0).astype(np.float32)
    labels, regions = residual_regions(residual, cfg.match)
    return replace(fitted, residual=residual, region_labels=labels, regions=regions)


def bad_frame_result(scene: SceneModel, problem: str) -> PerceptionResult:
    """A look that placed nothing because its frame is unfit (``frame_checks``)."""
    names = scene.problem.names
    m = scene.problem.grid_size
    occupancy = np.zeros((m, m), dtype=np.int8)
    occupancy[scene.walls_grid] = 1
    objects = tuple(ObjectEstimate(i, names[i], None, 0.0, float("nan"), float("nan")) for i in range(scene.num_objects))
    return PerceptionResult(objects, None, (Diagnostic(DiagnosticKind.BAD_FRAME, problem),), TablePlane.calibrated(),
                            occupancy, np.full((m, m), np.nan, dtype=np.float32))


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
