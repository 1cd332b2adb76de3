"""From a depth frame to per-cell evidence over the workspace grid (compiled per-pixel passes: kernels.py).

Deprojection: a pixel (u, v) with planar depth z is the camera-frame point ``z (xn, yn, 1)`` with
``xn = (u - cx) / fx``, ``yn = (v - cy) / fy``; the grid frame is ``T_grid_cam = T_base_grid^-1
T_base_cam``. Because ``xn`` depends on the column only and ``yn`` on the row only, each output
coordinate (grid x, grid y in cells, height above the fitted table) is ``z * (a_col + b_row) + c``:
one broadcast add, one multiply and one add per pixel and coordinate.

Steep pixels: the side faces of objects and walls deproject onto the cells' borders, where they
would make a free cell next to a tall face look occupied. A pixel whose height differs from its
image neighbours' by more than ``steep_m`` per sample is a face (or an edge), and neither counts
as table nor as top. Missing (invalid) neighbours do not count in that range: the camera drops most
pixels at a depth edge, and a top pixel beside a dropped one is still a top pixel (on a bar one
cell wide, about five pixels across, that keeps three rows rather than one). A pixel between two
missing neighbours on opposite sides is dropped, though: nothing shows it lies on a surface (a lone
sample of a face between dropped edges looks flat). What is left is binned into an *extended*
grid: the workspace grid plus ``pad`` cells on every side (to see objects pushed off it), with per
cell the count of flat points, the count of those higher than ``top_height_m`` (the top fraction
``f``) and their mean height.

Heights: the thresholds follow the objects' height ``h`` and the walls' (``for_heights``): a top is
a point above ``h / 2``; beside a wall, points above midway from an object's top to a wall's are
the wall's face.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property, lru_cache

import numpy as np

from npmo.drivers.types import CameraIntrinsics

from .kernels import BinLimits, GridProjection, PixelHeights, affine_image, bin_flat_points, median_step
from .table_plane import PlaneFitConfig, TablePlane, fit_table_plane


# The workcell's objects and walls (sim_backend SceneConfig.object_height and wall_height): every
# height threshold of perception is derived from these two (PerceptionConfig.for_object_height).
OBJECT_HEIGHT_M = 0.015
WALL_HEIGHT_M = 0.05


@dataclass(frozen=True)
class HeightMapConfig:
    stride: int = 1  # use every stride-th pixel in both directions
    plane_stride: int = 8  # pixels (of the full frame) between the plane fit's samples
    # The three heights below follow the objects' and walls' heights (see for_heights); the defaults
    # are for the workcell's (OBJECT_HEIGHT_M, WALL_HEIGHT_M).
    top_height_m: float = OBJECT_HEIGHT_M / 2  # a point this high above the table is on something (half an object)
    steep_slope_m: float = 0.0015  # half the height range over a pixel's 3 x 3 marking a face or edge (at least)
    steep_sigmas: float = 5.0  # and at least this many times the frame's depth noise (estimated from the frame)
    pad: int = 6  # cells of table beyond each grid edge
    min_points: int = 3  # a cell with fewer flat points is unobserved
    # things up to this high above the extended grid are binned: the tallest (walls), and a fifth more
    max_height_m: float = 1.2 * max(OBJECT_HEIGHT_M, WALL_HEIGHT_M)
    # next to a wall, points this high are its face or top edge, not an object: midway from an object's top to a wall's
    wall_face_m: float = (OBJECT_HEIGHT_M + WALL_HEIGHT_M) / 2

    @classmethod
    def for_heights(cls, object_height_m: float, wall_height_m: float = WALL_HEIGHT_M, **kw) -> "HeightMapConfig":
        """The height thresholds for objects ``object_height_m`` tall beside walls ``wall_height_m`` tall
        (the other settings from ``kw``, else the defaults)."""
        return cls(top_height_m=object_height_m / 2, max_height_m=1.2 * max(object_height_m, wall_height_m),
                   wall_face_m=(object_height_m + wall_height_m) / 2, **kw)


@dataclass(frozen=True)
class HeightMap:
    """Per-cell evidence on the extended grid ``(M + 2 pad)^2``; cell (i, j) of the grid is (i + pad, j + pad)."""

    counts: np.ndarray  # (E, E) float32: flat points
    top: np.ndarray  # (E, E) float32: flat points above top_height_m
    pad: int
    grid_size: int
    plane: TablePlane
    min_points: int
    _top_bins: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int32), repr=False)
    _top_heights: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.float32), repr=False)
    _hsum: np.ndarray | None = field(default=None, repr=False)  # (E * E,) summed heights of the top points

    @property
    def size(self) -> int:
        return self.counts.shape[0]

    @property
    def observed(self) -> np.ndarray:
        return self.counts >= self.min_points

    @cached_property
    def top_fraction(self) -> np.ndarray:
        """Fraction of a cell's flat points that are on top of something (0 where unobserved)."""
        out = np.zeros_like(self.counts)
        np.divide(self.top, self.counts, out=out, where=self.observed)
        return out

    @cached_property
    def height(self) -> np.ndarray:
        """(E, E) float32: mean height above the table of each cell's top points (nan where none)."""
        e = self.size
        hsum = self._hsum if self._hsum is not None else np.bincount(self._top_bins, weights=self._top_heights, minlength=e * e)
        top = self.top.ravel()
        with np.errstate(invalid="ignore", divide="ignore"):
            out = np.where(top > 0, hsum / np.maximum(top, 1), np.nan)
        return out.reshape(e, e).astype(np.float32)

    def grid_view(self, a: np.ndarray) -> np.ndarray:
        """The (M, M) part of an extended-grid array that is the workspace grid."""
        p, m = self.pad, self.grid_size
        return a[p:p + m, p:p + m]


@lru_cache(maxsize=8)
def _normalised_coords(intr: CameraIntrinsics, stride: int) -> tuple[np.ndarray, np.ndarray]:
    u = np.arange(0, intr.width, stride, dtype=np.float64)
    v = np.arange(0, intr.height, stride, dtype=np.float64)
    xn = (u - intr.cx) / intr.fx
    yn = (v - intr.cy) / intr.fy
    xn.setflags(write=False)
    yn.setflags(write=False)
    return xn, yn


def camera_to_grid(T_base_grid: np.ndarray, T_base_cam: np.ndarray) -> np.ndarray:
    """``T_grid_cam``."""
    return np.linalg.solve(np.asarray(T_base_grid, dtype=float), np.asarray(T_base_cam, dtype=float))


def deproject(depth: np.ndarray, intr: CameraIntrinsics, T_grid_cam: np.ndarray, stride: int = 1) -> np.ndarray:
    """Valid pixels (every ``stride``-th) as (N, 3) points in the grid frame, metres."""
    d = np.asarray(depth)[::stride, ::stride].astype(np.float64)
    xn, yn = _normalised_coords(intr, stride)
    rows, cols = np.nonzero(d > 0)
    z = d[rows, cols]
    cam = np.stack([xn[cols] * z, yn[rows] * z, z], axis=1)
    return cam @ T_grid_cam[:3, :3].T + T_grid_cam[:3, 3]


def image_window(intr: CameraIntrinsics, T_grid_cam: np.ndarray, lo: tuple[float, float], hi: tuple[float, float],
                 z_range: tuple[float, float]) -> tuple[int, int, int, int]:
    """Pixel rows and columns ``(r0, r1, c0, c1)`` that can see the grid-frame box ``lo..hi`` x ``z_range``
    (the whole frame where part of the box lies behind the camera)."""
    corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in z_range])
    t_cam_grid = np.linalg.inv(T_grid_cam)
    cam = corners @ t_cam_grid[:3, :3].T + t_cam_grid[:3, 3]
    if np.any(cam[:, 2] <= 1e-3):
        return 0, intr.height, 0, intr.width
    u = intr.fx * cam[:, 0] / cam[:, 2] + intr.cx
    v = intr.fy * cam[:, 1] / cam[:, 2] + intr.cy
    c0 = int(np.clip(np.floor(u.min()) - 2, 0, intr.width))
    c1 = int(np.clip(np.ceil(u.max()) + 3, 0, intr.width))
    r0 = int(np.clip(np.floor(v.min()) - 2, 0, intr.height))
    r1 = int(np.clip(np.ceil(v.max()) + 3, 0, intr.height))
    return r0, r1, c0, c1


def build_height_map(depth: np.ndarray, intr: CameraIntrinsics, T_grid_cam: np.ndarray, cell_size: float,
                     grid_size: int, cfg: HeightMapConfig = HeightMapConfig(),
                     plane_cfg: PlaneFitConfig = PlaneFitConfig(), near_walls: np.ndarray | None = None) -> HeightMap:
    """Fit the table, then bin the frame's flat points into the extended grid.

    Only the pixels that can see the extended grid (up to ``max_height_m`` above it) are read.
    ``near_walls`` (extended grid, optional): cells beside a wall, where points higher than
    ``wall_face_m`` are the wall's face and top edge (their central difference straddles the edge,
    so the steep test misses them) and are dropped.
    """
    import cv2

    cv2.setNumThreads(1)
    depth = np.asarray(depth)
    if depth.shape != (intr.height, intr.width):
        raise ValueError(f"depth frame is {depth.shape[1]} x {depth.shape[0]}, intrinsics say {intr.width} x {intr.height}")
    plane = fit_table_plane(deproject(depth, intr, T_grid_cam, cfg.plane_stride), plane_cfg)
    s = cfg.stride
    e = grid_size + 2 * cfg.pad
    side = e * cell_size
    lo = (-cfg.pad * cell_size, -cfg.pad * cell_size)
    r0, r1, c0, c1 = image_window(intr, T_grid_cam, lo, (lo[0] + side, lo[1] + side), (-0.01, cfg.max_height_m))
    r0, c0 = -(-r0 // s) * s, -(-c0 // s) * s  # on the stride's lattice
    xn_all, yn_all = _normalised_coords(intr, s)
    xn, yn = xn_all[c0 // s: -(-c1 // s)], yn_all[r0 // s: -(-r1 // s)]
    z = np.ascontiguousarray(depth[r0:r1:s, c0:c1:s], dtype=np.float32)
    if z.shape[0] < 3 or z.shape[1] < 3:
        empty = np.zeros((e, e), dtype=np.float32)
        return HeightMap(empty, empty.copy(), cfg.pad, grid_size, plane, cfg.min_points)
    rot, t = T_grid_cam[:3, :3], T_grid_cam[:3, 3]
    n, d0 = plane.normal, plane.offset
    inv_c = 1.0 / cell_size

    def coefs(row: np.ndarray, const: float):
        return ((row[1] * yn + row[2]).astype(np.float32), (row[0] * xn).astype(np.float32), np.float32(const))

    ah, bh, ch = coefs(n @ rot, float(n @ t + d0))
    h = affine_image(ah, bh, z, ch)
    # the flatness limit follows the frame's noise: the median step between neighbouring valid pixels
    # (mostly table) is 0.95 sigma; a flat 3 x 3 spans under ~5 sigma
    med = median_step(h, z, 8)
    sigma = med / 0.954 if med >= 0 else 0.0
    lim = np.float32(max(cfg.steep_slope_m * 2 * s, cfg.steep_sigmas * sigma))
    # steep: the height range over each pixel's valid 3 x 3 neighbours is big (a face, or a pixel beside
    # an edge, also one whose central difference straddles it, spans more than a flat top's noise);
    # invalid pixels, and those between two invalid ones, are dropped. Counts per cell: flat points
    # below the top height, above it, and above the wall-face height too (dropped beside walls), in
    # one compiled pass.
    ax, bx, cx = coefs(rot[0] * inv_c, t[0] * inv_c + cfg.pad)
    ay, by, cy = coefs(rot[1] * inv_c, t[1] * inv_c + cfg.pad)
    nw = np.zeros(e * e, dtype=np.bool_) if near_walls is None else np.ascontiguousarray(near_walls, dtype=np.bool_).ravel()
    bins = bin_flat_points(PixelHeights(h, z), GridProjection(ax, bx, cx, ay, by, cy, e),
                           BinLimits(lim, np.float32(cfg.top_height_m), np.float32(cfg.wall_face_m), nw))
    top_count = bins.top + bins.tall
    counts = bins.low + top_count
    shape = (e, e)
    return HeightMap(counts.reshape(shape).astype(np.float32), top_count.reshape(shape).astype(np.float32),
                     cfg.pad, grid_size, plane, cfg.min_points, _hsum=bins.height_sum)
