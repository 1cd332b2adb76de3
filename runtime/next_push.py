"""From the layout seen to the next push: the planner's choice, its grid path and its prediction.

The planner is asked from the state the grid world builds from what was seen, with the session's
history added (the layouts already planned from, the objects that have been at their target, the
pushes so far), so a closed loop plans as one episode would. A choice the grid world calls illegal
is refused here, before any path is made for the arm.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from npmo.policies.grid_world import GridState, GridWorld, Primitive
from npmo.policies.planners.base import Planner

from .push_path import path_with_margin
from .session_log import CycleLog, Pose


@dataclass(frozen=True)
class PlannedPush:
    obj: int
    name: str
    primitive: str  # the primitive's name, lower case
    prim: int
    path: np.ndarray  # (k, 3) grid poses, the start included: k - 1 cells
    predicted: GridState  # the state after the push, as the grid world predicts it


@dataclass(frozen=True)
class NoPush:
    """Nothing to push: why (the planner found nothing, or chose an illegal push)."""

    reason: str


class PushChooser:
    def __init__(self, world: GridWorld, planner: Planner, log: CycleLog):
        self.world, self.planner, self.log = world, planner, log
        self._seen: set[bytes] = set()  # layouts planned from (the planner's repetition check)
        self._arrived = np.zeros(world.n, dtype=bool)  # objects that have been at their target

    def at_target(self, layout: list[Pose]) -> np.ndarray:
        """Which objects of ``layout`` are at their targets (and remembered as having arrived)."""
        home = np.all(np.asarray(layout, dtype=np.int64) == self.world.targets, axis=1)
        self._arrived |= home
        return home

    def choose(self, layout: list[Pose], pushes: int) -> PlannedPush | NoPush:
        """The planner's push from ``layout`` after ``pushes`` pushes (its time counted as "plan")."""
        state = self.world.state_from_poses(layout)
        state.seen |= self._seen
        state.arrived_before[:] = self._arrived
        state.steps = pushes
        self._seen.add(state.layout_key())
        t0 = time.perf_counter()
        action = self.planner.act(state.copy())
        self.log.add_time("plan", time.perf_counter() - t0)
        names = self.world.problem.names
        if action is None:
            blocked = self.world.infeasible_objects()
            why = (f"{', '.join(names[i] for i in blocked)} cannot reach the target even alone"
                   if blocked else "no legal push leads on")
            return NoPush(f"the planner found no action: {why}")
        obj, prim = int(action[0]), int(action[1])
        path = path_with_margin(self.world, state, obj, prim)
        predicted = state.copy()
        primitive = Primitive(prim).name.lower()
        if not self.world.step(predicted, obj, prim).legal:
            return NoPush(f"the planner chose an illegal push ({names[obj]}, {primitive})")
        return PlannedPush(obj, names[obj], primitive, prim, path, predicted)
