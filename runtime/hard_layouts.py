"""The hard perception suite's layouts: scenes like those the closed loop meets, at continuous poses.

Layout ``k`` of a seed is one of three kinds in turn (``KINDS[k % 3]``), with 5-20 objects:

- ``initial``: a generated instance's initial scene as the generator places it (objects on their grid
  poses, often in touching clusters);
- ``pushed``: the same after simulated pushes: each object up to half a cell off its grid pose and
  turned up to +-10 degrees, then about half of them slid (along a grid axis, up to three cells)
  until they press against a neighbour or a wall;
- ``bars``: an instance with 1-3 thin bars (one cell wide, 3-12 long) added alongside straight wall
  runs, each pressed against its wall, turned a little, the other objects pushed as above.

Every pose is checked against the others and the walls with the collision geometry
(:mod:`npmo.sim_backend.placement`) before it is taken, and kept on the grid; what is placed is
what the simulator checks again and settles. Seeded: layout ``k`` depends only on ``(seed, k)``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from npmo.calibration.continuous_pose import ContinuousPose, of_grid_pose
from npmo.policies.footprint import footprint_offsets_reference
from npmo.policies.generator import generate_problem
from npmo.policies.problem import Pose, Problem
from npmo.sim_backend.placement import Rects, body_rects, collides, inside, rects_overlap, wall_rects
from npmo.sim_backend.scene import SceneConfig

KINDS = ("initial", "pushed", "bars")
MIN_OBJECTS, MAX_OBJECTS = 5, 20  # a layout's object count, drawn uniformly (the range)
OFFSET_CELLS = 0.5  # an object after a push lies up to this far off its grid pose, per axis
TURN_DEG = 10.0  # and turned up to this much (the issue's +-10 degrees)
PRESSED_FRACTION = 0.5  # of the objects, slid until they touch something
PRESS_REACH_CELLS = 3.0  # a slide stops after this far when it meets nothing (then it is not taken)
CONTACT_GAP_M = 2e-5  # left between pressed bodies: in contact for the eye, no interpenetration for MuJoCo
BAR_LENGTHS = (3, 12)  # cells, inclusive
BARS_PER_LAYOUT = (1, 3)
BAR_TURN_CELLS = 0.4  # a bar is turned at most so far as to swing its ends this far (cells)


@dataclass(frozen=True)
class HardLayout:
    kind: str  # one of KINDS
    problem: Problem  # shapes, walls, targets (initial: the grid poses the continuous ones came from)
    poses: tuple[ContinuousPose, ...]  # where to place each object (grid frame)
    pressed: int  # objects slid into contact
    bars: int  # thin bars added beside walls


@dataclass
class _Scene:
    """The layout being made: shapes, poses and their collision rectangles, the walls."""

    problem: Problem
    poses: list[ContinuousPose]
    rects: list[Rects]
    walls: Rects
    clearance_m: float

    @classmethod
    def of(cls, problem: Problem, clearance_m: float) -> "_Scene":
        c = problem.cell_size
        poses = [of_grid_pose(s, p, c) for s, p in zip(problem.shapes, problem.initial)]
        rects = [body_rects(s, p, c, clearance_m) for s, p in zip(problem.shapes, poses)]
        return cls(problem, poses, rects, wall_rects(problem.walls, c), clearance_m)

    def free(self, i: int, pose: ContinuousPose, obstacles: Rects | None = None) -> Rects | None:
        """Object ``i``'s rectangles at ``pose`` when it overlaps nothing (the others and the walls, or
        just ``obstacles`` when given: those near it) and stays on the grid."""
        c = self.problem.cell_size
        shape = self.problem.shapes[i]
        if not inside(body_rects(shape, pose, c), self.problem.grid_size * c):
            return None
        rects = body_rects(shape, pose, c, self.clearance_m)
        if obstacles is not None:
            return None if rects_overlap(rects, obstacles).any() else rects
        others = self.rects[:i] + self.rects[i + 1:]
        return None if collides(rects, others, self.walls) else rects

    def obstacles(self, i: int, reach_m: float) -> Rects:
        """Every rectangle (other objects', walls') that object ``i`` could touch within ``reach_m``."""
        body = self.rects[i].reshape(-1, 2)
        centre = body.mean(axis=0)
        radius = float(np.linalg.norm(body - centre, axis=1).max()) + reach_m
        rects = np.concatenate([r for j, r in enumerate(self.rects) if j != i] + [self.walls])
        corners = rects.reshape(len(rects), 4, 2)
        near = np.linalg.norm(corners - centre, axis=2).min(axis=1) <= radius + np.linalg.norm(corners[:, 0] - corners[:, 2], axis=1)
        return corners[near]

    def move(self, i: int, pose: ContinuousPose) -> bool:
        rects = self.free(i, pose)
        if rects is None:
            return False
        self.poses[i], self.rects[i] = pose, rects
        return True


def _shifted(p: ContinuousPose, dx: float, dy: float, dyaw: float = 0.0) -> ContinuousPose:
    return ContinuousPose(p.x_m + dx, p.y_m + dy, (p.yaw_deg + dyaw) % 360.0)


def _jitter(scene: _Scene, i: int, rng: np.random.Generator) -> None:
    """Object ``i`` a fraction of a cell off and turned a little; halved until it fits (else kept)."""
    c = scene.problem.cell_size
    dx, dy = rng.uniform(-OFFSET_CELLS, OFFSET_CELLS, 2) * c
    dyaw = float(rng.uniform(-TURN_DEG, TURN_DEG))
    for scale in (1.0, 0.5, 0.25):
        if scene.move(i, _shifted(scene.poses[i], dx * scale, dy * scale, dyaw * scale)):
            return


def _free_run(scene: _Scene, i: int, direction: np.ndarray, reach_m: float) -> float | None:
    """How far object ``i`` slides along ``direction`` before it touches something (None: nothing
    within ``reach_m``): stepped a millimetre at a time, then bisected to 1 um."""
    step = 1e-3  # m; well below the thinnest body (a 4.5 mm cell), so no slide passes through one
    p0 = scene.poses[i]
    near = scene.obstacles(i, reach_m)
    free, s = 0.0, step
    while s <= reach_m:
        if scene.free(i, _shifted(p0, *(direction * s)), near) is None:
            lo, hi = free, s
            while hi - lo > 1e-6:
                mid = (lo + hi) / 2
                lo, hi = (mid, hi) if scene.free(i, _shifted(p0, *(direction * mid)), near) is not None else (lo, mid)
            return lo
        free, s = s, s + step
    return None


AXES = (np.array([1.0, 0.0]), np.array([-1.0, 0.0]), np.array([0.0, 1.0]), np.array([0.0, -1.0]))


def _press(scene: _Scene, i: int, reach_m: float, directions=AXES) -> bool:
    """Slide object ``i`` along the grid axis in which it meets something soonest, until it touches."""
    runs = [(run, d) for d in directions if (run := _free_run(scene, i, d, reach_m)) is not None]
    if not runs:
        return False
    run, d = min(runs, key=lambda rd: rd[0])
    return scene.move(i, _shifted(scene.poses[i], *(d * max(run - CONTACT_GAP_M, 0.0))))


def _push_all(scene: _Scene, objects: list[int], rng: np.random.Generator) -> int:
    """Jitter ``objects`` (in random order), then press a share of them; returns how many pressed."""
    for i in rng.permutation(objects):
        _jitter(scene, int(i), rng)
    chosen = [int(i) for i in rng.permutation(objects)[: int(round(PRESSED_FRACTION * len(objects)))]]
    reach = PRESS_REACH_CELLS * scene.problem.cell_size
    return sum(_press(scene, i, reach) for i in chosen)


# -- thin bars beside walls ----------------------------------------------------------------------------
def _bar_sites(problem: Problem, length: int) -> list[tuple[int, int, int, int]]:
    """Where a bar of ``length`` cells fits on free cells (initial and target layouts) with a wall
    along its whole side: ``(x0, y0, axis, side)``, axis 0 along x, side +-1 where the wall is."""
    m = problem.grid_size
    wall = np.zeros((m, m), dtype=bool)
    for x, y in problem.walls:
        wall[x, y] = True
    blocked = wall.copy()
    for shape, pose in zip(problem.shapes, problem.initial):
        for a, b in footprint_offsets_reference(shape, pose[2]):
            blocked[pose[0] + a, pose[1] + b] = True
    sites: list[tuple[int, int, int, int]] = []
    for axis in (0, 1):
        w, blk = (wall, blocked) if axis == 0 else (wall.T, blocked.T)
        for side in (-1, 1):
            beside = np.zeros_like(w)
            if side > 0:
                beside[:, :-1] = w[:, 1:]
            else:
                beside[:, 1:] = w[:, :-1]
            ok = ~blk & beside  # a free cell with a wall on that side
            run = np.cumsum(ok, axis=0)  # consecutive along the bar's axis
            window = run[length - 1:] - np.vstack([np.zeros((1, m), int), run[:-length]])
            for x0, y0 in zip(*np.nonzero(window == length)):
                sites.append((int(x0), int(y0), axis, side) if axis == 0 else (int(y0), int(x0), axis, side))
    return sites


def _bar(length: int, axis: int) -> tuple[tuple[int, int], ...]:
    return tuple((a, 0) for a in range(length)) if axis == 0 else tuple((0, b) for b in range(length))


def _bar_pose(shape, x0: int, y0: int) -> Pose:
    """The grid pose (rotation 0) whose footprint's first cell is ``(x0, y0)``."""
    off = footprint_offsets_reference(shape, 0)
    return (x0 - min(a for a, _ in off), y0 - min(b for _, b in off), 0)


def _target_for(problem: Problem, shape, rng: np.random.Generator) -> Pose | None:
    """A free target pose (rotation 0) for one more object, or None."""
    m = problem.grid_size
    blocked = np.zeros((m, m), dtype=bool)
    for x, y in problem.walls:
        blocked[x, y] = True
    for s, p in zip(problem.shapes, problem.target):
        for a, b in footprint_offsets_reference(s, p[2]):
            blocked[p[0] + a, p[1] + b] = True
    off = np.array(footprint_offsets_reference(shape, 0))
    for _ in range(200):
        x, y = rng.integers(-off.min(axis=0), m - off.max(axis=0))
        cells = off + (x, y)
        if not blocked[cells[:, 0], cells[:, 1]].any():
            return (int(x), int(y), 0)
    return None


def _with_bars(problem: Problem, bars: int, rng: np.random.Generator) -> tuple[Problem, list[tuple[int, int]]]:
    """``problem`` with up to ``bars`` thin bars added beside walls; per bar added (its index, the
    side its wall is on as (axis, side))."""
    added: list[tuple[int, int]] = []
    for _ in range(bars):
        length = int(rng.integers(BAR_LENGTHS[0], BAR_LENGTHS[1] + 1))
        sites = _bar_sites(problem, length)
        if not sites:
            continue
        x0, y0, axis, side = sites[int(rng.integers(len(sites)))]
        shape = _bar(length, axis)
        target = _target_for(problem, shape, rng)
        if target is None:
            continue
        problem = Problem(shapes=problem.shapes + (shape,), initial=problem.initial + (_bar_pose(shape, x0, y0),),
                          target=problem.target + (target,), walls=problem.walls, grid_size=problem.grid_size,
                          cell_size=problem.cell_size)
        added.append((axis, side))
    return problem, added


def _place_bars(scene: _Scene, first: int, sides: list[tuple[int, int]], rng: np.random.Generator) -> int:
    """Turn each bar a little, shift it along its wall, press it against the wall; returns how many pressed."""
    c = scene.problem.cell_size
    pressed = 0
    for k, (axis, side) in enumerate(sides):
        i = first + k
        length = len(scene.problem.shapes[i])
        turn = math.degrees(math.atan(2 * BAR_TURN_CELLS / length))
        dx, dy = np.eye(2)[axis] * float(rng.uniform(-0.3, 0.3)) * c
        scene.move(i, _shifted(scene.poses[i], float(dx), float(dy), float(rng.uniform(-turn, turn))))  # else kept
        toward = np.eye(2)[1 - axis] * side
        pressed += _press(scene, i, c, directions=(toward,))
    return pressed


def hard_layout(seed: int, k: int, config: SceneConfig | None = None) -> HardLayout:
    """Layout ``k`` of ``seed`` (its kind ``KINDS[k % 3]``)."""
    rng = np.random.default_rng([seed, k])
    kind = KINDS[k % len(KINDS)]
    n = int(rng.integers(MIN_OBJECTS, MAX_OBJECTS + 1))
    clearance = (config or SceneConfig()).object_clearance_m
    bars = int(rng.integers(BARS_PER_LAYOUT[0], BARS_PER_LAYOUT[1] + 1)) if kind == "bars" else 0
    problem = generate_problem(n - bars, rng)
    sides: list[tuple[int, int]] = []
    if bars:
        problem, sides = _with_bars(problem, bars, rng)
    scene = _Scene.of(problem, clearance)
    pressed = 0
    if kind != "initial":
        pressed = _push_all(scene, list(range(problem.num_objects - len(sides))), rng)
        pressed += _place_bars(scene, problem.num_objects - len(sides), sides, rng)
    return HardLayout(kind, problem, tuple(scene.poses), pressed, len(sides))
