"""The planners' numba kernels compiled before the first decision, so no planner's budget pays for it.

numba compiles a kernel on its first call and caches the machine code on disk (``cache=True``):
the first run on a machine takes half a minute, every later one loads the cache in about a second.
Compiled inside the first decision, that half minute was charged to a 1 s budget without a word.
:func:`compile_kernels` exercises every kernel the planners use, once per process, on a small
fixed instance: planners call it from ``reset`` (silently), the commands first with ``notify``, so
that a slow (first) run says what it is doing, phase by phase, on one line of stderr.
"""

from __future__ import annotations

import sys
import threading
import time
from collections.abc import Callable

import numpy as np

NOTICE_AFTER_S = 2.0  # a cached load takes about a second; past this, compilation is under way: say so
_compiled = False
_under_way = False  # the planners reset here call compile_kernels() again: they must not wait for it
_lock = threading.RLock()


def _grid_world(world) -> None:
    state = world.initial_state()
    mask = world.legal_mask(state)
    world.astar_path(state.copy(), 0)
    legal = np.argwhere(mask)
    if len(legal):
        world.step(state.copy(), int(legal[0][0]), int(legal[0][1]))


def _search(world) -> None:
    from .planners import Budget, make_planner

    for name in ("greedy-k", "mcts-heuristic"):
        planner = make_planner(name, Budget(nodes=64))
        planner.reset(world, seed=0)  # its own compile_kernels() call returns at once: this one is under way
        planner.act(world.initial_state())


def _network_input(world) -> None:
    from .observation import MaskEncoder, action_mask_flat

    state = world.initial_state()
    MaskEncoder(world)(state)
    action_mask_flat(world, state)


PHASES: tuple[tuple[str, Callable], ...] = (("grid world", _grid_world), ("search", _search),
                                            ("network input", _network_input))


def compile_kernels(notify: Callable[[str], None] | None = None) -> float:
    """Compile (or load from numba's cache) every planner kernel, once per process; the seconds it
    took (0 when already done). ``notify`` (e.g. :func:`notify_stderr`) hears what is compiled when
    it takes longer than ``NOTICE_AFTER_S``: a one-line notice, then each phase as it ends."""
    global _compiled, _under_way
    with _lock:
        if _compiled or _under_way:
            return 0.0
        _under_way = True
        from .generator import generate_problem
        from .grid_world import GridWorld

        start = time.perf_counter()
        spoke = threading.Event()

        def announce() -> None:
            if notify is not None:
                spoke.set()
                notify("npmo: compiling the planners' numba kernels (first run here; cached for the next):")

        timer = threading.Timer(NOTICE_AFTER_S, announce)
        timer.daemon = True
        timer.start()
        try:
            world = GridWorld(generate_problem(3, np.random.default_rng(0)))
            for name, phase in PHASES:
                phase(world)
                if spoke.is_set() and notify is not None:
                    notify(f" {name} ({time.perf_counter() - start:.0f} s)")
        finally:
            timer.cancel()
            _under_way = False
        _compiled = True
        elapsed = time.perf_counter() - start
        if spoke.is_set() and notify is not None:
            notify(f" done in {elapsed:.0f} s\n")
        return elapsed


def notify_stderr(text: str) -> None:
    """A notice on stderr as it comes: the phases continue the notice's line, "done" ends it."""
    sys.stderr.write(text)
    sys.stderr.flush()
