"""The rearrangement problem as a value: grid, walls, object shapes, initial and target poses.

Every way in (SceneMover pickles, YAML scenarios, the generator, perception) ends in
:class:`Problem`, whose constructor checks it is well formed and raises :class:`ProblemError`
with a message naming the object and what is wrong; readers prefix the file and instance.
"""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass
from typing import cast

import numpy as np

from npmo.quoting import shown

from .colors import Rgb, object_colors
from .footprint import ROTATION_BINS, Cell, footprint_cells

DEFAULT_GRID_SIZE = 64
DEFAULT_CELL_SIZE_M = 0.0045  # a 64-cell grid of 4.5 mm cells fits the UR3's vertical-tool reach
T_MAX = 50  # legal moves per episode (the paper's cap)
MAX_OBJECTS = 125  # the occupancy grid is int8 and stores object i as i + 2
MAX_GRID_SIZE = 1024  # cells per side: the runtime config's cap too (workspace.grid_size); a million cells
# A cell of a grid a UR3 pushes on: the arm reaches about 0.5 m, a pad presses cells of a few mm.
# Below 1 mm no camera resolves a cell; above 0.2 m a 2 x 2 grid no longer fits the reach.
MIN_CELL_SIZE_M = 0.001
MAX_CELL_SIZE_M = 0.2


def cell_size_problem(cell_size) -> str | None:
    """Why ``cell_size`` (metres) is not a cell a UR3 workcell has, with a hint where it looks like
    millimetres (4.5 for 0.0045); None when it is one."""
    if isinstance(cell_size, bool) or not isinstance(cell_size, (int, float)) or not math.isfinite(cell_size) \
            or cell_size <= 0:
        return f"cell size must be a positive number of metres, got {shown(cell_size)}"
    if cell_size < MIN_CELL_SIZE_M or cell_size > MAX_CELL_SIZE_M:
        hint = (f" (it looks like millimetres: {cell_size:g} mm is {cell_size / 1000:g} m)"
                if 1 <= cell_size <= 1000 * MAX_CELL_SIZE_M else "")
        return (f"cell size {shown(cell_size)} m is outside {MIN_CELL_SIZE_M:g}..{MAX_CELL_SIZE_M:g} m, the cells a "
                f"UR3 pushes on{hint}")
    return None


class ProblemError(ValueError):
    """A problem (instance, scenario) is malformed; the message says where and what."""


Pose = tuple[int, int, int]
Action = tuple[int, int]  # (object index, primitive code)


def _as_int(value, what: str) -> int:
    if isinstance(value, (bool, np.bool_)):
        raise ProblemError(f"{what}: expected an integer, got {shown(value)}")
    if isinstance(value, (int, np.integer)):
        return int(value)
    if isinstance(value, (float, np.floating)) and float(value).is_integer():
        raise ProblemError(f"{what}: expected an integer, got the float {shown(value)}")
    raise ProblemError(f"{what}: expected an integer, got {shown(value)}")


def _pose(value, what: str) -> Pose:
    try:
        items = list(value)
    except TypeError:
        raise ProblemError(f"{what}: expected [x, y, r], got {shown(value)}") from None
    if len(items) != 3:
        raise ProblemError(f"{what}: expected [x, y, r], got {shown(value)}")
    x, y, r = (_as_int(v, what) for v in items)
    if not 0 <= r < ROTATION_BINS:
        raise ProblemError(f"{what}: rotation bin {r} outside 0..{ROTATION_BINS - 1}")
    return (x, y, r)


@dataclass(frozen=True)
class Problem:
    """One rearrangement instance. Object i has ``shapes[i]``, ``initial[i]`` and ``target[i]``.

    ``slots[i]`` is the object's slot index in the file it came from (SceneMover files pad to 25
    slots); ``names[i]`` is what operators and logs call it.
    """

    shapes: tuple[tuple[Cell, ...], ...]
    initial: tuple[Pose, ...]
    target: tuple[Pose, ...]
    walls: tuple[Cell, ...] = ()
    grid_size: int = DEFAULT_GRID_SIZE
    cell_size: float = DEFAULT_CELL_SIZE_M
    names: tuple[str, ...] = ()
    slots: tuple[int, ...] = ()
    expert_actions: tuple[Action, ...] = ()
    # Per object its colour (sRGB 0..255) as the scenario names it; () or None entries: the default
    # palette's (``object_colors``). ``colors`` always has one entry per object after construction.
    colors: tuple[Rgb | None, ...] = ()

    def __post_init__(self) -> None:
        n = len(self.shapes)
        object.__setattr__(self, "grid_size", _as_int(self.grid_size, "grid size"))
        if self.grid_size < 2:
            raise ProblemError(f"grid size {self.grid_size} is too small")
        if self.grid_size > MAX_GRID_SIZE:
            raise ProblemError(f"grid size {shown(self.grid_size)} is larger than {MAX_GRID_SIZE} cells per side")
        why = cell_size_problem(self.cell_size)
        if why:
            raise ProblemError(why)
        if n == 0:
            raise ProblemError("no objects")
        if n > MAX_OBJECTS:
            raise ProblemError(f"{n} objects; at most {MAX_OBJECTS} are supported")
        if len(self.initial) != n or len(self.target) != n:
            raise ProblemError(f"{n} shapes but {len(self.initial)} initial and {len(self.target)} target poses")
        names = tuple(self.names) if self.names else tuple(f"object {i}" for i in range(n))
        slots = tuple(self.slots) if self.slots else tuple(range(n))
        if len(names) != n or len(slots) != n:
            raise ProblemError("names and slots must have one entry per object")
        if len(set(names)) != n:
            raise ProblemError("object names must be unique")
        object.__setattr__(self, "names", names)
        object.__setattr__(self, "slots", tuple(int(s) for s in slots))
        if len(self.colors) not in (0, n):
            raise ProblemError(f"{len(self.colors)} colours for {n} objects: give one per object or none")
        object.__setattr__(self, "colors", object_colors(self.colors, n))
        shapes = []
        for i, shape in enumerate(self.shapes):
            cells = [(_as_int(a, f"{names[i]}: shape"), _as_int(b, f"{names[i]}: shape")) for a, b in shape]
            if not cells:
                raise ProblemError(f"{names[i]}: empty shape")
            if len(set(cells)) != len(cells):
                raise ProblemError(f"{names[i]}: shape lists a cell twice")
            shapes.append(tuple(cells))
        object.__setattr__(self, "shapes", tuple(shapes))
        object.__setattr__(self, "initial", tuple(_pose(p, f"{names[i]}: initial pose") for i, p in enumerate(self.initial)))
        object.__setattr__(self, "target", tuple(_pose(p, f"{names[i]}: target pose") for i, p in enumerate(self.target)))
        walls = tuple((_as_int(x, "wall cell"), _as_int(y, "wall cell")) for x, y in self.walls)
        object.__setattr__(self, "walls", walls)
        object.__setattr__(
            self, "expert_actions", tuple((_as_int(o, "action"), _as_int(p, "action")) for o, p in self.expert_actions)
        )
        self._check_geometry()

    # -- validation -------------------------------------------------------------------------
    def _check_geometry(self) -> None:
        m = self.grid_size
        wall_set = set()
        for x, y in self.walls:
            if not (0 <= x < m and 0 <= y < m):
                raise ProblemError(f"wall cell ({x}, {y}) outside the {m} x {m} grid")
            wall_set.add((x, y))
        for which, poses in (("initial", self.initial), ("target", self.target)):
            owner: dict[Cell, int] = {}
            for i, pose in enumerate(poses):
                for cell in footprint_cells(self.shapes[i], *pose):
                    x, y = cell
                    if not (0 <= x < m and 0 <= y < m):
                        raise ProblemError(
                            f"{self.names[i]}: {which} footprint at {list(pose)} covers cell {cell} outside the {m} x {m} grid"
                        )
                    if cell in wall_set:
                        raise ProblemError(f"{self.names[i]}: {which} footprint at {list(pose)} covers wall cell {cell}")
                    if cell in owner:
                        raise ProblemError(
                            f"{self.names[i]}: {which} footprint at {list(pose)} overlaps {self.names[owner[cell]]} at cell {cell}"
                        )
                    owner[cell] = i
        for k, (o, p) in enumerate(self.expert_actions):
            if not (0 <= o < len(self.shapes) and 0 <= p < 5):
                raise ProblemError(f"expert action {k}: ({o}, {p}) names no object or primitive")

    # -- convenience ------------------------------------------------------------------------
    def named_colors(self) -> tuple[tuple[str, Rgb], ...]:
        """Each object's name and colour (sRGB), as recordings and views label it."""
        return tuple((name, color) for name, color in zip(self.names, object_colors(self.colors, self.num_objects)))

    @property
    def num_objects(self) -> int:
        return len(self.shapes)

    def initial_array(self) -> np.ndarray:
        return np.array(self.initial, dtype=np.int64).reshape(-1, 3)

    def target_array(self) -> np.ndarray:
        return np.array(self.target, dtype=np.int64).reshape(-1, 3)

    def with_initial(self, poses) -> "Problem":
        """The same problem starting from other poses (e.g. a perceived layout)."""
        # Any length passes here: __post_init__ checks each is [x, y, r] and says which is not.
        initial = cast(tuple[Pose, ...], tuple(tuple(int(v) for v in p) for p in poses))
        return Problem(
            self.shapes, initial, self.target, self.walls,
            self.grid_size, self.cell_size, self.names, self.slots, (), self.colors,
        )

    def with_checked_initial(self, poses) -> "Problem":
        """``with_initial`` for poses the caller has already checked against this problem (footprints
        inside the grid, off the walls and each other: perception checks them on arrays, with
        ``with_initial``'s messages). Nothing is validated again: the shapes, walls and
        targets were when this problem was built, so only the initial poses (and no expert actions)
        differ."""
        layout = copy.copy(self)
        object.__setattr__(layout, "initial", tuple((int(x), int(y), int(r)) for x, y, r in poses))
        object.__setattr__(layout, "expert_actions", ())
        return layout
