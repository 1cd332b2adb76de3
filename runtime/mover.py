"""Moving the arm: the one gate every motion of the cycle passes, the choice among alternative
paths, the push path the wrist can follow, and the judgement of how a move ended.

The gate (:meth:`Mover.move`), in this order: the arm's safety flags, the path check (unless the
caller just chose the path with :meth:`Mover.first_acceptable`, from the same state), the
operator's abort, then motion. A path refused there is :class:`Refused`: nothing moved, and the
cycle faults (stopping the arm first).
"""

from __future__ import annotations

import threading
from dataclasses import dataclass

import numpy as np

from npmo.calibration.continuous_pose import ContinuousPose
from npmo.drivers.errors import PathRejected
from npmo.drivers.types import MoveOutcome, MoveResult, Waypoint

from .config import MotionSettings
from .cycle_parts import CycleParts
from .push_path import PushPath, home_path, plan_correction, plan_push
from .states import Failure

# The pad is round: a push the wrist cannot follow from the first yaw is tried with the wrist
# turned by these quarter turns, in this order (none, a quarter either way, a half).
WRIST_YAW_TURNS: tuple[int, ...] = (0, 1, -1, 2)


@dataclass(frozen=True)
class Refused:
    """A motion refused before it started (a safety stop, the path check, the operator's abort)."""

    reason: str
    failure: Failure = Failure.PATH_REFUSED


@dataclass(frozen=True)
class MoveVerdict:
    """How a move that did not reach its end is taken: ``recoverable`` for a controller fault
    (a lost link, a watchdog, a stale state); a protective or emergency stop is an operator's."""

    reason: str
    recoverable: bool
    failure: Failure


def judge(result: MoveResult, doing: str) -> MoveVerdict:
    """The verdict on a move that did not reach its end, while ``doing`` (e.g. "going home")."""
    if result.outcome is MoveOutcome.FAULT:
        return MoveVerdict(f"the arm faulted while {doing}: {result.reason}", True, Failure.ARM_FAULT)
    if result.outcome is MoveOutcome.PRESS_LOST:
        return MoveVerdict(f"the press lost its top while {doing}: {result.reason}", True, Failure.ARM_FAULT)
    failure = Failure.OPERATOR if result.outcome is MoveOutcome.STOPPED else Failure.PROTECTIVE_STOP
    return MoveVerdict(f"the arm stopped while {doing} ({result.outcome.value}): {result.reason}", False, failure)


def controller_seconds(result: MoveResult) -> float | None:
    """The move's duration on the controller clock, where the backend traced it."""
    trace = result.trace
    if trace is None or len(trace.t) <= 1:
        return None
    return float(trace.t[-1] - trace.t[0])


class Mover:
    def __init__(self, parts: CycleParts, motion: MotionSettings, abort: threading.Event):
        self.p = parts
        self.motion = motion
        self._abort = abort
        self.moves = 0  # moves handed to the arm this session (a frame read after one must be newer)

    def move(self, waypoints: list[Waypoint], checked: bool = False) -> MoveResult | Refused:
        """Through the gate (see the module), then move; ``checked``: the path was just chosen by
        :meth:`first_acceptable`."""
        state = self.p.arm.state()
        if not state.safety.ok:
            return Refused(f"the arm reports a safety stop ({state.safety}) before moving", Failure.PROTECTIVE_STOP)
        if not checked:
            try:
                self.p.checker.check(waypoints, state.T_base_tcp, state.q)
            except PathRejected as exc:
                return Refused(f"path refused before motion: {exc}")
        if self._abort.is_set():
            return Refused("aborted by the operator: arm stopped", Failure.OPERATOR)
        self.moves += 1
        return self.p.arm.move_path(waypoints)

    def stop(self) -> None:
        """Stop the arm if it is connected; never raises (stopping must never mask the fault being handled)."""
        try:
            if self.p.arm.is_connected:
                self.p.arm.stop()
        except Exception:  # noqa: BLE001
            pass

    def first_acceptable(self, candidates: list[list[Waypoint]]) -> list[Waypoint] | None:
        """The first of ``candidates`` the path check accepts from where the arm is, else None."""
        state = self.p.arm.state()
        for path in candidates:
            try:
                self.p.checker.check(path, state.T_base_tcp, state.q)
                return path
            except PathRejected:
                continue
        return None

    def go_home(self) -> MoveResult | Refused:
        """Back to the looking pose (straight up first when below travel height)."""
        state = self.p.arm.state()
        return self.move(home_path(self.motion, state.T_base_tcp, self.p.object_height))

    def push_path(self, obj: int, grid_path: np.ndarray, start: ContinuousPose | None = None) -> tuple[PushPath, bool]:
        """The press-slip path for ``grid_path`` (from the body's continuous pose ``start``, where
        known: :func:`plan_push`) and whether it passed the path check: the first of the wrist's yaw
        turns (``WRIST_YAW_TURNS``) the check accepts. When none passes, the first is returned
        unchecked (the check before motion then refuses it, naming why)."""
        return self._first_of(self._push_variants(obj, grid_path, start))

    def _push_variants(self, obj: int, grid_path: np.ndarray, start: ContinuousPose | None) -> list[PushPath]:
        """The press-slip for ``grid_path`` at each of the wrist's yaw turns (``WRIST_YAW_TURNS``)."""
        shape = self.p.problem.shapes[obj]
        return [plan_push(self.p.workspace, shape, grid_path, self.p.object_height, self.motion,
                          extra_yaw=turns * np.pi / 2, start=start) for turns in WRIST_YAW_TURNS]

    def checked_push_path(self, obj: int, grid_path: np.ndarray, start: ContinuousPose | None
                          ) -> tuple[PushPath, str | None]:
        """:meth:`push_path`, with why the path check refuses it from where the arm is (None: it
        passes): the planner's choice is refused, not the session faulted, when the arm cannot make it."""
        pushes = self._push_variants(obj, grid_path, start)
        state = self.p.arm.state()
        first_reason: str | None = None
        for push in pushes:  # each checked once; the first refusal's reason is the one reported
            try:
                self.p.checker.check(push.waypoints, state.T_base_tcp, state.q)
                return push, None
            except PathRejected as exc:
                first_reason = first_reason or str(exc)
        return pushes[0], first_reason

    def correction_path(self, obj: int, start: ContinuousPose, goal: ContinuousPose) -> tuple[PushPath, bool]:
        """A corrective press-slip from the continuous pose ``start`` to ``goal``, as :meth:`push_path`."""
        shape = self.p.problem.shapes[obj]
        return self._first_of([plan_correction(self.p.workspace, shape, start, goal, self.p.object_height, self.motion,
                                               extra_yaw=turns * np.pi / 2) for turns in WRIST_YAW_TURNS])

    def _first_of(self, pushes: list[PushPath]) -> tuple[PushPath, bool]:
        accepted = self.first_acceptable([p.waypoints for p in pushes])
        if accepted is None:
            return pushes[0], False
        return next(p for p in pushes if p.waypoints is accepted), True
