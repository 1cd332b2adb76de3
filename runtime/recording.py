"""Session recording: one rerun file (.rrd) per session of the perceive-plan-execute cycle.

:class:`SessionRecorder` takes plain numpy arrays and dicts (it knows none of the cycle's classes)
and writes as it goes through a rerun file sink; ``npmo replay`` (:mod:`npmo.runtime.replay`) reads
the file back or opens it in the viewer.

What lies where in the file (entity paths; "static" is shown on every timeline):

| entity | what | timelines |
|---|---|---|
| ``world`` | the robot base frame, REP 103 (x forward, y left, z up) | static |
| ``world/grid`` | the grid's outline on the table | static |
| ``world/camera`` | the camera's pose ``T_base_cam`` (optical frame: x right, y down, z forward) | cycle, wall_time |
| ``world/camera/depth`` | pinhole intrinsics + depth image (metres) | cycle, wall_time |
| ``world/camera/depth/color`` | the colour aligned to the depth (RGB), where the frame has one | cycle, wall_time |
| ``world/points`` | the depth frame's points in the base frame (subsampled, <= ~20k) | cycle, wall_time |
| ``world/action/path`` | the push path in the base frame | cycle, wall_time |
| ``world/tcp/commanded``, ``world/tcp/measured`` | TCP paths | cycle, wall_time |
| ``world/robot`` | the UR3 from its URDF (links static; ``world/robot/joints/*`` pose it) | static, arm_time |
| ``layout/{target,perceived,predicted}`` | layouts as RGB images (row = grid x), ``.../path`` the push | cycle, wall_time |
| ``cycle/transitions`` | text log ``SOURCE -> TARGET: reason`` | cycle (once started), wall_time |
| ``action`` | text log ``push NAME (object k) PRIMITIVE, n cells`` + its values | cycle, wall_time |
| ``joints/q0`` .. ``joints/q5`` | joint angles (rad) | arm_time (s) |
| ``timings/<stage>`` | seconds per stage | cycle, wall_time |
| ``session/cycle`` | one row per started cycle | cycle, wall_time |
| ``session/info``, ``session/summary`` | text documents + ``json`` (machine-readable) | static |

The file is flushed at every cycle boundary (and on a transition into ``FAULT``, and at the summary),
so a process that dies mid-session leaves a file readable up to its last flush. A file without
``session/summary`` is an interrupted session. Use a recorder from one thread at a time.
"""

from __future__ import annotations

import colorsys
import functools
import json
import logging
import math
import os
import re
import time
import uuid
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from .robot_view import log_joint_angles, log_pose, log_robot_model

logger = logging.getLogger(__name__)
LIVE_PORT = 9876  # rerun's default: the port the spawned viewer listens on
LIVE_START_S = 30.0  # a viewer not listening by then (software rendering starts slowly) is not waited for
MAX_POINTS = 20_000  # points logged per depth frame (a regular pixel stride keeps it under this)
N_JOINTS = 6
FAULT_STATE = "FAULT"
_STAGE_NAME = re.compile(r"^[A-Za-z0-9_\-]+$")
_LAYOUTS = ("target", "perceived", "predicted")
TABLE_POINT_RGB = (120, 120, 120)
_TEXT_LOG_LEVEL = {"DEBUG": rr.TextLogLevel.DEBUG, "INFO": rr.TextLogLevel.INFO, "WARNING": rr.TextLogLevel.WARN,
                   "ERROR": rr.TextLogLevel.ERROR, "CRITICAL": rr.TextLogLevel.CRITICAL}
DEFAULT_BOX_HEIGHT_M = 0.01  # the layouts' boxes in the 3-D view where the session does not say its parts' height
# perceived: what the camera saw, solid; target and predicted: outlines around it
_BOX_FILL = {"perceived": rr.components.FillMode.Solid, "target": rr.components.FillMode.MajorWireframe,
             "predicted": rr.components.FillMode.DenseWireframe}
MAX_LAYOUT_OBJECTS = 25  # classes named without a scene's names (a recorder given none): the paper's N
Rgb = tuple[int, int, int]

# Layout colours: free white, walls grey, object k a stable colour of its own.
FREE_RGB = (255, 255, 255)
WALL_RGB = (110, 110, 110)
_OBJECT_RGB = (
    (31, 119, 180), (255, 127, 14), (44, 160, 44), (214, 39, 40), (148, 103, 189),
    (140, 86, 75), (227, 119, 194), (188, 189, 34), (23, 190, 207), (255, 187, 120),
)
PATH_RGB = (0, 0, 0)
COMMANDED_RGB = (255, 160, 0)
MEASURED_RGB = (0, 170, 255)
GRID_RGB = (90, 90, 90)


def object_colour(k: int) -> tuple[int, int, int]:
    """Object ``k``'s colour (the same in every layout, every cycle and every session)."""
    if k < len(_OBJECT_RGB):
        return _OBJECT_RGB[k]
    hue = (k * 0.618033988749895) % 1.0  # golden-ratio steps keep later colours apart
    r, g, b = colorsys.hsv_to_rgb(hue, 0.65, 0.85)
    return int(r * 255), int(g * 255), int(b * 255)


def layout_codes(layout: np.ndarray) -> np.ndarray:
    """(M, M) layout codes (0 free, 1 wall, k + 2 object k), checked, as uint16 class ids."""
    grid = np.asarray(layout)
    if grid.ndim != 2 or grid.shape[0] != grid.shape[1] or not np.issubdtype(grid.dtype, np.integer):
        raise ValueError(f"a layout must be an (M, M) integer grid, got {grid.dtype} {grid.shape}")
    if grid.size and (grid.min() < 0 or grid.max() > 0xFFFF):
        raise ValueError("layout codes must be 0..65535 (0 free, 1 wall, k + 2 object k)")
    return grid.astype(np.uint16)


def layout_annotations(objects: Sequence[tuple[str, Rgb]]) -> rr.AnnotationContext:
    """The layouts' classes: free, wall, and each object by its name and colour (the scene's own
    where given, else :func:`object_colour`; objects past ``objects`` as "object k")."""
    classes = [rr.AnnotationInfo(id=0, label="free", color=FREE_RGB), rr.AnnotationInfo(id=1, label="wall", color=WALL_RGB)]
    named = list(objects)
    for k in range(max(len(named), MAX_LAYOUT_OBJECTS)):
        name, colour = named[k] if k < len(named) else (f"object {k}", object_colour(k))
        classes.append(rr.AnnotationInfo(id=k + 2, label=str(name), color=tuple(int(c) for c in colour)))
    return rr.AnnotationContext(classes)


def layout_rgb(layout: np.ndarray) -> np.ndarray:
    """(M, M) layout codes (0 free, 1 wall, k + 2 object k) to an (M, M, 3) uint8 image."""
    grid = layout_codes(layout)
    top = int(grid.max()) if grid.size else 1
    lut = np.array([FREE_RGB, WALL_RGB] + [object_colour(k) for k in range(max(top - 1, 0))], dtype=np.uint8)
    return lut[grid]


def blueprint() -> rrb.Blueprint:
    """The views the file opens with: the workcell in 3D, the layouts, the logs, the time series."""
    layouts = rrb.Horizontal(*(rrb.Spatial2DView(origin=f"layout/{name}", name=name) for name in _LAYOUTS))
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Vertical(
                # the depth image has its own view: in 3-D its false-colour cloud would hide the objects,
                # which the height-coloured points and the layouts' boxes show
                rrb.Spatial3DView(origin="world", contents=["+ $origin/**", "- $origin/camera/depth"],
                                  name="workcell (base frame)"),
                rrb.Horizontal(
                    rrb.TimeSeriesView(origin="timings", name="stage times (s)"),
                    rrb.TimeSeriesView(origin="joints", name="joints (rad, arm_time)"),
                ),
                row_shares=[3, 2],
            ),
            rrb.Vertical(
                layouts,
                rrb.Horizontal(
                    rrb.Spatial2DView(origin="world/camera/depth", contents=["$origin"], name="depth"),
                    rrb.Spatial2DView(origin="world/camera/depth", contents=["$origin/color"], name="colour"),
                ),
                rrb.TextLogView(origin="/", contents=["cycle/transitions", "action", "session/error"],
                                name="transitions, actions, errors"),
                rrb.Tabs(
                    rrb.TextDocumentView(origin="session/info", name="session"),
                    rrb.TextDocumentView(origin="session/summary", name="summary"),
                ),
                row_shares=[2, 2, 2, 1],
            ),
            column_shares=[3, 2],
        ),
        rrb.TimePanel(timeline="cycle"),
        collapse_panels=False,
    )


def _timed(method):
    """Add the method's own time to ``seconds_spent`` (the "record" stage)."""

    @functools.wraps(method)
    def wrapper(self, *args, **kwargs):
        t0 = time.perf_counter()
        try:
            return method(self, *args, **kwargs)
        finally:
            self.seconds_spent += time.perf_counter() - t0

    return wrapper


class SessionRecorder:
    """Write one session to ``path`` (a new .rrd file) as it runs.

    >>> with SessionRecorder("s.rrd", session_info={...}, T_base_grid=T, cell_size=0.02, grid_size=64) as rec:
    ...     rec.start_cycle(1); rec.transition("PERCEIVE", "PLAN", "layout estimated"); ...
    ...     rec.summary({"outcome": "done", "cycles": 1})

    ``seconds_spent`` is the recorder's own running time so far (every call, the flushes included).
    """

    def __init__(self, path: str | os.PathLike, *, session_info: dict, T_base_grid: np.ndarray, cell_size: float,
                 grid_size: int, application_id: str = "npmo", objects: Sequence[tuple[str, Rgb]] = (),
                 object_height_m: float = DEFAULT_BOX_HEIGHT_M, robot_model: bool = True, live_viewer: bool = False):
        t0 = time.perf_counter()
        self.seconds_spent = 0.0
        self.path = Path(path)
        self._closed = True
        self._live = False
        T = _pose(T_base_grid, "T_base_grid")
        if not cell_size > 0 or int(grid_size) < 1:
            raise ValueError(f"cell size ({cell_size}) and grid size ({grid_size}) must be positive")
        try:  # claim the name atomically: an existing file is never overwritten
            os.close(os.open(self.path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o644))
        except FileExistsError:
            raise FileExistsError(f"{self.path} exists; choose another recording file (nothing is overwritten)") from None
        try:
            self._rec = rr.RecordingStream(application_id, recording_id=uuid.uuid4())
            if not rr.is_enabled(self._rec):  # what self._rec.is_enabled() calls; rerun's types reject that form
                raise RuntimeError("rerun logging is disabled (the RERUN environment variable); no session is recorded")
            if live_viewer:  # the file, and a native viewer spawned beside it that shows the session as it runs
                from .rerun_cli import rerun_executable

                viewer = rerun_executable()
                if viewer is None:
                    raise RuntimeError("no rerun viewer executable (rerun-sdk's `rerun`) to show the session live")
                rr.spawn(port=LIVE_PORT, connect=False, executable_path=viewer, hide_welcome_screen=True)
                self._live = _port_open(LIVE_PORT, LIVE_START_S)
            if self._live:
                self._rec.set_sinks(rr.FileSink(str(self.path)), rr.GrpcSink(f"rerun+http://127.0.0.1:{LIVE_PORT}/proxy"),
                                    default_blueprint=blueprint())
            else:
                if live_viewer:
                    logger.warning("the rerun viewer did not start within %.0f s; recording to the file only", LIVE_START_S)
                self._rec.save(self.path, default_blueprint=blueprint())
        except BaseException:
            self.path.unlink(missing_ok=True)  # the name claimed above, still empty
            raise
        self._closed = False
        self._cycle: int | None = None
        self._wall = time.time()
        rec = self._rec
        rec.send_recording_name(self.path.stem)
        rec.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, rr.TransformAxes3D(0.1), static=True)
        side = float(cell_size) * int(grid_size)
        corners = np.array([[0, 0, 0], [side, 0, 0], [side, side, 0], [0, side, 0], [0, 0, 0]], dtype=float)
        rec.log("world/grid", rr.LineStrips3D([_apply(T, corners)], colors=[GRID_RGB], radii=0.002), static=True)
        info = dict(session_info)
        info.setdefault("cell_size_m", float(cell_size))
        info.setdefault("grid_size", int(grid_size))
        rec.log("session/info", rr.TextDocument(_markdown("Session", info), media_type=rr.MediaType.MARKDOWN),
                _values(info), static=True)
        annotations = layout_annotations(objects)  # the layouts' class ids: names and colours
        rec.log("layout", annotations, static=True)
        # the same layouts as boxes on the table: a frame whose axes are the grid's, in metres
        rec.log("world/grid_frame", rr.Transform3D(translation=T[:3, 3], mat3x3=T[:3, :3]), annotations, static=True)
        self._cell_size, self._box_height, self._T_base_grid = float(cell_size), float(object_height_m), T
        self._robot_model = robot_model
        if robot_model:  # the UR3 from its URDF (about 2 MB of meshes, once), posed by ``motion``
            log_robot_model(rec)
        self._flush()
        self.seconds_spent += time.perf_counter() - t0

    # -- context manager -------------------------------------------------------------------------
    def __enter__(self) -> SessionRecorder:
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is not None and not self._closed:
            self._log_error(f"session ended by {exc_type.__name__}: {exc}")
        self.close()

    # -- the cycle ---------------------------------------------------------------------------------
    @_timed
    def start_cycle(self, cycle: int) -> None:
        """Flush what the last cycle logged, then stamp what follows with ``cycle`` and now."""
        self._check_open()
        self._flush()
        self._cycle = int(cycle)
        self._wall = time.time()
        self._stamp()
        self._rec.log("session/cycle", rr.AnyValues(number=self._cycle, started_unix_s=self._wall))

    @_timed
    def transition(self, source: str, target: str, reason: str) -> None:
        """Log ``SOURCE -> TARGET: reason`` (flushed at once when the target is ``FAULT``)."""
        self._check_open()
        self._stamp()
        level = rr.TextLogLevel.ERROR if target == FAULT_STATE else (
            rr.TextLogLevel.WARN if target in ("RECOVER", "PAUSED") else rr.TextLogLevel.INFO)
        self._rec.log("cycle/transitions", rr.TextLog(f"{source} -> {target}: {reason}", level=level))
        if target == FAULT_STATE:
            self._flush()

    @_timed
    def depth(self, depth_m: np.ndarray, fx: float, fy: float, cx: float, cy: float, T_base_cam: np.ndarray,
              color: np.ndarray | None = None) -> None:
        """The camera's pose, intrinsics and depth image, the colour aligned to it (``color``, RGB
        uint8 of the depth's size, where the frame has one) and the frame's points in the base frame."""
        self._check_open()
        depth = np.asarray(depth_m, dtype=np.float32)
        if depth.ndim != 2:
            raise ValueError(f"a depth frame must be (H, W) metres, got {depth.shape}")
        h, w = depth.shape
        image = None if color is None else np.asarray(color)
        if image is not None and (image.dtype != np.uint8 or image.shape != (h, w, 3)):
            raise ValueError(f"a depth frame's colour must be ({h}, {w}, 3) uint8 RGB, got {image.dtype} {image.shape}")
        T = _pose(T_base_cam, "T_base_cam")
        self._stamp()
        rec = self._rec
        rec.log("world/camera", rr.Transform3D(translation=T[:3, 3], mat3x3=T[:3, :3]))
        rec.log("world/camera/depth",
                rr.Pinhole(focal_length=[float(fx), float(fy)], principal_point=[float(cx), float(cy)], width=w, height=h,
                           image_plane_distance=0.1),
                rr.DepthImage(depth, meter=1.0))
        if image is not None:  # in the depth's image plane (the same pinhole: colour aligned to depth)
            rec.log("world/camera/depth/color", rr.Image(image, color_model="RGB"))
        points = depth_points(depth, fx, fy, cx, cy, T)
        above_table = (points - self._T_base_grid[:3, 3]) @ self._T_base_grid[:3, 2]
        rec.log("world/points", rr.Points3D(points, colors=_height_colours(above_table), radii=0.0015))

    @_timed
    def layouts(self, *, target: np.ndarray, perceived: np.ndarray | None = None,
                predicted: np.ndarray | None = None) -> None:
        """The layouts as segmentation images at ``layout/<name>`` (row index = grid x, column =
        grid y; class 0 free, 1 wall, k + 2 object k, named and coloured by the session's
        annotation context, so the viewer names the object under the cursor)."""
        self._check_open()
        images = {name: layout_codes(grid) for name, grid in zip(_LAYOUTS, (target, perceived, predicted))
                  if grid is not None}
        self._stamp()
        for name, codes in images.items():
            self._rec.log(f"layout/{name}", rr.SegmentationImage(codes))
            self._rec.log(f"world/grid_frame/{name}", self._layout_boxes(codes, _BOX_FILL[name]))

    def _layout_boxes(self, codes: np.ndarray, fill: rr.components.FillMode) -> rr.Boxes3D:
        """A layout's object cells as boxes of the object's height, classed (named, coloured) by object."""
        xs, ys = np.nonzero(codes >= 2)
        c, h = self._cell_size, self._box_height
        centres = np.column_stack([(xs + 0.5) * c, (ys + 0.5) * c, np.full(len(xs), h / 2)])
        return rr.Boxes3D(centers=centres, half_sizes=np.tile([c / 2, c / 2, h / 2], (len(xs), 1)),
                          class_ids=codes[xs, ys], fill_mode=fill)

    @_timed
    def action(self, *, obj: int, name: str, primitive: str, grid_path: np.ndarray, path_base: np.ndarray) -> None:
        """The planned push: its text, its grid path over the layouts and its base-frame path.

        ``grid_path`` is (k, 3) int (x, y, rotation bin) from the object's start pose, so the push
        moves ``k - 1`` cells; ``path_base`` is (k', 3) metres in the base frame.
        """
        self._check_open()
        cells = np.asarray(grid_path)
        if cells.ndim != 2 or cells.shape[1] != 3 or len(cells) == 0:
            raise ValueError(f"grid_path must be (k, 3) (x, y, rotation bin), got {cells.shape}")
        base = _points(path_base, "path_base")
        n = len(cells) - 1
        text = f"push {name} (object {int(obj)}) {primitive}, {n} cell{'s' if n != 1 else ''}"
        self._stamp()
        rec = self._rec
        rec.log("action", rr.TextLog(text, level=rr.TextLogLevel.INFO),
                rr.AnyValues(obj=int(obj), name=str(name), primitive=str(primitive), cells=n))
        # pixel (u, v) = (column, row) = (grid y, grid x), at the cell's centre
        uv = np.column_stack([cells[:, 1], cells[:, 0]]).astype(np.float32) + 0.5
        strip = rr.LineStrips2D([uv], colors=[PATH_RGB], radii=0.12, draw_order=20.0)
        for layout in _LAYOUTS:
            rec.log(f"layout/{layout}/path", strip)
        rec.log("world/action/path", rr.LineStrips3D([base], colors=[object_colour(int(obj))], radii=0.003))

    @_timed
    def motion(self, *, commanded: np.ndarray, measured_t: np.ndarray, measured: np.ndarray, q: np.ndarray) -> None:
        """Commanded and measured TCP paths, and the joint angles against ``arm_time`` (s)."""
        self._check_open()
        cmd = _points(commanded, "commanded")
        meas = _points(measured, "measured")
        t = np.asarray(measured_t, dtype=np.float64).reshape(-1)
        joints = np.asarray(q, dtype=np.float64)
        if joints.ndim != 2 or joints.shape[1] != N_JOINTS or not (len(t) == len(joints) == len(meas)):
            raise ValueError(f"measured_t (m,), measured (m, 3) and q (m, {N_JOINTS}) must share m, got "
                             f"{t.shape}, {meas.shape}, {joints.shape}")
        self._stamp()
        rec = self._rec
        rec.log("world/tcp/commanded", rr.LineStrips3D([cmd], colors=[COMMANDED_RGB], radii=0.0015))
        rec.log("world/tcp/measured", rr.LineStrips3D([meas], colors=[MEASURED_RGB], radii=0.0015))
        if len(t):
            arm_time = rr.TimeColumn("arm_time", duration=t)
            for j in range(N_JOINTS):
                rec.send_columns(f"joints/q{j}", indexes=[arm_time], columns=rr.Scalars.columns(scalars=joints[:, j]))
            if self._robot_model:
                log_joint_angles(rec, arm_time, joints)
                log_pose(rec, joints[-1])

    @_timed
    def timings(self, seconds: dict[str, float]) -> None:
        """Each stage's time this cycle (seconds) at ``timings/<stage>``."""
        self._check_open()
        for stage in seconds:
            if not _STAGE_NAME.match(str(stage)):
                raise ValueError(f"stage names are letters, digits, '_' and '-': got {stage!r}")
        self._stamp()
        for stage, value in seconds.items():
            self._rec.log(f"timings/{stage}", rr.Scalars(float(value)))

    @_timed
    def summary(self, summary: dict) -> None:
        """The session's end (outcome, cycles, pushes, mismatches, ...): a document and its values."""
        self._check_open()
        self._stamp()
        self._rec.log("session/summary", rr.TextDocument(_markdown("Summary", summary), media_type=rr.MediaType.MARKDOWN),
                      _values(summary), static=True)
        self._flush()

    @_timed
    def close(self) -> None:
        """Flush and finish the file (its footer written); a second call does nothing."""
        if self._closed:
            return
        self._closed = True
        self._flush()
        self._rec.disconnect()  # finalizes the file sink: the footer is written here

    @property
    def closed(self) -> bool:
        return self._closed

    # -- helpers -----------------------------------------------------------------------------------
    def _flush(self) -> None:
        """Flush every sink. A live viewer that went away (closed, too slow to take the data) only
        ends the live view: the file sink has been written all the same."""
        try:
            self._rec.flush()
        except RuntimeError as exc:
            if not self._live:
                raise
            self._live = False
            logger.warning("the live rerun viewer stopped taking data (%s); the file is still written", str(exc)[:120])

    def _check_open(self) -> None:
        if self._closed:
            raise ValueError(f"the recording {self.path} is closed")

    def _stamp(self) -> None:
        # Timelines are thread-local in rerun: set them on every call, whichever thread logs.
        if self._cycle is not None:
            self._rec.set_time("cycle", sequence=self._cycle)
        self._rec.set_time("wall_time", timestamp=self._wall)

    def log_text(self, level: str, logger: str, text: str) -> None:
        """A record of npmo's log (``npmo.logs``) at ``log`` (no-op once closed)."""
        if self._closed:
            return
        self._stamp()
        self._rec.log("log", rr.TextLog(f"{logger}: {text}", level=_TEXT_LOG_LEVEL.get(level, rr.TextLogLevel.INFO)))

    def _log_error(self, text: str) -> None:
        self._stamp()
        self._rec.log("session/error", rr.TextLog(text, level=rr.TextLogLevel.ERROR))


def _port_open(port: int, within_s: float) -> bool:
    """Whether something listens on 127.0.0.1:``port`` within ``within_s`` seconds."""
    import socket

    deadline = time.monotonic() + within_s
    while time.monotonic() < deadline:
        try:
            with socket.create_connection(("127.0.0.1", port), timeout=0.5):
                return True
        except OSError:
            time.sleep(0.25)
    return False


def depth_points(depth_m: np.ndarray, fx: float, fy: float, cx: float, cy: float, T_base_cam: np.ndarray,
                 max_points: int = MAX_POINTS) -> np.ndarray:
    """The frame's valid pixels (depth > 0, finite) as (n, 3) base-frame points, at most ``max_points``.

    Pixels are taken on a regular stride (the same in rows and columns) that keeps the count under
    ``max_points``; the optical frame is x right, y down, z along the view.
    """
    depth = np.asarray(depth_m, dtype=np.float32)
    h, w = depth.shape
    stride = max(1, math.ceil(math.sqrt(h * w / max_points)))
    sub = depth[::stride, ::stride]
    rows, cols = np.nonzero(np.isfinite(sub) & (sub > 0))
    z = sub[rows, cols].astype(np.float64)
    x = (cols * stride - cx) * z / fx
    y = (rows * stride - cy) * z / fy
    T = np.asarray(T_base_cam, dtype=np.float64)
    return (np.column_stack([x, y, z]) @ T[:3, :3].T + T[:3, 3]).astype(np.float32)


TABLE_BAND_M = 0.003  # points this close to the table plane are the table (the depth noise is about 1 mm)
TALLEST_M = 0.06  # the top of the height ramp: above the walls (5 cm) of the workcell


def _height_colours(height: np.ndarray) -> np.ndarray:
    """Points by height above the table: the table grey, everything on it from teal (low) to yellow
    (``TALLEST_M`` and up), so that objects stand out of the table rather than in its noise."""
    h = np.asarray(height, dtype=np.float32)
    s = np.clip((h - TABLE_BAND_M) / (TALLEST_M - TABLE_BAND_M), 0.0, 1.0)[:, None]
    low, high = np.array([20, 170, 170], dtype=np.float32), np.array([250, 220, 40], dtype=np.float32)
    out = (low + s * (high - low)).astype(np.uint8)
    out[np.abs(h) < TABLE_BAND_M] = TABLE_POINT_RGB
    return out


def _pose(T: np.ndarray, name: str) -> np.ndarray:
    T = np.asarray(T, dtype=np.float64)
    if T.shape != (4, 4):
        raise ValueError(f"{name} must be a 4 x 4 pose, got {T.shape}")
    return T


def _points(p: np.ndarray, name: str) -> np.ndarray:
    p = np.asarray(p, dtype=np.float32)
    if p.ndim != 2 or p.shape[1] != 3:
        raise ValueError(f"{name} must be (n, 3) metres, got {p.shape}")
    return p


def _apply(T: np.ndarray, p: np.ndarray) -> np.ndarray:
    return p @ T[:3, :3].T + T[:3, 3]


def _jsonable(value):
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, (set, tuple)):
        return list(value)
    return str(value)


def to_json(values: dict) -> str:
    return json.dumps(values, default=_jsonable, sort_keys=False)


def _values(values: dict) -> rr.AnyValues:
    """The dict as ``json`` (the whole of it, for programs) and its plain scalars one per column."""
    flat: dict[str, bool | int | float | str] = {}
    for key, value in values.items():
        if isinstance(value, np.generic):
            value = value.item()
        if key != "json" and isinstance(value, (bool, int, float, str)):
            flat[str(key)] = value
    # drop_untyped_nones: the default, named so that the type checker sees **flat cannot fill it
    return rr.AnyValues(drop_untyped_nones=True, json=to_json(values), **flat)


def _markdown(title: str, values: dict) -> str:
    lines = [f"# {title}", "", "| key | value |", "|---|---|"]
    for key, value in values.items():
        text = value if isinstance(value, str) else json.dumps(value, default=_jsonable)
        lines.append(f"| {key} | {str(text).replace('|', '/')} |")
    return "\n".join(lines) + "\n"
