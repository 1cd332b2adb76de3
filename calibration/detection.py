"""Finding the ChArUco board in an image (OpenCV ``CharucoDetector``) and its pose (``solvePnP``).

``CameraModel`` is the pinhole camera the calibration works with: size, focal lengths, principal
point (pixel-centre convention: the first pixel's centre is (0, 0)) and OpenCV distortion
coefficients (none for a camera that reports rectified images).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .board import BoardSpec
from .errors import CalibrationError
from .transforms import make_pose

MIN_PNP_CORNERS = 6


@dataclass(frozen=True)
class CameraModel:
    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float
    distortion: tuple[float, ...] = ()  # OpenCV order: k1, k2, p1, p2[, k3[, k4, k5, k6]]

    def __post_init__(self) -> None:
        if self.width < 1 or self.height < 1 or not (self.fx > 0 and self.fy > 0):
            raise ValueError("camera size and focal lengths must be positive")
        if len(self.distortion) not in (0, 4, 5, 8):
            raise ValueError("distortion needs 0, 4, 5 or 8 coefficients")
        object.__setattr__(self, "distortion", tuple(float(v) for v in self.distortion))

    @classmethod
    def from_intrinsics(cls, k, distortion=()) -> "CameraModel":
        """From any object with ``width, height, fx, fy, cx, cy`` (e.g. the drivers' CameraIntrinsics)."""
        return cls(int(k.width), int(k.height), float(k.fx), float(k.fy), float(k.cx), float(k.cy), tuple(distortion))

    def matrix(self) -> np.ndarray:
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    def dist(self) -> np.ndarray:
        return np.asarray(self.distortion if self.distortion else (0.0, 0.0, 0.0, 0.0), dtype=float)

    def project(self, points_camera: np.ndarray) -> np.ndarray:
        """(n, 3) points in the optical frame to (n, 2) pixels (distortion applied)."""
        p = np.asarray(points_camera, dtype=float).reshape(-1, 3)
        x = p[:, 0] / p[:, 2]
        y = p[:, 1] / p[:, 2]
        if self.distortion:
            d = list(self.distortion) + [0.0] * (8 - len(self.distortion))
            k1, k2, p1, p2, k3, k4, k5, k6 = d
            r2 = x * x + y * y
            radial = (1 + k1 * r2 + k2 * r2**2 + k3 * r2**3) / (1 + k4 * r2 + k5 * r2**2 + k6 * r2**3)
            x, y = (x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x),
                    y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y)
        return np.column_stack([self.fx * x + self.cx, self.fy * y + self.cy])


@dataclass(frozen=True)
class BoardDetection:
    """The chessboard corners found in one image: their ids, pixels and board-frame points."""

    ids: np.ndarray  # (n,) int
    image_points: np.ndarray  # (n, 2) pixels
    object_points: np.ndarray  # (n, 3) board frame, m
    markers: int  # ArUco markers found

    @property
    def count(self) -> int:
        return int(len(self.ids))


def _detector(board: BoardSpec):
    import cv2

    params = cv2.aruco.CharucoParameters()
    params.minMarkers = 1  # a corner counts when one adjacent marker is seen
    detector_params = cv2.aruco.DetectorParameters()
    detector_params.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_NONE  # the chessboard corners are refined instead
    return cv2.aruco.CharucoDetector(board.cv_board(), params, detector_params)


def detect_board(image: np.ndarray, board: BoardSpec) -> BoardDetection:
    """The board's corners in an RGB (H, W, 3) or greyscale (H, W) uint8 image (possibly none)."""
    import cv2

    img = np.asarray(image)
    if img.ndim == 3:
        img = cv2.cvtColor(np.ascontiguousarray(img), cv2.COLOR_RGB2GRAY)
    if img.dtype != np.uint8:
        raise ValueError("expected a uint8 image")
    corners, ids, _, marker_ids = _detector(board).detectBoard(img)
    markers = 0 if marker_ids is None else int(len(marker_ids))
    if corners is None or ids is None or len(ids) == 0:
        return BoardDetection(np.zeros(0, dtype=int), np.zeros((0, 2)), np.zeros((0, 3)), markers)
    ids = np.asarray(ids, dtype=int).reshape(-1)
    pts = np.asarray(corners, dtype=float).reshape(-1, 2)
    # Sub-pixel refinement on the chessboard saddle points (the detector's interpolation is coarse).
    win = 5
    refined = cv2.cornerSubPix(img, pts.astype(np.float32).reshape(-1, 1, 2), (win, win), (-1, -1),
                               (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_COUNT, 50, 1e-3))
    pts = refined.reshape(-1, 2).astype(float)
    order = np.argsort(ids)
    return BoardDetection(ids[order], pts[order], board.corners()[ids[order]], markers)


def board_pose(detection: BoardDetection, camera: CameraModel) -> tuple[np.ndarray, np.ndarray]:
    """``T_camera_board`` by PnP (IPPE for a plane, then Levenberg-Marquardt), and the per-corner
    reprojection errors (n,) in pixels."""
    import cv2

    if detection.count < MIN_PNP_CORNERS:
        raise CalibrationError(f"only {detection.count} board corners; at least {MIN_PNP_CORNERS} are needed for a pose")
    obj = detection.object_points.astype(np.float64)
    img = detection.image_points.astype(np.float64)
    k, d = camera.matrix(), camera.dist()
    ok, rvecs, tvecs, _ = cv2.solvePnPGeneric(obj, img, k, d, flags=cv2.SOLVEPNP_IPPE)
    if not ok or not len(rvecs):
        raise CalibrationError("solvePnP found no board pose")
    best = None
    for rv, tv in zip(rvecs, tvecs):
        rv, tv = cv2.solvePnPRefineLM(obj, img, k, d, rv.copy(), tv.copy())
        t = make_pose(cv2.Rodrigues(rv)[0], tv.reshape(3))
        err = reprojection_errors(t, detection, camera)
        if t[2, 3] > 0 and (best is None or np.sqrt(np.mean(err**2)) < np.sqrt(np.mean(best[1] ** 2))):
            best = (t, err)
    if best is None:
        raise CalibrationError("solvePnP put the board behind the camera")
    return best


def reprojection_errors(T_camera_board: np.ndarray, detection: BoardDetection, camera: CameraModel) -> np.ndarray:
    """Distance (px) between each detected corner and its projection under ``T_camera_board``."""
    p = detection.object_points @ T_camera_board[:3, :3].T + T_camera_board[:3, 3]
    return np.linalg.norm(camera.project(p) - detection.image_points, axis=1)


def calibrate_intrinsics(detections: list[BoardDetection], width: int, height: int,
                         distortion_terms: int = 5) -> tuple[CameraModel, float]:
    """Intrinsics (and ``distortion_terms`` of 0, 4 or 5 distortion coefficients) from several views
    of the board (``cv2.calibrateCamera``); returns the model and its RMS reprojection error (px)."""
    import cv2

    usable = [d for d in detections if d.count >= MIN_PNP_CORNERS]
    if len(usable) < 4:
        raise CalibrationError(f"intrinsics need at least 4 views with {MIN_PNP_CORNERS}+ corners, {len(usable)} have them")
    obj = [d.object_points.astype(np.float32) for d in usable]
    img = [d.image_points.astype(np.float32).reshape(-1, 1, 2) for d in usable]
    f0 = 0.5 * width / np.tan(np.deg2rad(30))  # a guess; the solver moves it
    k0 = np.array([[f0, 0, (width - 1) / 2], [0, f0, (height - 1) / 2], [0, 0, 1]])
    flags = cv2.CALIB_USE_INTRINSIC_GUESS
    if distortion_terms == 0:
        flags |= cv2.CALIB_FIX_K1 | cv2.CALIB_FIX_K2 | cv2.CALIB_FIX_K3 | cv2.CALIB_ZERO_TANGENT_DIST
    elif distortion_terms == 4:
        flags |= cv2.CALIB_FIX_K3
    elif distortion_terms != 5:
        raise ValueError("distortion_terms must be 0, 4 or 5")
    rms, k, dist, _, _ = cv2.calibrateCamera(obj, img, (width, height), k0, np.zeros(5), flags=flags)
    dist = np.asarray(dist, dtype=float).reshape(-1)[: max(distortion_terms, 0)]
    model = CameraModel(width, height, float(k[0, 0]), float(k[1, 1]), float(k[0, 2]), float(k[1, 2]),
                        tuple(dist) if distortion_terms else ())
    return model, float(rms)


def board_in_view(T_camera_board: np.ndarray, board: BoardSpec, camera: CameraModel, margin_px: float) -> bool:
    """Whether every corner of the board's outline projects inside the image, ``margin_px`` from its edges."""
    p = board.outline() @ T_camera_board[:3, :3].T + T_camera_board[:3, 3]
    if np.any(p[:, 2] <= 0.05):
        return False
    uv = camera.project(p)
    return bool(np.all(uv[:, 0] >= margin_px) and np.all(uv[:, 0] <= camera.width - 1 - margin_px)
                and np.all(uv[:, 1] >= margin_px) and np.all(uv[:, 1] <= camera.height - 1 - margin_px))


__all__ = ["CameraModel", "BoardDetection", "detect_board", "board_pose", "reprojection_errors",
           "calibrate_intrinsics", "board_in_view", "MIN_PNP_CORNERS"]
