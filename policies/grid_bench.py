"""Grid-world speed: legality mask, one slide, one A*, a state copy, on generated instances.

Measured along random legal rollouts (the states search visits, not only initial layouts); the
figures are medians over all objects, primitives and states. The legality mask is timed twice:
cold (nothing known about the state) and after a move (the reachability certificates the move
left valid are reused, as in tree search, where every child is one move from a known parent).
"""

from __future__ import annotations

import os
import time
from typing import Callable

import numpy as np

from .generator import generate_problems
from .grid_world import Certificates, GridState, GridWorld

TARGETS_US = {"legal_mask": 500.0, "legal_mask_after_move": 500.0, "slide": 20.0, "slide_step": 20.0,
              "astar": 1000.0, "copy": 20.0}
TARGET_COPY_BYTES = 20_000


def _fresh(state: GridState) -> GridState:
    """A copy with nothing derived: no cached paths, mask or reachability certificates."""
    s = state.copy()
    s._astar_cache.clear()
    s._mask_cache = None
    s.certificates = Certificates(len(s.poses), s.certificates.bits.shape[1])
    return s


def _inherited(state: GridState) -> GridState:
    """A copy keeping the certificates its parent's moves left valid (what search sees)."""
    s = state.copy()
    s._astar_cache.clear()
    s._mask_cache = None
    return s


def state_bytes(state: GridState) -> int:
    """Bytes a copy owns once it has moved and computed its mask: its arrays, the seen-layout
    set's table (the keys are immutable and shared) and its own certificate arrays."""
    import sys

    return (
        state.grid.nbytes + state.poses.nbytes + state.arrived_before.nbytes + sys.getsizeof(state.seen)
        + state.certificates.kind.nbytes + state.certificates.bits.nbytes
    )


COPIES_PER_STATE = 20  # state copies timed per visited state


def run_grid_bench(objects: int = 20, instances: int = 10, states_per_instance: int = 5, seed: int = 0,
                   progress: Callable[[int], None] | None = None) -> dict:
    times: dict[str, list[float]] = {name: [] for name in TARGETS_US}
    sizes: list[int] = []
    rng = np.random.default_rng(seed)
    problems = generate_problems(objects, instances, seed)
    _warm_up(GridWorld(problems[0]))
    for k, problem in enumerate(problems):
        world = GridWorld(problem)
        state = world.initial_state()
        for _ in range(states_per_instance):
            mask = _time_state(world, state, times, sizes)
            legal = np.argwhere(mask)
            if len(legal) == 0 or state.done:
                break
            obj, prim = legal[rng.integers(len(legal))]  # walk on to a new state
            world.step(state, int(obj), int(prim))
        if progress is not None:
            progress(k)

    def stats(v: list[float]) -> dict:
        a = np.array(v) * 1e6
        return {"median_us": float(np.median(a)), "p95_us": float(np.percentile(a, 95)), "max_us": float(a.max()), "samples": len(a)}

    result: dict = {name: stats(v) for name, v in times.items() if v}
    result["copy_bytes_max"] = int(max(sizes))
    result["objects"] = objects
    result["instances"] = instances
    result["seed"] = seed
    result["load_average"] = list(os.getloadavg())
    result["cpus"] = os.cpu_count()
    return result


def _warm_up(warm: GridWorld) -> None:
    """Compile the kernels outside the timings."""
    ws = warm.initial_state()
    warm.legal_mask(ws)
    warm.astar_path(_fresh(ws), 0)
    warm.step(ws.copy(), 0, int(np.argmax(warm.legal_mask(ws)[0])) if warm.legal_mask(ws)[0].any() else 0)


def _time_state(world: GridWorld, state: GridState, times: dict[str, list[float]], sizes: list[int]) -> np.ndarray:
    """Time every operation on one state of the walk; returns its legality mask."""
    s = _fresh(state)
    t0 = time.perf_counter()
    mask = world.legal_mask(s)
    times["legal_mask"].append(time.perf_counter() - t0)
    if state.steps > 0:  # the state was reached by a move from one whose mask was known
        s = _inherited(state)
        t0 = time.perf_counter()
        world.legal_mask(s)
        times["legal_mask_after_move"].append(time.perf_counter() - t0)
    for i in range(world.n):
        for d in range(4):
            s = _fresh(state)
            t0 = time.perf_counter()
            world.slide_path(s, i, d)
            times["slide"].append(time.perf_counter() - t0)
            if mask[i, d]:
                t0 = time.perf_counter()
                world.step(s, i, d)
                times["slide_step"].append(time.perf_counter() - t0)
        s = _fresh(state)
        t0 = time.perf_counter()
        world.astar_path(s, i)
        times["astar"].append(time.perf_counter() - t0)
    for _ in range(COPIES_PER_STATE):
        t0 = time.perf_counter()
        c = state.copy()
        times["copy"].append(time.perf_counter() - t0)
    sizes.append(state_bytes(c))
    world.legal_mask(state)  # the walk's own state carries its certificates to the next one
    return mask


def format_grid_bench(result: dict) -> str:
    lines = [f"grid world, {result['objects']} objects, {result['instances']} generated instances (seed {result['seed']}),"
             f" load average {result['load_average'][0]:.2f} on {result['cpus']} CPUs",
             f"{'operation':28s}{'median':>12s}{'p95':>12s}{'max':>12s}{'target':>12s}{'samples':>9s}"]
    labels = {"legal_mask": "legality mask, cold", "legal_mask_after_move": "legality mask after a move",
              "slide": "one slide (path)", "slide_step": "one slide (full step)",
              "astar": "one A* (path)", "copy": "copy a state"}
    for key, label in labels.items():
        if key not in result:
            continue
        r = result[key]
        target = TARGETS_US.get(key)
        lines.append(f"{label:28s}{r['median_us']:10.1f}us{r['p95_us']:10.1f}us{r['max_us']:10.0f}us"
                     f"{('<= ' + format(target, 'g') + 'us') if target else '':>12s}{r['samples']:9d}")
    lines.append(f"{'state copy size (max)':28s}{result['copy_bytes_max']:10d} B{'':24s}{'<= 20000 B':>12s}")
    return "\n".join(lines)
