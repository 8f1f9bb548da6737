"""Tours on the leg table (`jaxbump.search.legs`): the exact cycle DP over the candidates as the
decoder of a tour, over every tour where there are few, else over a GA's population of tours.

For a fixed tour t, choosing one candidate per task point is a shortest cycle through M layers
of K nodes: the min-plus product of the tour's M leg blocks L[t_i, t_{i+1}] (K x K each), and
the cycle's time is the least diagonal entry (every start tried). That is O(M K^3) a tour, as
dense array work, vmapped over tours. Eq. 6 is symmetric, so a tour and its reverse cost the
same, and tours are taken with task 0 first.

The GA over tours is the paper's tour operators on permutations (tournament selection, Order
Crossover, inversion; `jaxbump.evolution.operators`) with this DP as the fitness: no angle genes,
since the DP chooses them exactly.
"""

from __future__ import annotations

import itertools
import math
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from jaxbump.evolution import operators


class TourSearch(NamedTuple):
    """The GA over tours ([ga] roadmap_tour_*, docs/formats.md)."""

    population: int
    generations: int
    crossover_rate: float  # Order Crossover per child
    mutation_rate: float  # inversion per child
    elite: int  # the best parents that replace the worst children


def blocks(leg_time, tour, k: int) -> jax.Array:
    """(M, K, K) the leg blocks of a tour (M,): from the candidates of tour[i] to tour[i + 1]."""
    lt = leg_time.reshape(leg_time.shape[0] // k, k, leg_time.shape[1] // k, k)
    return lt[tour, :, jnp.roll(tour, -1), :]


def cycle_time(leg_time, tour, k: int) -> jax.Array:
    """() s: the least cycle time of a tour (M >= 2) over every choice of candidates (the cycle
    DP): the min-plus product of the leg blocks, every start at once. Each block is gathered
    inside the scan, where it is used, rather than all M up front, and the last block closes
    the cycle, where only the diagonal of the product counts: min_l acc[i, l] + blk[l, i],
    O(K^2) instead of O(K^3). The two together: 1.6x the tours a second of the product of
    gathered blocks at M = 7, K = 64 (3,788 against 2,365, one vmap over 4,096 tours, 2 cores),
    with the same sums, so the same times bit for bit."""
    lt = leg_time.reshape(leg_time.shape[0] // k, k, leg_time.shape[1] // k, k)
    after = jnp.roll(tour, -1)

    def step(acc, i):
        blk = lt[tour[i], :, after[i], :]
        return jnp.min(acc[:, :, None] + blk[None, :, :], axis=1), None

    first = lt[tour[0], :, after[0], :]
    acc, _ = jax.lax.scan(step, first, jnp.arange(1, tour.shape[0] - 1))
    return jnp.min(acc + lt[tour[-1], :, after[-1], :].T)


# Tours decoded per vmapped batch (lax.map over batches): at M = 7, K = 64 a batch of 16
# keeps its accumulators (16 K x K floats) in cache: 1.25x one vmap over 4,096 tours (4,741
# against 3,788 tours/s, 2 cores; 4 to 32 measured within 10% of each other at K = 64).
DP_BATCH = 16


def cycle_times(leg_time, tours, k: int) -> jax.Array:
    """(P,) cycle_time of each tour (P, M), in lax.map batches of DP_BATCH tours."""
    return jax.lax.map(lambda t: cycle_time(leg_time, t, k), tours, batch_size=DP_BATCH)


def choice(leg_time, tour, k: int) -> tuple[float, np.ndarray]:
    """(time, (M,) the candidate index at each tour position) of a tour's best cycle (NumPy,
    the DP with back-pointers, for the few tours kept)."""
    b = np.asarray(blocks(leg_time, jnp.asarray(tour), k), np.float64)
    m = len(tour)
    best_time, best = np.inf, None
    for start in range(k):
        cost = b[0][start].copy()  # (K,) to each candidate of position 1
        back = []
        for i in range(1, m):
            total = cost[:, None] + b[i]
            back.append(np.argmin(total, axis=0))
            cost = total.min(axis=0)
        if cost[start] < best_time:
            picks = [start]
            for prev in reversed(back):
                picks.append(int(prev[picks[-1]]))
            # picks: start (back at the end), then positions m - 1 ... 1
            best_time, best = float(cost[start]), np.array([start, *reversed(picks[1:])])
    return best_time, best


def enumerated_tours(m: int) -> np.ndarray:
    """(T, M) every tour with task 0 first, one of each reverse pair: (M - 1)!/2 rows."""
    if m <= 2:
        return np.arange(m)[None, :]
    rest = [p for p in itertools.permutations(range(1, m)) if p[0] < p[-1]]
    return np.asarray([(0, *p) for p in rest], np.int32)


def num_tours(m: int) -> int:
    return 1 if m <= 2 else math.factorial(m - 1) // 2


def _canonical(tours):
    """Tours (P, M) rotated so that task 0 is first (the same cycle)."""
    at = jnp.argmax(tours == 0, axis=-1)
    idx = (at[:, None] + jnp.arange(tours.shape[1])) % tours.shape[1]
    return jnp.take_along_axis(tours, idx, axis=1)


def evolve(key, leg_time, k: int, m: int, s: TourSearch):
    """The GA over tours with the cycle DP as fitness. Returns ((P, M) tours, (P,) times) of
    the final population, best first."""
    key_init, key_loop = jax.random.split(key)
    pop = jax.vmap(lambda kk: jax.random.permutation(kk, m))(
        jax.random.split(key_init, s.population)
    )
    pop = _canonical(pop.astype(jnp.int32))
    fit = cycle_times(leg_time, pop, k)

    def generation(carry, key):
        pop, fit = carry
        k_sel, k_cx, k_cut, k_mut, k_inv = jax.random.split(key, 5)
        parents = operators.tournament_selection(k_sel, -fit, 2 * s.population)
        p1, p2 = pop[parents[: s.population]], pop[parents[s.population :]]
        a, b = jax.vmap(lambda kk: operators.cut_points(kk, m))(
            jax.random.split(k_cut, s.population)
        )
        child = jax.vmap(operators.order_crossover)(p1, p2, a, b)
        cross = jax.random.bernoulli(k_cx, s.crossover_rate, (s.population,))
        child = jnp.where(cross[:, None], child, p1)
        ia, ib = jax.vmap(lambda kk: operators.cut_points(kk, m))(
            jax.random.split(k_inv, s.population)
        )
        flipped = jax.vmap(operators.inversion)(child, ia, ib)
        mutate = jax.random.bernoulli(k_mut, s.mutation_rate, (s.population,))
        child = _canonical(jnp.where(mutate[:, None], flipped, child))
        child_fit = cycle_times(leg_time, child, k)
        # elitism: the best `elite` of the parents replace the worst children
        elite = jnp.argsort(fit)[: s.elite]
        worst = jnp.argsort(-child_fit)[: s.elite]
        child = child.at[worst].set(pop[elite])
        child_fit = child_fit.at[worst].set(fit[elite])
        return (child, child_fit), jnp.min(child_fit)

    (pop, fit), best = jax.lax.scan(
        generation, (pop, fit), jax.random.split(key_loop, s.generations)
    )
    order = jnp.argsort(fit)
    return pop[order], fit[order], best
