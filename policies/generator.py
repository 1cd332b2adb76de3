"""Seeded generator of instances like the published SceneMover test sets (grid-world.md, last part).

Shapes are mostly rectangles with sides 1..30 (one in ten is a rectangle with a corner or edge
notch cut out); their size falls with the object count, as in the published sets where large
objects do not fit once crowded. Walls are one random walk (turning with p = 0.05 per cell,
stopping with p = 0.005 per cell after 100 cells, at most 800, ending at the grid's edge or where it would touch itself). Initial and target layouts are
placed independently, each without overlaps and off the walls, all rotations 0, no object at
its target. Nothing here looks at the benchmark's instances: the size scale is fitted to the
published *mean areas* only (see ``_SIDE_SCALE``).

This wall model walls off some target (for a point or for a large object) in about a third of
the instances, against about one in six in the published sets; so an instance proven infeasible
is kept with probability ``infeasible_keep_p`` (0.35) and otherwise drawn again, which brings the
rate near the published one. Set it to 1 for the raw wall model.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .footprint import Cell, footprint_offsets_reference
from .problem import DEFAULT_CELL_SIZE_M, DEFAULT_GRID_SIZE, Pose, Problem, ProblemError

# Mean of the exponential side-length law per object count, fitted (on generated data) so mean
# areas come out near the published 50 (5 objects) ... 26 (20 objects) cells.
_SIDE_SCALE = {5: 6.9, 10: 6.3, 15: 5.6, 20: 4.7}
MAX_SIDE = 30
NOTCHED_FRACTION = 0.1
PLACEMENT_TRIES = 200


@dataclass(frozen=True)
class GeneratorConfig:
    grid_size: int = DEFAULT_GRID_SIZE
    cell_size: float = DEFAULT_CELL_SIZE_M
    walls: bool = True
    wall_turn_p: float = 0.05
    wall_stop_p: float = 0.005
    wall_min_cells: int = 100
    wall_max_cells: int = 800
    infeasible_keep_p: float = 0.35


def side_scale(num_objects: int) -> float:
    """Interpolated mean side length for ``num_objects`` (clamped outside 5..20)."""
    keys = sorted(_SIDE_SCALE)
    return float(np.interp(num_objects, keys, [_SIDE_SCALE[k] for k in keys]))


def random_shape(rng: np.random.Generator, scale: float) -> tuple[tuple[int, int], ...]:
    """A rectangle (sometimes notched) with sides drawn from 1 + Exp(scale), capped at 30."""
    w = int(min(MAX_SIDE, 1 + rng.exponential(scale)))
    h = int(min(MAX_SIDE, 1 + rng.exponential(scale)))
    cells = {(a, b) for a in range(w) for b in range(h)}
    if w >= 3 and h >= 3 and rng.random() < NOTCHED_FRACTION:
        nw = int(rng.integers(1, w - 1))
        nh = int(rng.integers(1, h - 1))
        a0 = 0 if rng.random() < 0.5 else w - nw  # a corner notch (L) or, with b0 inside, an edge notch (U)
        b0 = int(rng.choice([0, h - nh, int(rng.integers(1, h - nh))])) if h - nh > 1 else 0
        cells -= {(a, b) for a in range(a0, a0 + nw) for b in range(b0, b0 + nh)}
    return tuple(sorted(cells))


def _touches_walk(cells: set[tuple[int, int]], x: int, y: int, px: int, py: int) -> bool:
    """Would cell (x, y), stepped to from (px, py), meet the walk elsewhere (and close a loop)?"""
    if (x, y) in cells:
        return True
    return any((x + ex, y + ey) in cells for ex, ey in ((-1, 0), (1, 0), (0, -1), (0, 1)) if (x + ex, y + ey) != (px, py))


def random_walk_walls(rng: np.random.Generator, cfg: GeneratorConfig) -> set[tuple[int, int]]:
    """One random walk of wall cells. A walk ends when it would leave the grid or touch itself;
    walks that end so before ``wall_min_cells`` are drawn again. (A walk that touches the edge
    twice or closes a loop seals a region; letting every walk do so made about half of the
    instances infeasible, against about one in six in the published sets.)"""
    m = cfg.grid_size
    directions = ((-1, 0), (1, 0), (0, -1), (0, 1))
    while True:
        x, y = (int(v) for v in rng.integers(1, m - 1, size=2))  # off the edge: it may touch it once, at its end
        d = int(rng.integers(4))
        cells = {(x, y)}
        steps = 0
        while steps < cfg.wall_max_cells:
            if rng.random() < cfg.wall_turn_p:
                d = int(rng.choice([2, 3])) if d < 2 else int(rng.choice([0, 1]))
            dx, dy = directions[d]
            nx, ny = x + dx, y + dy
            if not (0 <= nx < m and 0 <= ny < m) or _touches_walk(cells, nx, ny, x, y):
                break
            x, y = nx, ny
            cells.add((x, y))
            steps += 1
            if steps >= cfg.wall_min_cells and rng.random() < cfg.wall_stop_p:
                break
        if steps >= min(cfg.wall_min_cells, m):
            return cells


def _place(rng, offsets, blocked: np.ndarray, m: int):
    """A random pose (rotation 0) whose footprint is inside the grid and on free cells, or None."""
    a_min, b_min = offsets.min(axis=0)
    a_max, b_max = offsets.max(axis=0)
    lo_x, hi_x = -a_min, m - 1 - a_max
    lo_y, hi_y = -b_min, m - 1 - b_max
    if lo_x > hi_x or lo_y > hi_y:
        return None
    for _ in range(PLACEMENT_TRIES):
        x = int(rng.integers(lo_x, hi_x + 1))
        y = int(rng.integers(lo_y, hi_y + 1))
        cells = offsets + (x, y)
        if not blocked[cells[:, 0], cells[:, 1]].any():
            return (x, y, 0), cells
    return None


MAX_DRAWS = 100  # instances drawn for one feasible one before giving up (a crowded grid has none)


def generate_problem(num_objects: int, rng: np.random.Generator, cfg: GeneratorConfig = GeneratorConfig()) -> Problem:
    """One instance with ``num_objects`` objects (see the module's note on infeasible ones)."""
    from .grid_world import GridWorld  # the feasibility check; a late import keeps this module light

    if num_objects > cfg.grid_size ** 2:  # every object needs a cell of its own
        raise ProblemError(f"{num_objects} objects cannot be placed on the {cfg.grid_size} x {cfg.grid_size} grid: "
                           "too crowded")
    for _draw in range(MAX_DRAWS):
        problem = _draw_problem(num_objects, rng, cfg)
        if cfg.infeasible_keep_p >= 1.0 or not GridWorld(problem).infeasible_objects():
            return problem
        if rng.random() < cfg.infeasible_keep_p:
            return problem
    raise ProblemError(f"no feasible instance of {num_objects} objects on the {cfg.grid_size} x {cfg.grid_size} grid "
                       f"in {MAX_DRAWS} draws: too crowded (dense scenes are all infeasible)")


def _draw_problem(num_objects: int, rng: np.random.Generator, cfg: GeneratorConfig) -> Problem:
    m = cfg.grid_size
    walls = random_walk_walls(rng, cfg) if cfg.walls else set()
    wall_mask = np.zeros((m, m), dtype=bool)
    for x, y in walls:
        wall_mask[x, y] = True
    scale = side_scale(num_objects)
    for _attempt in range(100):
        occ_initial = wall_mask.copy()
        occ_target = wall_mask.copy()
        shapes: list[tuple[Cell, ...]] = []
        initial: list[Pose] = []
        target: list[Pose] = []
        while len(shapes) < num_objects:
            placed = None
            for _shape_try in range(50):  # a shape that does not fit is replaced by another
                shape = random_shape(rng, scale)
                offsets = np.array(footprint_offsets_reference(shape, 0), dtype=np.int64)
                start = _place(rng, offsets, occ_initial, m)
                if start is None:
                    continue
                goal = None
                for _ in range(10):
                    goal = _place(rng, offsets, occ_target, m)
                    if goal is None or goal[0] != start[0]:
                        break
                if goal is None or goal[0] == start[0]:
                    continue
                placed = shape, start, goal
                break
            if placed is None:
                break
            shape, (pose0, cells0), (pose1, cells1) = placed
            occ_initial[cells0[:, 0], cells0[:, 1]] = True
            occ_target[cells1[:, 0], cells1[:, 1]] = True
            shapes.append(shape)
            initial.append(pose0)
            target.append(pose1)
        if len(shapes) == num_objects:
            return Problem(
                shapes=tuple(shapes), initial=tuple(initial), target=tuple(target),
                walls=tuple(sorted(walls)), grid_size=m, cell_size=cfg.cell_size,
            )
    raise ProblemError(f"could not place {num_objects} objects on the {m} x {m} grid: too crowded")


def generate_problems(num_objects: int, count: int, seed: int, cfg: GeneratorConfig = GeneratorConfig()) -> list[Problem]:
    """``count`` instances; instance k depends only on (seed, num_objects, k)."""
    return [
        generate_problem(num_objects, np.random.default_rng([seed, num_objects, k]), cfg)
        for k in range(count)
    ]
