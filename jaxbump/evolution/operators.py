"""Genetic operators (paper section 5.3), each written for one chromosome or one pair; the GA
vmaps them over the population. All are jax.lax / jax.numpy code, O(M) memory per child.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import jax.scipy.special


def roulette_selection(key, fitness, num: int) -> jax.Array:
    """Roulette wheel: `num` indices drawn with probability proportional to fitness (>= 0).

    A wheel with no positive slot (every fitness 0) falls back to uniform draws.
    """
    fitness = jnp.where(jnp.isfinite(fitness) & (fitness > 0), fitness, 0.0)
    total = jnp.sum(fitness)
    wheel = jnp.cumsum(jnp.where(total > 0, fitness, 1.0))
    spins = jax.random.uniform(key, (num,), wheel.dtype) * wheel[-1]
    idx = jnp.searchsorted(wheel, spins, side="right")
    return jnp.minimum(idx, fitness.shape[0] - 1).astype(jnp.int32)


def tournament_selection(key, fitness, num: int, size: int = 2) -> jax.Array:
    """`num` winners of tournaments of `size` uniformly drawn individuals (higher fitness wins)."""
    entrants = jax.random.randint(key, (num, size), 0, fitness.shape[0])
    scores = jnp.where(jnp.isfinite(fitness), fitness, -jnp.inf)[entrants]
    return jnp.take_along_axis(entrants, jnp.argmax(scores, axis=1)[:, None], 1)[:, 0].astype(
        jnp.int32
    )


def cut_points(key, length: int) -> tuple[jax.Array, jax.Array]:
    """Two cut points a <= b, uniform over the segments [a, b] of range(length)."""
    ends = jax.random.randint(key, (2,), 0, length)
    return jnp.min(ends), jnp.max(ends)


def order_crossover(p1, p2, a, b) -> jax.Array:
    """Order Crossover OX1 of two permutations (M,) with the segment [a, b] (inclusive).

    The child keeps p1[a..b] in place; the other positions, starting after b and wrapping,
    are filled with the remaining ids in the order they appear in p2 starting after b.
    O(M) memory: a membership mask by task id and a compaction by cumulative sum.
    """
    m = p1.shape[0]
    pos = jnp.arange(m)
    in_seg = (pos >= a) & (pos <= b)
    taken = jnp.zeros(m, bool).at[p1].set(in_seg)  # taken[id]: id is in p1's segment
    start = b + 1
    donor = jnp.roll(p2, -start)  # p2 read from b + 1, wrapping
    keep = ~taken[donor]
    rank = jnp.cumsum(keep) - 1  # the j-th kept id goes to position b + 1 + j (mod M)
    target = jnp.where(keep, (start + rank) % m, m)  # m: dropped by the scatter
    child = jnp.where(in_seg, p1, 0)
    return child.at[target].set(donor, mode="drop")


def one_point_crossover(x1, x2, cut) -> tuple[jax.Array, jax.Array]:
    """Swap the tails of two gene vectors after position `cut` (0 < cut < len: a real swap)."""
    head = jnp.arange(x1.shape[0]) < cut
    return jnp.where(head, x1, x2), jnp.where(head, x2, x1)


def inversion(tour, a, b) -> jax.Array:
    """Reverse the segment [a, b] (inclusive) of a permutation; the result is a permutation."""
    pos = jnp.arange(tour.shape[0])
    src = jnp.where((pos >= a) & (pos <= b), a + b - pos, pos)
    return tour[src]


def random_reset(key, genes, lo, hi) -> jax.Array:
    """Replace one uniformly chosen gene by a uniform value in its range [lo, hi]."""
    key_gene, key_value = jax.random.split(key)
    i = jax.random.randint(key_gene, (), 0, genes.shape[0])
    value = jax.random.uniform(key_value, (), genes.dtype, lo[i], hi[i])
    return genes.at[i].set(value)


def gaussian_mutation(key, genes, rate, sigma, lo, hi) -> jax.Array:
    """Add N(0, sigma^2) to each gene independently with probability `rate`; clip to [lo, hi].

    One uniform draw per gene decides both: a gene mutates when u < rate, and then u / rate is
    uniform on [0, 1) and independent of that event, so its normal step is sigma * ndtri(u /
    rate) (inverse CDF). Half the random numbers of drawing the event and the step apart, which
    is most of the cost of a generation's variation on the CPU.
    """
    u = jax.random.uniform(key, genes.shape, genes.dtype)
    which = u < rate
    q = jnp.clip(u / jnp.maximum(rate, 1e-30), 1e-7, 1.0 - 1e-7)
    step = sigma * jax.scipy.special.ndtri(q)
    return jnp.clip(jnp.where(which, genes + step, genes), lo, hi)
