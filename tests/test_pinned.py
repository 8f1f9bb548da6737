"""The shipped scenes at the suite's small settings: every plan collision-free by shapely and its
tips on the task points, and the best and the median cycle time over seeds 0-2 at most 2% above
those pinned in tests/data/pinned_small.json, all computed here, independently of the solver's
own figures.

These are tolerances, so they hold on any machine and for any release of the dependencies; an
improvement passes, a regression of more than 2% of a scene's best or median fails. The
bit-for-bit comparison of every key, for a change that should change no result, is
benchmarks/pinned.py (by hand):

    python benchmarks/pinned.py --check tests/data/pinned_small.json
"""

import json

import numpy as np
import pytest
from collision_oracle import arm_points, collides
from conftest import ROOT, SMALL, pinned_module

from jaxbump import load_scene, solve

PINNED = ROOT / "tests" / "data" / "pinned_small.json"
WANT = json.loads(PINNED.read_text())
SLACK = 1.02  # the best and median cycle time may be at most this much above the pinned


def test_the_pinned_settings_are_the_suites_small_solve():
    """conftest.SMALL (other tests' small solves, sharing the compiled programs) is what the
    pinned file was made with, and what benchmarks/pinned.py --small writes."""
    assert WANT["settings"] == SMALL == pinned_module().SMALL


def cycle_time(scene, doc) -> float:
    """Eq. 7 from the configurations alone, in NumPy: every move takes its slowest joint's
    time; continuous joints go the shorter way."""
    task = np.asarray(doc["task_configs"], float)
    inter = np.asarray(doc["intermediate_configs"], float).reshape(len(task), -1, task.shape[1])
    seq = np.concatenate([task[:, None], inter], axis=1).reshape(-1, task.shape[1])
    delta = np.roll(seq, -1, axis=0) - seq
    if scene.continuous:
        delta = (delta + np.pi) % (2 * np.pi) - np.pi
    return float(np.sum(np.max(np.abs(delta) / scene.joint_velocity, axis=1)))


@pytest.mark.parametrize("name", ["scene1", "scene2", "scene3"])
def test_shipped_scenes_stay_collision_free_on_target_and_as_fast(name):
    """Every seed's plan is checked on its own; the speed is checked over the seeds. A GA of 16
    for 4 generations is chaotic in the last bits of float32: on another CPU (other vector
    units, the same name) a seed can end in another basin (Scene III seed 1: 6.27 s where it
    was pinned, 6.90 s on a machine of the same name), while the best and the median over the
    three seeds move by under 1%."""
    scene = load_scene(ROOT / "configs" / f"{name}.toml")
    times, want = [], []
    for seed in range(3):
        want.append(WANT["results"][f"{name}/seed{seed}"]["cycle_time"])
        doc = solve(scene, seed=seed, **WANT["settings"]).result.to_dict()
        assert doc["collision_free"] is True, (name, seed)
        assert not collides(scene, doc, max_step=5e-4), (name, seed)  # shapely, not the checker
        tips = arm_points(scene, np.asarray(doc["task_configs"], float))[:, -1]
        targets = scene.tasks[np.asarray(doc["tour"]) - 1]
        assert np.linalg.norm(tips - targets, axis=-1).max() <= 1e-3 * scene.size, (name, seed)
        tc = cycle_time(scene, doc)
        assert tc == pytest.approx(doc["cycle_time"], rel=1e-5)  # the reported figure is eq. 7
        times.append(tc)
    assert min(times) <= SLACK * min(want), (name, times, want)
    assert np.median(times) <= SLACK * np.median(want), (name, times, want)


def test_the_cycle_time_oracle_is_eq_7():
    """On the pinned documents themselves: the NumPy cycle time is the stored one."""
    for key, doc in WANT["results"].items():
        scene = load_scene(ROOT / "configs" / f"{key.split('/')[0]}.toml")
        assert cycle_time(scene, doc) == pytest.approx(doc["cycle_time"], rel=1e-5), key
