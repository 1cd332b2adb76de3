"""Looking at the table, and every decision about looking again.

:meth:`Observer.look` reads a frame where the arm is and perceives it, then, in this order:
- objects not seen (a wall or a neighbour hid them from here), unsure splits, blobs, and what
  perception asks to see closer (``PerceptionResult.look_at``) are looked at from straight above,
  those views fused with the look's frame (:meth:`Observer._look_closer`);
- blocking doubts the cycle can settle itself are settled (:meth:`Observer._settle_doubts`);
- an object seen with low confidence somewhere it was not expected fails the look;
- a good look is taken as the truth (:meth:`Observer._accept`): objects perception could not tell
  apart (identical shapes, of one colour) keep the identities the plan expects
  (:func:`identity_order`), and the layout is compared with the
  prediction. Each object's continuous estimate (its sub-cell pose, None where perception gave
  none) goes with its grid pose: the cycle decides "at target" on it.
A failed look is counted; the cycle then looks again from another viewpoint of the relook pattern
(:meth:`Observer.move_to_look_again`), toward where the missing objects were expected, until
``perception.max_attempts`` looks in a row failed.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field, replace
from typing import cast

import numpy as np

from npmo.calibration.continuous_pose import ContinuousPose, body_radius_m, of_grid_pose, pose_error
from npmo.calibration.workspace import object_pose_in_base
from npmo.drivers.errors import DriverError
from npmo.drivers.types import DepthFrame, MoveResult
from npmo.perception.result import DiagnosticKind, PerceptionResult
from npmo.policies.footprint import ROTATION_BINS, footprint_cells
from npmo.policies.grid_world import GridWorld
from npmo.policies.problem import ProblemError

from .config import RuntimeConfig
from .cycle_parts import CycleParts
from .mover import Mover, Refused
from .push_path import look_above_path, look_path
from .target_check import SigmaFloor, Tolerance, small_turn_deg, target_error
from .session_log import CycleLog, Pose, SessionCounts

BLOB_TOLERANCE_CELLS = 12  # an unexplained blob this small touching an object is that object's edge
# A closer look (views from straight above, fused with the look's own frame) settles these; others
# (a bad frame, the table plane, an object off the grid, overlapping poses) it does not
CLOSER_SETTLES = frozenset({DiagnosticKind.MISSING, DiagnosticKind.MERGED, DiagnosticKind.UNEXPECTED_BLOB})
CLOSER_VIEWS = 3  # views from above per look at most
SAME_VIEW_M = 0.03  # points nearer than this are seen by one view from above
RELOOK_CANDIDATES = 8  # viewpoints of the relook pattern offered to the path check after a failed look
# An object the last push did not move, seen a cell or a rotation bin beside its expected pose while
# its body lies this near that pose, was nudged (a neighbour's push brushed it, or it sits where
# the cells round either way): it keeps its expected grid pose, and its continuous pose says where
# it is. Counted as a mismatch, each such nudge took the cycle nearer its fault limit, and a layout
# of 20 objects has a few every push.
NUDGE_CELLS = 0.6
NUDGE_DEG = 9.0
# ... or, for a body whose cells the two bins give alike (a 4.5 mm cube, a short tile at a bin's
# edge), turned less than its small-turn tolerance (``target_check.small_turn_deg``): a cube's yaw
# from home is uncertain by about a bin, and read as bin 23, 0, 1 of an unmoved cube in turn it
# was a mismatch after every third push of a 20-object scene (seed 6).


@dataclass(frozen=True)
class Seen:
    """A good look: the ``layout`` taken as the truth, and how it differs from the prediction
    (``mismatch``; None when it agrees, or when nothing was predicted); ``continuous``: per object
    its sub-cell pose (None: perception gave only the cell)."""

    layout: list[Pose]
    mismatch: str | None
    continuous: list[ContinuousPose | None]


@dataclass(frozen=True)
class LookFailed:
    """A look perception cannot be trusted with: ``attempts`` in a row so far; ``exhausted`` when
    that reached ``perception.max_attempts`` (the count then starts again)."""

    problem: str
    attempts: int
    exhausted: bool
    off_grid: bool = False  # among the problems, an object seen partly off the grid
    # When objects partly off the grid are the look's only problem: each one's continuous pose, and
    # every other object's grid pose (what a push back inside must keep clear of)
    off_grid_poses: dict[int, ContinuousPose] = field(default_factory=dict)
    other_poses: dict[int, Pose] = field(default_factory=dict)


def pose(p) -> Pose:
    return (int(p[0]), int(p[1]), int(p[2]))


def same_pose(seen, want, equivalent_rotations) -> bool:
    """The same pose, or the same cell at a rotation that looks the same (a symmetric body)."""
    return pose(seen) == pose(want) or (pose(seen)[:2] == pose(want)[:2] and int(want[2]) in equivalent_rotations)


def _prior(reference: list[Pose] | None) -> list[Pose | None] | None:
    """The poses expected, as the perceiver's prior (whose list may also hold unknown poses)."""
    return cast("list[Pose | None] | None", reference)


def interchangeable_groups(result: PerceptionResult) -> list[list[int]]:
    """Objects the look could not tell apart, in groups (perception's ``interchangeable_with``: of
    identical shape, and of one colour where the frame had colour)."""
    index = {o.name: i for i, o in enumerate(result.objects)}
    groups: list[list[int]] = []
    for i, o in enumerate(result.objects):
        members = sorted({i, *(index[n] for n in o.interchangeable_with if n in index)})
        if len(members) > 1 and members not in groups:
            groups.append(members)
    return groups


def identity_order(groups: list[list[int]], poses: list[Pose], reference: list[Pose]) -> list[int]:
    """Objects perception cannot tell apart (``groups``): within each, give the seen poses to the
    objects whose expected poses they are nearest (a tracker's choice; perception's own assignment
    there is arbitrary), as an order: object ``i`` takes the seen pose ``poses[order[i]]`` (and with
    it everything else seen of that body, its continuous pose included)."""
    from scipy.optimize import linear_sum_assignment

    def distance(seen: Pose, want: Pose) -> int:
        turn = min((seen[2] - want[2]) % ROTATION_BINS, (want[2] - seen[2]) % ROTATION_BINS)
        return abs(seen[0] - want[0]) + abs(seen[1] - want[1]) + turn

    order = list(range(len(poses)))
    for members in groups:
        cost = np.array([[distance(poses[j], reference[i]) for j in members] for i in members], dtype=float)
        rows, cols = linear_sum_assignment(cost)
        for r, c in zip(rows, cols):
            order[members[r]] = members[c]
    return order


class Observer:
    """What was seen and what is expected, and how to look (again)."""

    def __init__(self, parts: CycleParts, config: RuntimeConfig, world: GridWorld, mover: Mover, log: CycleLog,
                 counts: SessionCounts):
        self.p, self.config, self.world, self.mover, self.log, self.counts = parts, config, world, mover, log, counts
        self.layout: list[Pose] | None = None  # the last layout seen (a good look)
        self.continuous: list[ContinuousPose | None] | None = None  # its sub-cell poses, per object
        self.predicted: np.ndarray | None = None  # the plan's prediction, until a look checks it
        self._missing_xy: np.ndarray | None = None  # where the objects a failed look missed were expected
        self._frame: tuple[DepthFrame, np.ndarray] | None = None  # the last frame read from where the arm was, and its pose
        self._target_grid = world.state_from_poses(parts.problem.target).grid.copy()
        self.pushed: int | None = None  # the object the last push moved (with ``predicted``)
        self._last_read: tuple[float, int] | None = None  # the last frame's timestamp, and the moves made by then
        self._tolerance, self._floor = Tolerance.of(config.perception), SigmaFloor.of(config.perception)
        # objects whose continuous estimate is a close look's (:meth:`confirm_closer`), until the next
        # look: the cycle looks closer at each doubtful object once. Their estimates keep the floor
        # of their size: measured on isolated small tiles a close look's fit sigma was honest
        # (``tests/bench_close_look.py``), but in clutter a close look put a 5 x 3 tile at 0.6 deg
        # that lay 4.7 deg off, and DONE without the floor was wrong (loop bench, 20 objects seed 16)
        self.close_looked: frozenset[int] = frozenset()

    def reference(self) -> list[Pose] | None:
        """Where the objects should be: the plan's prediction, else the last layout seen."""
        poses = self.predicted if self.predicted is not None else self.layout
        return None if poses is None else [pose(p) for p in poses]

    def expected_xy(self, objects: list[int]) -> np.ndarray:
        """Base-frame xy of where ``objects`` (one or more) should be: the prediction, else the last
        layout seen, else (before the first complete look) the scenario's initial poses. Only ever a
        hint of where to point the camera: what is taken as the layout is always what a frame showed."""
        poses = self.reference() or [pose(p) for p in self.p.problem.initial]
        points = [object_pose_in_base(self.p.workspace, self.p.problem.shapes[i], poses[i])[:2, 3] for i in objects]
        return np.mean(points, axis=0)

    # -- looking again ------------------------------------------------------------------------
    def move_to_look_again(self) -> MoveResult | Refused:
        """To the next viewpoint of the relook pattern the arm can reach from here (toward where
        the missed objects were expected); when none passes the check (out of reach where the
        objects were missed), home, to look from there again: an unreachable viewpoint is not a
        reason to stop the session."""
        candidates = []
        for _ in range(RELOOK_CANDIDATES):
            self.counts.relooks += 1
            candidates.append(look_path(self.config.motion, self.counts.relooks, self._missing_xy,
                                        camera_in_pad_xy=self.p.camera_in_pad_xy))
        path = self.mover.first_acceptable(candidates)
        if path is not None:
            moved = self.mover.move(path, checked=True)
            if not isinstance(moved, Refused):  # else the arm's own check refused what the runtime's passed
                return moved
        return self.mover.go_home()

    # -- looking --------------------------------------------------------------------------------
    def look(self) -> Seen | LookFailed | Refused:
        """Look from where the arm is (and closer, where objects were missed); a good look is
        taken as the layout. ``Refused``: a look from above was refused before motion."""
        reference = self.reference()
        result = self._read(reference)
        if isinstance(result, str):  # no frame to perceive: the camera's problem
            return self._failed_frame(result)
        if not result.ok or result.look_at:
            closer = self._look_closer(result, reference)
            if isinstance(closer, Refused):
                return closer
            result = closer
        if not result.ok:
            result = self._settle_doubts(result, reference)
        low = [o.name for i, o in enumerate(result.objects) if o.pose is not None
               and o.confidence < self.config.perception.min_confidence
               and (reference is None or pose(o.pose) != reference[i])]
        if result.ok and not low:
            self.counts.failed_looks = 0
            return self._accept(result)
        return self._failed(result, low)

    def _read(self, reference: list[Pose] | None) -> PerceptionResult | str:
        """A frame from where the arm is, perceived (timed as "perceive") and recorded; or why the
        camera gave none to perceive (a driver error, a frame no newer than the last)."""
        t0 = time.perf_counter()
        q = self.p.arm.state().q
        frame = self._camera_frame()
        if isinstance(frame, str):
            return frame
        t_base_cam = self.p.camera_pose(q)
        self._frame = (frame, t_base_cam)
        result = self.p.perceiver.perceive(frame, t_base_cam, prior=_prior(reference))
        self.log.add_time("perceive", time.perf_counter() - t0)
        self.log.depth(frame, t_base_cam)
        predicted = self.world.state_from_poses(self.predicted).grid if self.predicted is not None else None
        self.log.layouts(self._target_grid, result.occupancy, predicted)
        return result

    def _camera_frame(self) -> DepthFrame | str:
        """The camera's next frame, or why there is none to trust: the driver failed (a dropout, a
        timeout), or the frame is no newer than the last one read although the arm has moved since
        (a stalled stream repeats its last frame: taken as the layout after a push, it would say
        the push moved nothing)."""
        try:
            frame = self.p.camera.read()
        except DriverError as exc:
            return f"camera: {exc}"
        last = self._last_read
        self._last_read = (float(frame.timestamp), self.mover.moves)
        if last is not None and float(frame.timestamp) <= last[0] and self.mover.moves > last[1]:
            return (f"camera: the frame is no newer than the last (timestamp {float(frame.timestamp):.3f} s) although "
                    "the arm has moved since: a stalled stream")
        return frame

    def _failed_frame(self, problem: str) -> LookFailed:
        """A look without a frame to perceive: counted as a failed look (look again, then recover)."""
        self.counts.failed_looks += 1
        attempts = self.counts.failed_looks
        exhausted = attempts >= self.config.perception.max_attempts
        if exhausted:
            self.counts.failed_looks = 0
        return LookFailed(problem, attempts, exhausted)

    def _failed(self, result: PerceptionResult, low: list[str]) -> LookFailed:
        self.counts.failed_looks += 1
        blocking = [f"{d.kind.value}: {d.message}" for d in result.diagnostics if d.blocking]
        if low:
            blocking.append(f"low confidence: {', '.join(low)}")
        missing = [i for i, o in enumerate(result.objects) if o.pose is None]
        self._missing_xy = self.expected_xy(missing) if missing else None
        attempts = self.counts.failed_looks
        exhausted = attempts >= self.config.perception.max_attempts
        if exhausted:
            self.counts.failed_looks = 0
        off_grid = any(d.blocking and d.kind is DiagnosticKind.OFF_WORKSPACE for d in result.diagnostics)
        off_poses, others = self._off_grid_only(result, low)
        return LookFailed("; ".join(blocking) or "incomplete layout", attempts, exhausted, off_grid, off_poses, others)

    def _off_grid_only(self, result: PerceptionResult, low: list[str]) -> tuple[dict[int, ContinuousPose], dict[int, Pose]]:
        """The continuous poses of the objects seen partly off the grid, and every other object's
        grid pose, when those objects are all that is wrong with the look (else two empty dicts)."""
        blocking = [d for d in result.diagnostics if d.blocking]
        if low or not blocking or any(d.kind is not DiagnosticKind.OFF_WORKSPACE for d in blocking):
            return {}, {}
        names = self.p.problem.names
        off = {names.index(n) for d in blocking for n in d.objects if n in names}
        if any(o.pose is None for o in result.objects):
            return {}, {}
        poses = {i: c for i in off if (c := result.objects[i].continuous) is not None}
        if len(poses) < len(off):
            return {}, {}
        others = {i: pose(o.pose) for i, o in enumerate(result.objects) if i not in off}
        return poses, others

    def _look_closer(self, result: PerceptionResult, reference: list[Pose] | None) -> PerceptionResult | Refused:
        """When what troubles a look is objects not seen (a wall or a neighbour hid them from here),
        touching objects split unsurely, or blobs, or when perception asks for a closer look though
        the look is good (an object kept where expected, one too little seen to fit below the cell),
        look from straight above where the missing objects were expected and where perception asks
        (``result.look_at``), at most ``CLOSER_VIEWS`` views,
        and perceive this look's frame fused with those views. Returns the fused result, or
        ``result`` unchanged when no view could be taken."""
        blocking = [d for d in result.diagnostics if d.blocking]
        if any(d.kind not in CLOSER_SETTLES for d in blocking) or not (blocking or result.look_at):
            return result
        views = self._views_above(self._closer_points(result))
        if isinstance(views, Refused):
            return views
        if not views or self._frame is None:
            return result
        t0 = time.perf_counter()
        fused = self.p.perceiver.perceive(*self._frame, prior=_prior(reference), extra_views=views)
        self.log.add_time("perceive", time.perf_counter() - t0)
        return fused

    def _views_above(self, points: list[np.ndarray], height_m: float | None = None
                     ) -> list[tuple[DepthFrame, np.ndarray]] | Refused:
        """A frame (and its camera pose) from straight above each of ``points`` (base xy) the path
        check lets the arm reach, the pad at ``height_m`` (None: looking height); each recorded."""
        views = []
        for xy in points:
            path = self.mover.first_acceptable([look_above_path(self.config.motion, xy, self.p.camera_in_pad_xy,
                                                                height_m)])
            if path is None:
                continue
            moved = self.mover.move(path, checked=True)
            if isinstance(moved, Refused):
                return moved
            if moved.reached:
                frame = self._camera_frame()
                if isinstance(frame, str):  # that view is lost; the others still count
                    continue
                t_base_cam = self.p.camera_pose(self.p.arm.state().q)
                self.log.depth(frame, t_base_cam)
                views.append((frame, t_base_cam))
        return views

    def _closer_points(self, result: PerceptionResult) -> list[np.ndarray]:
        """Base-frame xy to look at from above: where each missing object was expected, then the points
        perception asked for; points nearer than ``SAME_VIEW_M`` are one."""
        points = [self.expected_xy([i]) for i, o in enumerate(result.objects) if o.pose is None]
        points += [self.p.workspace.grid_to_base(np.array([x, y, 0.0]))[:2] for x, y in result.look_at]
        out: list[np.ndarray] = []
        for xy in points:
            if all(np.linalg.norm(xy - q) > SAME_VIEW_M for q in out):
                out.append(np.asarray(xy, dtype=float))
        return out[:CLOSER_VIEWS]

    def confirm_closer(self, objects: list[int]) -> set[int] | Refused:
        """Look at ``objects`` (each on its target cell, its estimate not confirmed within the
        tolerance: a small top's yaw is barely measurable from home) from straight above at
        ``motion.close_look_height_m``, at most ``CLOSER_VIEWS`` views (the objects first in the
        list first), and perceive the last look's frame fused with them. When the fused look agrees
        with the layout (every grid pose the same, or nudged: nothing moved, the arm only moved in
        the air), its sharper continuous poses replace the look's. Returns the objects a view was
        taken above (whether or not the fused look agreed): the caller asks again for the others."""
        if self._frame is None or self.layout is None or self.continuous is None or not objects:
            return set()
        points: list[np.ndarray] = []
        near: dict[int, int] = {}  # object -> the view point that sees it
        for i in objects:
            c = self.continuous[i]
            xy = self.expected_xy([i]) if c is None else self.p.workspace.grid_to_base(np.array([c.x_m, c.y_m, 0.0]))[:2]
            seen_by = next((k for k, q in enumerate(points) if np.linalg.norm(xy - q) <= SAME_VIEW_M), None)
            if seen_by is None and len(points) < CLOSER_VIEWS:
                seen_by = len(points)
                points.append(np.asarray(xy, dtype=float))
            if seen_by is not None:
                near[i] = seen_by
        views, taken = [], set()
        for k, xy in enumerate(points):
            view = self._views_above([xy], self.config.motion.close_look_height_m)
            if isinstance(view, Refused):
                return view
            if view:
                views += view
                taken.add(k)
        covered = {i for i, k in near.items() if k in taken}
        self.counts.close_looks += len(views)
        if not views:
            return covered
        t0 = time.perf_counter()
        fused = self.p.perceiver.perceive(*self._frame, prior=_prior(self.layout), extra_views=views)
        self.log.add_time("perceive", time.perf_counter() - t0)
        if fused.layout is None or not fused.ok:
            return covered
        poses = [pose(o.pose) for o in fused.objects]
        continuous = [o.continuous for o in fused.objects]
        order = identity_order(interchangeable_groups(fused), poses, self.layout)
        poses, continuous = [poses[j] for j in order], [continuous[j] for j in order]
        poses = self._snapped_to_targets(poses, continuous)
        if not all(same_pose(seen, want, fused.objects[j].equivalent_rotations)
                   or self._nudged(i, seen, want, continuous[i])
                   for i, (seen, want, j) in enumerate(zip(poses, self.layout, order))):
            return covered
        # per object the sharper of the two estimates of one still scene (a top at a close view's
        # edge, seen obliquely, can come out less certain than from home); only the objects a view
        # was taken above count as close-looked (the others' fused estimates are home's)
        sharper = [self._sharper(i, old, new) for i, (old, new) in enumerate(zip(self.continuous, continuous))]
        self.close_looked = self.close_looked | {i for i in covered if sharper[i] is not None
                                                 and sharper[i] is continuous[i]}
        self.continuous = sharper
        return covered

    def _sharper(self, i: int, a: ContinuousPose | None, b: ContinuousPose | None) -> ContinuousPose | None:
        """Of two estimates of body ``i``, the one less uncertain relative to the target tolerance,
        each as DONE takes it (with the floor of the body's size)."""
        if a is None or b is None:
            return a or b
        p = self.config.perception
        radius = body_radius_m(self.p.problem.shapes[i], self.p.workspace.cell_size)

        def doubt(c: ContinuousPose) -> float:
            floored = self._floor.applied(c, radius)
            assert floored is not None
            return max(floored.sigma_xy_m * 1e3 / p.target_tolerance_mm, floored.sigma_yaw_deg / p.target_tolerance_deg)

        return b if doubt(b) <= doubt(a) else a

    def _settle_doubts(self, result: PerceptionResult, reference: list[Pose] | None) -> PerceptionResult:
        """Blocking doubts the cycle can settle itself, when the layout is otherwise complete:
        a split of touching objects perception was unsure of, when its best split is the one the
        plan predicted (the expectation breaks the tie); and a small unexplained blob touching an
        object (its edge a millimetre off the cells after a push), up to ``BLOB_TOLERANCE_CELLS``.
        Anything else stays blocking. Returns the result with those doubts made non-blocking."""
        if result.layout is None:
            return result
        names = self.p.problem.names
        settled = []
        for d in result.diagnostics:
            if not d.blocking:
                settled.append(d)
                continue
            if d.kind is DiagnosticKind.UNEXPECTED_BLOB and d.objects and len(d.cells) <= BLOB_TOLERANCE_CELLS:
                settled.append(replace(d, blocking=False, message=d.message + " (tolerated: beside an object)"))
                continue
            if d.kind is DiagnosticKind.MERGED and reference is not None:
                idx = [names.index(n) for n in d.objects if n in names]
                agree = all(same_pose(result.objects[i].pose, reference[i], result.objects[i].equivalent_rotations)
                            for i in idx)
                if idx and agree:
                    settled.append(replace(d, blocking=False, message=d.message + " (settled: the predicted split)"))
                    continue
            return result
        self.counts.doubts_settled += sum(1 for a, b in zip(result.diagnostics, settled) if a.blocking and not b.blocking)
        return replace(result, diagnostics=tuple(settled))

    def _accept(self, result: PerceptionResult) -> Seen:
        """Take the seen layout as the truth, noting why it differs from the prediction, if it does."""
        poses = [pose(o.pose) for o in result.objects]
        continuous = [o.continuous for o in result.objects]
        reference = self.reference()
        if reference is not None:
            order = identity_order(interchangeable_groups(result), poses, reference)
            poses, continuous = [poses[j] for j in order], [continuous[j] for j in order]
        poses = self._snapped_to_targets(poses, continuous)
        mismatch = None
        if self.predicted is not None and reference is not None:
            wrong = []
            nudged = []
            for i, (seen, want) in enumerate(zip(poses, reference)):
                if same_pose(seen, want, result.objects[i].equivalent_rotations):
                    # indistinguishable rotations: keep the planned one (the continuous pose stays as
                    # seen: it is compared with the target modulo the shape's symmetry)
                    poses[i] = want
                    continue
                if i != self.pushed and self._nudged(i, seen, want, continuous[i]):
                    nudged.append((i, seen))
                    poses[i] = want
                    continue
                wrong.append(f"{self.p.problem.names[i]} at {list(seen)}, predicted {list(want)}")
            if nudged and not self._valid(poses):  # the expected cells are taken now: take what was seen
                for i, seen in nudged:
                    poses[i] = seen
                    wrong.append(f"{self.p.problem.names[i]} at {list(seen)}, predicted {list(reference[i])}")
                nudged = []
            self.counts.nudges += len(nudged)
            if wrong:
                mismatch = "; ".join(wrong)
        self.layout, self.continuous, self.close_looked = poses, continuous, frozenset()
        self.predicted, self.pushed = None, None
        return Seen(poses, mismatch, continuous)

    def _nudged(self, i: int, seen: Pose, want: Pose, body: ContinuousPose | None) -> bool:
        """Object ``i`` seen at ``seen``, a cell or a bin beside ``want``, with its body within
        ``NUDGE_CELLS`` and ``NUDGE_DEG`` of ``want``'s (see ``NUDGE_CELLS``)."""
        if body is None or max(abs(seen[0] - want[0]), abs(seen[1] - want[1])) > 1 \
                or (seen[2] - want[2]) % ROTATION_BINS not in (0, 1, ROTATION_BINS - 1):
            return False
        shape, cell = self.p.problem.shapes[i], self.p.workspace.cell_size
        distance, turn = pose_error(shape, body, of_grid_pose(shape, want, cell))
        return distance <= NUDGE_CELLS * cell and turn <= self._turn_allowance(i, seen, want)

    def _turn_allowance(self, i: int, seen: Pose, want: Pose) -> float:
        """How far object ``i`` seen at ``seen`` may be turned from ``want`` and count as nudged
        (``NUDGE_DEG``; more for a small body whose cells the two bins give alike)."""
        shape = self.p.problem.shapes[i]
        if sorted(footprint_cells(shape, 0, 0, int(seen[2]))) != sorted(footprint_cells(shape, 0, 0, int(want[2]))):
            return NUDGE_DEG
        return max(NUDGE_DEG, small_turn_deg(body_radius_m(shape, self.p.workspace.cell_size), self._tolerance))

    def _snapped_to_targets(self, poses: list[Pose], continuous: list[ContinuousPose | None]) -> list[Pose]:
        """``poses`` with each object whose continuous estimate lies within the target tolerance of
        its target (``TargetError.estimate_within``: confirmed, but without DONE's margin) at its
        target's grid pose: a body there is where the task wants it, whatever bin its yaw rounds to
        (a small body's tolerance spans more than a bin), and the grid world would otherwise spend a
        push turning a 4.5 mm cube by one bin (four of a 20-object scene's 36 pushes). DONE still
        asks for the margin: short of it, the object gets a corrective push from its continuous
        pose, not a planner's turn by the bin. Unchanged when the snapped layout would not be valid."""
        out = list(poses)
        for i, body in enumerate(continuous):
            want = pose(self.p.problem.target[i])
            if body is None or out[i] == want:
                continue
            shape, cell = self.p.problem.shapes[i], self.p.workspace.cell_size
            error = target_error(self.p.problem, i, out[i], self._floor.applied(body, body_radius_m(shape, cell)), cell)
            if error.estimate_within(self._tolerance):
                out[i] = want
        return out if out == poses or self._valid(out) else list(poses)

    def _valid(self, poses: list[Pose]) -> bool:
        try:
            self.world.state_from_poses(poses)
        except ProblemError:
            return False
        return True
