"""Quality of 3- and 4-link plans: the default solve, at the suite's small settings, against the
best plan an independent NumPy/SciPy search finds (tests/free_space_oracle.py) on obstacle-free
scenes, where that search is strong: every plan collision-free by shapely and on its points,
and its cycle time within the stated margins of the oracle's.

The scenes have the shipped scenes' static shapes (3 joints and 3 tasks as Scene I, 4 and 4 as
Scene II, their r and link samples), so the solves run the pinned test's compiled programs.
"""

import numpy as np
import pytest
from collision_oracle import arm_points, collides
from conftest import SMALL
from free_space_oracle import best_plan

from jaxbump import parse_scene, solve


def scene_text(name, links, velocity, points, link_samples):
    text = (
        f'name = "{name}"\n[workspace]\norigin = [-10.0, -10.0]\nsize = 20.0\n[robot]\n'
        f"base = [0.0, 0.0]\nlink_lengths = {links}\njoint_velocity = {velocity}\n"
    )
    text += "".join(f"[[task]]\npoint = [{x}, {y}]\n" for x, y in points)
    return text + f"[objective]\nintermediate = 2\nlink_samples = {link_samples}\n"


# name: (links, joint velocities, task points, link samples, oracle sample counts and seeds,
# the margins: every seed's gap at most `worst`, the median's at most `median`)
CASES = {
    "three-links": (
        [2.0, 2.0, 2.0],
        [0.5, 0.8, 1.2],
        [(4.0, 1.0), (-1.5, 3.5), (1.0, -4.5)],
        8,
        (360, [0]),
        dict(median=0.01, worst=0.03),
    ),
    "four-links": (
        [2.0, 1.5, 1.5, 1.0],
        [0.5, 0.7, 1.0, 1.3],
        [(4.0, 1.0), (-1.5, 3.5), (1.0, -4.5), (-3.0, -2.5)],
        16,
        (150, [0, 1, 2, 3]),
        dict(median=0.05, worst=0.12),
    ),
}


@pytest.mark.parametrize("name", list(CASES))
def test_the_default_is_near_the_best_plan_known(name):
    links, velocity, points, samples, (count, seeds), margin = CASES[name]
    best = min(
        best_plan([0.0, 0.0], links, velocity, points, count=count, seed=s)[0] for s in seeds
    )
    scene = parse_scene(scene_text(name, links, velocity, points, samples), name)
    gaps = []
    for seed in range(3):
        doc = solve(scene, seed=seed, **SMALL).result.to_dict()
        assert doc["collision_free"] and not collides(scene, doc, max_step=1e-3), seed
        tips = arm_points(scene, np.asarray(doc["task_configs"], float))[:, -1]
        miss = np.linalg.norm(tips - scene.tasks[np.asarray(doc["tour"]) - 1], axis=-1)
        assert miss.max() <= 1e-3 * scene.size, seed
        gaps.append(doc["cycle_time"] / best - 1.0)
    assert max(gaps) <= margin["worst"], (best, gaps)
    assert float(np.median(gaps)) <= margin["median"], (best, gaps)


def test_the_oracle_finds_the_best_plan_of_a_case_solved_by_hand():
    """A two-task scene whose optimum is known: both points at the arm's full reach, so each has
    one configuration (the arm straight, pointing at it), and the cycle is the base joint's swing
    there and back: 2 |a1 - a0| / v0."""
    a0, a1 = 0.4, 2.1
    points = [(6.0 * np.cos(a), 6.0 * np.sin(a)) for a in (a0, a1)]
    value, tour, configs = best_plan([0.0, 0.0], [2.0, 2.0, 2.0], [0.5, 0.8, 1.2], points)
    assert value == pytest.approx(2 * (a1 - a0) / 0.5, rel=1e-6)
    assert np.allclose(np.mod(configs[:, 1:] + 1e-6, 2 * np.pi), 1e-6, atol=1e-4)
