"""2-opt on keyed chromosomes (evolution/two_opt.py): the predicted gain is the exact change of
the cycle time, the legs inside the segment keep their configurations, improve() ends at a
2-opt local optimum; and the elbow-flip mutation."""

import itertools

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from jaxbump import load_scene
from jaxbump.evolution import two_opt, variation
from jaxbump.model import chromosome as chrom_lib
from jaxbump.model import objective
from jaxbump.tools import generate
from jaxbump.world.problem import make_problem


@pytest.fixture(scope="module")
def cases(configs):
    """(problem, jitted helpers) for a limited-joint scene and a continuous-joint one."""
    out = []
    for scene in (load_scene(configs / "scene2.toml"), generate.free_space(5, 7, continuous=True)):
        problem = make_problem(scene)
        out.append((scene, problem))
    return out


gains = jax.jit(two_opt.gains)
reverse = jax.jit(two_opt.reverse)
decode = jax.jit(chrom_lib.decode, static_argnums=2)
cycle_time = jax.jit(lambda p, c: objective.cycle_time(p, chrom_lib.decode(p, c, "keyed")))


def _random(problem, r, seed):
    return chrom_lib.random_chromosome(jax.random.key(seed), problem, r, "keyed")


def _cycle_time(problem, chrom):
    return float(cycle_time(problem, chrom))


@settings(max_examples=25, deadline=None)
@given(st.integers(0, 2**30), st.integers(0, 1), st.data())
def test_gain_is_the_exact_change_of_the_cycle_time(cases, seed, which, data):
    scene, problem = cases[which]
    chrom = _random(problem, scene.intermediate, seed)
    m = scene.num_tasks
    a = data.draw(st.integers(0, m - 2))
    b = data.draw(st.integers(a + 1, m - 1))
    gain = np.asarray(gains(problem, chrom))
    moved = reverse(chrom, a, b)
    assert sorted(np.asarray(moved.tour).tolist()) == list(range(m))
    np.testing.assert_array_equal(moved.task, chrom.task)
    before, after = _cycle_time(problem, chrom), _cycle_time(problem, moved)
    if a == 0 and b == m - 1:
        assert gain[a, b] == -np.inf
        return
    assert before - after == pytest.approx(float(gain[a, b]), abs=2e-4 * before)
    # the legs inside the segment are the old legs run backwards (same configurations)
    old = np.asarray(decode(problem, chrom, "keyed").intermediate_configs)
    new = np.asarray(decode(problem, moved, "keyed").intermediate_configs)
    for i in range(a, b):
        np.testing.assert_allclose(np.cos(new[i]), np.cos(old[a + b - 1 - i][::-1]), atol=1e-4)
        np.testing.assert_allclose(np.sin(new[i]), np.sin(old[a + b - 1 - i][::-1]), atol=1e-4)


def test_improve_reaches_a_two_opt_local_optimum(cases):
    scene, problem = cases[1]
    chrom = _random(problem, scene.intermediate, 3)
    better = jax.jit(two_opt.improve, static_argnums=2)(problem, chrom, 50)
    g = np.asarray(gains(problem, better))
    total = _cycle_time(problem, better)
    assert np.max(g) <= two_opt.MIN_RELATIVE_GAIN * total + 1e-6
    assert total < _cycle_time(problem, chrom)
    # a 2-opt local optimum by brute force over the reversals as well
    for a, b in itertools.combinations(range(scene.num_tasks), 2):
        if (a, b) != (0, scene.num_tasks - 1):
            assert _cycle_time(problem, reverse(better, a, b)) >= total * (1 - 1e-5)


def test_improve_never_lengthens_and_is_a_vmap(cases):
    scene, problem = cases[0]
    pop = jax.vmap(chrom_lib.random_chromosome, in_axes=(0, None, None, None))(
        jax.random.split(jax.random.key(1), 16), problem, scene.intermediate, "keyed"
    )
    out = jax.jit(jax.vmap(two_opt.improve, in_axes=(None, 0, None)), static_argnums=2)(
        problem, pop, 2
    )
    tc = jax.vmap(lambda c: objective.cycle_time(problem, chrom_lib.decode(problem, c, "keyed")))
    assert np.all(np.asarray(tc(out)) <= np.asarray(tc(pop)) * (1 + 1e-6))


def test_elbow_flip_mirrors_the_last_joint():
    lo = jnp.array([0.0, 0.0])
    hi = jnp.array([2 * np.pi, 2 * np.pi])
    task = jnp.array([[0.3, 1.0], [0.5, 5.0]])
    flipped = variation.flip_elbows(jax.random.key(0), task, 1.0, lo, hi)
    np.testing.assert_allclose(flipped[:, 0], task[:, 0])
    np.testing.assert_allclose(flipped[:, 1], [2 * np.pi - 1.0, 2 * np.pi - 5.0], rtol=1e-6)
    same = variation.flip_elbows(jax.random.key(0), task, 0.0, lo, hi)
    np.testing.assert_array_equal(same, task)
