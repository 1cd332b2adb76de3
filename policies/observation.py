"""The network's view of a grid-world state: the paper's M x M x (2N + 1) one-hot masks.

Layout (channel-first by default, ``C = 2 * slots + 1``):

- channel 0: walls (the immovable obstacles),
- channel ``1 + 2 i``: object i's *current* footprint,
- channel ``2 + 2 i``: object i's *target* footprint,
- channels of unused slots (``i >= world.n``) are all zero.

So an observation is an array of shape ``(C, M, M)`` indexed ``obs[c, x, y]`` (x the row, y the
column, as ``grid[x, y]`` in grid-world.md), or ``(M, M, C)`` with ``channels_last=True`` (the
paper's M x M x (2N + 1) order). Values are 0 or 1 in the requested dtype (default float32).

The wall and target channels never change during an episode: :class:`MaskEncoder` builds them
once per world as a template and, per call, copies the template and scatters the current
footprints, read straight from the state's occupancy grid (cell value ``i + 2`` is object i; the
grid is written from the same footprint tables as everything else). :func:`encode_masks` keeps one
encoder per world (weakly keyed, so worlds are not kept alive) for callers that do not hold one.

:func:`action_mask_flat` flattens :meth:`GridWorld.legal_mask` object-major to ``5 * slots`` entries:
action index ``object * 5 + primitive`` (``grid_world.encode_action``); padding slots are False.
"""

from __future__ import annotations

import weakref

import numpy as np
from numba import njit

from .grid_world import NUM_PRIMITIVES, OBJECT_BASE, WALL, GridState, GridWorld
from .problem import ProblemError

MAX_OBJECTS = 25  # the paper's N: object slots of the network input and of the action space


class TooManyObjectsError(ProblemError):
    """A problem has more objects than the observation / action layout (a network's input) has slots:
    a mistake in what the user asked for, so a one-line error like every other problem error."""


def num_channels(slots: int = MAX_OBJECTS) -> int:
    return 2 * slots + 1


def target_channel(obj: int) -> int:
    return 2 + 2 * obj


def _check_slots(world: GridWorld, slots: int) -> None:
    if slots < 1:
        raise ValueError(f"slots must be positive, got {slots}")
    if world.n > slots:
        raise TooManyObjectsError(
            f"the problem has {world.n} objects but the layout has only {slots} slots; "
            f"raise slots (the paper's network uses {MAX_OBJECTS})"
        )


@njit(cache=True)
def _scatter_current(out_flat, grid_flat, stride_c, stride_cell):
    """Set ``out[1 + 2 (v - 2), cell] = 1`` (object v - 2's current channel) for every object cell."""
    for k in range(grid_flat.shape[0]):
        v = grid_flat[k]
        if v >= OBJECT_BASE:
            out_flat[(2 * (v - OBJECT_BASE) + 1) * stride_c + k * stride_cell] = 1


def footprint_flat_indices(world: GridWorld, obj: int, pose) -> np.ndarray:
    """Flat cell indices ``x * M + y`` of object ``obj``'s footprint at ``pose`` (from the tables)."""
    x, y, r = (int(v) for v in pose)
    offs = world.offsets[obj, r, : world.counts[obj, r]]
    return (x + offs[:, 0]) * world.m + (y + offs[:, 1])


class MaskEncoder:
    """Encodes states of one :class:`GridWorld` as mask observations (see the module docstring).

    ``encoder(state)`` returns a fresh array; ``encoder(state, out=buf)`` fills ``buf`` (shape
    :attr:`shape`, dtype :attr:`dtype`) instead and returns it, for callers that batch.
    """

    def __init__(self, world: GridWorld, slots: int = MAX_OBJECTS, dtype=np.float32, channels_last: bool = False):
        _check_slots(world, slots)
        # No reference to the world is kept: encode_masks caches encoders weakly keyed by world.
        self.n = world.n
        self.slots = slots
        self.dtype = np.dtype(dtype)
        self.channels_last = channels_last
        m = world.m
        c = num_channels(slots)
        self.shape = (m, m, c) if channels_last else (c, m, m)
        template = np.zeros((c, m * m), dtype=self.dtype)
        template[0] = (world.wall_grid.ravel() == WALL)
        for i in range(world.n):
            template[target_channel(i), footprint_flat_indices(world, i, world.targets[i])] = 1
        if channels_last:
            template = np.ascontiguousarray(template.T)  # (M*M, C)
        self._template = template
        self._stride_c = 1 if channels_last else m * m  # flat step between channels
        self._stride_cell = c if channels_last else 1  # flat step between cells

    def __call__(self, state: GridState, out: np.ndarray | None = None) -> np.ndarray:
        if out is None:
            flat = self._template.copy()
            result = flat.reshape(self.shape)
        else:
            if out.shape != self.shape or out.dtype != self.dtype or not out.flags.c_contiguous:
                raise ValueError(f"out must be a C-contiguous {self.dtype} array of shape {self.shape}")
            flat = out.reshape(self._template.shape)
            flat[...] = self._template
            result = out
        _scatter_current(flat.reshape(-1), state.grid.reshape(-1), self._stride_c, self._stride_cell)
        return result


_ENCODERS: "weakref.WeakKeyDictionary[GridWorld, dict]" = weakref.WeakKeyDictionary()


def encoder_for(world: GridWorld, slots: int = MAX_OBJECTS, dtype=np.float32, channels_last: bool = False) -> MaskEncoder:
    """The cached :class:`MaskEncoder` of ``world`` for this layout (built on first use)."""
    per_world = _ENCODERS.get(world)
    if per_world is None:
        per_world = _ENCODERS[world] = {}
    key = (slots, dtype, channels_last)
    enc = per_world.get(key)
    if enc is None:
        enc = MaskEncoder(world, slots, dtype, channels_last)
        per_world[key] = per_world[(slots, enc.dtype.str, bool(channels_last))] = enc
    return enc


def encode_masks(
    world: GridWorld, state: GridState, slots: int = MAX_OBJECTS, dtype=np.float32, channels_last: bool = False
) -> np.ndarray:
    """Mask observation of ``state``: ``(2*slots+1, M, M)``, or ``(M, M, 2*slots+1)`` if ``channels_last``.

    Channel 0 walls, ``1 + 2i`` object i's current footprint, ``2 + 2i`` its target footprint,
    unused slots zero. The static channels are cached per world (see :func:`encoder_for`).
    """
    return encoder_for(world, slots, dtype, channels_last)(state)


def action_mask_flat(world: GridWorld, state: GridState, slots: int = MAX_OBJECTS) -> np.ndarray:
    """Bool mask of length ``5 * slots``, object-major (index ``object * 5 + primitive``).

    Entries of real objects are :meth:`GridWorld.legal_mask`; padding slots are False.
    """
    _check_slots(world, slots)
    flat = np.zeros(slots * NUM_PRIMITIVES, dtype=bool)
    flat[: world.n * NUM_PRIMITIVES] = world.legal_mask(state).reshape(-1)
    return flat

