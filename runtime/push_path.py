"""The low-level policy: a primitive's grid path becomes a Cartesian press-slip path for the arm.

The pad presses one point of the object's top and slides: the object then moves as if glued to
the pad, so the pad's path is the path of that *material point* of the object as it goes through
the grid path's poses (translation and rotation alike; a turn about a point other than the body
centre traces an arc, which is why every pose of a turn is kept). The pressed point is the cell
centre deepest inside the footprint (farthest from any edge, nearest the body centre among
equals): the 12 mm pad then overhangs the object, and so touches a neighbour, as little as possible.

The full path: from where the pad is, travel above the pressed point at travel height, descend
to the press depth, slide through the poses (every ``waypoint_spacing_cells``-th pose, every
corner and every pose of a turn; blended only where the path runs straight on, so the pad stops at
each corner), stop, lift, return home (where the
camera sees the whole grid). The pad's yaw follows the object's; its offset is chosen so the
wrist turns through as little as possible around yaw 0.
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np

from npmo.calibration.continuous_pose import (BIN_DEG, ContinuousPose, of_grid_pose, rotate_xy, signed_turn_deg,
                                              symmetry_deg)
from npmo.calibration.robot_model import pad_target
from npmo.calibration.tool import tool_down_rotation
from npmo.calibration.workspace import Workspace, object_pose_in_base
from npmo.drivers.types import Waypoint
from npmo.policies.footprint import ROTATION_BINS

from .config import MotionSettings

PHASES = ("travel", "descend", "slide", "lift", "home")


@dataclass(frozen=True)
class PushPath:
    """A Cartesian press-slip path and what it was made from (for checks and recordings)."""

    waypoints: list[Waypoint]
    phases: list[str]  # per waypoint, one of PHASES
    press_point_body_m: tuple[float, float]  # pressed point in the object's body frame
    pressed_track_base: np.ndarray  # (k, 3) the pressed point at every pose of the grid path, base frame

    @property
    def positions(self) -> np.ndarray:
        return np.array([w.T_base_tcp[:3, 3] for w in self.waypoints])


def press_point(shape, cell_size: float, subdivisions: int = 4) -> tuple[float, float]:
    """The body-frame point (m) the pad presses: the point deepest inside the footprint (farthest
    from its edge, on a raster ``subdivisions`` times finer than the cells), nearest the body
    centre among equals. A two-cell-wide bar is pressed on its axis, not on one of its cells."""
    import cv2

    a = np.array([c[0] for c in shape])
    b = np.array([c[1] for c in shape])
    ca, cb = (a.min() + a.max()) / 2.0, (b.min() + b.max()) / 2.0
    k = subdivisions
    mask = np.zeros(((a.max() - a.min() + 3) * k, (b.max() - b.min() + 3) * k), np.uint8)
    for u, v in zip(a - a.min() + 1, b - b.min() + 1):
        mask[u * k:(u + 1) * k, v * k:(v + 1) * k] = 1
    depth = cv2.distanceTransform(mask, cv2.DIST_L2, cv2.DIST_MASK_PRECISE)
    us, vs = np.nonzero(depth >= depth.max() - 1e-3)
    # sub-cell sample (i, j) has its centre at cell coordinate a.min() - 1 + (i + 0.5) / k
    pu = a.min() - 1 + (us + 0.5) / k - 0.5
    pv = b.min() - 1 + (vs + 0.5) / k - 0.5
    # the maxima of an even-width bar are two rows of samples: the mean of those around the one
    # nearest the centre lies on the axis
    best = np.argmin(np.hypot(pu - ca, pv - cb))
    near = np.hypot(pu - pu[best], pv - pv[best]) <= 1.5 / k
    return (float(np.mean(pu[near]) - ca) * cell_size, float(np.mean(pv[near]) - cb) * cell_size)


def _unwrapped_yaws(grid_path: np.ndarray, grid_yaw: float) -> np.ndarray:
    """Object yaw at each pose (rad, base frame), continuous along the path (bins 23 -> 0 is +1)."""
    bins = grid_path[:, 2].astype(float)
    steps = np.diff(bins)
    steps = (steps + ROTATION_BINS / 2) % ROTATION_BINS - ROTATION_BINS / 2
    continuous = np.concatenate([[bins[0]], bins[0] + np.cumsum(steps)])
    return grid_yaw + continuous * (2.0 * math.pi / ROTATION_BINS)


def _kept_indices(grid_path: np.ndarray, spacing: int) -> list[int]:
    """Pose indices the slide passes through: the ends, every ``spacing``-th pose, every corner
    (the move changes) and every pose of a turn."""
    n = len(grid_path)
    moves = np.diff(grid_path, axis=0)
    keep = {0, n - 1}
    since = 0
    for k in range(1, n - 1):
        since += 1
        turning = moves[k - 1][2] != 0 or moves[k][2] != 0
        corner = not np.array_equal(moves[k - 1], moves[k])
        if turning or corner or since >= spacing:
            keep.add(k)
            since = 0
    return sorted(keep)


def start_offset(workspace: Workspace, shape, grid_pose, start: ContinuousPose, uv) -> tuple[np.ndarray, float]:
    """How far the body at its continuous pose ``start`` is from the grid pose ``grid_pose`` it
    rounds to: (3,) the pressed point's offset in the base frame, and the yaw offset (rad, the
    smallest modulo the shape's symmetry)."""
    nominal = of_grid_pose(shape, (int(grid_pose[0]), int(grid_pose[1]), int(grid_pose[2])), workspace.cell_size)
    sym = symmetry_deg(shape)
    turn = math.radians((start.yaw_deg - nominal.yaw_deg + sym / 2) % sym - sym / 2)
    yaw = math.radians(nominal.yaw_deg)
    seen = np.array([start.x_m, start.y_m]) + rotate_xy(uv, yaw + turn)
    planned = np.array([nominal.x_m, nominal.y_m]) + rotate_xy(uv, yaw)
    return workspace.T_base_grid[:3, :2] @ (seen - planned), turn


def plan_push(workspace: Workspace, shape, grid_path: np.ndarray, object_height: float, motion: MotionSettings,
              extra_yaw: float = 0.0, start: ContinuousPose | None = None) -> PushPath:
    """The press-slip path that moves an object of ``shape`` through ``grid_path`` ((k, 3) poses);
    ``extra_yaw`` turns the (round) pad's yaw by that much throughout, for a wrist out of reach.

    ``start``: where the body is (its continuous pose, from perception), when it is off the grid
    pose it rounds to. The pad then presses the body's pressed point where it is, and the offset
    (position and yaw) fades out along the path, so that the body ends on the path's last pose: an
    object a couple of millimetres off its cell no longer ends a couple of millimetres (or, rounded,
    a cell) off its goal. An offset of a cell or more is not faded (the grid pose would be another)."""
    grid_path = np.asarray(grid_path, dtype=np.int64).reshape(-1, 3)
    if len(grid_path) < 2:
        raise ValueError("a grid path needs at least two poses")
    u, v = press_point(shape, workspace.cell_size)
    local = np.array([u, v, 0.0, 1.0])
    track = np.array([(object_pose_in_base(workspace, shape, tuple(p)) @ local)[:3] for p in grid_path])
    yaws = _unwrapped_yaws(grid_path, workspace.yaw_of_grid())
    pad_yaws = yaws + _wrist_offset(yaws) + extra_yaw
    kept = _kept_indices(grid_path, motion.waypoint_spacing_cells)
    if start is not None and start.sigma_xy_m <= workspace.cell_size / 4:  # an estimate good enough to press by
        offset, turn = start_offset(workspace, shape, grid_path[0], start, (u, v))
        if np.linalg.norm(offset) < workspace.cell_size and abs(math.degrees(turn)) < BIN_DEG:
            fade = 1.0 - _progress(track)
            track += fade[:, None] * offset
            pad_yaws = pad_yaws + fade * turn
    moves = np.diff(grid_path, axis=0)
    # Blend only where the path runs straight on: a controller passes a blended corner at speed (a
    # jump in velocity), so the pad stops at every corner and every turn.
    blends = [motion.slide_blend_m if k < len(moves) and np.array_equal(moves[k - 1], moves[k]) and moves[k][2] == 0
              else 0.0 for k in kept[1:]]
    waypoints, phases = _press_slide(track[kept], pad_yaws[kept], blends, object_height, motion)
    track[:, 2] = object_height - motion.press_depth_m
    return PushPath(waypoints, phases, (u, v), track)


def _progress(points: np.ndarray) -> np.ndarray:
    """How far along ``points`` each is, 0 at the first and 1 at the last: by the distance
    travelled, or, where the points do not move (a turn on the spot), by their index."""
    steps = np.linalg.norm(np.diff(points[:, :2], axis=0), axis=1)
    total = float(steps.sum())
    if total < 1e-9:
        return np.linspace(0.0, 1.0, len(points))
    return np.concatenate([[0.0], np.cumsum(steps) / total])


CORRECTION_STEP_DEG = 5.0  # a corrective turn is split into steps of at most this (the pressed point's arc)


def plan_correction(workspace: Workspace, shape, start: ContinuousPose, goal: ContinuousPose, object_height: float,
                    motion: MotionSettings, extra_yaw: float = 0.0) -> PushPath:
    """A short press-slip from the continuous pose ``start`` to ``goal`` (grid frame; the goal's yaw
    taken nearest the start's): the pressed point slides from where it is to where it belongs while
    the pad turns by the yaw error, so the body turns about that point and its centre lands on the
    goal's. ``extra_yaw``: the pad's yaw offset, as for :func:`plan_push`."""
    u, v = press_point(shape, workspace.cell_size)
    turn = math.radians(signed_turn_deg(start.yaw_deg, goal.yaw_deg))
    steps = max(1, int(math.ceil(abs(math.degrees(turn)) / CORRECTION_STEP_DEG)))
    yaw0 = math.radians(start.yaw_deg)
    # the pressed point moves straight from where it is to where it belongs, the yaw turns evenly
    p_start = np.array([start.x_m, start.y_m]) + rotate_xy((u, v), yaw0)
    p_goal = np.array([goal.x_m, goal.y_m]) + rotate_xy((u, v), yaw0 + turn)
    f = np.linspace(0.0, 1.0, steps + 1)[:, None]
    track = workspace.grid_to_base(np.c_[p_start + f * (p_goal - p_start), np.zeros(steps + 1)])
    yaws = yaw0 + f[:, 0] * turn + workspace.yaw_of_grid()
    waypoints, phases = _press_slide(track, yaws + _wrist_offset(yaws) + extra_yaw, [0.0] * steps, object_height, motion)
    track[:, 2] = object_height - motion.press_depth_m
    return PushPath(waypoints, phases, (u, v), track)


def _wrist_offset(yaws: np.ndarray) -> float:
    """The pad is round: any yaw offset presses the same. The offset (a whole rotation bin) that
    centres the wrist's turn on yaw 0."""
    step = 2.0 * math.pi / ROTATION_BINS
    return round(-0.5 * (yaws.min() + yaws.max()) / step) * step


def _press_slide(track: np.ndarray, pad_yaws: np.ndarray, blends: list[float], object_height: float,
                 m: MotionSettings) -> tuple[list[Waypoint], list[str]]:
    """Travel above the track's first point, descend, slide through the rest (``blends[k]`` at the
    (k + 1)-th point), lift at the last, go home. Descending and sliding, the tool is compliant along
    its axis and presses with the configured force; the commanded depth is the press's travel."""
    press_z = object_height - m.press_depth_m
    travel_z = object_height + m.travel_height_m
    waypoints: list[Waypoint] = []
    phases: list[str] = []

    def add(position, yaw: float, speed: float, phase: str, blend: float = 0.0) -> None:
        press = m.press_force_n if phase in ("descend", "slide") else None
        waypoints.append(Waypoint(pad_target(position, yaw), speed, m.acceleration, blend, press))
        phases.append(phase)

    start, end = track[0], track[-1]
    add((start[0], start[1], travel_z), pad_yaws[0], m.travel_speed, "travel")
    add((start[0], start[1], press_z), pad_yaws[0], m.descend_speed, "descend")
    for k in range(1, len(track)):
        add((track[k][0], track[k][1], press_z), pad_yaws[k], m.slide_speed, "slide", blends[k - 1])
    add((end[0], end[1], travel_z), pad_yaws[-1], m.lift_speed, "lift")
    add(m.home_position_m, m.home_yaw_rad, m.travel_speed, "home")
    return waypoints, phases


def home_path(motion: MotionSettings, T_base_tcp: np.ndarray, object_height: float) -> list[Waypoint]:
    """Back to the looking pose from ``T_base_tcp``: straight up to travel height first when below
    it (never dragging across objects, the yaw held so nothing pressed is turned), then home."""
    t = np.asarray(T_base_tcp, dtype=float)
    p = t[:3, 3]
    travel_z = object_height + motion.travel_height_m
    path = []
    if p[2] < travel_z:
        # tool down at the yaw it has: after a press stopped against a jammed part the wrist may be
        # tilted by a fraction of a degree, and a lift keeping that tilt is not a straight-down path
        yaw = math.atan2(t[1, 0], t[0, 0])
        path.append(Waypoint(pad_target((p[0], p[1], travel_z), yaw), motion.lift_speed, motion.acceleration))
    path.append(Waypoint(pad_target(motion.home_position_m, motion.home_yaw_rad), motion.travel_speed, motion.acceleration))
    return path


RELOOK_YAWS = (math.pi / 2, 0.0, -math.pi / 2, 0.0)  # quarter turns: a half turn at once could pass a wrist limit
LOOK_MAX_RADIUS_M = 0.38  # with the pad 0.30 m up, the UR3 reaches about 0.40 m from its axis
RELOOK_DIRECTIONS = tuple((math.cos(k * math.pi / 4), math.sin(k * math.pi / 4)) for k in range(8))


def _camera_offset(yaw: float, camera_in_pad_xy: tuple[float, float]) -> np.ndarray:
    """Base-frame xy from the pad axis to the camera with the tool down at ``yaw``."""
    return tool_down_rotation(yaw)[:2, :2] @ np.asarray(camera_in_pad_xy, dtype=float)


def look_path(motion: MotionSettings, attempt: int, toward_xy: np.ndarray | None = None, *,
              camera_in_pad_xy: tuple[float, float]) -> list[Waypoint]:
    """Where to look from on the ``attempt``-th try (0: home). Later tries turn the wrist a
    quarter turn one way, back, the other way, back (the tool hangs beside the camera and hides
    what lies behind it), and move the camera, from where it is at home, by the relook offset:
    toward ``toward_xy`` (base frame; where a missing object was expected: a wall or a neighbour
    hid it) when given, else around a circle of 8 directions in turn. ``camera_in_pad_xy``: the
    camera's offset from the pad axis in the tool frame (the mount's calibration). The pad stays within
    ``LOOK_MAX_RADIUS_M`` of the base axis (reach at looking height); the camera still sees the
    whole grid."""
    home = np.asarray(motion.home_position_m, dtype=float)
    if attempt <= 0:
        return [Waypoint(pad_target(home, motion.home_yaw_rad), motion.travel_speed, motion.acceleration)]
    camera = home[:2] + _camera_offset(motion.home_yaw_rad, camera_in_pad_xy)
    if toward_xy is not None and np.linalg.norm(np.asarray(toward_xy) - camera) > 1e-6:
        d = (np.asarray(toward_xy, dtype=float) - camera) / np.linalg.norm(np.asarray(toward_xy) - camera)
    else:
        d = np.array(RELOOK_DIRECTIONS[(attempt - 1) % len(RELOOK_DIRECTIONS)])
    yaw = motion.home_yaw_rad + RELOOK_YAWS[(attempt - 1) % len(RELOOK_YAWS)]
    pad_xy = camera + d * motion.relook_offset_m - _camera_offset(yaw, camera_in_pad_xy)
    radius = float(np.linalg.norm(pad_xy))
    if radius > LOOK_MAX_RADIUS_M:
        pad_xy = pad_xy * (LOOK_MAX_RADIUS_M / radius)
    return [Waypoint(pad_target((pad_xy[0], pad_xy[1], home[2]), yaw), motion.travel_speed, motion.acceleration)]


def look_above_path(motion: MotionSettings, xy: np.ndarray, camera_in_pad_xy: tuple[float, float],
                    height_m: float | None = None) -> list[Waypoint]:
    """Put the camera straight above ``xy`` (base frame) at looking height (the pad at ``height_m``
    where given: a close look): nothing standing beside a low object hides it from there. Of the
    four quarter-turn yaws, the one whose pad position is nearest home (and within reach,
    ``LOOK_MAX_RADIUS_M``)."""
    home = np.asarray(motion.home_position_m, dtype=float)
    best: tuple[float, np.ndarray, float] | None = None  # (cost, pad xy, yaw)
    for k in range(4):
        yaw = motion.home_yaw_rad + k * math.pi / 2
        pad = np.asarray(xy, dtype=float) - _camera_offset(yaw, camera_in_pad_xy)
        if not 0.2 <= np.linalg.norm(pad) <= LOOK_MAX_RADIUS_M:
            continue
        turn = abs((yaw - motion.home_yaw_rad + math.pi) % (2 * math.pi) - math.pi)
        cost = float(np.linalg.norm(pad - home[:2])) + 0.05 * turn
        if best is None or cost < best[0]:
            best = (cost, pad, yaw)
    if best is None:  # nowhere in reach: as close as the ring allows, home's yaw
        pad = np.asarray(xy, dtype=float) - np.asarray(camera_in_pad_xy, dtype=float)
        pad = pad * min(1.0, LOOK_MAX_RADIUS_M / max(float(np.linalg.norm(pad)), 1e-9))
        best = (0.0, pad, motion.home_yaw_rad)
    _, pad, yaw = best
    z = home[2] if height_m is None else height_m
    return [Waypoint(pad_target((pad[0], pad[1], z), yaw), motion.travel_speed, motion.acceleration)]


def path_with_margin(world, state, obj: int, primitive: int) -> np.ndarray:
    """The grid path to execute for (obj, primitive): the first of :func:`candidate_paths`."""
    return next(candidate_paths(world, state, obj, primitive))


def candidate_paths(world, state, obj: int, primitive: int) -> Iterator[np.ndarray]:
    """The grid paths that execute (obj, primitive), in order of preference, each searched only
    when asked for: for an A* move, paths to the same pose that keep two free cells, then one, from
    every other object and wall (where they exist and are not much longer), then the primitive's
    own path; for a slide, its path. The rules let footprints touch and turn past each other by the
    cell; a rigid body turned there reaches past its cells by up to about a cell and shoves the
    neighbour."""
    import cv2

    from npmo.policies.grid_world import OBJECT_BASE, Primitive

    path = world.path(state, obj, primitive)
    if primitive == Primitive.ASTAR and len(path):
        others = ((state.grid != 0) & (state.grid != obj + OBJECT_BASE)).astype(np.uint8)
        for margin in (2, 1):
            near = cv2.dilate(others, np.ones((2 * margin + 1, 2 * margin + 1), np.uint8)).astype(bool)
            clear = world.astar_path_avoiding(state, obj, near)
            if len(clear) and np.array_equal(clear[-1], path[-1]) and len(clear) <= 2 * len(path) + 10:
                yield clear
    yield path
