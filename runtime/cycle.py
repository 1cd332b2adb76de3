"""The closed perceive-plan-execute cycle, the same for the MuJoCo workcell and a real one.

:class:`RearrangementCycle` drives the :mod:`~npmo.runtime.states` machine over the drivers'
interfaces: an :class:`~npmo.drivers.Arm`, a :class:`~npmo.drivers.DepthCamera`, the camera's
pose from the arm's joints, a :class:`~npmo.perception.pipeline.Perceiver` and a planner. It
never assumes a push did what was planned: after each push VERIFY looks again, counts a
mismatch when the layout differs from the prediction, and the next PLAN starts from what was
seen. Every path passes :class:`~npmo.runtime.path_check.PathChecker` before the arm moves;
every fault stops the arm first. Ctrl-C (KeyboardInterrupt) stops the arm, ends the session in
FAULT with the record closed, and re-raises.
"""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass, field
from enum import Enum
from typing import Callable

import numpy as np

from npmo.calibration.workspace import Workspace
from npmo.drivers.errors import DriverError, PathRejected
from npmo.drivers.interfaces import Arm, DepthCamera
from npmo.drivers.types import MoveOutcome, MoveResult, Waypoint
from npmo.perception.pipeline import Perceiver
from npmo.perception.result import PerceptionResult
from npmo.policies.grid_world import GridState, GridWorld, Primitive
from npmo.policies.problem import Problem

from .config import RuntimeConfig
from .path_check import PathChecker
from .push_path import PushPath, home_path, look_above_path, look_path, path_with_margin, plan_push
from .states import Phase, StateMachine, Transition


BLOB_TOLERANCE_CELLS = 12  # an unexplained blob this small touching an object is that object's edge


class Outcome(str, Enum):
    SOLVED = "solved"  # every object seen at its target
    FAULT = "fault"  # stopped: a fault, a limit, or a planner that found nothing to do
    INTERRUPTED = "interrupted"  # the operator stopped it (Ctrl-C, or the abort key)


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
    perceived_poses: list[tuple[int, int, int]] | None  # the last layout seen
    transitions: list[Transition]
    wall_seconds: float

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
            "outcome": self.outcome.value, "reason": self.reason, "pushes": self.pushes, "mismatches": self.mismatches,
            "recoveries": self.recoveries, "wall_seconds": round(self.wall_seconds, 3),
            "perceived_poses": [list(p) for p in self.perceived_poses] if self.perceived_poses else None,
            "cycles": [{"cycle": c.cycle, "object": c.object, "name": c.name, "primitive": c.primitive,
                        "path_cells": c.path_cells, "move": c.move, "mismatch": c.mismatch,
                        "timings": {k: round(v, 4) for k, v in c.timings.items()},
                        "sim_seconds": None if c.sim_seconds is None else round(c.sim_seconds, 3)} for c in self.cycles],
            "transitions": [{"cycle": t.cycle, "from": t.source.value, "to": t.target.value, "reason": t.reason}
                            for t in self.transitions],
        }


def _pose(p) -> tuple[int, int, int]:
    return tuple(int(v) for v in p)


def _same_pose(seen, want, equivalent_rotations) -> bool:
    """The same pose, or the same cell at a rotation that looks the same (a symmetric body)."""
    return _pose(seen) == _pose(want) or (_pose(seen)[:2] == _pose(want)[:2] and int(want[2]) in equivalent_rotations)


class _Stop(Exception):
    """Ends the run loop: the machine reached a terminal state."""


@dataclass
class CycleParts:
    """Everything the cycle works with; backends are behind the drivers' interfaces."""

    problem: Problem  # the scenario: shapes, walls and targets (its initial poses are never used: they are seen)
    workspace: Workspace
    arm: Arm
    camera: DepthCamera
    camera_pose: Callable[[np.ndarray], np.ndarray]  # joints -> T_base_cam
    perceiver: Perceiver
    planner: object  # npmo.policies.planners.base.Planner
    object_height: float
    checker: PathChecker
    recorder: object | None = None  # npmo.runtime.recording.SessionRecorder
    camera_in_pad_xy: tuple[float, float] = (0.06, 0.0)  # the camera beside the pad axis, tool frame (the mount)


class RearrangementCycle:
    def __init__(self, parts: CycleParts, config: RuntimeConfig, status: Callable[[str], None] | None = None,
                 recover_arm_faults: bool = True):
        """``recover_arm_faults``: a move that ended FAULT (a lost link, a watchdog, a stale state)
        is recovered automatically (reconnect, home, look again; the simulation) or ends the
        session for an operator to decide (a real workcell: nothing moves again unasked)."""
        self.p = parts
        self.config = config
        self.recover_arm_faults = recover_arm_faults
        self.status = status or (lambda line: None)
        self.world = GridWorld(parts.problem)
        self.machine = StateMachine(self._record_transition)
        self.records: list[CycleRecord] = []
        self.pushes = 0
        self.mismatches = 0
        self.consecutive_mismatches = 0
        self.recoveries = 0
        self.failed_looks = 0
        self.doubts_settled = 0  # blocking perception doubts the cycle settled (see _settle_doubts)
        self._relooks = 0  # viewpoints tried after failed looks, over the session (the pattern goes on)
        self._missing_xy: np.ndarray | None = None  # where the objects a failed look missed were expected
        self._pause = threading.Event()
        self._resume = threading.Event()
        self._abort = threading.Event()
        self._seen: set[bytes] = set()
        self._arrived = np.zeros(self.world.n, dtype=bool)
        self._layout: list[tuple[int, int, int]] | None = None  # last valid perceived poses
        self._predicted: np.ndarray | None = None
        self._pending: CycleRecord | None = None
        self._target_grid = self.world.state_from_poses(parts.problem.target).grid.copy()
        self._timings: dict[str, float] = {}  # seconds per stage of the cycle under way
        self._look_problem = ""

    # -- operator ---------------------------------------------------------------------------
    def request_pause(self) -> None:
        """Pause at the next phase boundary (the arm finishes the move under way, then holds)."""
        self._resume.clear()
        self._pause.set()

    def resume(self) -> None:
        self._pause.clear()
        self._resume.set()

    def request_abort(self) -> None:
        """Stop the arm now (safe from another thread, e.g. the keyboard's), then end the session
        INTERRUPTED at the next check: a move under way ends STOPPED, a pause is left."""
        self._abort.set()
        self._stop_arm()
        self._resume.set()

    # -- the run ----------------------------------------------------------------------------
    def run(self) -> SessionResult:
        t0 = time.perf_counter()
        m = self.machine
        outcome, reason = Outcome.FAULT, ""
        try:
            m.go(Phase.CONNECT, "session started")
            self._connect()
            m.go(Phase.HOME, "arm and camera connected")
            while not m.finished:
                self._step()
        except _Stop:
            pass
        except KeyboardInterrupt:
            self._stop_arm()
            if not m.finished:
                m.go(Phase.FAULT, "interrupted by the operator (Ctrl-C): arm stopped")
            self._finish(Outcome.INTERRUPTED, "interrupted by the operator", t0)
            raise
        except Exception as exc:  # any fault: stop the arm first, keep the record
            self._stop_arm()
            if not m.finished:
                m.go(Phase.FAULT, f"{type(exc).__name__}: {exc}")
        last = m.history[-1]
        if m.phase is Phase.DONE:
            outcome, reason = Outcome.SOLVED, last.reason
        elif self._abort.is_set():
            outcome, reason = Outcome.INTERRUPTED, f"aborted by the operator ({last.reason})"
        else:
            reason = last.reason
        return self._finish(outcome, reason, t0)

    def _finish(self, outcome: Outcome, reason: str, t0: float) -> SessionResult:
        if self._pending is not None:  # a push whose result was never seen
            self._pending.mismatch = "not verified: the session ended first"
            self.records.append(self._pending)
            self._pending.timings = dict(self._timings)
            self._pending = None
        result = SessionResult(outcome, reason, self.pushes, self.records, self.mismatches, self.recoveries,
                               self._layout, list(self.machine.history), time.perf_counter() - t0)
        rec = self.p.recorder
        if rec is not None:
            stages = result.stage_seconds()
            rec.summary({"outcome": outcome.value, "reason": reason, "pushes": self.pushes, "cycles": self.machine.cycle,
                         "mismatches": self.mismatches, "recoveries": self.recoveries,
                         "wall_seconds": round(result.wall_seconds, 3),
                         "median_seconds": {k: round(float(np.median(v)), 4) for k, v in stages.items()}})
        return result

    def _step(self) -> None:
        m = self.machine
        if self._abort.is_set():
            self._fault("aborted by the operator: arm stopped")
        if self._pause.is_set() and m.phase in (Phase.HOME, Phase.PERCEIVE, Phase.PLAN, Phase.VERIFY):
            m.go(Phase.PAUSED, "paused by the operator")
            self._resume.wait()
            if self._abort.is_set():
                self._fault("aborted by the operator while paused")
            m.go(Phase.HOME, "resumed by the operator: home, then look again")
            return
        handler = {
            Phase.HOME: self._home,
            Phase.PERCEIVE: self._perceive,
            Phase.PLAN: self._plan,
            Phase.EXECUTE: self._execute,
            Phase.VERIFY: self._verify,
            Phase.RECOVER: self._recover,
        }[m.phase]
        handler()

    def _fault(self, reason: str) -> None:
        self._stop_arm()
        self.machine.go(Phase.FAULT, reason)
        raise _Stop

    def _stop_arm(self) -> None:
        try:
            if self.p.arm.is_connected:
                self.p.arm.stop()
        except Exception:  # noqa: BLE001 -- stopping must never mask the fault being handled
            pass

    # -- what is expected ---------------------------------------------------------------------
    def _reference(self) -> list[tuple[int, int, int]] | None:
        """Where the objects should be: the plan's prediction, else the last layout seen."""
        poses = self._predicted if self._predicted is not None else self._layout
        return None if poses is None else [_pose(p) for p in poses]

    # -- phases -----------------------------------------------------------------------------
    def _connect(self) -> None:
        try:
            self.p.arm.connect()
            self.p.camera.connect()
        except DriverError as exc:
            self._fault(f"could not connect: {exc}")

    def _move(self, waypoints: list[Waypoint], checked: bool = False) -> MoveResult:
        """Check the path (unless ``_first_acceptable`` just did, from the same state), then move;
        a refused path is a fault before any motion, and so is an abort that came during the checks."""
        state = self.p.arm.state()
        if not state.safety.ok:
            self._fault(f"the arm reports a safety stop ({state.safety}) before moving")
        if not checked:
            try:
                self.p.checker.check(waypoints, state.T_base_tcp, state.q)
            except PathRejected as exc:
                self._fault(f"path refused before motion: {exc}")
        if self._abort.is_set():
            self._fault("aborted by the operator: arm stopped")
        return self.p.arm.move_path(waypoints)

    def _first_acceptable(self, candidates: list[list[Waypoint]]) -> list[Waypoint] | None:
        """The first of ``candidates`` the path check accepts from where the arm is, else None."""
        state = self.p.arm.state()
        for path in candidates:
            try:
                self.p.checker.check(path, state.T_base_tcp, state.q)
                return path
            except PathRejected:
                continue
        return None

    def _home(self) -> None:
        state = self.p.arm.state()
        path = home_path(self.config.motion, state.T_base_tcp, self.p.object_height)
        result = self._move(path)
        if not result.reached:
            self._move_failed(result, "going home")
            return
        self.machine.go(Phase.PERCEIVE, "at home: the camera sees the grid")

    def _look(self) -> PerceptionResult | None:
        """Read a frame at home and perceive it; None (counted) when perception cannot be trusted."""
        t0 = time.perf_counter()
        q = self.p.arm.state().q
        frame = self.p.camera.read()
        t_base_cam = self.p.camera_pose(q)
        reference = self._reference()
        result = self.p.perceiver.perceive(frame, t_base_cam, prior=reference)
        self._add_time("perceive", time.perf_counter() - t0)
        k = frame.intrinsics
        self._record("depth", frame.depth, k.fx, k.fy, k.cx, k.cy, t_base_cam)
        predicted = self.world.state_from_poses(self._predicted).grid if self._predicted is not None else None
        self._record("layouts", target=self._target_grid, perceived=result.occupancy, predicted=predicted)
        if not result.ok:
            result = self._look_closer(result, reference)
        if not result.ok:
            result = self._settle_doubts(result, reference)
        low = [o.name for i, o in enumerate(result.objects) if o.pose is not None
               and o.confidence < self.config.perception.min_confidence
               and (reference is None or _pose(o.pose) != reference[i])]
        if result.ok and not low:
            self.failed_looks = 0
            return result
        self.failed_looks += 1
        blocking = [f"{d.kind.value}: {d.message}" for d in result.diagnostics if d.blocking]
        if low:
            blocking.append(f"low confidence: {', '.join(low)}")
        self._look_problem = "; ".join(blocking) or "incomplete layout"
        self._missing_xy = self._expected_xy([i for i, o in enumerate(result.objects) if o.pose is None])
        return None

    def _settle_doubts(self, result, reference):
        """Blocking doubts the cycle can settle itself, when the layout is otherwise complete:
        a split of touching objects perception was unsure of, when its best split is the one the
        plan predicted (the expectation breaks the tie); and a small unexplained blob touching an
        object (its edge a millimetre off the cells after a push), up to ``BLOB_TOLERANCE_CELLS``.
        Anything else stays blocking. Returns the result with those doubts made non-blocking."""
        from dataclasses import replace

        from npmo.perception.result import DiagnosticKind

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
                agree = all(_same_pose(result.objects[i].pose, reference[i], result.objects[i].equivalent_rotations)
                            for i in idx)
                if idx and agree:
                    settled.append(replace(d, blocking=False, message=d.message + " (settled: the predicted split)"))
                    continue
            return result
        self.doubts_settled += sum(1 for a, b in zip(result.diagnostics, settled) if a.blocking and not b.blocking)
        return replace(result, diagnostics=tuple(settled))

    def _look_closer(self, result, reference):
        """When the only trouble is objects not seen (a wall or a neighbour hid them from here), look
        at each from straight above where it was expected and take it from that frame; the whole
        layout is then checked for overlaps. Returns the completed result, or ``result`` unchanged."""
        from dataclasses import replace

        from npmo.perception.result import DiagnosticKind
        from npmo.policies.problem import ProblemError

        blocking = [d for d in result.diagnostics if d.blocking]
        missing = [i for i, o in enumerate(result.objects) if o.pose is None]
        if not missing or any(d.kind is not DiagnosticKind.MISSING for d in blocking):
            return result
        objects = list(result.objects)
        for i in missing:
            path = self._first_acceptable([look_above_path(self.config.motion, self._expected_xy([i]), self.p.camera_in_pad_xy)])
            if path is None or not self._move(path, checked=True).reached:
                return result
            frame = self.p.camera.read()
            closer = self.p.perceiver.perceive(frame, self.p.camera_pose(self.p.arm.state().q), prior=reference)
            if closer.objects[i].pose is None:
                return result
            objects[i] = closer.objects[i]
        poses = [o.pose for o in objects]
        try:
            self.world.state_from_poses(poses)
        except ProblemError:
            return result
        kept = tuple(d for d in result.diagnostics if d.kind is not DiagnosticKind.MISSING)
        return replace(result, objects=tuple(objects), diagnostics=kept, layout=self.p.problem.with_initial(poses))

    def _expected_xy(self, objects: list[int]) -> np.ndarray | None:
        """Base-frame xy of where ``objects`` should be: the prediction, else the last layout seen,
        else (before the first complete look) the scenario's initial poses. Only ever a hint of
        where to point the camera: what is taken as the layout is always what a frame showed."""
        if not objects:
            return None
        poses = self._reference() or [_pose(p) for p in self.p.problem.initial]
        from npmo.calibration.workspace import object_pose_in_base

        points = [object_pose_in_base(self.p.workspace, self.p.problem.shapes[i], poses[i])[:2, 3] for i in objects]
        return np.mean(points, axis=0)

    def _accept(self, result: PerceptionResult) -> str | None:
        """Take the seen layout as the truth; returns why it differs from the prediction, if it does."""
        poses = [_pose(o.pose) for o in result.objects]
        reference = self._reference()
        if reference is not None:
            poses = self._keep_identities(poses, reference)
        mismatch = None
        if self._predicted is not None:
            wrong = []
            for i, (seen, want) in enumerate(zip(poses, reference)):
                if _same_pose(seen, want, result.objects[i].equivalent_rotations):
                    poses[i] = want  # indistinguishable rotations: keep the planned one
                    continue
                wrong.append(f"{self.p.problem.names[i]} at {list(seen)}, predicted {list(want)}")
            if wrong:
                mismatch = "; ".join(wrong)
        self._layout = poses
        self._predicted = None
        return mismatch

    def _keep_identities(self, poses: list[tuple], reference: list[tuple]) -> list[tuple]:
        """Objects of identical shape cannot be told apart by looking: among each such group, give
        the seen poses to the objects whose expected poses they are nearest (a tracker's choice;
        perception's own assignment of twins is arbitrary)."""
        from scipy.optimize import linear_sum_assignment

        groups: dict[tuple, list[int]] = {}
        for i, shape in enumerate(self.p.problem.shapes):
            groups.setdefault(tuple(sorted(map(tuple, shape))), []).append(i)
        out = list(poses)
        for members in groups.values():
            if len(members) < 2:
                continue
            cost = np.array([[abs(poses[j][0] - reference[i][0]) + abs(poses[j][1] - reference[i][1])
                              + min((poses[j][2] - reference[i][2]) % 24, (reference[i][2] - poses[j][2]) % 24)
                              for j in members] for i in members], dtype=float)
            rows, cols = linear_sum_assignment(cost)
            for r, c in zip(rows, cols):
                out[members[r]] = poses[members[c]]
        return out

    def _perceive(self) -> None:
        if self.failed_looks > 0:  # another viewpoint: the next of the pattern the arm can reach from here
            candidates = []
            for _ in range(8):
                self._relooks += 1
                candidates.append(look_path(self.config.motion, self._relooks, self._missing_xy, self.p.camera_in_pad_xy))
            path = self._first_acceptable(candidates)
            moved = self._move(candidates[-1]) if path is None else self._move(path, checked=True)
            if not moved.reached:
                self._move_failed(moved, "moving to look again")
                return
        self._look_and_go_on()

    def _verify(self) -> None:
        self._look_and_go_on()

    def _look_and_go_on(self) -> None:
        """Look; take what was seen (comparing it with a pending prediction) or try again."""
        result = self._look()
        if result is None:
            self._failed_look()
            return
        self._after_look(self._accept(result))

    def _failed_look(self) -> None:
        if self.failed_looks >= self.config.perception.max_attempts:
            self.failed_looks = 0
            self._recover_or_fault(f"perception failed {self.config.perception.max_attempts} times: {self._look_problem}")
            return
        self.machine.go(Phase.PERCEIVE, f"look again ({self.failed_looks}/{self.config.perception.max_attempts}): "
                                        f"{self._look_problem}")

    def _after_look(self, mismatch: str | None) -> None:
        record = self._pending
        if record is not None:
            record.mismatch = mismatch
            self._close_cycle(record)
            self._pending = None
        if mismatch is not None:
            self.mismatches += 1
            self.consecutive_mismatches += 1
            limit = self.config.cycle.max_consecutive_mismatches
            if self.consecutive_mismatches >= limit:
                self._fault(f"{self.consecutive_mismatches} pushes in a row did not do what was planned (last: {mismatch})")
        elif record is not None:
            self.consecutive_mismatches = 0
        poses = np.asarray(self._layout, dtype=np.int64)
        home = np.all(poses == self.world.targets, axis=1)
        self._arrived |= home
        if home.all():
            self.machine.go(Phase.DONE, f"every object is at its target after {self.pushes} pushes")
            raise _Stop
        note = f"mismatch: {mismatch}" if mismatch else "as predicted" if record is not None else "layout seen"
        self.machine.go(Phase.PLAN, f"{int(home.sum())}/{len(home)} objects at target; {note}")

    def _state(self) -> GridState:
        state = self.world.state_from_poses(self._layout)
        state.seen |= self._seen
        state.arrived_before[:] = self._arrived
        state.steps = self.pushes
        return state

    def _plan(self) -> None:
        cfg = self.config.cycle
        if self.machine.cycle > cfg.max_cycles:
            self._fault(f"reached the limit of {cfg.max_cycles} cycles")
        if self.pushes >= self.world.t_max:
            self._fault(f"{self.pushes} pushes without finishing (the episode's limit is {self.world.t_max})")
        state = self._state()
        self._seen.add(state.layout_key())
        t0 = time.perf_counter()
        action = self.p.planner.act(state.copy())
        self._add_time("plan", time.perf_counter() - t0)
        if action is None:
            blocked = self.world.infeasible_objects()
            why = (f"{', '.join(self.p.problem.names[i] for i in blocked)} cannot reach the target even alone"
                   if blocked else "no legal push leads on")
            self._fault(f"the planner found no action: {why}")
        obj, prim = int(action[0]), int(action[1])
        path = path_with_margin(self.world, state, obj, prim)
        predicted = state.copy()
        step = self.world.step(predicted, obj, prim)
        if not step.legal:
            self._fault(f"the planner chose an illegal push ({self.p.problem.names[obj]}, {Primitive(prim).name.lower()})")
        self._action = (obj, prim, path, predicted)
        name = self.p.problem.names[obj]
        self.machine.go(Phase.EXECUTE, f"push {name} {Primitive(prim).name.lower()} ({len(path) - 1} cells)")

    def _execute(self) -> None:
        obj, prim, path, predicted = self._action
        name = self.p.problem.names[obj]
        push, checked = self._reachable_push(obj, path)
        record = CycleRecord(self.machine.cycle, obj, name, Primitive(prim).name.lower(), len(path) - 1, "")
        self._record("action", obj=obj, name=name, primitive=record.primitive, grid_path=np.asarray(path),
                     path_base=push.pressed_track_base)
        t0 = time.perf_counter()
        result = self._move(push.waypoints, checked=checked)
        self._add_time("execute", time.perf_counter() - t0)
        record.move = result.outcome.value
        record.sim_seconds = float(result.trace.t[-1] - result.trace.t[0]) if result.trace is not None and len(result.trace.t) > 1 else None
        if result.trace is not None:
            tr = result.trace
            self._record("motion", commanded=push.positions, measured_t=tr.t, measured=tr.tcp_measured, q=tr.q)
        self.pushes += 1
        self._predicted = predicted.poses.copy()
        self._pending = record
        if not result.reached:
            self._close_cycle(record)
            self._pending = None
            self._move_failed(result, f"pushing {name}")
            return
        self.machine.go(Phase.VERIFY, f"push of {name} done in {result.duration_s:.1f} s; look again")

    def _reachable_push(self, obj: int, path: np.ndarray) -> tuple[PushPath, bool]:
        """The press-slip path for ``path`` and whether it passed the path check; the pad is round,
        so when the wrist cannot follow the object's turn from the first yaw, the same push is tried
        with the wrist a quarter or half turn round. When none passes, the first is returned
        unchecked (the check before motion then refuses it, naming why)."""
        pushes = [plan_push(self.p.workspace, self.p.problem.shapes[obj], path, self.p.object_height, self.config.motion,
                            extra_yaw=turns * np.pi / 2) for turns in (0, 1, -1, 2)]
        accepted = self._first_acceptable([p.waypoints for p in pushes])
        if accepted is None:
            return pushes[0], False
        return next(p for p in pushes if p.waypoints is accepted), True

    def _move_failed(self, result: MoveResult, doing: str) -> None:
        if result.outcome is MoveOutcome.FAULT and not self.recover_arm_faults:
            self._fault(f"the arm faulted while {doing}: {result.reason}")
        if result.outcome is MoveOutcome.FAULT:
            self._recover_or_fault(f"the arm faulted while {doing}: {result.reason}")
        else:  # a protective or emergency stop, or stop(): an operator must look
            self._fault(f"the arm stopped while {doing} ({result.outcome.value}): {result.reason}")

    def _recover_or_fault(self, reason: str) -> None:
        if self.recoveries >= self.config.cycle.max_recoveries:
            self._fault(f"{reason} (after {self.recoveries} recoveries)")
        self.recoveries += 1
        self._predicted = None  # after a fault the prediction means nothing: take what is seen
        self.machine.go(Phase.RECOVER, reason)

    def _recover(self) -> None:
        self._stop_arm()
        clear = getattr(self.p.arm, "clear_fault", None)
        if callable(clear):
            clear()
        self.machine.go(Phase.HOME, f"recovery {self.recoveries}/{self.config.cycle.max_recoveries}: home, look again")

    # -- timings and recording --------------------------------------------------------------
    def _add_time(self, stage: str, seconds: float) -> None:
        self._timings[stage] = self._timings.get(stage, 0.0) + seconds

    def _record(self, what: str, *args, **kwargs) -> None:
        """Call the recorder's ``what`` (when recording), its time counted as the "record" stage."""
        rec = self.p.recorder
        if rec is None:
            return
        t = time.perf_counter()
        getattr(rec, what)(*args, **kwargs)
        self._add_time("record", time.perf_counter() - t)

    def _close_cycle(self, record: CycleRecord) -> None:
        self._record("timings", dict(self._timings))
        record.timings = dict(self._timings)
        self.records.append(record)
        home = "" if self._layout is None else f"{int(np.all(np.asarray(self._layout) == self.world.targets, axis=1).sum())}/{self.world.n} home"
        t = record.timings
        self.status(f"cycle {record.cycle:3d}  push {record.name:>4s} {record.primitive:5s} {record.path_cells:3d} cells  "
                    f"{record.move:8s} {'MISMATCH ' if record.mismatch else ''}{home}  perceive {t.get('perceive', 0) * 1e3:4.0f} ms"
                    f"  plan {t.get('plan', 0):5.2f} s  execute {t.get('execute', 0):5.2f} s")
        self._timings = {}

    def _record_transition(self, t: Transition) -> None:
        if t.target in (Phase.PAUSED, Phase.RECOVER) or t.source is Phase.PAUSED:
            self.status(f"{t.target.value}: {t.reason}")  # the operator sees the pause take hold, and why it went on
        if t.target is Phase.PLAN and self.p.recorder is not None:
            self.p.recorder.start_cycle(self.machine.cycle)
        if self.p.recorder is not None:
            self.p.recorder.transition(t.source.value, t.target.value, t.reason)
