"""The incremental legality mask (certificates carried along moves) equals a fresh computation."""

import numpy as np
import pytest

from npmo.policies.generator import generate_problem
from npmo.policies.grid_world import Certificates, GridWorld


def _fresh_mask(world, state):
    s = state.copy()
    s.certificates = Certificates(world.n, s.certificates.bits.shape[1])
    s._mask_cache = None
    s._astar_cache = {}
    return world.legal_mask(s)


@pytest.mark.parametrize("n,seed", [(5, 0), (10, 1), (15, 2), (20, 3), (20, 4)])
def test_incremental_mask_equals_fresh_mask_along_random_walks(n, seed):
    rng = np.random.default_rng(seed)
    problem = generate_problem(n, np.random.default_rng([seed, n, 0]))
    world = GridWorld(problem)
    state = world.initial_state()
    for _ in range(40):
        mask = world.legal_mask(state)
        assert np.array_equal(mask, _fresh_mask(world, state))
        legal = np.argwhere(mask)
        if len(legal) == 0 or state.done:
            break
        # Prefer A* moves now and then so objects reach targets and certificates of all kinds occur.
        astar = [tuple(a) for a in legal if a[1] == 4]
        obj, prim = astar[rng.integers(len(astar))] if astar and rng.random() < 0.3 else legal[rng.integers(len(legal))]
        branch = state.copy()  # a sibling keeps its certificates while the state moves on
        world.step(state, int(obj), int(prim))
        assert np.array_equal(world.legal_mask(branch), _fresh_mask(world, branch))


def test_astar_path_exists_exactly_when_mask_says_so():
    problem = generate_problem(12, np.random.default_rng([9, 12, 0]))
    world = GridWorld(problem)
    state = world.initial_state()
    mask = world.legal_mask(state)
    s = state.copy()
    s._mask_cache = None
    s.certificates = Certificates(world.n, s.certificates.bits.shape[1])
    for i in range(world.n):
        assert (len(world.astar_path(s, i)) > 0) == mask[i, 4]
