"""2-opt local improvement of a chromosome's tour (keyed encoding), for one individual.

A 2-opt move reverses the tour between positions a and b. In the keyed encoding every task
keeps its configuration, so only two legs change: tour[a-1] -> tour[a] and tour[b] -> tour[b+1]
become tour[a-1] -> tour[b] and tour[a] -> tour[b+1]; the legs inside the segment are the same
moves run backwards, and their intermediate offsets are carried along reversed, so they keep
their exact configurations and times. The two new legs start as direct moves (offsets 0).
The change of the cycle time (eq. 7) is therefore known exactly before the move:

    gain = T(a-1 -> a) + T(b -> b+1) - t(tour[a-1], tour[b]) - t(tour[a], tour[b+1]),

with T a current leg's time (its r + 1 sub-moves) and t the direct move time between two task
configurations. `improve` makes the best move while one gains, up to `passes` times. Only the
cycle time is looked at: a new direct leg can cross an obstacle a detour used to avoid, which
the GA's evaluation right after sees (the move is a Lamarckian operator, like the IK repair,
and elitism keeps the best individual whatever it does).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from jaxbump.model import chromosome as chrom_lib
from jaxbump.model import kinematics, objective
from jaxbump.model.chromosome import Chromosome
from jaxbump.world.problem import Problem

# A move must shorten the cycle by more than this share of it (float32 noise is not a gain).
MIN_RELATIVE_GAIN = 1e-6


def leg_times(problem: Problem, chrom: Chromosome) -> jax.Array:
    """(M,) s: the time of the leg leaving each tour position (its r + 1 sub-moves, eq. 6)."""
    plan = chrom_lib.decode(problem, chrom, "keyed")
    delta = objective.move_deltas(objective.configuration_sequence(plan), problem.continuous)
    times = jnp.max(jnp.abs(delta) / problem.joint_velocity, axis=-1)
    return times.reshape(chrom.tour.shape[0], -1).sum(axis=1)


def direct_times(problem: Problem, task: jax.Array) -> jax.Array:
    """(M, M) s: direct move time between the task configurations (keyed, by task id)."""
    d = task[None, :, :] - task[:, None, :]
    wrapped = kinematics.shorter_way(d)
    d = jnp.where(problem.continuous, wrapped, d)
    return jnp.max(jnp.abs(d) / problem.joint_velocity, axis=-1)


def gains(problem: Problem, chrom: Chromosome, legs=None) -> jax.Array:
    """(M, M) s: gain[a, b] of reversing tour positions a..b (a < b; not the whole tour);
    -inf where the move is not one. `legs`: leg_times(problem, chrom) if known."""
    m = chrom.tour.shape[0]
    tour = chrom.tour
    legs = leg_times(problem, chrom) if legs is None else legs
    direct = direct_times(problem, chrom.task)
    pos = jnp.arange(m)
    a, b = pos[:, None], pos[None, :]
    prev, nxt = (a - 1) % m, (b + 1) % m
    new = direct[tour[prev], tour[b]] + direct[tour[a], tour[nxt]]
    gain = legs[prev] + legs[b] - new
    valid = (a < b) & ~((a == 0) & (b == m - 1))
    return jnp.where(valid, gain, -jnp.inf)


def reverse(chrom: Chromosome, a, b) -> Chromosome:
    """The chromosome with tour positions a..b reversed (0 <= a < b < M), legs carried along."""
    m = chrom.tour.shape[0]
    tour = chrom.tour
    pos = jnp.arange(m)
    inside = (pos >= a) & (pos <= b)
    new_tour = tour[jnp.where(inside, a + b - pos, pos)]
    # Offsets by task id: the task at old position p in (a, b] now leaves toward the task that
    # was at p - 1, over the old leg p - 1 -> p backwards; tour[a - 1] and tour[a] get new legs.
    p = jnp.zeros(m, jnp.int32).at[tour].set(pos)  # old position of each task id
    carried = (p > a) & (p <= b)
    fresh = (p == a) | (p == (a - 1) % m)
    source = tour[jnp.maximum(p - 1, 0)]
    moved = jnp.flip(chrom.inter[source], axis=1)  # (M, r, n): the old leg run backwards
    inter = jnp.where(carried[:, None, None], moved, chrom.inter)
    inter = jnp.where(fresh[:, None, None], 0.0, inter)
    return Chromosome(new_tour, chrom.task, inter)


def improve(problem: Problem, chrom: Chromosome, passes: int) -> Chromosome:
    """Up to `passes` best-improvement 2-opt moves (each must gain, see MIN_RELATIVE_GAIN)."""
    m = chrom.tour.shape[0]
    if m < 4 or passes <= 0:
        return chrom  # with three tasks or fewer every tour is the same cycle

    def one(_, c):
        legs = leg_times(problem, c)
        g = gains(problem, c, legs).reshape(-1)
        k = jnp.argmax(g)
        a, b = k // m, k % m
        do = g[k] > MIN_RELATIVE_GAIN * jnp.sum(legs)
        moved = reverse(c, a, b)
        return jax.tree_util.tree_map(lambda x, y: jnp.where(do, x, y), moved, c)

    return jax.lax.fori_loop(0, passes, one, chrom)
