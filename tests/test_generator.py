import numpy as np
import pytest

from npmo.policies.footprint import footprint_cells
from npmo.policies.generator import generate_problem, generate_problems, random_walk_walls, GeneratorConfig
from npmo.policies.instance_stats import summarize


@pytest.mark.parametrize("n", [5, 10, 20])
def test_generated_instances_follow_the_published_rules(n):
    for p in generate_problems(n, 5, seed=11):
        assert p.num_objects == n
        assert all(pose[2] == 0 for pose in p.initial + p.target)
        assert all(a != b for a, b in zip(p.initial, p.target)), "no object starts at its target"
        for poses in (p.initial, p.target):
            cells = [c for i, pose in enumerate(poses) for c in footprint_cells(p.shapes[i], *pose)]
            assert len(cells) == len(set(cells))
            assert not set(cells) & set(p.walls)
        sides = [max(a for a, _ in s) - min(a for a, _ in s) + 1 for s in p.shapes]
        assert max(sides) <= 30


def test_generator_is_seeded():
    a = generate_problems(10, 3, seed=5)
    b = generate_problems(10, 3, seed=5)
    c = generate_problems(10, 3, seed=6)
    assert a == b
    assert a != c


def test_walls_are_one_walk_within_bounds():
    rng = np.random.default_rng(0)
    for _ in range(20):
        cells = random_walk_walls(rng, GeneratorConfig())
        assert 64 <= len(cells) <= 801
        assert all(0 <= x < 64 and 0 <= y < 64 for x, y in cells)


def test_statistics_are_near_the_published_ones():
    problems = generate_problems(5, 15, seed=3) + generate_problems(20, 15, seed=3)
    s = summarize(problems)
    assert 35 <= s[5]["mean_area"] <= 65 and 18 <= s[20]["mean_area"] <= 35
    assert 4.5 <= s[5]["lower_bound"] <= 6.0 and 19.0 <= s[20]["lower_bound"] <= 23.0
