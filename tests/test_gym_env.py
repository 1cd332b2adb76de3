"""The mask observations and the gymnasium environment over the grid world."""

from __future__ import annotations

import pickle
import warnings
from pathlib import Path

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from npmo.policies.footprint import footprint_cells
from npmo.policies.grid_world import EpisodeOver, GridWorld
from npmo.policies.gym_env import RearrangementEnv, make_env
from npmo.policies.observation import (
    MAX_OBJECTS,
    MaskEncoder,
    TooManyObjectsError,
    action_mask_flat,
    encode_masks,
)
from npmo.policies.problem import Problem

FIXTURE = Path(__file__).parent / "fixtures" / "scenemover_format_sample.pkl"


def load_scenemover(path) -> list[Problem]:
    """A tiny local reader of the SceneMover pickle format (grid-world.md)."""
    with open(path, "rb") as f:
        instances = pickle.load(f)
    problems = []
    for d in instances:
        idx = [i for i, s in enumerate(d["shape"]) if len(s) > 0]
        problems.append(Problem(
            shapes=[[(int(a), int(b)) for a, b in d["shape"][i]] for i in idx],
            initial=[(int(d["pos"][i][0]), int(d["pos"][i][1]), int(d["cstate"][i])) for i in idx],
            target=[(int(d["target"][i][0]), int(d["target"][i][1]), int(d["tstate"][i])) for i in idx],
            walls=[(int(x), int(y)) for x, y in d["wall"]],
            slots=idx,
        ))
    return problems


@pytest.fixture(scope="module")
def problems() -> list[Problem]:
    return load_scenemover(FIXTURE)


def small_problem() -> Problem:
    """10 x 10, two objects (one notched and rotated), a few walls; each object's A* goes home."""
    return Problem(
        shapes=[[(0, 0), (0, 1), (1, 0)], [(0, 0), (0, 1), (0, 2), (1, 0), (1, 1), (1, 2)]],
        initial=[(1, 1, 0), (7, 7, 0)],
        target=[(5, 2, 6), (2, 7, 3)],
        walls=[(9, 0), (9, 1), (0, 9)],
        grid_size=10,
    )


def expected_masks(problem: Problem, poses, slots: int) -> np.ndarray:
    m = problem.grid_size
    obs = np.zeros((2 * slots + 1, m, m), dtype=np.float32)
    for x, y in problem.walls:
        obs[0, x, y] = 1
    for i, shape in enumerate(problem.shapes):
        for x, y in footprint_cells(shape, *(int(v) for v in poses[i])):
            obs[1 + 2 * i, x, y] = 1
        for x, y in footprint_cells(shape, *problem.target[i]):
            obs[2 + 2 * i, x, y] = 1
    return obs


def masked_random_steps(env: RearrangementEnv, rng: np.random.Generator, count: int):
    for _ in range(count):
        legal = np.flatnonzero(env.action_masks())
        if len(legal) == 0 or env.state.done:
            return
        _, _, terminated, truncated, _ = env.step(int(rng.choice(legal)))
        if terminated or truncated:
            return


# -- observation ------------------------------------------------------------------------------
def test_channels_match_footprints(problems):
    rng = np.random.default_rng(0)
    for problem in [*problems, small_problem()]:
        env = RearrangementEnv([problem], slots=MAX_OBJECTS)
        obs, _ = env.reset(seed=1)
        assert obs.shape == (2 * MAX_OBJECTS + 1, problem.grid_size, problem.grid_size)
        assert obs.dtype == np.float32
        np.testing.assert_array_equal(obs, expected_masks(problem, env.state.poses, MAX_OBJECTS))
        masked_random_steps(env, rng, 6)
        obs = env._encoder(env.state)
        np.testing.assert_array_equal(obs, expected_masks(problem, env.state.poses, MAX_OBJECTS))
        assert not obs[2 * problem.num_objects + 1:].any()  # unused slots are zero


def test_encoder_layouts_agree(problems):
    world = GridWorld(problems[2])
    state = world.initial_state()
    base = encode_masks(world, state)
    assert base.shape == (51, 64, 64)
    last = encode_masks(world, state, channels_last=True)
    np.testing.assert_array_equal(last, np.moveaxis(base, 0, -1))
    np.testing.assert_array_equal(encode_masks(world, state, dtype=np.uint8), base.astype(np.uint8))
    np.testing.assert_array_equal(encode_masks(world, state, slots=12)[:25], base[:25])
    enc = MaskEncoder(world, channels_last=True, dtype=np.uint8)
    buf = np.full(enc.shape, 7, dtype=np.uint8)
    assert enc(state, out=buf) is buf
    np.testing.assert_array_equal(buf, last.astype(np.uint8))
    with pytest.raises(TooManyObjectsError):
        encode_masks(world, state, slots=5)


def test_action_mask_flat_matches_legal_mask(problems):
    for problem in problems:
        world = GridWorld(problem)
        state = world.initial_state()
        flat = action_mask_flat(world, state)
        assert flat.shape == (5 * MAX_OBJECTS,) and flat.dtype == bool
        np.testing.assert_array_equal(flat[: 5 * world.n].reshape(world.n, 5), world.legal_mask(state))
        assert not flat[5 * world.n:].any()


# -- environment ------------------------------------------------------------------------------
def test_check_env_passes(problems):
    for env in (
        RearrangementEnv(problems, render_mode="ansi"),
        RearrangementEnv(problems, sample="random", obs_dtype=np.uint8, channels_last=True),
        RearrangementEnv(lambda rng: problems[int(rng.integers(len(problems)))]),
    ):
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            check_env(env)
        relevant = [w for w in caught if "not having a spec" not in str(w.message)]
        assert not relevant, [str(w.message) for w in relevant]


def test_spaces_and_one_registration(problems):
    import npmo  # noqa: F401 (registers the env)

    env = make_env(problems, slots=10)
    assert env.observation_space.shape == (21, 64, 64)
    assert env.action_space.n == 50
    assert [k for k in gymnasium.registry if "npmo" in k.lower() or "rearrangement" in k.lower()] == [
        "npmo/Rearrangement-v0"]


def test_masks_follow_legal_mask(problems):
    rng = np.random.default_rng(3)
    env = RearrangementEnv(problems)
    for k in range(len(problems)):
        _, info = env.reset(options={"index": k})
        for _ in range(8):
            legal = env.world.legal_mask(env.state)
            np.testing.assert_array_equal(info["action_mask"][: 5 * env.world.n].reshape(-1, 5), legal)
            np.testing.assert_array_equal(env.action_masks(), info["action_mask"])
            assert not info["action_mask"][5 * env.world.n:].any()
            choices = np.flatnonzero(info["action_mask"])
            _, _, terminated, truncated, info = env.step(int(rng.choice(choices)))
            assert info["legal"]
            if terminated or truncated:
                break


def test_illegal_action_changes_nothing(problems):
    env = RearrangementEnv(problems)
    obs, info = env.reset(options={"index": 1})
    n = env.world.n
    illegal = [a for a in np.flatnonzero(~info["action_mask"]) if a < 5 * n]
    assert illegal, "expected some illegal action of a real object"
    for a in (illegal[0], 5 * n + 2, 5 * MAX_OBJECTS - 1):  # a blocked move, padding slots
        poses, grid = env.state.poses.copy(), env.state.grid.copy()
        obs2, reward, terminated, truncated, info2 = env.step(int(a))
        assert info2["legal"] is False and reward == 0.0 and not terminated and not truncated
        assert info2["steps"] == 0 and len(info2["path"]) == 0
        np.testing.assert_array_equal(obs2, obs)
        np.testing.assert_array_equal(env.state.poses, poses)
        np.testing.assert_array_equal(env.state.grid, grid)
        np.testing.assert_array_equal(info2["action_mask"], info["action_mask"])
    with pytest.raises(ValueError):
        env.step(5 * MAX_OBJECTS)


def test_random_masked_rollout_ends_within_cap(problems):
    env = RearrangementEnv(problems, sample="random")
    env.reset(seed=11)
    rng = np.random.default_rng(5)
    for _ in range(2):
        _, info = env.reset()
        legal_moves = 0
        while True:
            a = int(rng.choice(np.flatnonzero(info["action_mask"])))
            _, reward, terminated, truncated, info = env.step(a)
            assert info["legal"]
            legal_moves += 1
            assert info["steps"] == legal_moves <= env.world.t_max
            assert len(info["path"]) >= 2 and np.array_equal(info["path"][-1], env.state.poses[info["object"]])
            if terminated or truncated:
                break
        assert terminated == info["success"]
        if truncated and not info["stuck"]:
            assert legal_moves == env.world.t_max
        assert not env.action_masks().any()
        with pytest.raises(EpisodeOver):
            env.step(a)


def test_success_terminates():
    env = RearrangementEnv(small_problem(), slots=4, render_mode="ansi")
    _, info = env.reset(seed=0)
    _, r0, terminated, truncated, info = env.step(0 * 5 + 4)  # object 0: A* home
    assert info["legal"] and not terminated and not truncated and r0 == -1 + 4
    _, r1, terminated, truncated, info = env.step(1 * 5 + 4)  # object 1: A* home, layout done
    assert info["legal"] and terminated and not truncated and info["success"]
    assert r1 == -1 + 50 and info["reward_total"] == 52 and info["steps"] == 2
    np.testing.assert_array_equal(info["path"][-1], small_problem().target[1])


def test_reset_sampling_and_seeding(problems):
    env = RearrangementEnv(problems)
    order = [env.reset()[1]["problem_index"] for _ in range(4)]
    assert order == [0, 1, 2, 0]
    assert env.reset(seed=3)[1]["problem_index"] == 0
    rnd = RearrangementEnv(problems, sample="random")
    a = [rnd.reset(seed=9)[1]["problem_index"]] + [rnd.reset()[1]["problem_index"] for _ in range(5)]
    b = [rnd.reset(seed=9)[1]["problem_index"]] + [rnd.reset()[1]["problem_index"] for _ in range(5)]
    assert a == b
    gen = RearrangementEnv(lambda rng: problems[int(rng.integers(3))])
    o1, _ = gen.reset(seed=4)
    o2, _ = gen.reset(seed=4)
    np.testing.assert_array_equal(o1, o2)
    with pytest.raises(ValueError):
        RearrangementEnv(problems, sample="shuffle")


def test_too_many_objects_raise(problems):
    with pytest.raises(TooManyObjectsError, match="slots"):
        RearrangementEnv(problems, slots=5)
    gen = RearrangementEnv(lambda rng: problems[2], slots=5)
    with pytest.raises(TooManyObjectsError):
        gen.reset(seed=0)


def test_render_ansi():
    env = RearrangementEnv(small_problem(), slots=2, render_mode="ansi")
    env.reset(seed=0)
    text = env.render()
    rows = text.splitlines()
    assert len(rows) == 10 and all(len(r) == 10 for r in rows)
    problem = small_problem()
    for i, symbol in enumerate("AB"):
        assert all(rows[x][y] == symbol for x, y in footprint_cells(problem.shapes[i], *problem.initial[i]))
    assert all(rows[x][y] == "#" for x, y in problem.walls)
    assert text.count("A") == 3 and text.count("B") == 6 and text.count("#") == 3
    assert set(text) <= set("#.ABab\n")
    plain = RearrangementEnv(small_problem(), slots=2, render_mode="ansi", render_targets=False)
    plain.reset()
    assert set(plain.render()) == set("#.AB\n")


def test_gymnasium_make_gives_the_registered_env_with_the_compact_observation():
    import npmo  # noqa: F401 (registers the env)

    env = gymnasium.make("npmo/Rearrangement-v0", objects=5, render_mode="rgb_array")
    assert env.spec is not None and env.spec.max_episode_steps == 200
    obs, info = env.reset(seed=3)
    assert obs.dtype == np.uint8 and obs.shape == (51, 64, 64) and obs.nbytes == 51 * 64 * 64
    image = env.render()
    assert image.shape == (512, 512, 3) and image.dtype == np.uint8 and len(np.unique(image.reshape(-1, 3), axis=0)) > 5
    again, _ = env.reset(seed=3)
    assert np.array_equal(obs, again)  # a seeded reset draws the same instance
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no warning either
        check_env(env.unwrapped, skip_render_check=False)
    env.close()
    with pytest.raises(ValueError, match="objects must be"):
        gymnasium.make("npmo/Rearrangement-v0", objects=40)
