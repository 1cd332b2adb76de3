"""The grid world of grid-world.md: states, the five path primitives, legality, rewards, episodes.

:class:`GridWorld` holds what never changes during an episode (footprint tables, targets, the A*
workspace); :class:`GridState` holds what does (the occupancy grid, poses, history) as a few
small arrays, so search copies a state in microseconds. ``GridWorld.step`` mutates a state in
place and returns a :class:`StepResult`; copy first to branch.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import IntEnum

import numpy as np

from . import kernels
from .footprint import FootprintTable, stack_tables
from .problem import T_MAX, Action, Problem, ProblemError

WALL = 1
OBJECT_BASE = 2  # object i is stored as i + 2


class Primitive(IntEnum):
    UP = 0
    DOWN = 1
    LEFT = 2
    RIGHT = 3
    ASTAR = 4


NUM_PRIMITIVES = 5


def encode_action(obj: int, primitive: int) -> int:
    """``(object, primitive)`` to the flat, object-major action index ``obj * 5 + primitive``
    (the network's and the gym environment's action space)."""
    return int(obj) * NUM_PRIMITIVES + int(primitive)


def decode_action(action: int) -> Action:
    """The flat action index back to ``(object, primitive)``."""
    obj, primitive = divmod(int(action), NUM_PRIMITIVES)
    return obj, primitive

REWARD_MOVE = -1
REWARD_LEAVE = -4
REWARD_SUCCESS = 50
REWARD_REPEAT = -2
REWARD_FIRST_ARRIVAL = 4
REWARD_LATER_ARRIVAL = 2


class EpisodeOver(RuntimeError):
    """A move was asked of a state whose episode has ended."""


class Certificates:
    """Per object, why its A* legality holds (see ``kernels.reachable``), shared copy-on-write.

    ``kind[i]`` is unknown, reachable or unreachable; ``bits[i]`` the cells it relies on. A move
    drops only the certificates it may have broken, so a search tree's child recomputes the
    reachability of a few objects, not of all.
    """

    __slots__ = ("kind", "bits", "_shared")

    def __init__(self, n: int, words: int):
        self.kind = np.zeros(n, dtype=np.int8)
        self.bits = np.zeros((n, words), dtype=np.uint64)
        self._shared = False

    def share(self) -> "Certificates":
        twin = Certificates.__new__(Certificates)
        twin.kind, twin.bits = self.kind, self.bits
        twin._shared = self._shared = True
        return twin

    def writable(self) -> "Certificates":
        if self._shared:
            self.kind, self.bits = self.kind.copy(), self.bits.copy()
            self._shared = False
        return self


@dataclass
class GridState:
    """The mutable part of an episode. ``seen`` holds every layout visited (``layout_key``)."""

    grid: np.ndarray  # (M, M) int8
    poses: np.ndarray  # (N, 3) int64
    arrived_before: np.ndarray  # (N,) bool: object has arrived at its target in this episode
    seen: set[bytes]
    certificates: Certificates
    # Objects whose target is walled off from where the episode started (read-only, shared by copies).
    walls_blocked: np.ndarray
    steps: int = 0
    total_reward: int = 0
    path_length: int = 0  # cells travelled (poses along all paths, minus one each)
    success: bool = False
    done: bool = False
    last_action: Action | None = None
    # Actions the runtime refused to execute from this very layout (a rigid body's sweep would hit
    # something the rules let it pass): masked out of ``legal_mask``, dropped by every move. Not a
    # rule of the grid world; planners see fewer choices, nothing else changes.
    refused: frozenset[Action] = frozenset()
    # Derived from grid and poses, dropped by every move: A* paths and the legality mask.
    _astar_cache: dict[int, np.ndarray] = field(default_factory=dict, repr=False)
    _mask_cache: np.ndarray | None = field(default=None, repr=False)

    def copy(self) -> "GridState":
        return GridState(
            self.grid.copy(), self.poses.copy(), self.arrived_before.copy(), set(self.seen),
            self.certificates.share(), self.walls_blocked, self.steps, self.total_reward, self.path_length,
            self.success, self.done, self.last_action, self.refused, dict(self._astar_cache), self._mask_cache,
        )

    def layout_key(self) -> bytes:
        """The poses as compact bytes (int16 holds every pose of a grid up to 16k cells)."""
        return self.poses.astype(np.int16).tobytes()


@dataclass(frozen=True)
class StepResult:
    legal: bool
    reward: int = 0
    done: bool = False
    success: bool = False
    path: np.ndarray = field(default_factory=lambda: np.zeros((0, 3), dtype=np.int64))

    @property
    def path_length(self) -> int:
        """Moves along the path: cells slid, or A* poses minus one."""
        return max(0, len(self.path) - 1)


class GridWorld:
    """The static side of one problem, and the rules that move a :class:`GridState`."""

    def __init__(self, problem: Problem, t_max: int = T_MAX):
        self.problem = problem
        self.t_max = t_max
        self.n = problem.num_objects
        self.m = problem.grid_size
        self.tables = [FootprintTable.build(s) for s in problem.shapes]
        self.offsets, self.counts, self.gained, self.gained_counts = stack_tables(self.tables)
        # the kernels' view of the same arrays: every object's stacked, and each object's
        self.stacked_tables = kernels.ShapeTables(self.offsets, self.counts, self.gained, self.gained_counts)
        self.object_tables = [kernels.ShapeTables(self.offsets[i], self.counts[i], self.gained[i], self.gained_counts[i])
                              for i in range(self.n)]
        self.targets = problem.target_array()
        self.margin = max(t.reach for t in self.tables) + 1
        self.wall_grid = np.zeros((self.m, self.m), dtype=np.int8)
        for x, y in problem.walls:
            self.wall_grid[x, y] = WALL
        self._workspace = kernels.AStarWorkspace(self.m, self.margin)
        self._initial_walls_blocked = self._walls_blocked(self.problem.initial_array())
        self._swept_cache: dict[tuple[int, int, int, int], np.ndarray] = {}
        # each object's target footprint as sorted flat cell indices (x * M + y)
        self.target_cells_flat = [
            np.unique((self.targets[i, :2] + self.offsets[i, self.targets[i, 2], : self.counts[i, self.targets[i, 2]]])
                      @ np.array([self.m, 1]))
            for i in range(self.n)
        ]

    def _walls_blocked(self, poses: np.ndarray) -> np.ndarray:
        """Objects that cannot reach their target from ``poses`` past the walls alone: they never
        can by legal moves either (which keep an object in its walls-only region), so A* is
        illegal for them without a search."""
        blocked = np.zeros(self.n, dtype=bool)
        for i in range(self.n):
            if not np.array_equal(poses[i], self.targets[i]):
                blocked[i] = not self._workspace.reachable(
                    self.object_tables[i], self.wall_grid, poses[i], self.targets[i], OBJECT_BASE + i,
                )
        blocked.setflags(write=False)
        return blocked

    # -- states -----------------------------------------------------------------------------
    def state_from_poses(self, poses) -> GridState:
        """A fresh episode state at the given poses (the first layout counts as seen).

        Poses that do not make a valid layout (a footprint off the grid, on a wall or on another
        object, a rotation bin outside 0..23) raise ProblemError naming the object."""
        poses = np.asarray(poses, dtype=np.int64).reshape(self.n, 3).copy()
        grid = self.wall_grid.copy()
        for i in range(self.n):
            x, y, r = (int(v) for v in poses[i])
            if not 0 <= r < len(self.counts[i]):
                raise ProblemError(f"{self.problem.names[i]}: rotation bin {r} outside 0..{len(self.counts[i]) - 1}")
            status = kernels.place_footprint(grid, self.offsets[i], self.counts[i], x, y, r, i + OBJECT_BASE)
            if status:
                where = "off the grid" if status == 1 else "on a wall or another object"
                raise ProblemError(f"{self.problem.names[i]}: footprint at {[x, y, r]} lies {where}")
        initial = np.array_equal(poses, self.problem.initial_array())
        blocked = self._initial_walls_blocked if initial else self._walls_blocked(poses)
        # Starting at a target is not an arrival: the first arrival bonus is still to be earned.
        return GridState(grid, poses, np.zeros(self.n, dtype=bool), {poses.astype(np.int16).tobytes()},
                         Certificates(self.n, self._workspace.certificate_words), blocked)

    def initial_state(self) -> GridState:
        return self.state_from_poses(self.problem.initial_array())

    def at_target(self, state: GridState) -> np.ndarray:
        return np.all(state.poses == self.targets, axis=1)

    # -- primitives -------------------------------------------------------------------------
    def astar_path(self, state: GridState, obj: int) -> np.ndarray:
        """The A* primitive's path for ``obj`` (empty when illegal); cached until the next move."""
        cached = state._astar_cache.get(obj)
        if cached is not None:
            return cached
        pose = state.poses[obj]
        target = self.targets[obj]
        legal = self.astar_legal(state, obj)
        if not legal:
            path = np.zeros((0, 3), dtype=np.int64)
        else:
            path = self._workspace.search(self.object_tables[obj], state.grid, pose, target, obj + OBJECT_BASE)
        path.setflags(write=False)  # shared by the cache and by copies of the state
        state._astar_cache[obj] = path
        return path

    def astar_path_avoiding(self, state: GridState, obj: int, avoid: np.ndarray) -> np.ndarray:
        """An A* path (the primitive's moves) for ``obj`` to its target that also stays off the
        free cells marked in ``avoid`` ((M, M) bool), or an empty one when there is none. Not a
        primitive of the rules: execution uses it to keep a margin where the rules allow touching."""
        grid = state.grid.copy()
        grid[np.asarray(avoid, dtype=bool) & (grid == 0)] = WALL
        return self._workspace.search(self.object_tables[obj], grid, state.poses[obj], self.targets[obj],
                                      obj + OBJECT_BASE)

    def astar_legal(self, state: GridState, obj: int, max_expansions: int | None = None) -> bool | None:
        """Whether the A* primitive is legal for ``obj`` (a path to its target exists).

        With ``max_expansions``, a question the cheap tests leave open and the full search cannot
        settle within that many poses answers None (unknown); rollouts use this to skip objects
        that are expensive to decide. Without it the answer is exact.
        """
        if state._mask_cache is not None:
            return bool(state._mask_cache[obj, 4])
        pose, target = state.poses[obj], self.targets[obj]
        if state.walls_blocked[obj] or np.array_equal(pose, target):
            return False
        certs = state.certificates
        if certs.kind[obj] != kernels.CERT_UNKNOWN:
            return bool(certs.kind[obj] == kernels.CERT_REACHABLE)
        certs = certs.writable()
        ok = self._workspace.astar_legal(self.object_tables[obj], state.grid, pose, target, obj + OBJECT_BASE,
                                         certs.bits[obj], -1 if max_expansions is None else max_expansions)
        if ok < 0:
            return None
        certs.kind[obj] = kernels.CERT_REACHABLE if ok == 1 else kernels.CERT_UNREACHABLE
        return ok == 1

    def can_slide(self, state: GridState, obj: int, direction: int) -> bool:
        """Whether slide ``direction`` (0 up .. 3 down) moves ``obj`` at least one cell."""
        x, y, r = state.poses[obj]
        return bool(kernels.can_slide(state.grid, self.gained[obj], self.gained_counts[obj], x, y, r, direction,
                                      obj + OBJECT_BASE))

    def slide_path(self, state: GridState, obj: int, direction: int) -> np.ndarray:
        x, y, r = state.poses[obj]
        path = kernels.slide_path(state.grid, self.gained[obj], self.gained_counts[obj], x, y, r, direction, obj + OBJECT_BASE)
        return path if len(path) > 1 else path[:0]

    def path(self, state: GridState, obj: int, primitive: int) -> np.ndarray:
        """Poses the primitive would move ``obj`` through, start to end; empty when illegal."""
        if primitive == Primitive.ASTAR:
            return self.astar_path(state, obj)
        return self.slide_path(state, obj, primitive)

    def legal_mask(self, state: GridState) -> np.ndarray:
        """(N, 5) bool: which (object, primitive) actions are legal in ``state`` (less those it refused)."""
        if state._mask_cache is None:
            mask = np.zeros((self.n, 5), dtype=bool)
            if not state.done:
                certs = state.certificates.writable()
                self._workspace.legal_mask(self.stacked_tables, state.grid, state.poses, self.targets,
                                           state.walls_blocked, certs.kind, certs.bits, mask)
            state._mask_cache = mask
        mask = state._mask_cache.copy()
        for obj, prim in state.refused:
            mask[obj, prim] = False
        return mask

    def step(self, state: GridState, obj: int, primitive: int) -> StepResult:
        """Apply (obj, primitive) to ``state`` in place. An illegal action changes nothing."""
        if state.done:
            raise EpisodeOver("the episode has ended; start a new state")
        if not (0 <= obj < self.n and 0 <= primitive < NUM_PRIMITIVES):
            return StepResult(legal=False)
        path = self.path(state, obj, primitive)
        if len(path) == 0:
            return StepResult(legal=False)
        return self._apply(state, obj, path, (obj, primitive))

    def _apply(self, state: GridState, obj: int, path: np.ndarray, action: Action) -> StepResult:
        state._astar_cache.clear()
        state._mask_cache = None
        state.refused = frozenset()
        certs = state.certificates.writable()
        was_home, is_home, success = kernels.apply_move(
            state.grid, state.poses, self.targets, self.offsets, self.counts, certs.kind, certs.bits, obj, path[-1]
        )
        reward = REWARD_MOVE
        if was_home and not is_home:
            reward += REWARD_LEAVE
        key = state.layout_key()
        if success:
            reward += REWARD_SUCCESS
        elif key in state.seen:
            reward += REWARD_REPEAT
        elif is_home and not was_home:
            reward += REWARD_LATER_ARRIVAL if state.arrived_before[obj] else REWARD_FIRST_ARRIVAL
        if is_home:
            state.arrived_before[obj] = True
        state.seen.add(key)
        state.steps += 1
        state.total_reward += reward
        state.path_length += len(path) - 1
        state.last_action = action
        state.success = success
        state.done = success or state.steps >= self.t_max
        return StepResult(legal=True, reward=reward, done=state.done, success=success, path=path)

    # -- analysis ---------------------------------------------------------------------------
    def walls_only_swept_cells(self, obj: int, pose) -> np.ndarray:
        """Flat indices (x * M + y) of the cells a shortest walls-only path of ``obj`` from ``pose``
        to its target sweeps (empty when there is none); cached, since walls never move. The
        objects on these cells are what stands between the object and its target."""
        key = (obj, int(pose[0]), int(pose[1]), int(pose[2]))
        cached = self._swept_cache.get(key)
        if cached is None:
            path = self._workspace.search(self.object_tables[obj], self.wall_grid, np.asarray(key[1:], dtype=np.int64),
                                          self.targets[obj], OBJECT_BASE + obj)
            cells = [path[:, :2][path[:, 2] == r][:, None, :] + self.offsets[obj, r, None, : self.counts[obj, r]]
                     for r in np.unique(path[:, 2])] if len(path) else []
            flat = np.unique(np.concatenate([c.reshape(-1, 2) for c in cells]) @ np.array([self.m, 1])) if cells else np.zeros(0, dtype=np.int64)
            if len(self._swept_cache) > 20_000:
                self._swept_cache.clear()
            self._swept_cache[key] = cached = flat
        return cached


    def infeasible_objects(self) -> list[int]:
        """Objects that cannot reach their target even with every other object removed."""
        return [int(i) for i in np.flatnonzero(self._initial_walls_blocked)]
