"""The genetic algorithm (paper section 5) as one compiled generation over a pytree state.

`step(state, problem, params, config)` is one generation in four parts: vary (selection,
islands.py; crossover and mutation of chromosomes, variation.py), improve (IK repair, 2-opt),
evaluate (evaluation.py, the whole population as one vmapped batch), replace (elitism, the
memetic refinement of memetic.py, migration) and record (the best so far and the Metrics).
Individuals are ordered by constraint.py (E, or Deb's constraint domination). `config` (a
`GAConfig`, settings.py) holds what fixes shapes or code paths and is static; `params` (a
`GAParams`) holds the rates, traced, so a sweep over rates is a vmap. `run` scans generations
in compiled chunks and returns to the host between chunks only to show progress and test
termination; memory.py checks first that a chunk fits, sharding.py spreads the population
over devices.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from jaxbump.evolution import islands, two_opt, variation
from jaxbump.evolution.constraint import better, fitness_of, order_key
from jaxbump.evolution.evaluation import population_terms
from jaxbump.evolution.memetic import memetic

# The configuration types, re-exported: `ga.GAConfig` and `ga.make_params` serve as well as
# their home module's.
from jaxbump.evolution.settings import ConfigError as ConfigError
from jaxbump.evolution.settings import GAConfig as GAConfig
from jaxbump.evolution.settings import GAParams as GAParams
from jaxbump.evolution.settings import check_config as check_config
from jaxbump.evolution.settings import make_params as make_params
from jaxbump.evolution.sharding import shard
from jaxbump.model import chromosome as chrom_lib
from jaxbump.model import objective
from jaxbump.model.chromosome import Chromosome, take
from jaxbump.world import programs
from jaxbump.world.problem import Problem


class GAState(NamedTuple):
    """The GA between generations.

    population:  Chromosome with a leading (P,) axis.
    fitness:     (P,) float32, what selection maximizes: 1 / E (0 where E is not finite) with
                 constraint "penalty"; P - rank under constraint domination with "deb".
    energy:      (P,) float32, the search energy E of each individual.
    violation:   (P,) float32, its collision violation: Flat summed over the configurations and
                 motion samples the search looks at (unit heights; 0 in free space).
    best:        Chromosome, the best individual seen so far.
    best_energy: () float32, its E.
    best_violation: () float32, its violation.
    generation:  () int32, generations done in this run.
    stall:       () int32, generations since `best` last changed.
    key:         typed PRNG key.
    """

    population: Chromosome
    fitness: jax.Array
    energy: jax.Array
    violation: jax.Array
    best: Chromosome
    best_energy: jax.Array
    best_violation: jax.Array
    generation: jax.Array
    stall: jax.Array
    key: jax.Array


class Metrics(NamedTuple):
    """Per-generation figures (scalars; stacked along generations by `run`)."""

    best_energy: jax.Array
    mean_energy: jax.Array
    cycle_time: jax.Array
    flatness: jax.Array
    position_error: jax.Array
    active: jax.Array  # False for the no-op steps after termination inside a chunk


def init(
    key,
    problem: Problem,
    config: GAConfig,
    seeds: Chromosome | None = None,
    start_tour=None,
    num_seeds=None,
) -> GAState:
    """A random initial population; `seeds` (leading axis k <= P) replace the first k (the
    first `num_seeds` only, when given: a traced count, so that seeds padded to P rows serve
    every k with one compiled program, see `init_jit`).

    With config.repair the task configurations are solved analytically from random proximal
    joints, so D starts near 0 (the analytic-IK initialization). `start_tour` (M,) int32,
    0-based: every individual starts on that tour (whether it stays is params.free_tour), unless
    its first entry is negative (then the tours are random: one compiled init serves both).
    """
    check_config(config)
    key, key_pop = jax.random.split(key)
    keys = jax.random.split(key_pop, config.population)
    population = jax.vmap(chrom_lib.random_chromosome, in_axes=(0, None, None, None))(
        keys, problem, config.num_intermediate, config.encoding
    )
    if start_tour is not None:
        start = jnp.broadcast_to(jnp.asarray(start_tour, jnp.int32), population.tour.shape)
        use = jnp.asarray(start_tour)[0] >= 0
        population = population._replace(tour=jnp.where(use, start, population.tour))
    if config.repair:
        population = chrom_lib.repair_population(problem, population, config.encoding)
    if seeds is not None:
        seeded = jnp.arange(config.population) < (
            seeds.tour.shape[0] if num_seeds is None else num_seeds
        )
        population = jax.tree_util.tree_map(
            lambda p, s: jnp.where(seeded.reshape((-1,) + (1,) * (p.ndim - 1)), s, p),
            population,
            _pad_rows(seeds, config.population),
        )
    population = shard(population, config)
    energy, violation = population_terms(problem, population, config)
    i = jnp.argmin(order_key(energy, violation, config))
    return GAState(
        population=population,
        fitness=fitness_of(energy, violation, config),
        energy=energy,
        violation=violation,
        best=take(population, i),
        best_energy=energy[i],
        best_violation=violation[i],
        generation=jnp.int32(0),
        stall=jnp.int32(0),
        key=key,
    )


def step(state: GAState, problem: Problem, params: GAParams, config: GAConfig):
    """One generation: vary (selection, crossover, mutation), improve (IK repair, 2-opt),
    evaluate, replace (elitism, memetic refinement, migration), record (the best so far and
    the Metrics). Returns (state, Metrics)."""
    key, key_select, key_cross, key_mutate = jax.random.split(state.key, 4)
    children = _vary((key_select, key_cross, key_mutate), state, problem, params, config)
    children = _improve(children, problem, params, config)
    energy, violation = population_terms(problem, children, config)
    children, energy, violation = _replace(children, energy, violation, state, problem, config)
    return _record(key, children, energy, violation, state, problem, config)


def _vary(keys, state: GAState, problem: Problem, params: GAParams, config: GAConfig):
    """Children: parents drawn by selection (within islands), crossed in pairs and mutated."""
    key_select, key_cross, key_mutate = keys
    size, num_islands = config.population, config.islands
    island = size // num_islands
    pairs = (island + 1) // 2
    parents = islands.select(key_select, state.fitness, 2 * pairs, config)  # (islands, 2 pairs)
    mothers = take(state.population, parents[:, 0::2].reshape(-1))
    fathers = take(state.population, parents[:, 1::2].reshape(-1))
    kids1, kids2 = jax.vmap(variation.crossover_pair, in_axes=(0, 0, 0, None, None))(
        jax.random.split(key_cross, num_islands * pairs),
        mothers,
        fathers,
        params.crossover_rate,
        config.crossover == "blocks",
    )

    def pair_up(x, y):  # each island's first children, then its second ones, island by island
        x = x.reshape((num_islands, pairs) + x.shape[1:])
        y = y.reshape((num_islands, pairs) + y.shape[1:])
        return jnp.concatenate([x, y], axis=1)[:, :island].reshape((size,) + x.shape[2:])

    children = shard(jax.tree_util.tree_map(pair_up, kids1, kids2), config)
    gene_lo, gene_hi = chrom_lib.gene_bounds(problem, config.num_intermediate, config.encoding)
    progress = jnp.minimum(state.generation / jnp.maximum(params.horizon, 1.0), 1.0)
    sigma = params.mutation_sigma * (1.0 - 0.9 * progress)
    return jax.vmap(variation.mutate, in_axes=(0, 0) + (None,) * 8)(
        jax.random.split(key_mutate, size),
        children,
        params.mutation_rate,
        sigma,
        gene_lo,
        gene_hi,
        (problem.joint_lo, problem.joint_hi),
        config.mutation == "gaussian",
        params.free_tour > 0,
        config.elbow_flip,
    )


def _improve(children: Chromosome, problem: Problem, params: GAParams, config: GAConfig):
    """Every child's task configurations put on their task points (config.repair) and its
    tour shortened by 2-opt moves (config.two_opt, free tours only)."""
    if config.repair:
        children = chrom_lib.repair_population(problem, children, config.encoding)
    if config.two_opt:
        if config.encoding != "keyed":
            raise ValueError("two_opt needs the keyed encoding")
        improved = jax.vmap(two_opt.improve, in_axes=(None, 0, None))(
            problem, children, config.two_opt
        )
        children = jax.tree_util.tree_map(
            lambda a, b: jnp.where(params.free_tour > 0, a, b), improved, children
        )
    return children


def _replace(children, energy, violation, state: GAState, problem: Problem, config: GAConfig):
    """The next population: elitism (each island's best k parents replace its worst k
    children), the memetic refinement, migration between islands."""
    if config.elitism:
        k = config.elitism
        parents_key = order_key(state.energy, state.violation, config)
        elite = islands.per_island(jnp.argsort, parents_key, k, config)
        worst = islands.per_island(jnp.argsort, -order_key(energy, violation, config), k, config)
        children = jax.tree_util.tree_map(
            lambda c, p: c.at[worst].set(p[elite]), children, state.population
        )
        energy = energy.at[worst].set(state.energy[elite])
        violation = violation.at[worst].set(state.violation[elite])
    if config.refine_every:
        children, energy, violation = memetic(problem, children, energy, violation, state, config)

    if config.islands > 1:
        children, energy, violation = islands.migrate(children, energy, violation, state, config)
    return shard((children, energy, violation), config)


def _record(key, children, energy, violation, state: GAState, problem: Problem, config):
    """The new GAState (the best so far kept by `better`) and this generation's Metrics."""
    i = jnp.argmin(order_key(energy, violation, config))
    improved = better(energy[i], violation[i], state.best_energy, state.best_violation, config)
    best = jax.tree_util.tree_map(
        lambda new, old: jnp.where(improved, new, old), take(children, i), state.best
    )
    best_energy = jnp.where(improved, energy[i], state.best_energy)
    best_violation = jnp.where(improved, violation[i], state.best_violation)
    new_state = GAState(
        population=children,
        fitness=fitness_of(energy, violation, config),
        energy=energy,
        violation=violation,
        best=best,
        best_energy=best_energy,
        best_violation=best_violation,
        generation=state.generation + 1,
        stall=jnp.where(improved, 0, state.stall + 1).astype(jnp.int32),
        key=key,
    )
    terms = objective.terms(problem, chrom_lib.decode(problem, best, config.encoding))
    finite = jnp.isfinite(energy)
    mean = jnp.sum(jnp.where(finite, energy, 0.0)) / jnp.maximum(jnp.sum(finite), 1)
    metrics = Metrics(
        best_energy=best_energy,
        mean_energy=mean,
        cycle_time=terms.cycle_time,
        flatness=terms.flatness,
        position_error=terms.position_error,
        active=jnp.bool_(True),
    )
    return new_state, metrics


def finished(state: GAState, max_generations, max_stall):
    """Termination (section 5.4): the generation limit, or the best unchanged for max_stall
    generations. Traced inside a chunk, and evaluated on the host between chunks."""
    return (state.generation >= max_generations) | (state.stall >= max_stall)


def chunk_generations(state, problem, params, max_generations, max_stall, *, config, length):
    """`length` generations as one lax.scan (unjitted: `run_chunk` is its jit; sweep.py vmaps it
    over runs). Returns (state, Metrics stacked over the chunk)."""

    def body(state, _):
        done = finished(state, max_generations, max_stall)
        new, metrics = step(state, problem, params, config)
        state = jax.tree_util.tree_map(lambda n, o: jnp.where(done, o, n), new, state)
        return state, metrics._replace(active=~done)

    return jax.lax.scan(body, state, None, length=length)


run_chunk = programs.jit(chunk_generations, static_argnames=("config", "length"))
run_chunk.__doc__ = """`length` generations as one lax.scan; steps after termination are no-ops.

Returns (state, Metrics stacked over the chunk). Compiled once per (config, length, shapes)."""


init_program = programs.jit(init, static_argnames=("config",), once=True)


def _pad_rows(tree, rows: int):
    """Every leaf's leading axis filled up to `rows` with zeros."""
    return jax.tree_util.tree_map(
        lambda x: jnp.concatenate([x, jnp.zeros((rows - x.shape[0], *x.shape[1:]), x.dtype)]),
        tree,
    )


def init_inputs(problem: Problem, config: GAConfig, seeds=None, start_tour=None):
    """The traced inputs after (key, problem) of the compiled init: (seeds padded to P rows,
    start tour, number of seeds). The same shapes with or without seeds (any k of them) and a
    start tour (-1s when none), so one compiled init serves every run of a solve."""
    p = config.population
    if seeds is None:
        shapes = jax.eval_shape(
            lambda k: chrom_lib.random_chromosome(
                k, problem, config.num_intermediate, config.encoding
            ),
            jax.random.key(0),
        )
        seeds, k = jax.tree_util.tree_map(lambda x: jnp.zeros((p, *x.shape), x.dtype), shapes), 0
    else:
        k = seeds.tour.shape[0]
        if k > p:
            raise ValueError(f"{k} seeds for a population of {p}")
        seeds = _pad_rows(seeds, p)
    if start_tour is None:
        start_tour = jnp.full((problem.num_tasks,), -1, jnp.int32)
    return seeds, jnp.asarray(start_tour, jnp.int32), jnp.int32(k)


def init_jit(key, problem: Problem, config: GAConfig, seeds=None, start_tour=None) -> GAState:
    """`init`, compiled once per config and problem shape (seeds and start tour are traced)."""
    seeds, start_tour, k = init_inputs(problem, config, seeds, start_tour)
    return init_program(key, problem, config, seeds, start_tour, k)


def init_shapes(problem: Problem, config: GAConfig, start_tour=None) -> GAState:
    """The GAState `init_jit` returns, as ShapeDtypeStructs: traced once per config and
    problem shape (the trace the compiled init then reuses), nothing computed."""
    inputs = init_inputs(problem, config, None, start_tour)
    return init_program.eval_shape(jax.random.key(0), problem, config, *inputs)


def run(
    key,
    problem: Problem,
    params: GAParams,
    config: GAConfig,
    *,
    generations: int,
    stall_generations: int,
    chunk: int = 25,
    seeds: Chromosome | None = None,
    on_chunk: Callable[[GAState, Metrics], None] | None = None,
    state: GAState | None = None,
    start_tour=None,
):
    """One GA run to termination: `generations` generations, or `stall_generations` without a
    change of the best chromosome, whichever comes first.

    The result does not depend on `chunk` (the host only looks in between). `on_chunk(state,
    metrics)` is called after every chunk (for a progress bar, or a checkpoint). `state`
    continues a run from a saved state instead of a new population (`key` is then unused).
    Returns (final GAState, Metrics as NumPy arrays over the generations actually run).
    """
    if state is None:
        state = init_jit(key, problem, config, seeds, start_tour)
    max_gen, max_stall = jnp.int32(generations), jnp.int32(stall_generations)

    def advance(state):
        state, metrics = run_chunk(
            state, problem, params, max_gen, max_stall, config=config, length=chunk
        )
        return state, jax.tree_util.tree_map(np.asarray, metrics)

    state, history = drive(
        state, advance, lambda s: bool(finished(s, max_gen, max_stall)), on_chunk
    )
    if history:
        stacked = Metrics(*(np.concatenate(f) for f in zip(*history, strict=True)))
        active = stacked.active
        stacked = Metrics(*(f[active] for f in stacked))
    else:
        stacked = Metrics(*(np.zeros(0) for _ in Metrics._fields))
    return state, stacked


def drive(state, advance, done, on_chunk=None):
    """The host loop of a run, or of a batch of runs (sweep.py): `advance(state) -> (state,
    metrics)`, one compiled chunk at a time, until `done(state)`; `on_chunk(state, metrics)`
    after every chunk. Returns (state, the chunks' metrics in order)."""
    chunks = []
    while not done(state):
        state, metrics = advance(state)
        chunks.append(metrics)
        if on_chunk is not None:
            on_chunk(state, metrics)
    return state, chunks
