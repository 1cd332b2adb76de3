"""A gymnasium environment over the grid world of grid-world.md, for learning and for planners.

Observation: the mask stack of :mod:`npmo.policies.observation`, a ``Box(0, 1, (2*slots+1, M, M))``
channel-first (``channels_last=True`` gives ``(M, M, 2*slots+1)``), float32 by default
(``obs_dtype=np.uint8`` gives a 4x smaller array of the same 0/1 values).

Action: ``Discrete(5 * slots)``, object-major: action ``a`` is object ``a // 5``, primitive ``a % 5``
(0 up, 1 down, 2 left, 3 right, 4 astar). Actions of padding slots (objects the problem does not
have) are always illegal.

Illegal actions: as in the grid world, an illegal action changes nothing and is not counted as a
step; the environment returns the same observation, reward 0, ``info["legal"] = False`` and
neither terminates nor truncates. Agents and planners should mask: ``info["action_mask"]`` and
:meth:`RearrangementEnv.action_masks` (the sb3-contrib MaskablePPO convention) give the legal
actions as a bool vector of length ``5 * slots``.

Episodes: ``terminated`` on success (every object at its target); ``truncated`` when the legal-move
cap ``GridWorld.t_max`` (50) is reached without success, and also when no action is legal any more
(``info["stuck"] = True``; nothing could ever change). Stepping an ended episode raises
:class:`~npmo.policies.grid_world.EpisodeOver`; call ``reset``.

``info`` of ``step`` (and of ``reset``, with no action taken): ``action_mask``, ``legal``,
``success``, ``steps`` (legal moves so far), ``path`` (the primitive's poses ``(L, 3)``, start to
end, empty when illegal), ``reward_total``, ``path_length`` (cells travelled in the episode),
``stuck``, ``object``, ``primitive``, ``problem_index`` (index in the list, or -1 for generated or
given problems).

Registered with gymnasium as ``npmo/Rearrangement-v0`` when npmo is imported (:data:`ENV_ID`,
:func:`make_registered`): ``gymnasium.make("npmo/Rearrangement-v0", objects=10)`` gives an env
over freshly generated instances of that many objects with the compact uint8 observation (205 KB
a step at 25 slots, a quarter of float32's), ``max_episode_steps`` of :data:`MAX_EPISODE_STEPS`
calls (illegal tries included). Render modes: ``ansi`` (the text grid) and ``rgb_array`` (the
layout image of :mod:`npmo.policies.layout_image`). Or build one directly with
:class:`RearrangementEnv` or :func:`make_env`.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any, SupportsInt

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from npmo import GYM_ENV_ID, GYM_MAX_EPISODE_STEPS

from .grid_world import NUM_PRIMITIVES, EpisodeOver, GridState, GridWorld, decode_action
from .observation import MAX_OBJECTS, MaskEncoder, TooManyObjectsError, action_mask_flat, num_channels
from .problem import DEFAULT_GRID_SIZE, T_MAX, Problem
from .text_view import grid_text

ProblemSource = Sequence[Problem] | Callable[[np.random.Generator], Problem] | Problem

# Render symbols: objects upper case then digits; target cells of objects (where free) lower case.


class RearrangementEnv(gym.Env):
    """Rearrangement episodes over :class:`Problem` s (see the module docstring for the contract).

    ``problems`` is a list of problems (``reset`` takes them in turn with ``sample="cycle"``, or
    draws one with the env's ``np_random`` with ``sample="random"``), a single problem, or a
    generator ``rng -> Problem`` called with the env's ``np_random``. ``grid_size`` is needed only
    for generators (the observation space is fixed at construction); a list's problems must share
    one grid size. ``reset(options={"index": k})`` picks problem k of the list and
    ``reset(options={"problem": p})`` runs a given problem. ``reset(seed=...)`` also restarts the
    cycle, so a seeded reset is reproducible.
    """

    metadata = {"render_modes": ["ansi", "rgb_array"], "render_fps": 4}
    action_space: spaces.Discrete  # Discrete(5 * slots), set in __init__

    def __init__(
        self,
        problems: ProblemSource,
        *,
        slots: int = MAX_OBJECTS,
        sample: str = "cycle",
        grid_size: int | None = None,
        t_max: int = T_MAX,
        obs_dtype=np.float32,
        channels_last: bool = False,
        render_mode: str | None = None,
        render_targets: bool = True,
    ):
        super().__init__()
        if sample not in ("cycle", "random"):
            raise ValueError(f"sample must be 'cycle' or 'random', got {sample!r}")
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be one of {self.metadata['render_modes']} or None, got {render_mode!r}")
        if slots < 1:
            raise ValueError(f"slots must be positive, got {slots}")
        if isinstance(problems, Problem):
            problems = [problems]
        self._generator: Callable[[np.random.Generator], Problem] | None = None
        self._problems: list[Problem] = []
        if callable(problems):
            self._generator = problems
            grid_size = DEFAULT_GRID_SIZE if grid_size is None else int(grid_size)
        else:
            self._problems = list(problems)
            grid_size = self._list_grid_size(self._problems, slots, grid_size)
        self.slots = slots
        self.sample = sample
        self.grid_size = grid_size
        self.t_max = t_max
        self.obs_dtype = np.dtype(obs_dtype)
        self.channels_last = channels_last
        self.render_mode = render_mode
        self.render_targets = render_targets
        c, m = num_channels(slots), grid_size
        self.observation_space = spaces.Box(
            0, 1, shape=(m, m, c) if channels_last else (c, m, m), dtype=self.obs_dtype
        )
        self.action_space = spaces.Discrete(NUM_PRIMITIVES * slots)
        self._worlds: dict[int, tuple[GridWorld, MaskEncoder]] = {}  # list problems' static parts
        self._cursor = 0
        self.world: GridWorld | None = None
        self.state: GridState | None = None
        self.problem: Problem | None = None
        self.problem_index = -1
        self._encoder: MaskEncoder | None = None
        self._mask = np.zeros(self.action_space.n, dtype=bool)

    # -- problems ---------------------------------------------------------------------------
    def _list_grid_size(self, problems: list[Problem], slots: int, grid_size: int | None) -> int:
        """The one grid size of a list of problems, each checked (type, object count, size)."""
        if not problems:
            raise ValueError("no problems given")
        for k, p in enumerate(problems):
            if not isinstance(p, Problem):
                raise TypeError(f"problem {k}: expected a Problem, got {type(p).__name__}")
            self._check_problem(p, slots, f"problem {k}")
        sizes = {p.grid_size for p in problems}
        if len(sizes) > 1:
            raise ValueError(f"the problems have different grid sizes {sorted(sizes)}; one env needs one size")
        (only,) = sizes
        if grid_size is not None and int(grid_size) != only:
            raise ValueError(f"grid_size {grid_size} does not match the problems' grid size {only}")
        return only

    def _check_problem(self, problem: Problem, slots: int, where: str) -> None:
        if problem.num_objects > slots:
            raise TooManyObjectsError(
                f"{where}: {problem.num_objects} objects but the environment has only {slots} slots; "
                f"construct it with slots >= {problem.num_objects}"
            )

    def _world_for(self, problem: Problem, index: int) -> tuple[GridWorld, MaskEncoder]:
        if index >= 0 and index in self._worlds:
            return self._worlds[index]
        self._check_problem(problem, self.slots, "problem" if index < 0 else f"problem {index}")
        if problem.grid_size != self.grid_size:
            raise ValueError(f"problem grid size {problem.grid_size} differs from the environment's {self.grid_size}")
        world = GridWorld(problem, self.t_max)
        pair = (world, MaskEncoder(world, self.slots, self.obs_dtype, self.channels_last))
        if index >= 0:
            self._worlds[index] = pair
        return pair

    def _choose(self, seeded: bool, options: dict[str, Any]) -> tuple[Problem, int]:
        if options.get("problem") is not None:
            return options["problem"], -1
        if options.get("index") is not None:
            if self._generator is not None:
                raise ValueError("options['index'] needs a list of problems, not a generator")
            k = int(options["index"])
            if not 0 <= k < len(self._problems):
                raise IndexError(f"problem index {k} outside 0..{len(self._problems) - 1}")
            return self._problems[k], k
        if self._generator is not None:
            problem = self._generator(self.np_random)
            if not isinstance(problem, Problem):
                raise TypeError(f"the generator returned {type(problem).__name__}, not a Problem")
            return problem, -1
        if self.sample == "random":
            k = int(self.np_random.integers(len(self._problems)))
        else:
            if seeded:
                self._cursor = 0
            k = self._cursor % len(self._problems)
            self._cursor = k + 1
        return self._problems[k], k

    # -- gymnasium API ----------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed)
        problem, index = self._choose(seed is not None, options or {})
        self.world, self._encoder = self._world_for(problem, index)
        self.problem, self.problem_index = problem, index
        self.state = self.world.initial_state()
        self._mask = action_mask_flat(self.world, self.state, self.slots)
        info = self._info(self.state, legal=True, path=np.zeros((0, 3), dtype=np.int64), obj=-1, primitive=-1)
        return self._encoder(self.state), info

    def step(self, action: SupportsInt) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        state, world, encoder = self.state, self.world, self._encoder
        if state is None:
            raise RuntimeError("call reset() before step()")
        assert world is not None and encoder is not None, "reset() sets the world and encoder with the state"
        if state.done or self._stuck(state):
            raise EpisodeOver("the episode has ended; call reset()")
        a = int(action)
        if not 0 <= a < self.action_space.n:
            raise ValueError(f"action {action!r} outside Discrete({self.action_space.n})")
        obj, primitive = decode_action(a)
        if obj < world.n:
            result = world.step(state, obj, primitive)
        else:
            result = None  # a padding slot: no such object
        if result is None or not result.legal:
            info = self._info(state, legal=False, path=np.zeros((0, 3), dtype=np.int64), obj=obj, primitive=primitive)
            return encoder(state), 0.0, False, False, info
        self._mask = action_mask_flat(world, state, self.slots)
        terminated = bool(result.success)
        truncated = not terminated and (state.done or self._stuck(state))
        info = self._info(state, legal=True, path=result.path, obj=obj, primitive=primitive)
        return encoder(state), float(result.reward), terminated, truncated, info

    def action_masks(self) -> np.ndarray:
        """Legal actions now, bool ``(5 * slots,)``, object-major (all False once the episode ended)."""
        return self._mask.copy()

    def render(self) -> str | np.ndarray | None:
        if self.render_mode is None:
            gym.logger.warn("render() called without a render_mode; construct the env with render_mode='ansi' "
                            "or 'rgb_array'")
            return None
        if self.render_mode == "rgb_array":
            return self.render_image()
        return self.render_text()

    def render_image(self, scale: int = 8) -> np.ndarray:
        """The layout as an RGB image (see :func:`npmo.policies.layout_image.layout_image`)."""
        from .layout_image import layout_image

        if self.state is None or self.world is None:
            raise RuntimeError("call reset() before render()")
        return layout_image(self.world, self.state, scale=scale, show_targets=self.render_targets)

    def render_text(self) -> str:
        """The grid as text (see :func:`npmo.policies.text_view.grid_text`)."""
        if self.state is None or self.world is None:  # reset() sets both
            raise RuntimeError("call reset() before render()")
        return grid_text(self.world, self.state, show_targets=self.render_targets)

    # -- helpers ----------------------------------------------------------------------------
    def _stuck(self, state: GridState) -> bool:
        return not state.done and not self._mask.any()

    def _info(self, s: GridState, *, legal: bool, path: np.ndarray, obj: int, primitive: int) -> dict[str, Any]:
        return {
            "action_mask": self._mask.copy(),
            "legal": legal,
            "success": bool(s.success),
            "steps": int(s.steps),
            "path": np.array(path, dtype=np.int64, copy=True),
            "reward_total": int(s.total_reward),
            "path_length": int(s.path_length),
            "stuck": self._stuck(s),
            "object": int(obj),
            "primitive": int(primitive),
            "problem_index": int(self.problem_index),
        }


def make_env(problems: ProblemSource, **kwargs) -> RearrangementEnv:
    """A :class:`RearrangementEnv` over ``problems`` (list, single problem or ``rng -> Problem``).

    Keyword arguments are those of :class:`RearrangementEnv` (``slots``, ``sample``, ``grid_size``,
    ``t_max``, ``obs_dtype``, ``channels_last``, ``render_mode``, ``render_targets``). For
    ``gymnasium.make`` see :func:`make_registered`.
    """
    return RearrangementEnv(problems, **kwargs)


ENV_ID = GYM_ENV_ID  # registered when npmo is imported (npmo/__init__.py)
MAX_EPISODE_STEPS = GYM_MAX_EPISODE_STEPS  # step() calls, illegal tries (which change nothing) included


def make_registered(objects: int = 10, obs_dtype=np.uint8, **kwargs) -> RearrangementEnv:
    """The env behind ``gymnasium.make(ENV_ID)``: generated instances of ``objects`` objects, one
    new instance per reset (seeded by ``reset(seed=...)``), the compact uint8 observation."""
    from .generator import generate_problem

    if not isinstance(objects, int) or isinstance(objects, bool) or not 1 <= objects <= MAX_OBJECTS:
        raise ValueError(f"objects must be an integer 1..{MAX_OBJECTS}, got {objects!r}")
    return RearrangementEnv(lambda rng: generate_problem(objects, rng), obs_dtype=obs_dtype, **kwargs)

