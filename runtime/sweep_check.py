"""Execution's knowledge of rigid bodies: the volume a push sweeps, checked before the arm moves.

The grid world's rules let footprints touch and turn past each other by the cell; a rigid body
turned 15-30 deg next to a neighbour sweeps its corners into it. Before a push is executed, the
pushed body (its true size: each outer face ``body_inset_m`` inside its cells, as the parts are)
is swept along the push as the arm moves it: the pressed point travels straight between the path's
poses while the body turns about it. Every point of the body, in steps no point moves more than
half the raster's resolution, is tested against a fine raster of the obstacles: the other bodies
at their continuous poses where perception gave them (else their grid poses) and the walls, each
grown by ``clearance_m``. Points already inside an obstacle at the start (perception's noise, a
neighbour touching) are not counted against the push. The rules in ``grid-world.md`` stay as they
are: this only refuses pushes a rigid body cannot make.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

import numpy as np

from npmo.calibration.continuous_pose import ContinuousPose, of_grid_pose, rotate_xy
from npmo.policies.footprint import ROTATION_BINS
from npmo.policies.problem import Problem

RESOLUTION_M = 0.00025  # the obstacle raster's pixel
FILL_SPACING_M = 0.7 * RESOLUTION_M  # between the points that fill an obstacle's raster (no holes)


@dataclass(frozen=True)
class SweepHit:
    """Where a sweep first runs into something: the path pose it was heading for and what it hit."""

    path_index: int
    obstacle: str  # an object's name, or "a wall"

    def describe(self, name: str) -> str:
        return f"{name} would sweep into {self.obstacle} on the way to path pose {self.path_index}"


class SweepChecker:
    def __init__(self, problem: Problem, cell_size: float, clearance_m: float, body_inset_m: float = 0.0003):
        if clearance_m < 0 or body_inset_m < 0:
            raise ValueError("the sweep's clearance and the bodies' inset must not be negative")
        self.problem, self.c = problem, cell_size
        self.clearance_m = clearance_m
        self.size_px = int(math.ceil(problem.grid_size * cell_size / RESOLUTION_M))
        self._body_points = [self._points(shape, body_inset_m) for shape in problem.shapes]
        # The swept outline is one more pixel inside: a body ending against a wall or a neighbour,
        # as every slide does by the rules (0.3 mm and 0.6 mm apart), is not a hit by quantisation.
        self._outlines = [self._points(shape, body_inset_m + RESOLUTION_M, outline_only=True) for shape in problem.shapes]
        walls = np.zeros((self.size_px, self.size_px), np.int16)
        self._paint(walls, self._wall_points(), 1, clearance_m)
        self._walls = walls > 0
        self._cached: tuple | None = None

    # -- geometry ------------------------------------------------------------------------------
    def _points(self, shape, inset: float, outline_only: bool = False) -> np.ndarray:
        """(n, 2) sample points of a body in its frame (origin at the centre of its cells' bounding
        box), its outer faces ``inset`` inside its cells: every cell filled, or (``outline_only``)
        only the outer faces (enough for a sweep in fine steps: nothing gets inside unseen)."""
        cells = {(int(a), int(b)) for a, b in shape}
        arr = np.asarray(sorted(cells), dtype=float)
        centre = (arr.min(axis=0) + arr.max(axis=0)) / 2.0
        half = self.c / 2
        k = max(2, int(math.ceil(self.c / FILL_SPACING_M)) + 1)
        line = np.linspace(-half, half, k)
        out = []
        for a, b in sorted(cells):
            # each side moved in by the inset where it is an outer face
            lo_a = -half + (inset if (a - 1, b) not in cells else 0.0)
            hi_a = half - (inset if (a + 1, b) not in cells else 0.0)
            lo_b = -half + (inset if (a, b - 1) not in cells else 0.0)
            hi_b = half - (inset if (a, b + 1) not in cells else 0.0)
            xs, ys = np.clip(line, lo_a, hi_a), np.clip(line, lo_b, hi_b)
            if outline_only:
                sides = [np.c_[np.full(k, lo_a), ys] if (a - 1, b) not in cells else None,
                         np.c_[np.full(k, hi_a), ys] if (a + 1, b) not in cells else None,
                         np.c_[xs, np.full(k, lo_b)] if (a, b - 1) not in cells else None,
                         np.c_[xs, np.full(k, hi_b)] if (a, b + 1) not in cells else None]
                local = np.concatenate([p for p in sides if p is not None] or [np.zeros((0, 2))])
            else:
                local = np.stack(np.meshgrid(xs, ys, indexing="ij"), axis=-1).reshape(-1, 2)
            out.append((np.array([a, b]) - centre) * self.c + local)
        return np.concatenate(out)

    def _wall_points(self) -> np.ndarray:
        if not self.problem.walls:
            return np.zeros((0, 2))
        half = self.c / 2
        k = max(2, int(math.ceil(self.c / FILL_SPACING_M)) + 1)
        grid = np.linspace(-half, half, k)
        local = np.stack(np.meshgrid(grid, grid, indexing="ij"), axis=-1).reshape(-1, 2)
        cells = (np.asarray(self.problem.walls, dtype=float) + 0.5) * self.c
        return (cells[:, None, :] + local[None]).reshape(-1, 2)

    @staticmethod
    def _placed(points: np.ndarray, x: float, y: float, yaw: float) -> np.ndarray:
        c, s = math.cos(yaw), math.sin(yaw)
        return points @ np.array([[c, s], [-s, c]]) + (x, y)

    def _pixels(self, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        ij = np.floor(xy / RESOLUTION_M).astype(np.int64)
        return ij[:, 0], ij[:, 1]

    def _paint(self, labels: np.ndarray, points: np.ndarray, label: int, grow: float) -> None:
        """Set ``label`` on the free pixels of ``labels`` under ``points``, grown by ``grow`` (m)
        (dilated in the points' own window, not the whole raster)."""
        import cv2

        if len(points) == 0:
            return
        radius = int(math.ceil(grow / RESOLUTION_M))
        i, j = self._pixels(points)
        i0, j0 = max(0, int(i.min()) - radius), max(0, int(j.min()) - radius)
        i1, j1 = min(self.size_px, int(i.max()) + radius + 1), min(self.size_px, int(j.max()) + radius + 1)
        if i0 >= i1 or j0 >= j1:
            return
        window = np.zeros((i1 - i0, j1 - j0), np.uint8)
        ok = (i >= i0) & (i < i1) & (j >= j0) & (j < j1)
        window[i[ok] - i0, j[ok] - j0] = 1
        if radius:
            window = np.asarray(cv2.dilate(window, cv2.getStructuringElement(cv2.MORPH_ELLIPSE,
                                                                             (2 * radius + 1, 2 * radius + 1))))
        region = labels[i0:i1, j0:j1]
        region[(window > 0) & (region == 0)] = label

    def obstacles(self, layout: Sequence[Sequence[int]], continuous: Sequence[ContinuousPose | None] | None) -> np.ndarray:
        """The label raster of a layout: -1 a wall, 1 + i body i grown by the clearance, 0 free (where
        two grown bodies overlap, in the strip between touching ones, the first keeps the pixel).
        The last layout's is kept: every candidate path and every refused push of one decision
        shares it."""
        key = (np.asarray(layout, dtype=np.int64).tobytes(),
               None if continuous is None else tuple(None if q is None else (q.x_m, q.y_m, q.yaw_deg) for q in continuous))
        if self._cached is not None and self._cached[0] == key:
            return self._cached[1]
        labels = np.where(self._walls, -1, 0).astype(np.int16)
        for i in range(self.problem.num_objects):
            self._paint(labels, self._placed(self._body_points[i], *self._pose_of(i, layout, continuous)), i + 1,
                        self.clearance_m)
        self._cached = (key, labels)
        return labels

    # -- the check -----------------------------------------------------------------------------
    def first_hit(self, obj: int, grid_path: np.ndarray, press_point_m: tuple[float, float],
                  layout: Sequence[Sequence[int]], continuous: Sequence[ContinuousPose | None] | None = None
                  ) -> SweepHit | None:
        """The first obstacle the body of ``obj`` would sweep into along ``grid_path`` ((k, 3) grid
        poses, pressed at ``press_point_m`` in its frame) with the others where ``layout`` (and,
        where given, ``continuous``) has them; None when the sweep is clear."""
        labels = self.obstacles(layout, continuous)
        body = self._outlines[obj]
        track = [self._pose_of_grid(obj, p) for p in np.asarray(grid_path)]
        own = obj + 1
        start = self._label(self._placed(body, *track[0]), labels)
        body = body[(start == 0) | (start == own)]  # points already inside something are not counted
        for k in range(1, len(track)):
            for xy in self._substeps(body, track[k - 1], track[k], press_point_m):
                hit = self._label(xy, labels)
                touched = np.flatnonzero((hit != 0) & (hit != own))
                if touched.size:
                    which = int(hit[touched[0]])
                    return SweepHit(k, "a wall" if which < 0 else self.problem.names[which - 1])
        return None

    def _label(self, xy: np.ndarray, labels: np.ndarray) -> np.ndarray:
        """The raster's label under each point (0 off the raster: the grid's edge is perception's)."""
        i, j = self._pixels(xy)
        ok = (i >= 0) & (i < self.size_px) & (j >= 0) & (j < self.size_px)
        return np.where(ok, labels[np.where(ok, i, 0), np.where(ok, j, 0)], 0)

    def _substeps(self, body: np.ndarray, a: tuple[float, float, float], b: tuple[float, float, float],
                  press: tuple[float, float]):
        """The body's points from pose ``a`` to ``b``: the pressed point straight, the yaw linear."""
        turn = (b[2] - a[2] + math.pi) % (2 * math.pi) - math.pi
        pa = np.array(a[:2]) + rotate_xy(press, a[2])
        pb = np.array(b[:2]) + rotate_xy(press, a[2] + turn)
        reach = float(np.max(np.linalg.norm(body - press, axis=1))) if len(body) else 0.0
        travel = float(np.linalg.norm(pb - pa)) + abs(turn) * reach
        n = max(1, int(math.ceil(travel / (RESOLUTION_M / 2))))
        for s in range(1, n + 1):
            f = s / n
            yaw = a[2] + f * turn
            centre = pa + f * (pb - pa) - rotate_xy(press, yaw)
            yield self._placed(body, float(centre[0]), float(centre[1]), yaw)

    def _pose_of_grid(self, i: int, pose) -> tuple[float, float, float]:
        p = of_grid_pose(self.problem.shapes[i], (int(pose[0]), int(pose[1]), int(pose[2]) % ROTATION_BINS), self.c)
        return (p.x_m, p.y_m, math.radians(p.yaw_deg))

    def _pose_of(self, i: int, layout, continuous) -> tuple[float, float, float]:
        q = continuous[i] if continuous is not None else None
        if q is not None:
            return (q.x_m, q.y_m, math.radians(q.yaw_deg))
        return self._pose_of_grid(i, layout[i])
