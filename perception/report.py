"""Fitted poses to what perception hands the runtime (``PerceptionResult``): per object its grid
pose, confidence and residual; the layout when every object is placed validly; the occupancy grid;
and a diagnostic for everything it could not explain, in this order: per object (missing, off the
grid, low confidence), touching objects, unexplained blobs, identical shapes, the table plane, an
invalid layout."""

from __future__ import annotations

import math
from collections import Counter
from dataclasses import replace

import numpy as np

from npmo.calibration.continuous_pose import BIN_DEG, ContinuousPose, rounded

from npmo.policies.colors import object_colors
from npmo.policies.footprint import ROTATION_BINS
from npmo.policies.problem import Pose, ProblemError

from .color_classes import has_hue
from .config import PerceptionConfig
from .evidence import FrameEvidence
from .fitting import FittedPoses
from .layout import checked_layout
from .matching import Fit
from .result import Diagnostic, DiagnosticKind, ObjectEstimate, PerceptionResult
from .rounding import without_overlaps
from .scene_model import Expectation, SceneModel
from .segmentation import Segmentation
from .subcell import SubcellFit

MISSING_OCCLUDED_SHARE = 0.5  # a missing object is "occluded or off the workspace" when this share of its area is unobserved
CONFIDENCE_MARGIN_CELLS = 2.0  # a best pose this much mismatch (cells) better than the next is fully confident
UNSURE_YAW_SIGMAS = 0.5  # a sub-cell yaw this uncertain (half a bin, 7.5 deg, one sigma) does not choose the bin
CERTAIN_SIGMAS = 2.0  # a sub-cell pose this many sigmas inside its grid pose rounds to it surely
MERGED_CERTAINTY_SHARE = 0.5
# An expected object the cell-level stages missed is kept when at most this share of its top is
# contradicted (seen as table, another colour, a neighbour), and at most
# TRACKED_MAX_CONTRADICTED_SEEN of what was seen of it: hidden (behind a wall, the tool), nothing can
# say it left; seen as table where it should be, it left. Its confidence is at most TRACKED_CONFIDENCE
# (its top seen in full), half that when none of its top was seen.
TRACKED_MAX_CONTRADICTED = 0.05
TRACKED_MAX_CONTRADICTED_SEEN = 0.25
TRACKED_CONFIDENCE = 0.6  # of that certainty, what counts for an object sharing its segment
# An object whose top shows at least this many pixels inside it, this share of them without a hue,
# lies turned over (``_undersides``): a flat tile's own colour leaves a few per cent (shading, the
# pixels by its edges); its white core seen on top, nearly all, or three fifths of the side face
# of a one-cell bar on its side (its 2 mm cap along one edge of the 5 mm face)
UNDERSIDE_MIN_PIXELS = 20
UNDERSIDE_SHARE = 0.4
SUBCELL_MIN_SUPPORT = 0.4
SUBCELL_MAX_CONTRADICTED = 0.1
COVERED_CELL_MIN = 0.5  # a body's cell counts for the segment under it when covered more than this


def report(scene: SceneModel, evidence: FrameEvidence, segmentation: Segmentation, fitted: FittedPoses,
           expectation: Expectation, config: PerceptionConfig, cell_size: float,
           subcell: dict[int, SubcellFit] | None = None, with_color: bool = False,
           top_colour: tuple[np.ndarray, np.ndarray] | None = None) -> PerceptionResult:
    """The result: every object's estimate and the diagnostics. ``top_colour``: per extended-grid cell,
    the views' eroded top pixels and those of them without a hue (``view_evidence``), where the
    frames had colour."""
    height_map = evidence.height_map
    unobserved = int(np.sum(~height_map.grid_view(height_map.observed) & ~height_map.grid_view(scene.walls)))
    objects: list[ObjectEstimate] = []
    poses: list[Pose | None] = []
    diagnostics: list[Diagnostic] = []
    twins = scene.twins_seen(with_color)
    sharing = Counter(fit.region for fit in fitted.fits.values() if fit.region >= 0)
    for i in range(scene.num_objects):
        fit = fitted.fits.get(i)
        sub = (subcell or {}).get(i)
        if fit is None and sub is not None and kept_where_expected(sub):
            estimate, found = _tracked(scene, i, sub, expectation.rotations[i], cell_size, twins[i])
        elif fit is None:
            estimate, found = _missing(scene, i, unobserved, twins[i])
        else:
            estimate, found = _estimate(scene, i, fit, expectation.rotations[i], config, cell_size,
                                        (subcell or {}).get(i), twins[i], sharing[fit.region] == 1)
        objects.append(estimate)
        poses.append(estimate.pose)
        diagnostics += found
    _round_apart(scene, objects, poses, expectation, cell_size)
    by_segment = _objects_by_segment(scene, fitted, segmentation)
    diagnostics += _touching(scene, objects, by_segment, config)
    diagnostics += _blobs(scene, evidence, segmentation, fitted, by_segment, config, cell_size)
    diagnostics += _identical_shapes(scene, twins)
    diagnostics += _table_plane(evidence, config)
    if top_colour is not None:
        diagnostics += _undersides(scene, poses, *top_colour)
    layout = None
    off_grid = any(d.kind is DiagnosticKind.OFF_WORKSPACE for d in diagnostics)
    placed = [q for q in poses if q is not None]
    if len(placed) == len(poses) and not off_grid:
        try:
            layout = checked_layout(scene, placed)
        except ProblemError as exc:
            diagnostics.append(Diagnostic(DiagnosticKind.INVALID_LAYOUT, f"perceived poses do not make a layout: {exc}",
                                          tuple(scene.problem.names)))
    return PerceptionResult(tuple(objects), layout, tuple(diagnostics), height_map.plane, _occupancy(scene, poses),
                            height_map.grid_view(height_map.height).copy())


def _round_apart(scene: SceneModel, objects: list[ObjectEstimate], poses: list[Pose | None], expectation: Expectation,
                 cell_size: float) -> None:
    """Bodies whose rounded footprints overlap take the nearest grid poses around their continuous
    ones that do not (``rounding.without_overlaps``); ``objects`` and ``poses`` updated in place."""
    resolved = without_overlaps(scene, poses, [o.continuous for o in objects], cell_size)
    for i, (was, now) in enumerate(zip(poses, resolved)):
        if now is None or now == was:
            continue
        tpl = scene.templates[i]
        r = tpl.canonical_rotation(now[2], expectation.rotations[i])
        poses[i] = (now[0], now[1], r)
        objects[i] = replace(objects[i], pose=poses[i], equivalent_rotations=tpl.equivalent_rotations(r))


def kept_where_expected(sub: SubcellFit) -> bool:
    """Is an object the cell-level stages did not find, fitted from where it was expected, still there:
    its evidence may be weak (hidden by a wall, the tool, a neighbour) but must not contradict it?"""
    return (sub.tracked and sub.contradicted_share <= TRACKED_MAX_CONTRADICTED
            and sub.contradicted_share <= TRACKED_MAX_CONTRADICTED_SEEN * sub.seen_share)


def _tracked(scene: SceneModel, i: int, sub: SubcellFit, expected_rotation: int, cell_size: float,
             twins: tuple[int, ...]) -> tuple[ObjectEstimate, list[Diagnostic]]:
    """An object kept where it was expected (``kept_where_expected``): its grid pose rounded from the
    fit, a confidence that says how little was seen, and a non-blocking diagnostic saying so."""
    name, tpl = scene.problem.names[i], scene.templates[i]
    pose, continuous = _rounded_canonical(scene, i, sub.pose, expected_rotation, cell_size)
    confidence = TRACKED_CONFIDENCE * (1.0 + sub.supported_share) / 2.0
    estimate = ObjectEstimate(i, name, pose, confidence, float("nan"), float("nan"), tpl.equivalent_rotations(pose[2]),
                              tuple(scene.problem.names[j] for j in twins), -1, sub.seen_share, continuous)
    why = (f"{name} kept where expected at {list(pose)}: {100 * sub.supported_share:.0f} % of its top seen, "
           f"{100 * sub.contradicted_share:.0f} % against it")
    return estimate, [Diagnostic(DiagnosticKind.LOW_CONFIDENCE, why, (name,), blocking=False)]


def _missing(scene: SceneModel, i: int, unobserved: int, twins_of: tuple[int, ...]) -> tuple[ObjectEstimate, list[Diagnostic]]:
    name = scene.problem.names[i]
    twins = tuple(scene.problem.names[j] for j in twins_of)
    why = ("occluded or off the workspace" if unobserved >= MISSING_OCCLUDED_SHARE * scene.templates[i].area
           else "nowhere on the workspace that the camera sees")
    return (ObjectEstimate(i, name, None, 0.0, float("nan"), float("nan"), interchangeable_with=twins),
            [Diagnostic(DiagnosticKind.MISSING, f"{name} not found ({why}; {unobserved} grid cells unobserved)", (name,))])


def _grid_pose(scene: SceneModel, i: int, fit: Fit, expected_rotation: int, cell_size: float,
               sub: SubcellFit | None) -> tuple[Pose, ContinuousPose | None]:
    """The grid pose (rounded from the sub-cell pose where there is one, else the fit's) and the
    continuous pose, both at the rotation, of those that look alike, nearest the expected one."""
    if sub is None:
        return (fit.x - scene.pad, fit.y - scene.pad, scene.templates[i].canonical_rotation(fit.r, expected_rotation)), None
    pose = sub.pose
    if pose.sigma_yaw_deg > UNSURE_YAW_SIGMAS * BIN_DEG:
        # a top too small to measure its turn (a one-cell cube): the cell-level bin stands, and the yaw
        # reported is that bin's, with the sub-cell fit's (large) uncertainty saying how little is known
        pose = replace(pose, yaw_deg=fit.r * BIN_DEG)
    return _rounded_canonical(scene, i, pose, expected_rotation, cell_size)


def _rounded_canonical(scene: SceneModel, i: int, pose: ContinuousPose, expected_rotation: int,
                       cell_size: float) -> tuple[Pose, ContinuousPose]:
    """The grid pose ``pose`` rounds to, and ``pose``, both turned to the rotation, of those that look
    alike, nearest the expected one."""
    x, y, r = rounded(scene.problem.shapes[i], pose, cell_size)
    canonical = scene.templates[i].canonical_rotation(r, expected_rotation)
    turned = replace(pose, yaw_deg=(pose.yaw_deg + (canonical - r) * BIN_DEG) % 360.0)
    return (x, y, canonical), turned


def rounding_certainty(scene: SceneModel, i: int, pose: Pose, continuous: ContinuousPose, cell_size: float) -> float:
    """0..1: how many sigmas (over ``CERTAIN_SIGMAS``) the continuous pose lies inside the grid pose it
    rounds to, in x, y and (where the neighbouring bins' footprints differ from its own) yaw."""
    du, dv = scene.centre_offsets[i]
    sigma = max(continuous.sigma_xy_m, 1e-6)
    fx, fy = continuous.x_m / cell_size - du, continuous.y_m / cell_size - dv
    margins = [(0.5 - abs(fx - pose[0])) * cell_size / sigma, (0.5 - abs(fy - pose[1])) * cell_size / sigma]
    table, r = scene.footprints[i], pose[2]
    own = table.offsets[r, :table.counts[r]]
    turns = [(r + d) % ROTATION_BINS for d in (-1, 1)]
    if any(table.counts[q] != table.counts[r] or not np.array_equal(table.offsets[q, :table.counts[q]], own) for q in turns):
        off = abs((continuous.yaw_deg - r * BIN_DEG + 180.0) % 360.0 - 180.0)
        margins.append((BIN_DEG / 2 - off) / max(continuous.sigma_yaw_deg, 1e-3))
    return float(min(1.0, max(0.0, min(margins) / CERTAIN_SIGMAS)))


def _estimate(scene: SceneModel, i: int, fit: Fit, expected_rotation: int, config: PerceptionConfig,
              cell_size: float, sub: SubcellFit | None = None, twins: tuple[int, ...] = (),
              alone: bool = True) -> tuple[ObjectEstimate, list[Diagnostic]]:
    """Object i's estimate from its fit and sub-cell fit (of the rotation bins that look alike, the
    one nearest the expected one) and its diagnostics: off the grid, low confidence."""
    name, tpl, m = scene.problem.names[i], scene.templates[i], scene.problem.grid_size
    pose, continuous = _grid_pose(scene, i, fit, expected_rotation, cell_size, sub)
    r = pose[2]
    quality = max(0.0, 1.0 - fit.cost / max(tpl.area, 1.0))
    margin = min(1.0, max(0.0, (fit.second - fit.cost) / CONFIDENCE_MARGIN_CELLS))
    if continuous is not None and sub is not None and sub.refined:
        # the cell-level margin is between neighbouring cells and bins, which the sub-cell pose decides
        # (how surely it rounds to this grid pose); sharing a segment with objects of its colour, the
        # sub-cell fit was made against theirs, and the split itself is only as sure as it is unique:
        # it counts for less
        certainty = rounding_certainty(scene, i, pose, continuous, cell_size)
        margin = max(margin, certainty if alone else MERGED_CERTAINTY_SHARE * certainty)
        # and the cell-level quality is the grid template's: a bar turned half a bin misses it by a
        # cell at each end (15 x 1 at 7 deg: 0.1), though its sub-cell pose explains what was seen
        quality = max(quality, subcell_quality(sub))
    confidence = quality * margin
    estimate = ObjectEstimate(i, name, pose, confidence, math.hypot(*fit.offset) * cell_size, fit.cost * cell_size * cell_size,
                              tpl.equivalent_rotations(r), tuple(scene.problem.names[j] for j in twins), fit.region,
                              fit.visible, continuous)
    diagnostics = []
    cells = scene.footprint(i, pose)
    off = (cells[:, 0] < 0) | (cells[:, 0] >= m) | (cells[:, 1] < 0) | (cells[:, 1] >= m)
    if np.any(off):
        outside = tuple((int(x), int(y)) for x, y in cells[off])
        diagnostics.append(Diagnostic(DiagnosticKind.OFF_WORKSPACE,
                                      f"{name} at {list(pose)} lies partly off the grid ({len(outside)} cells)", (name,), outside))
    if confidence < config.low_confidence:
        diagnostics.append(Diagnostic(DiagnosticKind.LOW_CONFIDENCE,
                                      f"{name} at {list(pose)}: confidence {confidence:.2f} (mismatch {fit.cost:.1f} cells, "
                                      f"next pose {fit.second - fit.cost:+.1f})", (name,), blocking=False))
    return estimate, diagnostics


def subcell_quality(sub: SubcellFit) -> float:
    """How well a body's sub-cell pose explains its view, 0..1: nothing where too little of it was seen
    as its top (under ``SUBCELL_MIN_SUPPORT``: a correct fit sees 0.55-0.6, its edges eroded), else
    falling from 1 with the share of its samples seen as something else, to 0 at
    ``SUBCELL_MAX_CONTRADICTED``."""
    if sub.supported_share < SUBCELL_MIN_SUPPORT:
        return 0.0
    return max(0.0, 1.0 - sub.contradicted_share / SUBCELL_MAX_CONTRADICTED)


def _objects_by_segment(scene: SceneModel, fitted: FittedPoses, segmentation: Segmentation) -> dict[int, list[int]]:
    """Per segment label, the objects whose bodies lie mostly on it (in the order they were fitted)."""
    by_segment: dict[int, list[int]] = {}
    size = segmentation.labels.shape[0]
    for i, fit in fitted.fits.items():
        cells, coverage = scene.body_cells(fit.obj, (fit.x, fit.y, fit.r))
        ok = ((cells[:, 0] >= 0) & (cells[:, 0] < size) & (cells[:, 1] >= 0) & (cells[:, 1] < size)
              & (coverage > COVERED_CELL_MIN))
        labels = segmentation.labels[cells[ok, 0], cells[ok, 1]]
        labels = labels[labels > 0]
        if labels.size:
            by_segment.setdefault(int(np.bincount(labels).argmax()), []).append(i)
    return by_segment


def _touching(scene: SceneModel, objects: list[ObjectEstimate], by_segment: dict[int, list[int]],
              config: PerceptionConfig) -> list[Diagnostic]:
    """Several objects in one segment: resolved, or unsure where one of them is barely confident."""
    out = []
    names_of = scene.problem.names
    for _label, members in sorted(by_segment.items()):
        if len(members) > 1:
            names = tuple(names_of[i] for i in sorted(members))
            weak = [names_of[i] for i in members if objects[i].confidence < config.low_confidence]
            out.append(Diagnostic(
                DiagnosticKind.MERGED,
                f"{', '.join(names)} touch (one segment); " + (f"split unsure for {', '.join(weak)}" if weak else "split resolved"),
                names, blocking=bool(weak)))
    return out


def _blobs(scene: SceneModel, evidence: FrameEvidence, segmentation: Segmentation, fitted: FittedPoses,
           by_segment: dict[int, list[int]], config: PerceptionConfig, cell_size: float) -> list[Diagnostic]:
    """What no object explains, at least ``blob_min_area`` big, with the objects it touches."""
    out = []
    pad = scene.pad
    for region in fitted.regions:
        if region.area < config.blob_min_area:
            continue
        where = np.nonzero(fitted.region_labels == region.label)
        cells = tuple((int(x) - pad, int(y) - pad) for x, y in zip(*where))
        height = float(np.nanmax(np.where(fitted.region_labels == region.label, evidence.height_map.height, np.nan)))
        segment_labels = segmentation.labels[where]
        near = (sorted({scene.problem.names[i] for i in by_segment.get(int(np.bincount(segment_labels).argmax()), [])})
                if np.any(segment_labels > 0) else [])
        around = [int(round(region.centroid[0] - 0.5)) - pad, int(round(region.centroid[1] - 0.5)) - pad]
        out.append(Diagnostic(
            DiagnosticKind.UNEXPECTED_BLOB,
            f"unexplained blob of {region.area * cell_size * cell_size * 1e4:.1f} cm^2 ({region.area:.1f} cells), "  # m^2 -> cm^2
            f"up to {height * 1000:.0f} mm high, around cell {around}" + (f", touching {', '.join(near)}" if near else ""),
            tuple(near), cells))
    return out


def _identical_shapes(scene: SceneModel, twins: list[tuple[int, ...]]) -> list[Diagnostic]:
    names = scene.problem.names
    groups = sorted({tuple(sorted((i,) + twins[i])) for i in range(scene.num_objects) if twins[i]})
    return [Diagnostic(DiagnosticKind.AMBIGUOUS_IDENTITY, f"{', '.join(names[i] for i in group)} have identical shapes"
                       " (and, where the frame has colour, colours): either may be either",
                       tuple(names[i] for i in group), blocking=False) for group in groups]


def _table_plane(evidence: FrameEvidence, config: PerceptionConfig) -> list[Diagnostic]:
    plane = evidence.height_map.plane
    if not plane.fitted:
        return [Diagnostic(DiagnosticKind.TABLE_PLANE, f"table plane not found ({plane.points} points near it); "
                           "heights are above the calibrated plane", blocking=False)]
    tilt_deg = math.degrees(plane.tilt_rad)
    if tilt_deg > config.plane_max_tilt_deg or abs(plane.height_at_origin_m) > config.plane_max_offset_m:
        return [Diagnostic(DiagnosticKind.TABLE_PLANE, f"table plane {tilt_deg:.2f} deg and {plane.height_at_origin_m * 1000:.1f} mm "
                           "off the calibrated one: check the calibration")]
    return []


def _undersides(scene: SceneModel, poses: list[Pose | None], top: np.ndarray, hueless: np.ndarray) -> list[Diagnostic]:
    """Objects of a colour with a hue whose top, where they were placed, is mostly without one: a
    two-colour part (``SceneConfig.object_core_rgb``) turned over or on its side shows its white core.
    It lies where it should, flat tops of its height, but no push can right it."""
    out = []
    rgb = object_colors(scene.problem.colors, scene.num_objects)
    e = top.shape[0]
    for i, q in enumerate(poses):
        if q is None or not has_hue(rgb[i]):
            continue
        cells = scene.footprint(i, q) + scene.pad
        cells = cells[(cells[:, 0] >= 0) & (cells[:, 0] < e) & (cells[:, 1] >= 0) & (cells[:, 1] < e)]
        seen = int(top[cells[:, 0], cells[:, 1]].sum())
        share = float(hueless[cells[:, 0], cells[:, 1]].sum()) / seen if seen else 0.0
        if seen >= UNDERSIDE_MIN_PIXELS and share >= UNDERSIDE_SHARE:
            name = scene.problem.names[i]
            out.append(Diagnostic(DiagnosticKind.NOT_FLAT,
                                  f"{name} shows its uncoloured underside on top ({100 * share:.0f} % of its top pixels "
                                  "have no hue): it lies turned over or on its side, which no push can right",
                                  (name,), tuple((int(x), int(y)) for x, y in cells - scene.pad)))
    return out


def _occupancy(scene: SceneModel, poses: list[Pose | None]) -> np.ndarray:
    """(M, M) int8 like the planner's grid: 0 free, 1 wall, i + 2 object i (the first placed keeps a shared cell)."""
    m = scene.problem.grid_size
    occupancy = np.zeros((m, m), dtype=np.int8)
    for x, y in scene.problem.walls:
        occupancy[x, y] = 1
    for i, q in enumerate(poses):
        if q is None:
            continue
        cells = scene.footprint(i, q)
        cells = cells[(cells[:, 0] >= 0) & (cells[:, 0] < m) & (cells[:, 1] >= 0) & (cells[:, 1] < m)]
        free = occupancy[cells[:, 0], cells[:, 1]] == 0
        occupancy[cells[free, 0], cells[free, 1]] = i + 2
    return occupancy
