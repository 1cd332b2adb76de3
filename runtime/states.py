"""The cycle's states and the one table of the transitions between them.

``IDLE -> CONNECT -> HOME -> PERCEIVE -> PLAN -> EXECUTE -> VERIFY -> (PLAN | DONE)``, with
``PAUSED`` (the operator), ``RECOVER`` (a fault the runtime can clear: re-home, look again) and
``FAULT`` (motion stopped, the record kept, an operator needed; also where a session ends that
has every object on its target cell but not all within the tolerance: outcome ``not_reached``).
DONE is taken only when every object is confirmed within the tolerance of its target (its
continuous pose, :mod:`~npmo.runtime.target_check`). VERIFY looks at the table after
a push and compares what it sees with what the plan predicted; the next PLAN starts from what
VERIFY saw, so the scene is not perceived twice (``VERIFY -> PERCEIVE`` is taken only when that
look failed). Every transition goes through :meth:`StateMachine.go`, which refuses any that is
not in ``TRANSITIONS`` and logs each one with its reason.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass
from enum import Enum
from typing import Callable

log = logging.getLogger("npmo.cycle")


class Phase(str, Enum):
    IDLE = "IDLE"
    CONNECT = "CONNECT"
    HOME = "HOME"
    PERCEIVE = "PERCEIVE"
    PLAN = "PLAN"
    EXECUTE = "EXECUTE"
    VERIFY = "VERIFY"
    DONE = "DONE"
    PAUSED = "PAUSED"
    RECOVER = "RECOVER"
    FAULT = "FAULT"


P = Phase
TRANSITIONS: dict[Phase, frozenset[Phase]] = {
    P.IDLE: frozenset({P.CONNECT, P.FAULT}),
    P.CONNECT: frozenset({P.HOME, P.FAULT}),
    P.HOME: frozenset({P.PERCEIVE, P.PAUSED, P.RECOVER, P.FAULT}),
    P.PERCEIVE: frozenset({P.PERCEIVE, P.PLAN, P.DONE, P.PAUSED, P.RECOVER, P.FAULT}),
    P.PLAN: frozenset({P.EXECUTE, P.PAUSED, P.FAULT}),
    P.EXECUTE: frozenset({P.VERIFY, P.HOME, P.RECOVER, P.FAULT}),  # HOME: a press lost its top (lift, look again)
    P.VERIFY: frozenset({P.PLAN, P.DONE, P.PERCEIVE, P.PAUSED, P.RECOVER, P.FAULT}),
    P.PAUSED: frozenset({P.HOME, P.FAULT}),
    P.RECOVER: frozenset({P.HOME, P.FAULT}),
    P.DONE: frozenset(),
    P.FAULT: frozenset(),
}
TERMINAL = frozenset({P.DONE, P.FAULT})
PAUSABLE = frozenset({P.HOME, P.PERCEIVE, P.PLAN, P.VERIFY})  # an operator's pause takes hold before these


class IllegalTransition(RuntimeError):
    """A transition that is not in the table: a bug in the runtime, never a user's mistake."""


@dataclass(frozen=True)
class Transition:
    cycle: int
    source: Phase
    target: Phase
    reason: str
    wall_time: float


class Failure(str, Enum):
    """Why a session ended without DONE, as one word a benchmark or an operator can count by
    (the reason says the rest)."""

    PERCEPTION = "perception"  # looks failed (missing objects, unsure splits, low confidence, ...)
    OFF_GRID = "off_grid"  # an object seen partly off the grid
    MISMATCH_STREAK = "mismatch_streak"  # pushes in a row that did not do what was planned
    PLANNER = "planner"  # the planner found nothing to push
    SWEEP_BLOCKED = "sweep_blocked"  # every push offered would sweep a rigid body into something
    PUSH_LIMIT = "push_limit"  # the episode's push limit or the cycle limit reached
    NOT_REACHED = "not_reached"  # every object on its target cell, not all within the tolerance
    PROTECTIVE_STOP = "protective_stop"  # the arm stopped (a protective or emergency stop): an operator's
    ARM_FAULT = "arm_fault"  # a controller fault (lost link, watchdog) not cleared by recovery
    PATH_REFUSED = "path_refused"  # a path refused before motion (workspace, reach, speed, safety flags)
    CONNECT = "connect"  # the arm or the camera could not be connected
    OPERATOR = "operator"  # aborted or interrupted by the operator
    INTERNAL = "internal"  # an exception inside the runtime (a bug): the record says which


@dataclass(frozen=True)
class Next:
    """The transition a phase of the cycle leads to, with its reason (what its handler returns);
    a transition to FAULT says its ``failure`` class."""

    phase: Phase
    reason: str
    failure: Failure | None = None


class StateMachine:
    def __init__(self, on_transition: Callable[[Transition], None] | None = None):
        self.phase = Phase.IDLE
        self.cycle = 0
        self.history: list[Transition] = []
        self._on_transition = on_transition

    def go(self, target: Phase, reason: str) -> None:
        if target not in TRANSITIONS[self.phase]:
            raise IllegalTransition(f"{self.phase.value} -> {target.value} is not a transition of the cycle ({reason})")
        if target is Phase.PLAN:  # each plan starts a cycle (a push and the look after it)
            self.cycle += 1
        t = Transition(self.cycle, self.phase, target, reason, time.time())
        self.history.append(t)
        log.info("cycle %d: %s -> %s: %s", t.cycle, t.source.value, t.target.value, reason)
        self.phase = target
        if self._on_transition is not None:
            self._on_transition(t)

    @property
    def finished(self) -> bool:
        return self.phase in TERMINAL
