"""The whole population's search energies and violations as one batch: vmapped over
individuals (chromosome.search_terms), in lax.map batches of EVAL_BATCH, and with
GAConfig.devices > 1 a shard_map, each device evaluating its own shard."""

from __future__ import annotations

from functools import partial

import jax
import jax.numpy as jnp

from jaxbump.evolution.settings import GAConfig
from jaxbump.evolution.sharding import mesh
from jaxbump.model import chromosome as chrom_lib
from jaxbump.model.chromosome import Chromosome
from jaxbump.world.problem import Problem

# Individuals evaluated per batch: the population is evaluated as lax.map over batches of
# this many, each batch vmapped, so the intermediate arrays of one batch stay in cache and
# memory stays bounded for large populations (1.3-1.5x faster than one vmap at P = 10^4).
EVAL_BATCH = 1024


def evaluate_population(problem: Problem, population: Chromosome, config: GAConfig):
    """(P,) search energies of a population (the first half of `evaluate_terms`)."""
    return evaluate_terms(problem, population, config)[0]


def evaluate_terms(problem: Problem, population: Chromosome, config: GAConfig):
    """(P,) search energies and (P,) violations of a population (chromosome.search_terms): a
    lax.map over equal batches of at most EVAL_BATCH individuals, each batch vmapped (the last batch
    padded with copies of the last individual, so the objective is compiled once, not once more
    for a remainder)."""
    size = population.tour.shape[0]
    energy = jax.vmap(partial(chrom_lib.search_terms, problem, config=config))
    if size <= EVAL_BATCH:
        return energy(population)
    num = -(-size // EVAL_BATCH)
    batch = -(-size // num)

    def split(x):
        x = jnp.pad(x, [(0, num * batch - size)] + [(0, 0)] * (x.ndim - 1), mode="edge")
        return x.reshape((num, batch) + x.shape[1:])

    batched = jax.tree_util.tree_map(split, population)
    e, v = jax.lax.map(energy, batched)
    return e.reshape(-1)[:size], v.reshape(-1)[:size]


def population_energy(problem: Problem, population: Chromosome, config: GAConfig):
    """(P,) search energies (the first half of `population_terms`)."""
    return population_terms(problem, population, config)[0]


def population_terms(problem: Problem, population: Chromosome, config: GAConfig):
    """(P,) search energies and violations; with config.devices > 1 a shard_map, each device
    evaluating the individuals of its own shard (`evaluate_terms` on P / devices)."""
    if config.devices > 1:
        P = jax.sharding.PartitionSpec
        return jax.shard_map(
            partial(evaluate_terms, config=config),
            mesh=mesh(config),
            in_specs=(P(), P("pop")),
            out_specs=(P("pop"), P("pop")),
        )(problem, population)
    return evaluate_terms(problem, population, config)
