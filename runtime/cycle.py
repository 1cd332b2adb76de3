"""The closed perceive-plan-execute cycle, the same for the MuJoCo workcell and a real one.

:class:`RearrangementCycle` drives the :mod:`~npmo.runtime.states` machine over the drivers'
interfaces. Each phase handler returns the transition it leads to (a :class:`~npmo.runtime.states.Next`); the run loop
takes it, stopping the arm first whenever it is a fault. The parts, each with one job:

- :class:`~npmo.runtime.observer.Observer`: looks, looks again (closer, from another viewpoint),
  settles doubts, keeps the identities of twins, compares what was seen with the prediction;
- :class:`~npmo.runtime.mover.Mover`: the one gate every motion passes (the arm's safety flags,
  the path check, the operator's abort, then motion), the push path the wrist can follow, and the
  verdict on a move that did not reach its end;
- :class:`~npmo.runtime.next_push.PushChooser`: the planner's next push from the layout seen;
- :class:`~npmo.runtime.session_log.CycleLog`: stage timings, records, the recorder, status lines
  and the session's result.

It never assumes a push did what was planned: after each push VERIFY looks again, counts a
mismatch when the layout differs from the prediction, and the next PLAN starts from what was
seen. DONE means done: when every object's grid pose is its target's, each object's continuous
estimate must also lie within ``perception.target_tolerance_mm`` / ``_deg`` of its target
(:mod:`~npmo.runtime.target_check`); an object off by less than a cell, or without a sub-cell pose
to confirm it, ends the session ``not_reached`` (in FAULT, the arm stopped) with each such object
named and how far off it is, never as solved. Before that, such an object gets a short corrective
push from its continuous pose to its target's (:meth:`RearrangementCycle._correct_sub_cell`, at most
``cycle.max_corrections`` per object), and VERIFY looks again. Ctrl-C (KeyboardInterrupt) stops the arm, ends the session in FAULT with the record closed,
and re-raises.
"""

from __future__ import annotations

import math
import threading
import time
from dataclasses import dataclass
from typing import Callable

import numpy as np

from npmo.calibration.continuous_pose import BIN_DEG, of_grid_pose, signed_turn_deg, symmetry_deg
from npmo.drivers.errors import DriverError
from npmo.drivers.types import MoveOutcome, MoveResult
from npmo.policies.grid_world import GridWorld

from .config import ConfigError, RuntimeConfig, tolerance_problems
from .cycle_parts import CycleParts
from .mover import Mover, Refused, controller_seconds, judge
from .next_push import NoPush, PlannedPush, PushChooser
from .observer import BLOB_TOLERANCE_CELLS, LookFailed, Observer
from .pull_back import nearest_free_pose
from .push_path import PushPath
from .session_log import CycleLog, CycleRecord, Outcome, SessionCounts, SessionResult
from .states import PAUSABLE, Failure, Next, Phase, StateMachine
from .sweep_check import SweepChecker
from .target_check import Correction, SigmaFloor, TargetCheck, TargetError, Tolerance, check_targets, nearest_turn

__all__ = ["BLOB_TOLERANCE_CELLS", "CycleParts", "CycleRecord", "Next", "Outcome", "RearrangementCycle",
           "SessionResult"]


@dataclass
class LastPush:
    """The planner's last push, as VERIFY judges it: the object, its primitive, the predicted layout,
    and whether a corrective push for stopping short of it has been made."""

    obj: int
    prim: int
    predicted: np.ndarray  # (N, 3) grid poses
    corrected: bool = False

    start: tuple[int, ...] = ()  # the object's grid pose the push started from

    @property
    def want(self) -> tuple[int, ...]:
        return tuple(int(v) for v in self.predicted[self.obj])

    def planned_from(self) -> np.ndarray:
        """The layout the push was planned from (the prediction, its object where it started)."""
        layout = self.predicted.copy()
        layout[self.obj] = self.start
        return layout


SHORT_PUSH_CELLS = 0.9  # a push whose object stops nearer its predicted pose than this (cells) gets a correction


class RearrangementCycle:
    def __init__(self, parts: CycleParts, config: RuntimeConfig, status: Callable[[str], None] | None = None,
                 recover_arm_faults: bool = True):
        """``recover_arm_faults``: a move that ended FAULT (a lost link, a watchdog, a stale state)
        is recovered automatically (reconnect, home, look again; the simulation) or ends the
        session for an operator to decide (a real workcell: nothing moves again unasked)."""
        self.p = parts
        self.config = config
        self.recover_arm_faults = recover_arm_faults
        self.world = GridWorld(parts.problem)
        problems = tolerance_problems(config, parts.workspace.cell_size, config.source, " of this grid")
        if problems:  # the commands check the scenario's cell first: this is a caller's bug
            raise ConfigError(problems)
        self.tolerance = Tolerance.of(config.perception)
        self.sigma_floor = SigmaFloor.of(config.perception)
        self._not_reached = False  # the session ended with every object on its cell, not all within tolerance
        self.counts = SessionCounts()
        self.log = CycleLog(parts.recorder, status)
        self.machine = StateMachine(self.log.transition)
        self._pause = threading.Event()
        self._resume = threading.Event()
        self._abort = threading.Event()
        self.mover = Mover(parts, config.motion, self._abort)
        self.observer = Observer(parts, config, self.world, self.mover, self.log, self.counts)
        sweep = None if config.motion.sweep_clearance_m is None else \
            SweepChecker(parts.problem, parts.workspace.cell_size, config.motion.sweep_clearance_m)
        self.chooser = PushChooser(self.world, parts.planner, self.log, sweep, self.mover.checked_push_path,
                                   plan_ahead=config.cycle.plan_ahead)
        self._action: PlannedPush | None = None
        self._correction: Correction | None = None  # a corrective push PLAN hands to EXECUTE
        self._last_push: LastPush | None = None  # the planner's last push, until VERIFY has judged it
        self._pull_backs: dict[int, int] = {}  # object -> pushes back inside the grid since a push went as planned
        self._corrections: dict[int, int] = {}  # corrective pushes so far, per object
        self._failure: Failure | None = None  # the class of the fault the session ended on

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
        self.mover.stop()
        self._resume.set()

    # -- the run ----------------------------------------------------------------------------
    def run(self) -> SessionResult:
        t0 = time.perf_counter()
        m = self.machine
        try:
            m.go(Phase.CONNECT, "session started")
            self._take(self._connect())
            while not m.finished:
                self._take(self._step())
        except KeyboardInterrupt:
            self.mover.stop()
            if not m.finished:
                self._failure = Failure.OPERATOR
                m.go(Phase.FAULT, "interrupted by the operator (Ctrl-C): arm stopped")
            self._finish(Outcome.INTERRUPTED, "interrupted by the operator", t0)
            raise
        except Exception as exc:  # any fault: stop the arm first, keep the record
            self.mover.stop()
            if not m.finished:
                self._failure = Failure.INTERNAL
                m.go(Phase.FAULT, f"{type(exc).__name__}: {exc}")
        last = m.history[-1]
        if m.phase is Phase.DONE:
            return self._finish(Outcome.SOLVED, last.reason, t0)
        if self._not_reached:
            return self._finish(Outcome.NOT_REACHED, last.reason, t0)
        if self._abort.is_set():
            return self._finish(Outcome.INTERRUPTED, f"aborted by the operator ({last.reason})", t0)
        return self._finish(Outcome.FAULT, last.reason, t0)

    def _take(self, nxt: Next) -> None:
        if nxt.phase is Phase.FAULT:
            self.mover.stop()  # every fault stops the arm first
            self._failure = nxt.failure or Failure.INTERNAL
        self.machine.go(nxt.phase, nxt.reason)

    def _finish(self, outcome: Outcome, reason: str, t0: float) -> SessionResult:
        if self.chooser.ahead is not None:  # no thread outlives the session
            self.chooser.ahead.settle()
            counts = self.chooser.ahead.counts
            self.counts.plans_ahead_used, self.counts.plans_ahead_discarded = counts.used, counts.discarded
        failure = None if outcome is Outcome.SOLVED else Failure.OPERATOR if outcome is Outcome.INTERRUPTED else \
            self._failure
        return self.log.finish(outcome, reason, self.counts, self.observer.layout, self.machine, t0, self._final(),
                               failure)

    def _final(self) -> TargetCheck | None:
        """Each object's distance from its target in the last layout seen (None before any)."""
        layout, continuous = self.observer.layout, self.observer.continuous
        if layout is None or continuous is None:
            return None
        return check_targets(self.p.problem, layout, continuous, self.p.workspace.cell_size, self.tolerance,
                             self.sigma_floor)

    def _step(self) -> Next:
        phase = self.machine.phase
        if phase is Phase.PAUSED:
            self._resume.wait()
            if self._abort.is_set():
                return Next(Phase.FAULT, "aborted by the operator while paused", Failure.OPERATOR)
            return Next(Phase.HOME, "resumed by the operator: home, then look again")
        if self._abort.is_set():
            return Next(Phase.FAULT, "aborted by the operator: arm stopped", Failure.OPERATOR)
        if self._pause.is_set() and phase in PAUSABLE:
            return Next(Phase.PAUSED, "paused by the operator")
        handler = {Phase.HOME: self._home, Phase.PERCEIVE: self._perceive, Phase.PLAN: self._plan,
                   Phase.EXECUTE: self._execute, Phase.VERIFY: self._look, Phase.RECOVER: self._recover}[phase]
        return handler()

    # -- phases -----------------------------------------------------------------------------
    def _connect(self) -> Next:
        try:
            self.p.arm.connect()
            self.p.camera.connect()
        except DriverError as exc:
            return Next(Phase.FAULT, f"could not connect: {exc}", Failure.CONNECT)
        return Next(Phase.HOME, "arm and camera connected")

    def _home(self) -> Next:
        failed = self._after_move(self.mover.go_home(), "going home")
        return failed or Next(Phase.PERCEIVE, "at home: the camera sees the grid")

    def _perceive(self) -> Next:
        if self.counts.failed_looks > 0:  # another viewpoint: the next of the pattern the arm can reach from here
            failed = self._after_move(self.observer.move_to_look_again(), "moving to look again")
            if failed is not None:
                return failed
        return self._look()

    def _look(self) -> Next:
        """Look (PERCEIVE and VERIFY); take what was seen, comparing it with a pending prediction, or look again."""
        seen = self.observer.look()
        if isinstance(seen, Refused):
            return Next(Phase.FAULT, seen.reason, seen.failure)
        if isinstance(seen, LookFailed):
            pulled = self._pull_back(seen)
            if pulled is not None:
                return pulled
            limit = self.config.perception.max_attempts
            if seen.exhausted:
                return self._recover_or_fault(f"perception failed {limit} times: {seen.problem}",
                                              Failure.OFF_GRID if seen.off_grid else Failure.PERCEPTION)
            return Next(Phase.PERCEIVE, f"look again ({seen.attempts}/{limit}): {seen.problem}")
        mismatch, record = seen.mismatch, self.log.pending
        if record is not None:
            record.mismatch = mismatch
            self._close_cycle(record)
        short = self._short_of_plan(seen.layout) if mismatch is not None else None
        if short is not None:
            return short
        last, self._last_push = self._last_push, None
        # did the planner's push take its own object where planned? (None: the push was a correction)
        own_as_planned = None if last is None else tuple(int(v) for v in seen.layout[last.obj]) == last.want
        if mismatch is not None and last is not None and own_as_planned is False:
            self.chooser.push_failed(last.obj, last.prim, last.planned_from())
        elif mismatch is None and last is not None:  # a planner's push as predicted (a correction or
            # pull-back going as planned says nothing of the push that failed before it: a bar jammed
            # on a wall, pulled back inside, was offered the same jamming push again, and again)
            self.chooser.push_as_predicted()
            # and an object bumped off the grid again after that is a new bump, not a pull-back failing
            self._pull_backs.clear()
        # a push whose own object went where planned, a neighbour moved (brushed by the body's turn):
        # a mismatch to replan from, not a push that failed (in clutter most pushes brush something)
        collateral = own_as_planned is True
        if mismatch is not None:
            self.counts.mismatches += 1
            self.counts.consecutive_mismatches = 0 if collateral else self.counts.consecutive_mismatches + 1
            if self.counts.consecutive_mismatches >= self.config.cycle.max_consecutive_mismatches:
                return Next(Phase.FAULT, f"{self.counts.consecutive_mismatches} pushes in a row did not do what was "
                                         f"planned (last: {mismatch})", Failure.MISMATCH_STREAK)
        elif record is not None:
            self.counts.consecutive_mismatches = 0
        home = self.chooser.at_target(seen.layout)
        if home.all():
            return self._on_target_cells(self._final())
        note = f"mismatch: {mismatch}" if mismatch else "as predicted" if record is not None else "layout seen"
        return Next(Phase.PLAN, f"{int(home.sum())}/{len(home)} objects at target; {note}")

    def _on_target_cells(self, check: TargetCheck | None) -> Next:
        """Every object's grid pose is its target's: DONE when every continuous estimate confirms it
        within the tolerance; otherwise a correction, or the end, not reached, naming each object
        that is not at its target (the planner has nothing left to do on the grid)."""
        assert check is not None, "a good look was taken"
        closer = self._confirm_closer(check)
        if isinstance(closer, Refused):
            return Next(Phase.FAULT, closer.reason, closer.failure)
        check = closer
        if check.done:
            return Next(Phase.DONE, f"every object is within the tolerance of its target after {self.counts.pushes} "
                                    f"pushes ({check.worst()})")
        corrected = self._correct_sub_cell(check.off_sub_cell())
        if corrected is not None:
            return corrected
        self._not_reached = True
        return Next(Phase.FAULT, f"not reached: every object is on its target cell, but {check.shortfall()}",
                    Failure.NOT_REACHED)

    def _confirm_closer(self, check: TargetCheck) -> TargetCheck | Refused:
        """Close looks (:meth:`Observer.confirm_closer`, a few view points each) until every object
        not within the tolerance has had one, or its view could not be taken: a correction, or the
        end not reached, is then decided on the close look's estimate, not home's (a 4.5 mm cube's
        yaw from home is off by up to 15 deg: a 20-object scene made eleven corrective turns of
        bodies that lay within the tolerance). The check of the estimates then."""
        tried: set[int] = set()
        while not check.done:
            doubtful = [e.index for e in check.errors if not e.within(self.tolerance)
                        and e.index not in self.observer.close_looked and e.index not in tried]
            if not doubtful:
                break
            covered = self.observer.confirm_closer(doubtful)
            if isinstance(covered, Refused):
                return covered
            if not covered:  # no view above any of them could be taken
                break
            tried |= covered
            final = self._final()
            assert final is not None, "a good look was taken"
            check = final
        return check

    def _correct_sub_cell(self, off: list[TargetError]) -> Next | None:
        """A corrective push for the object furthest off among those on their target cells but off by
        more than the tolerance (less than a cell), each with its continuous error: from its
        continuous pose to its target's. None when there is none to make (none off, or each has had
        ``cycle.max_corrections``)."""
        continuous = self.observer.continuous
        if continuous is None:
            return None
        candidates = [e for e in off if continuous[e.index] is not None
                      and self._corrections.get(e.index, 0) < self.config.cycle.max_corrections]
        if not candidates:
            return None
        e = max(candidates, key=lambda e: (e.position_m or 0.0, e.yaw_deg or 0.0))
        shape, start = self.p.problem.shapes[e.index], continuous[e.index]
        assert start is not None
        x, y, r = (int(v) for v in self.world.targets[e.index])
        goal = nearest_turn(of_grid_pose(shape, (x, y, r), self.p.workspace.cell_size), start, symmetry_deg(shape))
        self._corrections[e.index] = self._corrections.get(e.index, 0) + 1
        layout = self.observer.layout
        assert layout is not None, "a correction follows a good look"
        self._correction = Correction(e.index, e.name, start, goal, np.asarray(layout).copy())
        return Next(Phase.PLAN, f"{e.why_not(self.tolerance)}: corrective push {self._corrections[e.index]}/"
                                f"{self.config.cycle.max_corrections}")

    def _short_of_plan(self, layout: list) -> Next | None:
        """After a push whose object stopped less than a cell from its predicted pose (a large
        tile lags the pad by a few per cent of a long slide) while every other object is where the
        plan said: a corrective push onto the predicted pose, to be verified against the same
        prediction, instead of a mismatch and a replan. Once per push. None otherwise."""
        last, continuous = self._last_push, self.observer.continuous
        if last is None or continuous is None or last.corrected:
            return None
        obj, want = last.obj, last.want
        start = continuous[obj]
        if start is None or any(tuple(int(v) for v in layout[j]) != tuple(int(v) for v in last.predicted[j])
                                for j in range(len(layout)) if j != obj):
            return None
        shape, cell = self.p.problem.shapes[obj], self.p.workspace.cell_size
        goal = nearest_turn(of_grid_pose(shape, (want[0], want[1], want[2]), cell), start, symmetry_deg(shape))
        offset_m = math.hypot(goal.x_m - start.x_m, goal.y_m - start.y_m)
        if offset_m >= SHORT_PUSH_CELLS * cell or abs(signed_turn_deg(start.yaw_deg, goal.yaw_deg)) >= BIN_DEG:
            return None
        last.corrected = True
        self._correction = Correction(obj, self.p.problem.names[obj], start, goal, last.predicted.copy(), True)
        name = self.p.problem.names[obj]
        return Next(Phase.PLAN, f"{name} stopped {offset_m * 1e3:.1f} mm short of its predicted pose: corrective push")

    def _pull_back(self, seen: LookFailed) -> Next | None:
        """A corrective push back inside for an object seen partly off the grid (when that is all
        that is wrong with the look), to the nearest free grid pose; at most ``cycle.max_corrections``
        per object between planner's pushes that go as predicted. None when there is none to make."""
        if self.observer.layout is None:
            return None
        for i, start in seen.off_grid_poses.items():
            if self._pull_backs.get(i, 0) >= self.config.cycle.max_corrections:
                continue
            goal = nearest_free_pose(self.p.problem, i, start, seen.other_poses, self.p.workspace.cell_size)
            if goal is None:
                continue
            shape = self.p.problem.shapes[i]
            target = nearest_turn(of_grid_pose(shape, goal, self.p.workspace.cell_size), start, symmetry_deg(shape))
            self._pull_backs[i] = self._pull_backs.get(i, 0) + 1
            self._correction = Correction(i, self.p.problem.names[i], start, target)  # verify: the look as it is
            self.counts.failed_looks = 0
            return Next(Phase.PLAN, f"{self.p.problem.names[i]} lies partly off the grid: pushing it back to "
                                    f"{list(goal)} ({self._pull_backs[i]}/{self.config.cycle.max_corrections})")
        return None

    def _plan(self) -> Next:
        # The episode's limit (the grid world's and the paper's T_max) counts the planner's pushes,
        # its steps; corrective pushes and pull-backs finish those (each object's bounded by
        # cycle.max_corrections), and the cycle limit bounds everything
        cfg, pushes = self.config.cycle, self.counts.planner_pushes
        if self.machine.cycle > cfg.max_cycles:
            return Next(Phase.FAULT, f"reached the limit of {cfg.max_cycles} cycles", Failure.PUSH_LIMIT)
        if pushes >= self.world.t_max and self._correction is None:
            n = self.counts.corrections
            return Next(Phase.FAULT, f"{pushes} planner's pushes without finishing (the episode's limit is "
                                     f"{self.world.t_max}; {n} corrective push{'' if n == 1 else 'es'} besides)",
                        Failure.PUSH_LIMIT)
        if self._correction is not None:
            c = self._correction
            return Next(Phase.EXECUTE, f"correct {c.name}: {c.offset_mm():.1f} mm, {c.turn_deg():.1f} deg")
        layout = self.observer.layout
        assert layout is not None, "PLAN follows a good look"
        chosen = self.chooser.choose(layout, pushes, self.observer.continuous)
        if isinstance(chosen, NoPush):
            failure = Failure.PATH_REFUSED if chosen.out_of_reach else \
                Failure.SWEEP_BLOCKED if chosen.sweep_blocked else Failure.PLANNER
            return Next(Phase.FAULT, chosen.reason, failure)
        self._action = chosen
        return Next(Phase.EXECUTE, f"push {chosen.name} {chosen.primitive} ({len(chosen.path) - 1} cells)")

    def _execute(self) -> Next:
        if self._correction is not None:
            c = self._correction
            assert self.observer.layout is not None, "a correction follows a good look"
            push, checked = self.mover.correction_path(c.obj, c.start, c.goal)
            layout = np.asarray(self.observer.layout)
            record = CycleRecord(self.machine.cycle, c.obj, c.name, "correct", 0, "")
            self.log.action(record, layout[[c.obj, c.obj]], push.pressed_track_base)
            if not c.of_last_push:
                self._last_push = None
            try:
                return self._push(push, checked, record, c.verify, c.name, correction=True)
            finally:
                self._correction = None
        a = self._action
        assert a is not None, "EXECUTE follows PLAN"
        continuous = self.observer.continuous
        if a.arm_path is not None:  # checked when chosen, from here
            push, checked = a.arm_path, True
        else:
            push, checked = self.mover.push_path(a.obj, a.path, None if continuous is None else continuous[a.obj])
        record = CycleRecord(self.machine.cycle, a.obj, a.name, a.primitive, len(a.path) - 1, "")
        self.log.action(record, np.asarray(a.path), push.pressed_track_base)
        predicted = a.predicted.poses.copy()
        self._last_push = LastPush(a.obj, a.prim, predicted.copy(), start=tuple(int(v) for v in a.path[0]))
        self.chooser.plan_ahead(a, self.counts.planner_pushes + 1)  # while the arm pushes (plan_ahead)
        return self._push(push, checked, record, predicted, a.name)

    def _push(self, push: PushPath, checked: bool, record: CycleRecord, predicted: np.ndarray | None,
              name: str, correction: bool = False) -> Next:
        """Move along a push's path (``correction``: a corrective push or pull-back, not the
        planner's); what VERIFY will compare the next look with is ``predicted`` (None: nothing,
        the look is taken as it is)."""
        t0 = time.perf_counter()
        result = self.mover.move(push.waypoints, checked=checked)
        elapsed = time.perf_counter() - t0
        self.chooser.settle()  # the planning done while it pushed: nothing else runs beside the look
        if isinstance(result, Refused):
            return Next(Phase.FAULT, result.reason, result.failure)
        self.log.add_time("execute", elapsed)
        record.move, record.sim_seconds = result.outcome.value, controller_seconds(result)
        if result.trace is not None:
            self.log.motion(push.positions, result.trace)
        self.counts.pushes += 1
        self.counts.corrections += int(correction)
        self.observer.predicted, self.observer.pushed = predicted, record.object
        self.log.pending = record
        if result.outcome is MoveOutcome.PRESS_LOST:  # nothing wrong with the arm: lift, look, plan again
            self._close_cycle(record)
            self.observer.predicted = None
            if self._last_push is not None:
                self.chooser.push_failed(self._last_push.obj, self._last_push.prim, self._last_push.planned_from())
                self._last_push = None
            return Next(Phase.HOME, f"pushing {name}: {result.reason}; home, look again")
        if not result.reached:
            self._close_cycle(record)
        failed = self._after_move(result, f"pushing {name}")
        return failed or Next(Phase.VERIFY, f"push of {name} done in {result.duration_s:.1f} s; look again")

    def _recover(self) -> Next:
        self.mover.stop()
        self.p.arm.clear_fault()
        return Next(Phase.HOME, f"recovery {self.counts.recoveries}/{self.config.cycle.max_recoveries}: home, look again")

    # -- after a move, a fault ------------------------------------------------------------------
    def _after_move(self, result: MoveResult | Refused, doing: str) -> Next | None:
        """None when the move reached its end; else where the cycle goes (a refusal is a fault)."""
        if isinstance(result, Refused):
            return Next(Phase.FAULT, result.reason, result.failure)
        if result.reached:
            return None
        verdict = judge(result, doing)
        if verdict.recoverable and self.recover_arm_faults:
            return self._recover_or_fault(verdict.reason, verdict.failure)
        return Next(Phase.FAULT, verdict.reason, verdict.failure)  # a stop (an operator must look), or a fault not to recover here

    def _recover_or_fault(self, reason: str, failure: Failure) -> Next:
        if self.counts.recoveries >= self.config.cycle.max_recoveries:
            return Next(Phase.FAULT, f"{reason} (after {self.counts.recoveries} recoveries)", failure)
        self.counts.recoveries += 1
        self.observer.predicted = None  # after a fault the prediction means nothing: take what is seen
        return Next(Phase.RECOVER, reason)

    def _close_cycle(self, record: CycleRecord) -> None:
        layout, final = self.observer.layout, self._final()
        self.log.close_cycle(record, None if layout is None else np.all(np.asarray(layout) == self.world.targets, axis=1),
                             "" if final is None else final.worst())
