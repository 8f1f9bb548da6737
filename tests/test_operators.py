import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from jaxbump.evolution import operators

ox = jax.jit(operators.order_crossover)
inv = jax.jit(operators.inversion)


@st.composite
def parents_and_cuts(draw):
    # a few tour lengths, small and large: each length is one compilation of the operator
    m = draw(st.sampled_from([2, 3, 4, 7, 13, 30]))
    p1 = draw(st.permutations(range(m)))
    p2 = draw(st.permutations(range(m)))
    a = draw(st.integers(0, m - 1))
    b = draw(st.integers(a, m - 1))
    return np.array(p1), np.array(p2), a, b


def reference_ox1(p1, p2, a, b):
    """OX1 written plainly (Michalewicz's description)."""
    m = len(p1)
    child = [None] * m
    child[a : b + 1] = p1[a : b + 1]
    fill = [p2[(b + 1 + k) % m] for k in range(m) if p2[(b + 1 + k) % m] not in p1[a : b + 1]]
    positions = [(b + 1 + k) % m for k in range(m) if child[(b + 1 + k) % m] is None]
    for pos, gene in zip(positions, fill, strict=True):
        child[pos] = gene
    return np.array(child)


@settings(max_examples=150, deadline=None)
@given(parents_and_cuts())
def test_ox1_is_a_valid_permutation_and_matches_reference(case):
    p1, p2, a, b = case
    child = np.asarray(ox(jnp.asarray(p1), jnp.asarray(p2), a, b))
    assert sorted(child.tolist()) == list(range(len(p1)))
    np.testing.assert_array_equal(child[a : b + 1], p1[a : b + 1])
    np.testing.assert_array_equal(child, reference_ox1(p1.tolist(), p2.tolist(), a, b))


@settings(max_examples=150, deadline=None)
@given(parents_and_cuts())
def test_inversion_is_a_valid_permutation(case):
    p1, _, a, b = case
    out = np.asarray(inv(jnp.asarray(p1), a, b))
    assert sorted(out.tolist()) == list(range(len(p1)))
    np.testing.assert_array_equal(out[a : b + 1], p1[a : b + 1][::-1])
    np.testing.assert_array_equal(np.delete(out, range(a, b + 1)), np.delete(p1, range(a, b + 1)))


def test_ox1_memory_is_linear():
    # no M x M intermediate in the compiled program: the largest buffer grows linearly with M
    def biggest(m):
        p = jnp.arange(m, dtype=jnp.int32)
        hlo = jax.jit(operators.order_crossover).lower(p, p, 1, m // 2).as_text()
        return f"{m},{m}" in hlo or f"[{m},{m}]" in hlo

    assert not biggest(97)


def test_roulette_frequencies_proportional_to_fitness():
    fitness = jnp.array([1.0, 2.0, 3.0, 4.0, 0.0])
    n = 200_000
    idx = operators.roulette_selection(jax.random.key(0), fitness, n)
    freq = np.bincount(np.asarray(idx), minlength=5) / n
    expected = np.asarray(fitness / fitness.sum())
    # binomial standard error at n = 2e5 is <= 0.0012; allow 4 sigma
    np.testing.assert_allclose(freq, expected, atol=0.005)
    assert freq[4] == 0.0


def test_roulette_ignores_nan_and_inf():
    fitness = jnp.array([jnp.nan, 1.0, jnp.inf, 1.0])
    idx = np.asarray(operators.roulette_selection(jax.random.key(1), fitness, 10_000))
    assert set(np.unique(idx).tolist()) == {1, 3}


def test_tournament_prefers_fitter():
    fitness = jnp.arange(10.0)
    idx = np.asarray(operators.tournament_selection(jax.random.key(2), fitness, 20_000, 3))
    assert np.mean(idx) > 6.0  # mean of the max of 3 uniform draws on 0..9 is about 6.7


def test_one_point_and_reset_and_gaussian():
    x1, x2 = jnp.zeros(6), jnp.ones(6)
    c1, c2 = operators.one_point_crossover(x1, x2, 2)
    np.testing.assert_array_equal(c1, [0, 0, 1, 1, 1, 1])
    np.testing.assert_array_equal(c2, [1, 1, 0, 0, 0, 0])
    lo, hi = jnp.full(6, 2.0), jnp.full(6, 3.0)
    out = operators.random_reset(jax.random.key(3), x1, lo, hi)
    changed = np.flatnonzero(np.asarray(out) != 0)
    assert len(changed) == 1 and 2.0 <= float(out[changed[0]]) <= 3.0
    g = operators.gaussian_mutation(jax.random.key(4), jnp.full(1000, 2.5), 0.1, 0.2, lo[0], hi[0])
    moved = np.asarray(g) != 2.5
    assert 50 < moved.sum() < 150 and np.all((np.asarray(g) >= 2) & (np.asarray(g) <= 3))


@pytest.mark.parametrize("rate", [0.05, 0.5, 1.0])
def test_gaussian_mutation_steps_are_normal(rate):
    """The one-draw scheme: the share of mutated genes is `rate` and their steps are N(0, sigma)
    (Kolmogorov-Smirnov against scipy's normal)."""
    from scipy import stats

    n, sigma = 200_000, 0.3
    g = np.asarray(operators.gaussian_mutation(jax.random.key(7), jnp.zeros(n), rate, sigma, -9, 9))
    moved = g != 0
    assert abs(moved.mean() - rate) < 4 * np.sqrt(rate * (1 - rate) / n) + 1e-9
    assert stats.kstest(g[moved], "norm", args=(0, sigma)).pvalue > 1e-3
