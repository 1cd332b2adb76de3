"""Planning while the arm pushes: the next decision is planned from the layout the push is
predicted to leave, on a thread, while the push runs; VERIFY's look decides whether it is used.

``AheadPlanner`` wraps the config's planner (the ``Planner`` protocol, unchanged). The cycle calls
``plan_ahead(state)`` as a push starts, with the state the next PLAN will build if the push does
what was predicted (its layout, the layouts seen so far, the objects that have arrived, the push
count, nothing refused), and ``settle()`` once the push has ended: it waits for the planning to
finish (that wait is time the arm spent waiting for the planner). The next ``act(state)`` returns
the planned action when ``state`` is the one planned from, exactly (``planning_key``); anything
else (the push went elsewhere, a correction, a refusal's re-ask) is planned afresh and the ahead
plan discarded. The planner runs one call at a time, in the same order of calls whether or not
the arm was fast: a session's decisions stay reproducible from its seed.
"""

from __future__ import annotations

import threading
from dataclasses import dataclass

from npmo.policies.grid_world import GridState, GridWorld
from npmo.policies.planners.base import Planner
from npmo.policies.problem import Action


def planning_key(state: GridState) -> tuple:
    """What a planner's choice depends on in ``state`` (two states with one key get one answer)."""
    return (state.layout_key(), state.steps, frozenset(state.seen), state.arrived_before.tobytes(), state.refused)


@dataclass
class AheadCounts:
    used: int = 0  # decisions taken from a plan made while the arm pushed
    discarded: int = 0  # plans made ahead that the look after the push did not match


class AheadPlanner:
    """``planner`` with ``plan_ahead`` (see the module)."""

    def __init__(self, planner: Planner):
        self.inner = planner
        self.name = planner.name
        self.counts = AheadCounts()
        self._thread: threading.Thread | None = None
        self._key: tuple | None = None
        self._action: Action | None = None
        self._ok = False

    def reset(self, world: GridWorld, seed: int | None = None) -> None:
        self.discard()
        self.inner.reset(world, seed)

    def plan_ahead(self, state: GridState) -> None:
        """Start planning from ``state`` (copied) on a thread; an earlier plan ahead is discarded."""
        self.discard()
        state = state.copy()
        self._key, self._ok = planning_key(state), False

        def plan() -> None:
            try:
                self._action, self._ok = self.inner.act(state), True
            except Exception:  # noqa: BLE001 -- the fresh call in act() raises it where the cycle handles faults
                self._ok = False

        self._thread = threading.Thread(target=plan, name="npmo-plan-ahead", daemon=True)
        self._thread.start()

    def settle(self) -> None:
        """Wait until the plan ahead (if any) is made."""
        if self._thread is not None:
            self._thread.join()
            self._thread = None

    def discard(self) -> None:
        """Drop the plan ahead (waiting for it: the planner answers one call at a time)."""
        self.settle()
        if self._key is not None:
            self.counts.discarded += 1
        self._key = None

    def act(self, state: GridState) -> Action | None:
        self.settle()
        if self._key is not None and self._ok and planning_key(state) == self._key:
            self._key = None
            self.counts.used += 1
            return self._action
        self.discard()
        return self.inner.act(state)
