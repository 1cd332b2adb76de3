"""Hand-eye calibration of a camera on the flange: ``T_tool0_camera`` from flange poses and board views.

For view i the flange is at ``A_i = T_base_tool0`` and the camera sees the board at
``B_i = T_camera_board`` (PnP). The board is fixed on the table, so ``A_i X B_i = Y`` for every
view, with ``X = T_tool0_camera`` and ``Y = T_base_board`` unknown. The procedure:

1. refuse data that cannot determine X: too few views, or flange rotations all about one axis
   (then the translation along that axis is unobservable) or too small;
2. solve ``cv2.calibrateHandEye`` with each of its methods (Tsai, Park, Horaud, Andreff,
   Daniilidis); for each, ``Y`` is the mean of ``A_i X B_i``; keep the method whose (X, Y)
   reprojects the detected corners best (the most consistent);
3. refine X and Y (and the intrinsics, when they were calibrated from the same views) by
   minimising the reprojection error over all corners of all views (``scipy.optimize.least_squares``,
   soft-L1 loss at 1 px); a view whose residual stays above ``outlier_px`` is dropped once;
4. report residuals per view and the standard deviations of X from the fit's covariance; a fit
   whose median residual or X's uncertainty is too large is an error, not a calibration. The
   covariance treats corners as independent: errors shared by a view's corners (a flange pose
   read with joint noise) make it optimistic, by about 5x in simulation with the default noise.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .detection import BoardDetection, CameraModel
from .errors import CalibrationError
from .transforms import invert, make_pose, mean_pose, pose_difference, pose_from_vec

MIN_VIEWS = 6


def hand_eye_methods() -> dict[str, int]:
    import cv2

    return {
        "tsai": cv2.CALIB_HAND_EYE_TSAI,
        "park": cv2.CALIB_HAND_EYE_PARK,
        "horaud": cv2.CALIB_HAND_EYE_HORAUD,
        "andreff": cv2.CALIB_HAND_EYE_ANDREFF,
        "daniilidis": cv2.CALIB_HAND_EYE_DANIILIDIS,
    }


@dataclass(frozen=True)
class View:
    """One capture: where the flange was, what was detected, the board's pose by PnP."""

    T_base_tool0: np.ndarray
    detection: BoardDetection
    T_camera_board: np.ndarray
    index: int = 0  # the view's number in the plan (for reports)


@dataclass(frozen=True)
class SolverSettings:
    min_views: int = MIN_VIEWS
    min_rotation_deg: float = 10.0  # the largest relative flange rotation must exceed this
    min_axis_spread: float = 0.05  # second/first eigenvalue of the rotation axes' scatter
    outlier_px: float = 2.0  # a view whose RMS residual exceeds this is dropped once
    max_median_px: float = 1.0
    max_translation_std_mm: float = 0.5
    max_rotation_std_deg: float = 0.1


@dataclass(frozen=True)
class MethodResult:
    name: str
    T_tool0_camera: np.ndarray | None
    reprojection_rms_px: float  # with Y the mean of A_i X B_i
    board_spread_mm: float  # RMS distance of A_i X B_i from their mean
    board_spread_deg: float
    failure: str | None = None


@dataclass(frozen=True)
class ViewResidual:
    index: int
    corners: int
    rms_px: float
    max_px: float
    board_offset_mm: float  # A_i X B_i (this view's own PnP) from the fitted Y
    board_offset_deg: float


@dataclass(frozen=True)
class HandEyeSolution:
    T_tool0_camera: np.ndarray
    T_base_board: np.ndarray
    camera: CameraModel
    method: str  # the calibrateHandEye method the refinement started from
    methods: tuple[MethodResult, ...]
    per_view: tuple[ViewResidual, ...]
    dropped_views: tuple[tuple[int, str], ...]
    reprojection_px_median: float
    reprojection_px_rms: float
    reprojection_px_max: float
    translation_std_mm: float
    rotation_std_deg: float
    rotation_span_deg: float
    axis_spread: float
    intrinsics_refined: bool = False
    extra: dict = field(default_factory=dict)

    @property
    def views(self) -> int:
        return len(self.per_view)


# ---------------------------------------------------------------------------------------------
# Motion checks


def motion_diversity(flange_poses) -> tuple[float, float]:
    """(largest relative flange rotation in degrees, axis spread) of a set of flange poses.

    The axis spread is the second eigenvalue over the first of the angle-weighted scatter of the
    relative rotations' axes (flange frame): 0 when every rotation is about one axis."""
    rs = [np.asarray(t, dtype=float)[:3, :3] for t in flange_poses]
    scatter = np.zeros((3, 3))
    largest = 0.0
    from scipy.spatial.transform import Rotation

    for i in range(len(rs)):
        for j in range(i + 1, len(rs)):
            v = Rotation.from_matrix(rs[i].T @ rs[j]).as_rotvec()
            angle = float(np.linalg.norm(v))
            largest = max(largest, angle)
            if angle > math.radians(1.0):
                a = v / angle
                scatter += angle * angle * np.outer(a, a)
    w = np.sort(np.linalg.eigvalsh(scatter))[::-1]
    spread = float(w[1] / w[0]) if w[0] > 0 else 0.0
    return math.degrees(largest), spread


def check_motion(flange_poses, settings: SolverSettings = SolverSettings()) -> tuple[float, float]:
    """Raise :class:`CalibrationError` when the views cannot determine the mount; else return
    ``motion_diversity``."""
    n = len(flange_poses)
    if n < settings.min_views:
        raise CalibrationError(f"too few views: {n} usable, at least {settings.min_views} are needed")
    largest, spread = motion_diversity(flange_poses)
    if largest < settings.min_rotation_deg:
        raise CalibrationError(f"degenerate views: the flange turns at most {largest:.1f} degrees between views "
                               f"(at least {settings.min_rotation_deg:g} needed)")
    if spread < settings.min_axis_spread:
        raise CalibrationError(f"degenerate views: the flange rotations are all about one axis (axis spread "
                               f"{spread:.3f} < {settings.min_axis_spread:g}); tilt the camera about two different axes")
    return largest, spread


# ---------------------------------------------------------------------------------------------
# Solving


def _reprojection(X: np.ndarray, Y: np.ndarray, views: list[View], camera: CameraModel) -> list[np.ndarray]:
    """Per view, the (n,) pixel errors of the corners under X and Y."""
    out = []
    for v in views:
        t_cb = invert(X) @ invert(v.T_base_tool0) @ Y
        p = v.detection.object_points @ t_cb[:3, :3].T + t_cb[:3, 3]
        if np.any(p[:, 2] <= 0):
            out.append(np.full(len(p), 1e6))
            continue
        out.append(np.linalg.norm(camera.project(p) - v.detection.image_points, axis=1))
    return out


def _board_poses(X: np.ndarray, views: list[View]) -> list[np.ndarray]:
    return [v.T_base_tool0 @ X @ v.T_camera_board for v in views]


def _spread(poses: list[np.ndarray], centre: np.ndarray) -> tuple[float, float]:
    d = [pose_difference(p, centre) for p in poses]
    return (float(np.sqrt(np.mean([a * a for a, _ in d]))) * 1000.0, math.degrees(float(np.sqrt(np.mean([b * b for _, b in d])))))


def initial_estimates(views: list[View], camera: CameraModel) -> list[MethodResult]:
    """``cv2.calibrateHandEye`` with each method, scored by reprojection with its mean board pose."""
    import cv2

    r_g2b = [v.T_base_tool0[:3, :3] for v in views]
    t_g2b = [v.T_base_tool0[:3, 3].reshape(3, 1) for v in views]
    r_t2c = [v.T_camera_board[:3, :3] for v in views]
    t_t2c = [v.T_camera_board[:3, 3].reshape(3, 1) for v in views]
    out = []
    for name, flag in hand_eye_methods().items():
        try:
            r, t = cv2.calibrateHandEye(r_g2b, t_g2b, r_t2c, t_t2c, method=flag)
            X = make_pose(np.asarray(r, dtype=float), np.asarray(t, dtype=float).reshape(3))
            if not np.all(np.isfinite(X)):
                raise ValueError("non-finite result")
            # calibrateHandEye returns the rotation as given; make it exactly orthonormal
            u, _, vt = np.linalg.svd(X[:3, :3])
            X[:3, :3] = u @ vt
        except (cv2.error, ValueError, np.linalg.LinAlgError) as exc:
            out.append(MethodResult(name, None, math.inf, math.inf, math.inf, f"{type(exc).__name__}: {str(exc).splitlines()[0]}"))
            continue
        poses = _board_poses(X, views)
        Y = mean_pose(poses)
        errs = np.concatenate(_reprojection(X, Y, views, camera))
        mm, deg = _spread(poses, Y)
        out.append(MethodResult(name, X, float(np.sqrt(np.mean(errs**2))), mm, deg))
    return out


def _refine(X0: np.ndarray, Y0: np.ndarray, views: list[View], camera: CameraModel, refine_intrinsics: bool):
    from scipy.optimize import least_squares

    n_k = 4 if refine_intrinsics else 0
    k0 = np.array([camera.fx, camera.fy, camera.cx, camera.cy])
    A_inv = [invert(v.T_base_tool0) for v in views]
    obj = [v.detection.object_points for v in views]
    img = [v.detection.image_points for v in views]

    def unpack(p):
        X = X0 @ pose_from_vec(p[:6])
        Y = Y0 @ pose_from_vec(p[6:12])
        cam = camera
        if n_k:
            fx, fy, cx, cy = k0 + p[12:16]
            cam = CameraModel(camera.width, camera.height, fx, fy, cx, cy, camera.distortion)
        return X, Y, cam

    def residuals(p):
        X, Y, cam = unpack(p)
        x_inv = invert(X)
        res = []
        for a_inv, o, m in zip(A_inv, obj, img):
            t_cb = x_inv @ a_inv @ Y
            pc = o @ t_cb[:3, :3].T + t_cb[:3, 3]
            pc[:, 2] = np.maximum(pc[:, 2], 1e-6)
            res.append((cam.project(pc) - m).ravel())
        return np.concatenate(res)

    p0 = np.zeros(12 + n_k)
    fit = least_squares(residuals, p0, method="trf", loss="soft_l1", f_scale=1.0, x_scale="jac", max_nfev=200)
    X, Y, cam = unpack(fit.x)
    r = residuals(fit.x)
    jac = fit.jac
    dof = max(1, r.size - p0.size)
    sigma2 = float(r @ r) / dof
    jtj = jac.T @ jac
    if not np.all(np.isfinite(jtj)) or np.linalg.cond(jtj) > 1e14:
        raise CalibrationError("the refinement is ill-conditioned: the views do not determine the camera mount")
    cov = sigma2 * np.linalg.inv(jtj)
    rot_std = math.degrees(math.sqrt(max(0.0, float(np.trace(cov[:3, :3])))))
    trans_std = math.sqrt(max(0.0, float(np.trace(cov[3:6, 3:6])))) * 1000.0
    return X, Y, cam, trans_std, rot_std


def solve_hand_eye(views: list[View], camera: CameraModel, settings: SolverSettings = SolverSettings(),
                   refine_intrinsics: bool = False) -> HandEyeSolution:
    """Calibrate ``T_tool0_camera`` (and locate the board, ``T_base_board``) from ``views``."""
    views = list(views)
    largest, spread = check_motion([v.T_base_tool0 for v in views], settings)
    methods = initial_estimates(views, camera)
    ranked = sorted((m for m in methods if m.T_tool0_camera is not None), key=lambda m: m.reprojection_rms_px)
    if not ranked:
        raise CalibrationError("every calibrateHandEye method failed: " + "; ".join(f"{m.name}: {m.failure}" for m in methods))
    best = ranked[0]
    dropped: list[tuple[int, str]] = []
    X0 = best.T_tool0_camera
    assert X0 is not None  # ranked holds only the methods that gave an estimate
    Y0 = mean_pose(_board_poses(X0, views))
    while True:
        X, Y, cam, t_std, r_std = _refine(X0, Y0, views, camera, refine_intrinsics)
        errs = _reprojection(X, Y, views, cam)
        rms = [float(np.sqrt(np.mean(e**2))) for e in errs]
        worst = int(np.argmax(rms))
        if rms[worst] <= settings.outlier_px or dropped or len(views) - 1 < settings.min_views:
            break
        dropped.append((views[worst].index, f"RMS residual {rms[worst]:.2f} px > {settings.outlier_px:g} px"))
        views = views[:worst] + views[worst + 1:]
        largest, spread = check_motion([v.T_base_tool0 for v in views], settings)
        X0, Y0 = X, Y
    per_view = []
    for v, e in zip(views, errs):
        mm, rad = pose_difference(v.T_base_tool0 @ X @ v.T_camera_board, Y)
        per_view.append(ViewResidual(v.index, v.detection.count, float(np.sqrt(np.mean(e**2))), float(e.max()), mm * 1000.0,
                                     math.degrees(rad)))
    all_errs = np.concatenate(errs)
    solution = HandEyeSolution(
        T_tool0_camera=X, T_base_board=Y, camera=cam, method=best.name, methods=tuple(methods), per_view=tuple(per_view),
        dropped_views=tuple(dropped), reprojection_px_median=float(np.median(all_errs)),
        reprojection_px_rms=float(np.sqrt(np.mean(all_errs**2))), reprojection_px_max=float(all_errs.max()),
        translation_std_mm=t_std, rotation_std_deg=r_std, rotation_span_deg=largest, axis_spread=spread,
        intrinsics_refined=refine_intrinsics,
    )
    if solution.reprojection_px_median > settings.max_median_px:
        raise CalibrationError(f"not a trustworthy calibration: median reprojection error {solution.reprojection_px_median:.2f} px "
                               f"> {settings.max_median_px:g} px (is the board flat and fixed, the camera in focus?)")
    if t_std > settings.max_translation_std_mm or r_std > settings.max_rotation_std_deg:
        raise CalibrationError(f"not a trustworthy calibration: the mount's uncertainty {t_std:.2f} mm / {r_std:.3f} deg exceeds "
                               f"{settings.max_translation_std_mm:g} mm / {settings.max_rotation_std_deg:g} deg; use more or more "
                               "varied views")
    return solution


__all__ = ["View", "SolverSettings", "MethodResult", "ViewResidual", "HandEyeSolution", "solve_hand_eye",
           "check_motion", "motion_diversity", "initial_estimates", "hand_eye_methods", "MIN_VIEWS"]
