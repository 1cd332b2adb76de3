"""One depth frame to the planner's layout: height map, segments, identities and grid poses, diagnostics.

``Perceiver(problem, workspace)`` holds what does not change between frames (the scenario's
shapes and walls, their coverage templates, the grid's placement); ``perceive(frame, T_base_cam)``
runs the whole chain on one thread. ``problem`` is the scenario perception is told about: its
objects (shapes, names), its walls and its target poses (the preferred one among rotation bins
that look the same, so an object sitting at its target reads as at its target).
"""

from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass, field

import numpy as np

from npmo.calibration.workspace import Workspace
from npmo.drivers.types import DepthFrame
from npmo.policies.footprint import FootprintTable
from npmo.policies.problem import Pose, Problem, ProblemError

from .kernels import warm_up
from .height_map import OBJECT_HEIGHT_M, WALL_HEIGHT_M, HeightMap, HeightMapConfig, build_height_map, camera_to_grid
from .matching import Fit, FitMaps, MatchConfig, area_candidates, assign, area_subsets, joint_fit, residual_regions
from .result import Diagnostic, DiagnosticKind, ObjectEstimate, PerceptionResult
from .segmentation import segment, wall_mask
from .table_plane import PlaneFitConfig
from .templates import normalised_shape, shape_templates


@dataclass(frozen=True)
class PerceptionConfig:
    """Perception's settings. Those that follow the objects' height (the height map's top and wall-face
    heights, the plane fit's window, ``free_margin_m``) are derived from it by ``for_object_height``;
    the defaults are ``for_object_height(OBJECT_HEIGHT_M)``, the workcell's."""

    height: HeightMapConfig = field(default_factory=HeightMapConfig)
    plane: PlaneFitConfig = field(default_factory=lambda: PlaneFitConfig(window_m=OBJECT_HEIGHT_M / 2))
    match: MatchConfig = field(default_factory=MatchConfig)
    top_fraction: float = 0.5  # a cell is on top of something above this share of high points
    min_top_points: int = 2
    blob_min_area: float = 2.0  # unexplained regions at least this big (cells) are reported as blobs
    low_confidence: float = 0.3
    plane_max_tilt_deg: float = 2.0  # the fitted table may differ this much from the calibrated one
    plane_max_offset_m: float = 0.005
    object_height_m: float = OBJECT_HEIGHT_M  # the objects' height (the workcell's boxes)
    edge_cells: float = 0.2  # the height map drops pixels beside an edge: about one pixel (0.9 mm at 0.42 m)
    # An unobserved cell's pixel at an object top's height that saw this much beyond it saw no top there;
    # this much before it, something nearer hides where a top would be. A quarter of an object: several
    # times the depth noise (0.7 mm at 0.42 m) for objects of 1 cm and more, and short of half an object
    # (where the height map tells top from table)
    free_margin_m: float = OBJECT_HEIGHT_M / 4

    @classmethod
    def for_object_height(cls, height_m: float, wall_height_m: float = WALL_HEIGHT_M) -> "PerceptionConfig":
        """The defaults, for objects ``height_m`` tall (and walls ``wall_height_m`` tall): tops are points
        above half an object, the table plane is fitted to points below that, walls' faces are points
        beside a wall above midway from an object's top to a wall's."""
        if not 0 < height_m < wall_height_m:
            raise ValueError(f"object height {height_m} m: perception needs objects lower than the walls "
                             f"({wall_height_m} m)")
        return cls(height=HeightMapConfig.for_heights(height_m, wall_height_m),
                   plane=PlaneFitConfig(window_m=height_m / 2), object_height_m=height_m, free_margin_m=height_m / 4)


class Perceiver:
    def __init__(self, problem: Problem, workspace: Workspace | None = None, config: PerceptionConfig = PerceptionConfig()):
        self.problem = problem
        self.workspace = workspace or Workspace(cell_size=problem.cell_size, grid_size=problem.grid_size)
        if self.workspace.grid_size != problem.grid_size or not math.isclose(self.workspace.cell_size, problem.cell_size):
            raise ValueError(f"workspace grid ({self.workspace.grid_size} cells of {self.workspace.cell_size} m) does not match "
                             f"the scenario's ({problem.grid_size} cells of {problem.cell_size} m)")
        self.config = config
        warm_up()
        self.templates = [shape_templates(tuple(s), 8, config.edge_cells) for s in problem.shapes]
        self.footprints = [FootprintTable.build(s) for s in problem.shapes]
        self.areas = np.array([t.area for t in self.templates], dtype=np.float64)
        pad = config.height.pad
        self.pad = pad
        self.walls = wall_mask(problem.walls, problem.grid_size, pad)
        import cv2

        grown = cv2.dilate(self.walls.astype(np.uint8), np.ones((3, 3), np.uint8)).astype(bool)
        self.near_walls = grown & ~self.walls
        self.walls_grid = np.zeros((problem.grid_size, problem.grid_size), dtype=bool)
        for x, y in problem.walls:
            self.walls_grid[x, y] = True
        self.margin = max(t.reach for t in self.templates) + 3
        groups: dict[frozenset, list[int]] = {}
        for i, s in enumerate(problem.shapes):
            groups.setdefault(normalised_shape(s), []).append(i)
        from npmo.calibration.workspace import shape_centre_offset

        self.centre_offsets = [shape_centre_offset(s) for s in problem.shapes]
        self.twins = [tuple(j for j in groups[normalised_shape(s)] if j != i) for i, s in enumerate(problem.shapes)]

    # -- the chain --------------------------------------------------------------------------------
    def perceive(self, frame: DepthFrame, T_base_cam: np.ndarray, prior: list[Pose | None] | None = None) -> PerceptionResult:
        """Perceive ``frame`` taken from ``T_base_cam``; ``prior`` (optional) is where the objects are
        expected (e.g. the plan's prediction), used only to break ties between equal fits."""
        t0 = time.perf_counter()
        timings: dict[str, float] = {}
        cfg = self.config
        t_grid_cam = camera_to_grid(self.workspace.T_base_grid, T_base_cam)
        hm = build_height_map(frame.depth, frame.intrinsics, t_grid_cam, self.workspace.cell_size, self.problem.grid_size,
                              cfg.height, cfg.plane, self.near_walls)
        t1 = time.perf_counter()
        timings["height_map"] = (t1 - t0) * 1e3
        free, hidden = self._seen_at_top_height(frame, t_grid_cam, hm)
        seg = segment(hm, self.walls, cfg.top_fraction, cfg.min_top_points, hidden)
        t2 = time.perf_counter()
        timings["segmentation"] = (t2 - t1) * 1e3
        fits, resid, regions, region_labels = self._match(hm, seg, prior, free, hidden)
        t3 = time.perf_counter()
        timings["matching"] = (t3 - t2) * 1e3
        result = self._result(hm, seg, fits, resid, regions, region_labels, prior)
        timings["result"] = (time.perf_counter() - t3) * 1e3
        timings["total"] = (time.perf_counter() - t0) * 1e3
        object.__setattr__(result, "timings_ms", timings)
        return result

    def _rotation_penalty(self, i: int, prior) -> np.ndarray:
        """Per rotation bin, ``rotation_weight`` times its distance in bins from the expected one (the
        prior's, else the target's; symmetric bins counted as the same; at most ``rotation_cap_bins``:
        it decides between neighbouring bins, never against a clearly seen turn)."""
        w = self.config.match.rotation_weight
        expected = prior[i][2] if prior is not None and prior[i] is not None else self.problem.target[i][2]
        step = self.templates[i].step
        d = (np.arange(24) - expected) % step
        return w * np.minimum(np.minimum(d, step - d), self.config.match.rotation_cap_bins).astype(np.float64)

    def _prior_centre(self, i: int, prior) -> tuple[float, float] | None:
        if prior is None or prior[i] is None:
            return None
        from npmo.calibration.workspace import shape_centre_offset

        du, dv = shape_centre_offset(self.problem.shapes[i])
        x, y, _r = prior[i]
        return (x + self.pad + du, y + self.pad + dv)

    def _seen_at_top_height(self, frame: DepthFrame, t_grid_cam: np.ndarray,
                            hm: HeightMap) -> tuple[np.ndarray, np.ndarray]:
        """What the pixel looking at an unobserved cell's centre at object height measured (extended-grid
        masks): ``free``, something farther away (the table in a shadow beside an object is hidden, the
        top of an object there would not be); ``hidden``, something nearer (behind a wall a top would
        be hidden too)."""
        e, c, pad = hm.size, self.workspace.cell_size, self.pad
        un = ~hm.observed & ~self.walls
        xs, ys = np.nonzero(un)
        out = np.zeros((e, e), dtype=bool)
        hidden = np.zeros((e, e), dtype=bool)
        if len(xs) == 0:
            return out, hidden
        pts = np.stack([(xs - pad + 0.5) * c, (ys - pad + 0.5) * c, np.full(len(xs), self.config.object_height_m)], 1)
        t_cam_grid = np.linalg.inv(t_grid_cam)
        cam = pts @ t_cam_grid[:3, :3].T + t_cam_grid[:3, 3]
        k = frame.intrinsics
        z = cam[:, 2]
        ok = z > 1e-3
        u = np.round(k.fx * cam[:, 0] / np.where(ok, z, 1) + k.cx).astype(np.int64)
        v = np.round(k.fy * cam[:, 1] / np.where(ok, z, 1) + k.cy).astype(np.int64)
        ok &= (u >= 0) & (u < k.width) & (v >= 0) & (v < k.height)
        d = np.zeros(len(xs))
        d[ok] = np.asarray(frame.depth)[v[ok], u[ok]]
        free = ok & (d > 0) & (d > z + self.config.free_margin_m)
        out[xs[free], ys[free]] = True
        behind = ok & (d > 0) & (d < z - self.config.free_margin_m)
        hidden[xs[behind], ys[behind]] = True
        return out, hidden

    def _match(self, hm: HeightMap, seg, prior, free=None, hidden=None):
        cfg = self.config.match
        f = hm.top_fraction
        maps = FitMaps(f, hm.observed, self.walls, self.margin, cfg.unobserved_weight, free, hidden, cfg.hidden_weight)
        labels = maps.padded(seg.labels, fill=-1)
        segs = list(seg.segments)
        f2 = [float(np.sum(np.where(seg.labels == s.label, f, 0.0) ** 2)) for s in segs]
        n = self.problem.num_objects
        costs = np.full((n, len(segs)), np.inf)
        rot_pens = [self._rotation_penalty(i, prior) for i in range(n)]
        pair_fits: dict[tuple[int, int], Fit] = {}
        for i, cands in enumerate(area_candidates(self.areas, segs, cfg)):
            tpl = self.templates[i]
            from npmo.calibration.workspace import shape_centre_offset

            du, dv = shape_centre_offset(self.problem.shapes[i])
            pc = self._prior_centre(i, prior)
            for k in cands:
                s = segs[k]
                start = (int(round(s.centroid[0] - du)), int(round(s.centroid[1] - dv)))
                # one object alone in a segment has the segment's second moments: only the rotations that do
                rots = tpl.rotations_like(s.moments) if s.area >= self.areas[i] - 0.5 else None
                fit = maps.fit(tpl, i, start, maps.F, labels, s.label, f2[k], rot_pen=rot_pens[i], rots=rots)
                pair_fits[(i, k)] = fit
                costs[i, k] = fit.cost
                if pc is not None:
                    costs[i, k] += cfg.prior_weight * math.hypot(s.centroid[0] - pc[0], s.centroid[1] - pc[1])
        prior_centres = [self._prior_centre(i, prior) for i in range(n)]
        accept = cfg.accept_frac * self.areas + cfg.accept_cells
        fits: dict[int, Fit] = {}
        for i, k in assign(costs, accept):
            fits[i] = pair_fits[(i, k)]
        # what the assigned objects leave unexplained
        top = np.where(seg.top_mask, f, 0.0).astype(np.float32)
        resid = top.copy()
        for fit in fits.values():
            self._subtract(resid, fit)
        # segments no single object explains: several touching objects, placed jointly
        used = {fit.region for fit in fits.values()}
        unassigned = [i for i in range(n) if i not in fits]
        # per such segment, the object sets whose areas add up to its own, each fitted jointly; then the
        # disjoint choice of sets (one or none per segment) that explains the most
        options: list[list[tuple[float, frozenset, list]]] = []
        for s in sorted((s for s in segs if s.label not in used), key=lambda s: -s.area):
            objs = [i for i in unassigned if self.areas[i] <= (1 + cfg.area_tol_frac) * s.area + cfg.area_tol_cells]
            if not objs:
                continue
            R0 = maps.padded(np.where((seg.labels == s.label) & hm.observed, f, 0.0).astype(np.float32))
            slack = 0.5 * self._unobserved_near(hm, s)
            subsets = area_subsets(self.areas, objs, s.area, cfg.subset_frac * s.area + cfg.subset_cells, slack,
                                   cfg.subsets_tried) or [objs]
            cand = self._cells_in(maps, s.bbox)(R0)
            opts = []
            for sub in subsets:
                total, pl = joint_fit(maps, self.templates, sub, R0, cand, prior_centres, self.centre_offsets, cfg, rot_pens)
                for q in pl:
                    q.fit.region = s.label
                if pl:
                    opts.append((total, frozenset(q.fit.obj for q in pl), pl))
            if opts:
                options.append(sorted(opts, key=lambda o: o[0]))
        for pl in self._choose_disjoint(options):
            fits[pl.fit.obj] = pl.fit
            unassigned.remove(pl.fit.obj)
            self._subtract(resid, pl.fit)
        region_labels, regions = residual_regions(resid, cfg)
        while unassigned and regions:
            rlab = maps.padded(region_labels, fill=-1)
            rF = maps.padded(np.where(hm.observed, resid, 0.0).astype(np.float32))
            best: tuple[float, Fit] | None = None
            region_cells = self._region_cells(region_labels, regions)
            for g in regions:
                if g.area < cfg.residual_min_cell:
                    continue
                x0, y0, x1, y1 = g.bbox
                for i in unassigned:
                    if self.areas[i] > (1 + cfg.area_tol_frac) * g.area + cfg.area_tol_cells + 0.5 * self._unobserved_near(hm, g):
                        continue
                    tpl = self.templates[i]
                    from npmo.calibration.workspace import shape_centre_offset

                    du, dv = shape_centre_offset(self.problem.shapes[i])
                    cells = np.unique(np.floor(region_cells[g.label] + 0.5 - (du, dv)).astype(np.int64), axis=0)
                    fit = maps.fit(tpl, i, (0, 0), rF, rlab, g.label, 0.0, cells=cells, rot_pen=rot_pens[i])
                    gain = -fit.cost  # sum (2 c f - c^2) o over the region
                    seen = fit.visible * float((tpl.coverage[fit.r] ** 2).sum())
                    if seen <= 0 or gain < cfg.containment * seen or fit.visible < cfg.min_visible:
                        continue
                    fit.region = -1
                    pc = self._prior_centre(i, prior)
                    score = gain - (cfg.prior_weight * math.hypot(fit.x - pc[0], fit.y - pc[1]) if pc else 0.0)
                    if best is None or score > best[0]:
                        best = (score, fit)
            if best is None:
                break
            fit = best[1]
            # its mismatch against the whole observation, for confidence and residuals (the next pose's
            # cost on the same footing: it was as much worse in the region)
            mismatch = self._mismatch(maps, fit, resid)
            fit.cost, fit.second = mismatch, mismatch + (fit.second - fit.cost)
            fits[fit.obj] = fit
            unassigned.remove(fit.obj)
            self._subtract(resid, fit)
            region_labels, regions = residual_regions(resid, cfg)
        return fits, resid, regions, region_labels

    @staticmethod
    def _choose_disjoint(options: list[list[tuple[float, frozenset, list]]], budget: int = 4000) -> list:
        """One option or none per segment, no object in two, the lowest summed mismatch change
        (branch and bound, options cheapest first; ``budget`` nodes, then the best found)."""
        best_rest = [0.0] * (len(options) + 1)
        for k in range(len(options) - 1, -1, -1):
            best_rest[k] = best_rest[k + 1] + min(0.0, options[k][0][0])
        best: list = [0.0, []]
        nodes = 0

        def go(k: int, total: float, taken: frozenset, chosen: list) -> None:
            nonlocal nodes
            nodes += 1
            if total + best_rest[k] >= best[0] - 1e-9 or nodes > budget:
                return
            if k == len(options):
                best[0], best[1] = total, list(chosen)
                return
            for t, objs, pl in options[k]:
                if not (objs & taken):
                    go(k + 1, total + t, taken | objs, chosen + pl)
            go(k + 1, total, taken, chosen)

        go(0, 0.0, frozenset(), [])
        return best[1]

    @staticmethod
    def _cells_in(maps: FitMaps, bbox):
        """Candidate pose cells of a residual within ``bbox`` (extended grid): where it is still
        unexplained, and one cell around."""
        import cv2

        x0, y0, x1, y1 = bbox
        m, p = maps.margin, maps.p

        def cells(R: np.ndarray) -> np.ndarray:
            crop = R.reshape(p, p)[x0 + m - 1:x1 + m + 2, y0 + m - 1:y1 + m + 2] > 0.5
            grown = cv2.dilate(crop.astype(np.uint8), np.ones((3, 3), np.uint8))
            xs, ys = np.nonzero(grown)
            return np.stack([xs + x0 - 1, ys + y0 - 1], axis=1).astype(np.int64)

        return cells

    @staticmethod
    def _region_cells(region_labels: np.ndarray, regions) -> dict[int, np.ndarray]:
        """Per region, the cells where a body centre may lie: its cells and their 8 neighbours (centres, cell units)."""
        import cv2

        out = {}
        for g in regions:
            x0, y0, x1, y1 = g.bbox
            crop = np.pad(region_labels[x0:x1 + 1, y0:y1 + 1] == g.label, 1).astype(np.uint8)
            grown = cv2.dilate(crop, np.ones((3, 3), np.uint8))
            xs, ys = np.nonzero(grown)
            out[g.label] = np.stack([xs + x0 - 1 + 0.5, ys + y0 - 1 + 0.5], axis=1)
        return out

    def _unobserved_near(self, hm: HeightMap, g) -> float:
        x0, y0, x1, y1 = g.bbox
        e = hm.size
        sl = (slice(max(0, x0 - 3), min(e, x1 + 4)), slice(max(0, y0 - 3), min(e, y1 + 4)))
        return float(np.sum(~hm.observed[sl] & ~self.walls[sl]))

    def _footprint(self, i: int, pose: Pose) -> np.ndarray:
        """(K, 2) int64 grid cells of object i's footprint at ``pose``, sorted as ``footprint_cells``."""
        t = self.footprints[i]
        x, y, r = pose
        return t.offsets[r, : t.counts[r]] + (x, y)

    def _layout(self, poses: list[Pose]) -> Problem:
        """``problem.with_initial(poses)`` without its per-cell Python validation: the same checks of the
        initial footprints (inside the grid, off the walls, no overlap; first failure in the same order,
        same message) vectorised; the targets, walls and shapes were validated with the problem."""
        p = self.problem
        m = p.grid_size
        cells = [self._footprint(i, q) for i, q in enumerate(poses)]
        owner = np.repeat(np.arange(len(cells)), [len(c) for c in cells])
        allc = np.concatenate(cells, 0)
        inside = (allc[:, 0] >= 0) & (allc[:, 0] < m) & (allc[:, 1] >= 0) & (allc[:, 1] < m)
        flat = np.where(inside, allc[:, 0] * m + allc[:, 1], -1 - np.arange(len(allc)))
        wall = np.zeros(len(allc), dtype=bool)
        wall[inside] = self.walls_grid.ravel()[flat[inside]]
        _u, first, inv = np.unique(flat, return_index=True, return_inverse=True)
        seen_before = first[inv.ravel()] < np.arange(len(allc))
        bad = ~inside | wall | seen_before
        if np.any(bad):
            k = int(np.argmax(bad))
            i = int(owner[k])
            cell = (int(allc[k, 0]), int(allc[k, 1]))
            pose = [int(v) for v in poses[i]]
            if not inside[k]:
                raise ProblemError(f"{p.names[i]}: initial footprint at {pose} covers cell {cell} outside the {m} x {m} grid")
            if wall[k]:
                raise ProblemError(f"{p.names[i]}: initial footprint at {pose} covers wall cell {cell}")
            j = int(owner[first[inv.ravel()[k]]])
            raise ProblemError(f"{p.names[i]}: initial footprint at {pose} overlaps {p.names[j]} at cell {cell}")
        layout = object.__new__(Problem)
        for f in dataclasses.fields(Problem):
            object.__setattr__(layout, f.name, getattr(p, f.name))
        object.__setattr__(layout, "initial", tuple((int(x), int(y), int(r)) for x, y, r in poses))
        object.__setattr__(layout, "expert_actions", ())
        return layout

    def _cells(self, fit: Fit) -> tuple[np.ndarray, np.ndarray]:
        off, cov = self.templates[fit.obj].cells(fit.r)
        return off + (fit.x, fit.y), cov

    def _subtract(self, resid: np.ndarray, fit: Fit) -> None:
        cells, cov = self._cells(fit)
        e = resid.shape[0]
        ok = (cells[:, 0] >= 0) & (cells[:, 0] < e) & (cells[:, 1] >= 0) & (cells[:, 1] < e)
        c = cells[ok]
        resid[c[:, 0], c[:, 1]] = np.maximum(resid[c[:, 0], c[:, 1]] - cov[ok], 0.0)

    def _mismatch(self, maps: FitMaps, fit: Fit, resid: np.ndarray) -> float:
        """Squared mismatch of a fit placed in a residual region, over the model's own cells."""
        tpl = self.templates[fit.obj]
        rF = maps.padded(resid)
        cost, _idx, f, _c2o = maps.evaluate(tpl, np.array([fit.r]), np.array([[fit.x, fit.y]]), rF, None, 0)
        return float(cost[0, 0] + np.sum(f[0, 0] ** 2))

    # -- the result -------------------------------------------------------------------------------
    def _result(self, hm: HeightMap, seg, fits: dict[int, Fit], resid, regions, region_labels, prior) -> PerceptionResult:
        cfg = self.config
        p = self.problem
        m, pad = p.grid_size, self.pad
        c = self.workspace.cell_size
        diags: list[Diagnostic] = []
        objects: list[ObjectEstimate] = []
        poses: list[Pose | None] = []
        off_grid: list[int] = []
        unobserved = int(np.sum(~hm.grid_view(hm.observed) & ~hm.grid_view(self.walls)))
        for i in range(p.num_objects):
            tpl = self.templates[i]
            twins = tuple(p.names[j] for j in self.twins[i])
            fit = fits.get(i)
            if fit is None:
                objects.append(ObjectEstimate(i, p.names[i], None, 0.0, float("nan"), float("nan"),
                                              interchangeable_with=twins))
                poses.append(None)
                why = ("occluded or off the workspace" if unobserved >= 0.5 * tpl.area
                       else "nowhere on the workspace that the camera sees")
                diags.append(Diagnostic(DiagnosticKind.MISSING, f"{p.names[i]} not found ({why}; {unobserved} grid cells unobserved)",
                                        (p.names[i],)))
                continue
            preferred = prior[i][2] if prior is not None and prior[i] is not None else p.target[i][2]
            r = tpl.canonical_rotation(fit.r, preferred)
            pose = (fit.x - pad, fit.y - pad, r)
            quality = max(0.0, 1.0 - fit.cost / max(tpl.area, 1.0))
            margin = min(1.0, max(0.0, (fit.second - fit.cost) / 2.0))
            conf = quality * margin
            objects.append(ObjectEstimate(
                i, p.names[i], pose, conf, math.hypot(*fit.offset) * c, fit.cost * c * c,
                tpl.equivalent_rotations(r), twins, fit.region, fit.visible))
            poses.append(pose)
            cells = self._footprint(i, pose)
            out_mask = (cells[:, 0] < 0) | (cells[:, 0] >= m) | (cells[:, 1] < 0) | (cells[:, 1] >= m)
            if np.any(out_mask):
                off_grid.append(i)
                outside = tuple((int(x), int(y)) for x, y in cells[out_mask])
                diags.append(Diagnostic(DiagnosticKind.OFF_WORKSPACE,
                                        f"{p.names[i]} at {list(pose)} lies partly off the grid ({len(outside)} cells)",
                                        (p.names[i],), outside))
            if conf < cfg.low_confidence:
                diags.append(Diagnostic(DiagnosticKind.LOW_CONFIDENCE,
                                        f"{p.names[i]} at {list(pose)}: confidence {conf:.2f} (mismatch {fit.cost:.1f} cells, "
                                        f"next pose {fit.second - fit.cost:+.1f})", (p.names[i],), blocking=False))
        # several objects in one segment
        by_segment: dict[int, list[int]] = {}
        for i, fit in fits.items():
            cells, cov = self._cells(fit)
            e = seg.labels.shape[0]
            ok = (cells[:, 0] >= 0) & (cells[:, 0] < e) & (cells[:, 1] >= 0) & (cells[:, 1] < e) & (cov > 0.5)
            labs = seg.labels[cells[ok, 0], cells[ok, 1]]
            labs = labs[labs > 0]
            if labs.size:
                by_segment.setdefault(int(np.bincount(labs).argmax()), []).append(i)
        for lab, members in sorted(by_segment.items()):
            if len(members) > 1:
                names = tuple(p.names[i] for i in sorted(members))
                weak = [p.names[i] for i in members if objects[i].confidence < cfg.low_confidence]
                diags.append(Diagnostic(
                    DiagnosticKind.MERGED,
                    f"{', '.join(names)} touch (one segment); " + (f"split unsure for {', '.join(weak)}" if weak else "split resolved"),
                    names, blocking=bool(weak)))
        # what no object explains
        for g in regions:
            if g.area >= cfg.blob_min_area:
                ys = np.nonzero(region_labels == g.label)
                cells = tuple((int(x) - pad, int(y) - pad) for x, y in zip(*ys))
                h = float(np.nanmax(np.where(region_labels == g.label, hm.height, np.nan)))
                near = sorted({p.names[i] for i in by_segment.get(int(np.bincount(seg.labels[ys]).argmax()), [])}) \
                    if np.any(seg.labels[ys] > 0) else []
                diags.append(Diagnostic(
                    DiagnosticKind.UNEXPECTED_BLOB,
                    f"unexplained blob of {g.area * c * c * 1e4:.1f} cm^2 ({g.area:.1f} cells), up to {h * 1000:.0f} mm high, "
                    f"around cell {[int(round(g.centroid[0] - 0.5)) - pad, int(round(g.centroid[1] - 0.5)) - pad]}"
                    + (f", touching {', '.join(near)}" if near else ""), tuple(near), cells))
        present = sorted({tuple(sorted((i,) + self.twins[i])) for i in range(p.num_objects) if self.twins[i]})
        for group in present:
            diags.append(Diagnostic(DiagnosticKind.AMBIGUOUS_IDENTITY,
                                    f"{', '.join(p.names[i] for i in group)} have identical shapes: either may be either",
                                    tuple(p.names[i] for i in group), blocking=False))
        plane = hm.plane
        if not plane.fitted:
            diags.append(Diagnostic(DiagnosticKind.TABLE_PLANE, f"table plane not found ({plane.points} points near it); "
                                    "heights are above the calibrated plane", blocking=False))
        elif math.degrees(plane.tilt_rad) > cfg.plane_max_tilt_deg or abs(plane.height_at_origin_m) > cfg.plane_max_offset_m:
            diags.append(Diagnostic(DiagnosticKind.TABLE_PLANE,
                                    f"table plane {math.degrees(plane.tilt_rad):.2f} deg and {plane.height_at_origin_m * 1000:.1f} mm "
                                    "off the calibrated one: check the calibration"))
        layout = None
        occupancy = np.zeros((m, m), dtype=np.int8)
        for x, y in p.walls:
            occupancy[x, y] = 1
        if all(q is not None for q in poses) and not off_grid:
            try:
                layout = self._layout(poses)
            except ProblemError as exc:
                diags.append(Diagnostic(DiagnosticKind.INVALID_LAYOUT, f"perceived poses do not make a layout: {exc}",
                                        tuple(p.names)))
        for i, q in enumerate(poses):
            if q is None:
                continue
            cells = self._footprint(i, q)
            cells = cells[(cells[:, 0] >= 0) & (cells[:, 0] < m) & (cells[:, 1] >= 0) & (cells[:, 1] < m)]
            free = occupancy[cells[:, 0], cells[:, 1]] == 0
            occupancy[cells[free, 0], cells[free, 1]] = i + 2
        return PerceptionResult(tuple(objects), layout, tuple(diags), hm.plane, occupancy,
                                hm.grid_view(hm.height).copy())
