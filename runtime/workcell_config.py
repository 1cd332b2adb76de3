"""The real workcell's calibration, loaded and checked against the runtime configuration.

:func:`npmo.runtime.config.load_config` reads only the config file; this reads the calibration file
it names (``calibration_file``) and checks that it fits the workcell the config describes: the
camera mount near the drawings' (``mount``), the grid where it should be and the same grid
(``workspace``), intrinsics for the resolution the camera will stream (``camera``). A calibration
made with another mount, board placement or camera mode would misplace every push, so any
disagreement is a one-line :class:`CalibrationError` naming the calibration file, the config file,
what disagrees and by how much.
"""

from __future__ import annotations

import math
from collections.abc import Iterable

import numpy as np

from ..calibration.calibration_file import Calibration, require_calibration
from ..calibration.errors import CalibrationError
from ..calibration.transforms import pose_difference, pose_from_xyz_rpy
from .config import ConfigError, RuntimeConfig


def load_workcell_calibration(config: RuntimeConfig) -> Calibration:
    """The calibration named by a ur3 config, complete, plausible and agreeing with the config.

    Raises :class:`ConfigError` for a config without a calibration (backend sim) and
    :class:`CalibrationError` for a missing, invalid or disagreeing calibration file."""
    if config.backend != "ur3" or config.calibration_file is None:
        raise ConfigError(f"{config.source}: calibration_file: backend {config.backend} has no workcell calibration")
    calibration = require_calibration(config.calibration_file)
    check_calibration_fits(calibration, config)
    return calibration


def check_calibration_fits(cal: Calibration, config: RuntimeConfig) -> None:
    """Raise :class:`CalibrationError` where ``cal`` disagrees with ``config``'s mount, workspace or camera."""
    _check_mount(cal, config)
    _check_grid(cal, config)
    _check_intrinsics(cal, config)


def _fail(cal: Calibration, key: str, message: str) -> CalibrationError:
    return CalibrationError(f"{cal.path or '<calibration>'}: {key}: {message}")


def _mm(v: float) -> str:
    return f"{v * 1000:.1f} mm"


def _xyz(v: Iterable[float]) -> str:
    return "[" + ", ".join(f"{float(x):.4f}" for x in v) + "]"


def _check_mount(cal: Calibration, config: RuntimeConfig) -> None:
    m = config.mount_section()
    nominal = pose_from_xyz_rpy(m.nominal_xyz_m, np.radians(m.nominal_rpy_deg))
    dp, dr = pose_difference(cal.T_tool0_camera, nominal)
    if dp > m.tolerance_m:
        raise _fail(cal, "camera.T_tool0_camera",
                    f"the camera is at {_xyz(cal.T_tool0_camera[:3, 3])} m in tool0, {_mm(dp)} from "
                    f"{config.source}'s mount.nominal_xyz_m {_xyz(m.nominal_xyz_m)} (tolerance {_mm(m.tolerance_m)})")
    if math.degrees(dr) > m.tolerance_deg:
        raise _fail(cal, "camera.T_tool0_camera",
                    f"the camera is turned {math.degrees(dr):.1f} degrees from {config.source}'s mount.nominal_rpy_deg "
                    f"{list(m.nominal_rpy_deg)} (tolerance {m.tolerance_deg:g} degrees)")


def _check_grid(cal: Calibration, config: RuntimeConfig) -> None:
    w, ws = config.workspace_section(), cal.workspace
    origin = ws.T_base_grid[:3, 3]
    d = float(np.linalg.norm(origin - np.asarray(w.nominal_grid_origin_m)))
    if d > w.tolerance_m:
        raise _fail(cal, "workspace.T_base_grid",
                    f"the grid's origin is at {_xyz(origin)} m, {_mm(d)} from {config.source}'s "
                    f"workspace.nominal_grid_origin_m {_xyz(w.nominal_grid_origin_m)} (tolerance {_mm(w.tolerance_m)})")
    if ws.grid_size != w.grid_size:
        raise _fail(cal, "workspace.grid_size",
                    f"{ws.grid_size} cells, but {config.source}'s workspace.grid_size is {w.grid_size}")
    if not math.isclose(ws.cell_size, w.cell_size_m, rel_tol=1e-6, abs_tol=1e-9):
        raise _fail(cal, "workspace.cell_size_m",
                    f"{ws.cell_size:g} m, but {config.source}'s workspace.cell_size_m is {w.cell_size_m:g} m")


def _check_intrinsics(cal: Calibration, config: RuntimeConfig) -> None:
    c, cam = config.camera_section(), cal.camera
    if (cam.width, cam.height) != (c.width, c.height):
        raise _fail(cal, "camera.intrinsics",
                    f"for {cam.width} x {cam.height} px, but {config.source}'s camera streams {c.width} x {c.height} px")
