"""Variation of whole chromosomes (section 5.3), built from the array operators of
operators.py: crossover of a pair (Order Crossover of the tours; one-point or, keyed, per-task
blocks of the angle genes) and mutation of one chromosome (inversion, elbow flip, random reset,
gaussian steps). ga.step vmaps them over the population."""

from __future__ import annotations

import jax
import jax.numpy as jnp

from jaxbump.evolution import operators
from jaxbump.model import chromosome as chrom_lib
from jaxbump.model import kinematics
from jaxbump.model.chromosome import Chromosome


def crossover_pair(key, a: Chromosome, b: Chromosome, rate, blocks: bool):
    key_do, key_cut, key_point = jax.random.split(key, 3)
    m = a.tour.shape[0]
    lo, hi = operators.cut_points(key_cut, m)
    tour1 = operators.order_crossover(a.tour, b.tour, lo, hi)
    tour2 = operators.order_crossover(b.tour, a.tour, lo, hi)
    if blocks:
        # Each task id's block (its configuration and its leg's offsets) from either parent.
        take_a = jax.random.bernoulli(key_point, 0.5, (m,))
        mix = lambda x, y: jnp.where(take_a.reshape((m,) + (1,) * (x.ndim - 1)), x, y)  # noqa
        c1 = Chromosome(tour1, mix(a.task, b.task), mix(a.inter, b.inter))
        c2 = Chromosome(tour2, mix(b.task, a.task), mix(b.inter, a.inter))
    else:
        ga, gb = chrom_lib.flat_angles(a), chrom_lib.flat_angles(b)
        cut = jax.random.randint(key_point, (), 1, max(ga.shape[0], 2))
        g1, g2 = operators.one_point_crossover(ga, gb, cut)
        c1 = chrom_lib.with_flat_angles(a._replace(tour=tour1), g1)
        c2 = chrom_lib.with_flat_angles(b._replace(tour=tour2), g2)
    do = jax.random.uniform(key_do) < rate
    pick = lambda child, parent: jax.tree_util.tree_map(  # noqa: E731
        lambda c, p: jnp.where(do, c, p), child, parent
    )
    return pick(c1, a), pick(c2, b)


def flip_elbows(key, task, rate, lo, hi):
    """Each task configuration's last joint negated (the mirrored elbow) with probability rate,
    kept in the joint's range."""
    flip = jax.random.uniform(key, task.shape[:-1]) < rate
    mirrored = jnp.clip(kinematics.wrap_angle(-task[..., -1], lo[-1]), lo[-1], hi[-1])
    return task.at[..., -1].set(jnp.where(flip, mirrored, task[..., -1]))


def mutate(
    key, c: Chromosome, rate, sigma, gene_lo, gene_hi, limits, gaussian: bool, invert, flip: bool
):
    """`invert`: traced bool, the tour may be inverted."""
    key_inv, key_cut, key_reset, key_gene, key_gauss, key_flip = jax.random.split(key, 6)
    lo, hi = operators.cut_points(key_cut, c.tour.shape[0])
    inverted = invert & (jax.random.uniform(key_inv) < rate)
    tour = jnp.where(inverted, operators.inversion(c.tour, lo, hi), c.tour)
    if flip:
        c = c._replace(task=flip_elbows(key_flip, c.task, rate, *limits))
    genes = chrom_lib.flat_angles(c)
    genes = jnp.where(
        jax.random.uniform(key_reset) < rate,
        operators.random_reset(key_gene, genes, gene_lo, gene_hi),
        genes,
    )
    if gaussian:
        genes = operators.gaussian_mutation(key_gauss, genes, rate, sigma, gene_lo, gene_hi)
    return chrom_lib.with_flat_angles(c._replace(tour=tour), genes)
