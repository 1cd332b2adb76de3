"""One view's pixels as evidence for the sub-cell fit: where the camera saw a surface at an object
top's height (support), where it saw lower than that (free), and the colour class of each top pixel.

Per pixel of the window that sees the extended grid, the height above the fitted table of the
surface the pixel measured (the same deprojection as ``height_map``). Ray reasoning at the top
plane: a pixel whose surface lies within ``tolerance`` of the objects' height says "a top is here";
one that lies lower says "the ray crossed the top plane here unobstructed: no top here"; one that
lies higher (a wall, the tool) or is invalid or steep (a face, an edge: its 3 x 3 spans more than a
flat surface's noise) says nothing. The support image is blurred by about a pixel, which fills the
camera's scattered dropouts and makes the fit's score vary smoothly below the pixel.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from npmo.drivers.types import DepthFrame

from .color_classes import UNKNOWN, ColorClasses, without_hue
from .height_map import HeightMapConfig, _normalised_coords, image_window
from .kernels import affine_image, median_step
from .subcell_kernels import ViewStack
from .table_plane import TablePlane

BLUR_SIGMA_PX = 0.8  # Gaussian blur of the support image (pixels)
TOP_SIGMAS = 3.5  # a surface within this many depth-noise sigmas of the objects' height is a top
MIN_TOP_TOLERANCE_M = 0.002  # but within at least this (the noise is estimated from the frame)
TOP_TOLERANCE_SHARE = 0.4  # and at most this share of the objects' height


@dataclass(frozen=True)
class ViewEvidence:
    support: np.ndarray  # (H, W) float32 0..1 over the window
    free: np.ndarray  # (H, W) float32 0..1
    classes: np.ndarray  # (H, W) int8 colour class of top pixels (UNKNOWN elsewhere or without colour)
    origin: tuple[int, int]  # the window's first row and column in the frame
    intrinsics: tuple[float, float, float, float]  # fx, fy, cx, cy
    T_cam_grid: np.ndarray  # (4, 4)
    plane: TablePlane
    has_color: bool
    class_votes: np.ndarray  # (E, E, C) int32: per extended-grid cell, its top pixels of each colour class
    top_points: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))  # (N, 2) top pixels, grid frame (m)
    top_classes: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int8))  # (N,) their colour classes
    # per extended-grid cell (E, E): its eroded top pixels, and those of them without a hue (a
    # two-colour part's core, where a part shows it on top); zero without colour
    top_votes: np.ndarray = field(default_factory=lambda: np.zeros((0, 0), np.int32))
    hueless_votes: np.ndarray = field(default_factory=lambda: np.zeros((0, 0), np.int32))


def top_tolerance(object_height_m: float, depth_sigma_m: float) -> float:
    """How far from the objects' height a surface is still a top: a few times the depth noise, at
    least ``MIN_TOP_TOLERANCE_M``, at most ``TOP_TOLERANCE_SHARE`` of the height."""
    return min(TOP_TOLERANCE_SHARE * object_height_m, max(MIN_TOP_TOLERANCE_M, TOP_SIGMAS * depth_sigma_m))


def _steep(h: np.ndarray, valid: np.ndarray, limit: float) -> np.ndarray:
    """Pixels whose valid 3 x 3 neighbours' heights span more than ``limit``."""
    import cv2

    kernel = np.ones((3, 3), np.uint8)
    high = cv2.dilate(np.where(valid, h, -1e3).astype(np.float32), kernel)
    low = cv2.erode(np.where(valid, h, 1e3).astype(np.float32), kernel)
    return (high - low) > limit


def view_evidence(frame: DepthFrame, T_grid_cam: np.ndarray, plane: TablePlane, grid_size: int, cell_size: float,
                  object_height_m: float, height_cfg: HeightMapConfig, colors: ColorClasses | None) -> ViewEvidence:
    """The evidence images of one frame over the window that can see the extended grid."""
    import cv2

    intr = frame.intrinsics
    pad = height_cfg.pad
    side = (grid_size + 2 * pad) * cell_size
    lo = (-pad * cell_size, -pad * cell_size)
    r0, r1, c0, c1 = image_window(intr, T_grid_cam, lo, (lo[0] + side, lo[1] + side), (-0.01, height_cfg.max_height_m))
    z = np.ascontiguousarray(np.asarray(frame.depth)[r0:r1, c0:c1], dtype=np.float32)
    xn_all, yn_all = _normalised_coords(intr, 1)
    xn, yn = xn_all[c0:c1], yn_all[r0:r1]
    rot, t = T_grid_cam[:3, :3], T_grid_cam[:3, 3]
    nr = plane.normal @ rot
    h = affine_image((nr[1] * yn + nr[2]).astype(np.float32), (nr[0] * xn).astype(np.float32), z,
                     np.float32(plane.normal @ t + plane.offset))
    valid = z > 0
    med = median_step(h, z, 8) if z.size else -1.0
    sigma = med / 0.954 if med >= 0 else 0.0
    steep = _steep(h, valid, max(height_cfg.steep_slope_m * 2, height_cfg.steep_sigmas * sigma))
    flat = valid & ~steep
    tol = top_tolerance(object_height_m, sigma)
    at_top = valid & (np.abs(h - object_height_m) <= tol)
    # a top pixel is one whose valid neighbours are all at a top's height too: this drops the pixel on
    # each edge of a top alike (beside the table beyond it, and beside the upper rows of a visible side
    # face, whose heights come within the tolerance), so the support is centred on the top
    top = at_top & cv2.erode((at_top | ~valid).astype(np.uint8), np.ones((3, 3), np.uint8)).astype(bool)
    below = flat & (h < object_height_m - tol)
    blur = (0, 0)
    support = cv2.GaussianBlur(top.astype(np.float32), blur, BLUR_SIGMA_PX)
    # free stays sharp: blurred, it would reach into a top across the one-pixel steep band on the side
    # away from the camera but not across the visible side face on the near side, and pull every
    # fit toward the camera by a fraction of a pixel
    free = below.astype(np.float32)
    classes = np.full(z.shape, UNKNOWN, dtype=np.int8)
    has_color = frame.color is not None and colors is not None and colors.count > 0
    e = grid_size + 2 * pad
    votes = np.zeros((e, e, colors.count if colors is not None else 0), dtype=np.int32)
    # the pixels at a top's height, where they lie on the grid (once: colour votes count them all,
    # the sub-cell fit the eroded tops among them)
    rows, cols = np.nonzero(at_top)
    depth = z[rows, cols].astype(np.float64)
    cam = np.stack([xn[cols] * depth, yn[rows] * depth, depth], axis=1)
    points = cam @ T_grid_cam[:2, :3].T + T_grid_cam[:2, 3]
    eroded = top[rows, cols]
    top_votes = np.zeros((e, e, 1), dtype=np.int32)
    hueless_votes = np.zeros((e, e, 1), dtype=np.int32)
    if has_color:
        assert colors is not None and frame.color is not None
        rgb = np.asarray(frame.color)[r0:r1, c0:c1]
        found = colors.classify(rgb[rows, cols])
        classes[rows, cols] = np.where(eroded, found, UNKNOWN)
        _add_votes(votes, points, found, cell_size, pad)
        # inside the tops only (their edges blend with the table in the colour image)
        hueless = without_hue(rgb[rows, cols])
        _add_votes(top_votes, points[eroded], np.zeros(int(eroded.sum()), np.int8), cell_size, pad)
        _add_votes(hueless_votes, points[eroded & hueless], np.zeros(int((eroded & hueless).sum()), np.int8), cell_size, pad)
    return ViewEvidence(support, free, classes, (r0, c0), (intr.fx, intr.fy, intr.cx, intr.cy),
                        np.linalg.inv(T_grid_cam), plane, has_color, votes, points[eroded],
                        classes[rows[eroded], cols[eroded]].copy(), top_votes[:, :, 0], hueless_votes[:, :, 0])


def _add_votes(votes: np.ndarray, points: np.ndarray, found: np.ndarray, cell_size: float, pad: int) -> None:
    """Count each classified top pixel (grid-frame ``points``, classes ``found``) for its class in the
    extended-grid cell it sees (in place)."""
    keep = found >= 0
    grid, found = points[keep], found[keep]
    cells = np.floor(grid / cell_size).astype(np.int64) + pad
    e = votes.shape[0]
    inside = (cells[:, 0] >= 0) & (cells[:, 0] < e) & (cells[:, 1] >= 0) & (cells[:, 1] < e)
    c = votes.shape[2]
    flat = (cells[inside, 0] * e + cells[inside, 1]) * c + found[inside].astype(np.int64)
    votes += np.bincount(flat, minlength=e * e * c).reshape(votes.shape).astype(np.int32)


def stack_views(views: list[ViewEvidence], top_height_m: float) -> ViewStack:
    """The views as the kernel's table (images padded to the largest window)."""
    rows = max(v.support.shape[0] for v in views)
    cols = max(v.support.shape[1] for v in views)
    n = len(views)
    support = np.zeros((n, rows, cols), np.float32)
    free = np.zeros((n, rows, cols), np.float32)
    classes = np.full((n, rows, cols), UNKNOWN, np.int8)
    for k, v in enumerate(views):
        r, c = v.support.shape
        support[k, :r, :c], free[k, :r, :c], classes[k, :r, :c] = v.support, v.free, v.classes
    points = np.concatenate([v.top_points for v in views]).astype(np.float64).reshape(-1, 2)
    point_classes = np.concatenate([v.top_classes for v in views]).astype(np.int8)
    order = np.argsort(points[:, 0], kind="stable")
    return ViewStack(
        support, free, classes,
        np.array([v.support.shape for v in views], dtype=np.int64),
        np.array([v.origin for v in views], dtype=np.float64),
        np.array([v.intrinsics for v in views], dtype=np.float64),
        np.ascontiguousarray(np.array([v.T_cam_grid[:3, :3] for v in views], dtype=np.float64)),
        np.ascontiguousarray(np.array([v.T_cam_grid[:3, 3] for v in views], dtype=np.float64)),
        np.array([[*v.plane.normal, v.plane.offset] for v in views], dtype=np.float64),
        float(top_height_m), np.ascontiguousarray(points[order]), np.ascontiguousarray(point_classes[order]),
        1.0 / n)
