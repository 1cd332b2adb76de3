"""What a session leaves behind: its records, its counts, the recorder, the status lines, the result.

The cycle hands everything it reports to a :class:`CycleLog`: the seconds of each stage of the
cycle under way (perceive, plan, execute, and "record", the recorder's own time), the record of
each push, the operator's status lines, the calls to a :class:`Recorder` (a rerun
:class:`~npmo.runtime.recording.SessionRecorder`, or :class:`NullRecorder` when nothing is
recorded: then no "record" stage is counted) and, at the end, the :class:`SessionResult` and its
JSON, with every object's final distance from its target (:class:`~npmo.runtime.target_check.TargetCheck`)
where it is known.
"""

from __future__ import annotations

import dataclasses

import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from enum import Enum
from typing import Callable, Protocol, runtime_checkable

import numpy as np

from npmo.drivers.types import DepthFrame, MotionTrace

from .states import Failure, Phase, StateMachine, Transition
from .target_check import TargetCheck

Pose = tuple[int, int, int]


@runtime_checkable
class Recorder(Protocol):
    """The session recording the cycle writes to (see :class:`~npmo.runtime.recording.SessionRecorder`)."""

    def start_cycle(self, cycle: int) -> None: ...

    def transition(self, source: str, target: str, reason: str) -> None: ...

    def depth(self, depth_m: np.ndarray, fx: float, fy: float, cx: float, cy: float, T_base_cam: np.ndarray,
              color: np.ndarray | None = None) -> None: ...

    def layouts(self, *, target: np.ndarray, perceived: np.ndarray | None = None,
                predicted: np.ndarray | None = None) -> None: ...

    def action(self, *, obj: int, name: str, primitive: str, grid_path: np.ndarray, path_base: np.ndarray) -> None: ...

    def motion(self, *, commanded: np.ndarray, measured_t: np.ndarray, measured: np.ndarray, q: np.ndarray) -> None: ...

    def timings(self, seconds: dict[str, float]) -> None: ...

    def summary(self, summary: dict) -> None: ...


class NullRecorder:
    """Records nothing: the recorder of a session run without one."""

    def start_cycle(self, cycle: int) -> None:
        pass

    def transition(self, source: str, target: str, reason: str) -> None:
        pass

    def depth(self, depth_m: np.ndarray, fx: float, fy: float, cx: float, cy: float, T_base_cam: np.ndarray,
              color: np.ndarray | None = None) -> None:
        pass

    def layouts(self, *, target: np.ndarray, perceived: np.ndarray | None = None,
                predicted: np.ndarray | None = None) -> None:
        pass

    def action(self, *, obj: int, name: str, primitive: str, grid_path: np.ndarray, path_base: np.ndarray) -> None:
        pass

    def motion(self, *, commanded: np.ndarray, measured_t: np.ndarray, measured: np.ndarray, q: np.ndarray) -> None:
        pass

    def timings(self, seconds: dict[str, float]) -> None:
        pass

    def summary(self, summary: dict) -> None:
        pass


class Outcome(str, Enum):
    SOLVED = "solved"  # every object seen within the tolerance of its target (continuous poses)
    # every object on its target's cell, but some not within the tolerance or not confirmed (no
    # sub-cell pose): the session stops with the arm stopped and says which
    NOT_REACHED = "not_reached"
    FAULT = "fault"  # stopped: a fault, a limit, or a planner that found nothing to do
    INTERRUPTED = "interrupted"  # the operator stopped it (Ctrl-C, or the abort key)


@dataclass
class SessionCounts:
    """The session's counters, over all its cycles."""

    pushes: int = 0  # every push: the planner's and the corrective ones
    # corrective pushes and pull-backs: the low-level policy's, finishing the planner's pushes
    # (each object's bounded by ``cycle.max_corrections``); the episode's limit counts the others
    corrections: int = 0
    mismatches: int = 0  # pushes whose result differed from the prediction
    consecutive_mismatches: int = 0
    recoveries: int = 0
    failed_looks: int = 0  # in a row, since the last good look (reset when the cycle recovers)
    doubts_settled: int = 0  # blocking perception doubts the cycle settled itself (see observer.settle_doubts)
    relooks: int = 0  # viewpoints offered after failed looks, over the session (the pattern goes on)
    nudges: int = 0  # objects seen a cell or bin beside their expected pose, kept there (observer.NUDGE_CELLS)
    close_looks: int = 0  # views from close above objects unconfirmed at their targets (observer.confirm_closer)
    plans_ahead_used: int = 0  # decisions planned while the arm pushed, taken (plan_ahead)
    plans_ahead_discarded: int = 0  # ... discarded: the look after the push did not match the prediction

    @property
    def planner_pushes(self) -> int:
        """The pushes the planner chose: the steps of the episode its limit counts."""
        return self.pushes - self.corrections


@dataclass
class CycleRecord:
    """One push: what was planned, how it went, what was seen after it."""

    cycle: int
    object: int
    name: str
    primitive: str
    path_cells: int
    move: str  # the MoveOutcome's value
    mismatch: str | None = None  # why the seen layout differs from the prediction, None when it agrees
    timings: dict[str, float] = field(default_factory=dict)  # seconds: perceive, plan, execute, record
    sim_seconds: float | None = None  # the push's duration on the controller clock


@dataclass
class SessionResult:
    outcome: Outcome
    reason: str
    pushes: int
    cycles: list[CycleRecord]
    mismatches: int
    recoveries: int
    perceived_poses: list[Pose] | None  # the last layout seen
    transitions: list[Transition]
    wall_seconds: float
    final: TargetCheck | None = None  # how far each object was from its target in the last layout seen
    failure: Failure | None = None  # why it ended without DONE (None when solved)
    counts: SessionCounts | None = None  # the session's counters (close looks, nudges, plans ahead, ...)

    @property
    def solved(self) -> bool:
        return self.outcome is Outcome.SOLVED

    def stage_seconds(self) -> dict[str, list[float]]:
        stages: dict[str, list[float]] = {}
        for c in self.cycles:
            for k, v in c.timings.items():
                stages.setdefault(k, []).append(v)
        return stages

    def to_json(self) -> dict:
        return {
            "outcome": self.outcome.value, "failure": self.failure.value if self.failure else None,
            "reason": self.reason, "pushes": self.pushes,
            "corrections": self.counts.corrections if self.counts else 0, "mismatches": self.mismatches,
            "recoveries": self.recoveries, "wall_seconds": round(self.wall_seconds, 3),
            "perceived_poses": [list(p) for p in self.perceived_poses] if self.perceived_poses else None,
            "tolerance": self.final.tolerance.to_json() if self.final else None,
            "final_errors": self.final.to_json() if self.final else None,
            "cycles": [_cycle_json(c) for c in self.cycles],
            "transitions": [{"cycle": t.cycle, "from": t.source.value, "to": t.target.value, "reason": t.reason}
                            for t in self.transitions],
        }


def _cycle_json(c: CycleRecord) -> dict:
    return {"cycle": c.cycle, "object": c.object, "name": c.name, "primitive": c.primitive,
            "path_cells": c.path_cells, "move": c.move, "mismatch": c.mismatch,
            "timings": {k: round(v, 4) for k, v in c.timings.items()},
            "sim_seconds": None if c.sim_seconds is None else round(c.sim_seconds, 3)}


def cycle_status_line(record: CycleRecord, home: str) -> str:
    """The operator's line for a finished push; ``home`` is ``"k/n home"`` (empty before any layout)."""
    t = record.timings
    return (f"cycle {record.cycle:3d}  push {record.name:>4s} {record.primitive:5s} {record.path_cells:3d} cells  "
            f"{record.move:8s} {'MISMATCH ' if record.mismatch else ''}{home}  perceive {t.get('perceive', 0) * 1e3:4.0f} ms"
            f"  plan {t.get('plan', 0):5.2f} s  execute {t.get('execute', 0):5.2f} s")


def transition_status_line(t: Transition) -> str | None:
    """The operator sees the pause take hold, a recovery start, and why a pause went on; else None."""
    if t.target in (Phase.PAUSED, Phase.RECOVER) or t.source is Phase.PAUSED:
        return f"{t.target.value}: {t.reason}"
    return None


class CycleLog:
    """The records, stage timings, recorder calls and status lines of one session."""

    def __init__(self, recorder: Recorder | None, status: Callable[[str], None] | None = None):
        self._recording = recorder is not None
        self.recorder: Recorder = recorder if recorder is not None else NullRecorder()
        self.status = status or (lambda line: None)
        self.records: list[CycleRecord] = []
        self.pending: CycleRecord | None = None  # a push whose result has not been seen yet
        self._timings: dict[str, float] = {}  # seconds per stage of the cycle under way

    # -- timings ------------------------------------------------------------------------------
    def add_time(self, stage: str, seconds: float) -> None:
        self._timings[stage] = self._timings.get(stage, 0.0) + seconds

    @contextmanager
    def _record_stage(self) -> Iterator[None]:
        """The recorder's time, counted as the "record" stage (when recording)."""
        t0 = time.perf_counter()
        yield
        if self._recording:
            self.add_time("record", time.perf_counter() - t0)

    # -- what the cycle records -----------------------------------------------------------------
    def depth(self, frame: DepthFrame, T_base_cam: np.ndarray) -> None:
        k = frame.intrinsics
        with self._record_stage():
            self.recorder.depth(frame.depth, k.fx, k.fy, k.cx, k.cy, T_base_cam, color=frame.color)

    def layouts(self, target: np.ndarray, perceived: np.ndarray | None, predicted: np.ndarray | None) -> None:
        with self._record_stage():
            self.recorder.layouts(target=target, perceived=perceived, predicted=predicted)

    def action(self, record: CycleRecord, grid_path: np.ndarray, path_base: np.ndarray) -> None:
        with self._record_stage():
            self.recorder.action(obj=record.object, name=record.name, primitive=record.primitive, grid_path=grid_path,
                                 path_base=path_base)

    def motion(self, commanded: np.ndarray, trace: MotionTrace) -> None:
        with self._record_stage():
            self.recorder.motion(commanded=commanded, measured_t=trace.t, measured=trace.tcp_measured, q=trace.q)

    def transition(self, t: Transition) -> None:
        """Every transition: the status line when the operator should see it, and the recorder's."""
        line = transition_status_line(t)
        if line is not None:
            self.status(line)
        if t.target is Phase.PLAN:
            self.recorder.start_cycle(t.cycle)
        self.recorder.transition(t.source.value, t.target.value, t.reason)

    def close_cycle(self, record: CycleRecord, at_target: np.ndarray | None, how_far: str = "") -> None:
        """The push's stage timings recorded and kept with it, its status line shown (``at_target``:
        per object, in the layout last seen; None before any; ``how_far``: how far off the objects on
        their target cells are), the next cycle's timings started."""
        with self._record_stage():
            self.recorder.timings(dict(self._timings))
        record.timings = dict(self._timings)
        self.records.append(record)
        home = "" if at_target is None else f"{int(at_target.sum())}/{len(at_target)} home"
        if home and how_far:
            home += f" ({how_far})"
        self.status(cycle_status_line(record, home))
        self._timings = {}
        self.pending = None

    # -- the end --------------------------------------------------------------------------------
    def finish(self, outcome: Outcome, reason: str, counts: SessionCounts, layout: list[Pose] | None,
               machine: StateMachine, t0: float, final: TargetCheck | None = None,
               failure: Failure | None = None) -> SessionResult:
        """The session's result (a push never verified is kept, marked so) and the recorder's summary
        (``final``: each object's distance from its target in the last layout seen)."""
        if self.pending is not None:
            self.pending.mismatch = "not verified: the session ended first"
            self.records.append(self.pending)
            self.pending.timings = dict(self._timings)
            self.pending = None
        result = SessionResult(outcome, reason, counts.pushes, self.records, counts.mismatches, counts.recoveries,
                               layout, list(machine.history), time.perf_counter() - t0, final, failure,
                               dataclasses.replace(counts))
        if self._recording:
            stages = result.stage_seconds()
            self.recorder.summary({
                "outcome": outcome.value, "failure": failure.value if failure else None, "reason": reason,
                "pushes": counts.pushes, "corrections": counts.corrections, "cycles": machine.cycle,
                "mismatches": counts.mismatches, "recoveries": counts.recoveries,
                "plans_ahead": {"used": counts.plans_ahead_used, "discarded": counts.plans_ahead_discarded},
                "wall_seconds": round(result.wall_seconds, 3),
                "tolerance": final.tolerance.to_json() if final else None,
                "final_errors": final.to_json() if final else None,
                "median_seconds": {k: round(float(np.median(v)), 4) for k, v in stages.items()}})
        return result
