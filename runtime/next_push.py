"""From the layout seen to the next push: the planner's choice, its grid path and its prediction.

The planner is asked from the state the grid world builds from what was seen, with the session's
history added (the layouts already planned from, the objects that have been at their target, the
pushes so far), so a closed loop plans as one episode would. A choice the grid world calls illegal
is refused here, before any path is made for the arm. A push none of whose candidate paths the
arm can make (its rigid-body sweep runs into something, or the path check refuses the press-slip:
out of reach, outside the workspace) is refused too, and the planner is asked for its next-best,
that push masked out of its choice.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from npmo.calibration.continuous_pose import ContinuousPose
from npmo.policies.grid_world import GridState, GridWorld, Primitive
from npmo.policies.problem import Action
from npmo.policies.planners.base import Planner

from .plan_ahead import AheadPlanner
from .push_path import PushPath, candidate_paths, press_point
from .session_log import CycleLog, Pose
from .sweep_check import SweepChecker

MAX_REFUSED = 8  # pushes refused (sweep, reach) before the planner is no longer asked again
# A push that failed this often from the same surroundings (its object's pose and its neighbours')
# is not offered from them again, whatever went as predicted in between: a 9 mm bar whose turn
# scraped a wall was offered the same jamming push six times, other pushes going well in between.
PLANNER_TRIES = 2  # a planner that raises is asked again once (a transient: a plan ahead's thread, memory)
REPEATED_FAILURES = 2
# A layout planned from this many times is not pushed into again: the grid world only charges a
# repeat (REWARD_REPEAT), and the planner, asked afresh each cycle, pushed one object back and forth
# (down 4 cells, back home by A*) 24 times until the 50-push limit (10 objects, seed 19).
MAX_LAYOUT_VISITS = 2
# (obj, grid path, its body's continuous pose or None) -> the arm's press-slip for it, and why the
# path check refuses it (None: it passes)
ArmPath = Callable[[int, np.ndarray, ContinuousPose | None], tuple[PushPath, str | None]]
REACH_REFUSAL = "the arm's path check refuses its press-slip"


@dataclass(frozen=True)
class PlannedPush:
    obj: int
    name: str
    primitive: str  # the primitive's name, lower case
    prim: int
    path: np.ndarray  # (k, 3) grid poses, the start included: k - 1 cells
    predicted: GridState  # the state after the push, as the grid world predicts it
    arm_path: PushPath | None = None  # the press-slip the path check passed (None: no arm check was asked for)


@dataclass(frozen=True)
class NoPush:
    """Nothing to push: why (the planner found nothing, or chose an illegal push)."""

    reason: str
    sweep_blocked: bool = False  # every push the planner offered would sweep into something
    out_of_reach: bool = False  # ... or the arm's path check refused its press-slip


class PushChooser:
    def __init__(self, world: GridWorld, planner: Planner, log: CycleLog, sweep: SweepChecker | None = None,
                 arm_path: ArmPath | None = None, plan_ahead: bool = False):
        """``plan_ahead``: the planner also plans while a push runs (``runtime.plan_ahead``)."""
        self.ahead = AheadPlanner(planner) if plan_ahead else None
        self.planner: Planner = self.ahead or planner
        self.world, self.log, self.sweep, self.arm_path = world, log, sweep, arm_path
        self.refusals: list[str] = []  # why pushes were refused for their sweep, over the session
        self._seen: set[bytes] = set()  # layouts planned from (the planner's repetition check)
        self._visits: dict[bytes, int] = {}  # how often each layout was planned from (MAX_LAYOUT_VISITS)
        self._arrived = np.zeros(world.n, dtype=bool)  # objects that have been at their target
        # Pushes that did not take their object where planned, in the present streak of mismatches
        # (a body jammed on a wall corner, or caught by a neighbour): the planner, which knows only
        # the grid world, would offer the same push from the layout it left, again and again.
        self._failed: set[tuple[int, int]] = set()
        # and how often each push failed from the surroundings it was planned in (``_surroundings``)
        self._failures: dict[tuple[int, int, bytes], int] = {}
        shapes = [np.asarray(s, dtype=np.int64).reshape(-1, 2) for s in world.problem.shapes]
        self._reach = np.array([int(np.abs(s).max()) + 1 for s in shapes])  # cells from a pose to its footprint's far side

    def push_failed(self, obj: int, prim: int, planned_from: np.ndarray | None = None) -> None:
        """The push (``obj``, ``prim``) did not take its object where planned: not offered again
        until a push goes as predicted, and, failed ``REPEATED_FAILURES`` times from the same
        surroundings of ``planned_from`` (the layout it was planned from), never from them."""
        self._failed.add((obj, prim))
        if planned_from is not None:
            key = (obj, prim, self._surroundings(planned_from, obj))
            self._failures[key] = self._failures.get(key, 0) + 1

    def _surroundings(self, layout, obj: int) -> bytes:
        """``obj``'s pose and those of the objects whose footprints could touch it (by their poses'
        distance and the footprints' reach), as a key: the same key, the same push meets the same
        neighbours and walls."""
        poses = np.asarray(layout, dtype=np.int64)
        near = np.max(np.abs(poses[:, :2] - poses[obj, :2]), axis=1) <= self._reach + self._reach[obj] + 1
        return np.concatenate([np.flatnonzero(near), poses[near].ravel()]).tobytes()

    def _repeated_failures(self, layout) -> frozenset[tuple[int, int]]:
        """The pushes that failed ``REPEATED_FAILURES`` times from the surroundings ``layout`` gives them."""
        out = set()
        for (obj, prim, key), count in self._failures.items():
            if count >= REPEATED_FAILURES and self._surroundings(layout, obj) == key:
                out.add((obj, prim))
        return frozenset(out)

    def push_as_predicted(self) -> None:
        self._failed.clear()

    def at_target(self, layout: list[Pose]) -> np.ndarray:
        """Which objects of ``layout`` are at their targets (and remembered as having arrived)."""
        home = np.all(np.asarray(layout, dtype=np.int64) == self.world.targets, axis=1)
        self._arrived |= home
        return home

    def choose(self, layout: list[Pose], pushes: int, continuous=None) -> PlannedPush | NoPush:
        """The planner's push from ``layout`` after ``pushes`` pushes (its time counted as "plan"),
        on a path whose rigid-body sweep is clear (``continuous``: the bodies' sub-cell poses, where
        perception gave them); a push no path of which sweeps clear is refused and the planner asked
        for its next-best (the refused actions masked out of its choice)."""
        state = self._planning_state(layout, pushes, self._arrived, frozenset(self._failed))
        key = state.layout_key()
        self._seen.add(key)
        self._visits[key] = self._visits.get(key, 0) + 1
        names = self.world.problem.names
        refused: list[str] = []
        out_of_reach = False  # the arm's path check refused one of the pushes offered
        while True:
            t0 = time.perf_counter()
            action = self._ask(state)
            self.log.add_time("plan", time.perf_counter() - t0)
            if isinstance(action, NoPush):
                return action
            if action is None:
                if refused:
                    return self._all_refused(f"every push the planner offered was refused: {'; '.join(refused)}",
                                             out_of_reach)
                blocked = self.world.infeasible_objects()
                why = (f"{', '.join(names[i] for i in blocked)} cannot reach the target even alone"
                       if blocked else "no legal push leads on")
                return NoPush(f"the planner found no action: {why}")
            obj, prim = int(action[0]), int(action[1])
            primitive = Primitive(prim).name.lower()
            if (obj, prim) in state.refused:
                return self._all_refused(f"the planner offered a refused push again ({names[obj]}, {primitive})",
                                         out_of_reach)
            predicted = state.copy()
            if not self.world.step(predicted, obj, prim).legal:
                return NoPush(f"the planner chose an illegal push ({names[obj]}, {primitive})")
            t0 = time.perf_counter()
            path, arm_path, why, unreachable = self._clear_path(state, obj, prim, layout, continuous)
            self.log.add_time("plan", time.perf_counter() - t0)  # the sweep and path checks are part of deciding
            if path is not None:
                return PlannedPush(obj, names[obj], primitive, prim, path, predicted, arm_path)
            refused.append(f"{names[obj]} {primitive}: {why}")
            out_of_reach = out_of_reach or unreachable
            self.refusals.append(refused[-1])
            state.refused = state.refused | {(obj, prim)}
            if len(refused) >= MAX_REFUSED:
                return self._all_refused(f"{len(refused)} pushes refused: {'; '.join(refused)}", out_of_reach)

    def _ask(self, state: GridState) -> Action | None | NoPush:
        """The planner's answer from ``state``; asked once more when it raises (the arm stands still
        meanwhile), a NoPush when it raises again: a planner that fails is a fault, never a guess."""
        problems: list[str] = []
        for _ in range(PLANNER_TRIES):
            try:
                return self.planner.act(state.copy())
            except Exception as exc:  # noqa: BLE001 -- any planner bug: the session ends as a planner fault
                problems.append(f"{type(exc).__name__}: {exc}")
                self.log.status(f"the planner raised ({problems[-1]}); asking again")
        return NoPush(f"the planner raised {len(problems)} times: {problems[-1]}")

    def _returns(self, state: GridState) -> frozenset[tuple[int, int]]:
        """The legal pushes from ``state`` into a layout already planned from ``MAX_LAYOUT_VISITS``
        times (a livelock), unless that is every legal push (then the planner may still choose)."""
        if not self._visits or max(self._visits.values()) < MAX_LAYOUT_VISITS:
            return frozenset()  # nothing visited that often: the check costs nothing
        legal = np.argwhere(self.world.legal_mask(state))
        back = set()
        for obj, prim in legal:
            after = state.copy()
            if self.world.step(after, int(obj), int(prim)).legal \
                    and self._visits.get(after.layout_key(), 0) >= MAX_LAYOUT_VISITS:
                back.add((int(obj), int(prim)))
        return frozenset(back) if len(back) < len(legal) else frozenset()

    def _planning_state(self, layout, pushes: int, arrived: np.ndarray, refused: frozenset) -> GridState:
        """The state the planner is asked from: ``layout``, with the session's history."""
        state = self.world.state_from_poses(layout)
        state.seen |= self._seen
        state.arrived_before[:] = arrived
        state.steps = pushes
        state.refused = state.refused | refused | self._repeated_failures(layout)
        state.refused = state.refused | self._returns(state)  # after the others: it keeps one legal push
        return state

    def plan_ahead(self, chosen: PlannedPush, pushes: int) -> None:
        """While ``chosen`` is pushed (``pushes``: the count after it), let the planner plan from the
        layout it is predicted to leave, as ``choose`` will ask if the push goes as predicted (without
        ``plan_ahead``, nothing happens)."""
        if self.ahead is None:
            return
        poses = chosen.predicted.poses
        arrived = self._arrived | np.all(np.asarray(poses, dtype=np.int64) == self.world.targets, axis=1)
        self.ahead.plan_ahead(self._planning_state(poses, pushes, arrived, frozenset()))

    def settle(self) -> None:
        """Wait for a plan ahead to be made (the wait counted as planning: the arm waits for it)."""
        if self.ahead is not None:
            t0 = time.perf_counter()
            self.ahead.settle()
            self.log.add_time("plan", time.perf_counter() - t0)

    @staticmethod
    def _all_refused(reason: str, out_of_reach: bool) -> NoPush:
        """Nothing left to push: ``out_of_reach`` when the arm's path check refused any of it."""
        return NoPush(reason, sweep_blocked=not out_of_reach, out_of_reach=out_of_reach)

    def _clear_path(self, state, obj: int, prim: int, layout, continuous
                    ) -> tuple[np.ndarray | None, PushPath | None, str, bool]:
        """The first candidate path whose sweep is clear and whose press-slip the arm's path check
        passes (that press-slip with it), or None, why the last candidate was refused, and whether
        the path check refused any."""
        name = self.world.problem.names[obj]
        uv = press_point(self.world.problem.shapes[obj], self.world.problem.cell_size)
        why, unreachable = "", False
        for path in candidate_paths(self.world, state, obj, prim):
            if self.sweep is not None:
                hit = self.sweep.first_hit(obj, path, uv, layout, continuous)
                if hit is not None:
                    why = hit.describe(name)
                    continue
            if self.arm_path is None:
                return path, None, "", False
            arm_path, rejected = self.arm_path(obj, path, None if continuous is None else continuous[obj])
            if rejected is None:
                return path, arm_path, "", False
            why, unreachable = f"{REACH_REFUSAL}: {rejected}", True
        return None, None, why, unreachable
