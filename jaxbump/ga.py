"""The genetic algorithm (paper section 5) as one compiled generation over a pytree state.

`step(state, problem, params, config)` is one generation: roulette-wheel selection on fitness
1/E, Order Crossover on the tours and one-point crossover on the angle genes, inversion and
random-reset mutation, optional elitism and IK repair, then evaluation of the whole population
as one vmapped batch. `config` (a `GAConfig`) holds what fixes shapes or code paths and is
static; `params` (a `GAParams`) holds the rates, traced, so a sweep over rates is a vmap.
`run` scans generations in compiled chunks and returns to the host between chunks only to show
progress and test termination.
"""

from __future__ import annotations

from collections.abc import Callable
from functools import partial
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from jaxbump import chromosome as chrom_lib
from jaxbump import kinematics, objective, operators, two_opt
from jaxbump.chromosome import Chromosome
from jaxbump.gradient import RefineConfig, refine_one
from jaxbump.problem import Problem

# Values of the options beyond the paper, per preset. "paper" is section 5 as written;
# "default" is what jaxbump recommends (README: "Encodings and presets").
PRESETS = {
    "paper": {
        "generations": 500,
        "encoding": "paper",
        "selection": "roulette",
        "mutation": "reset",
        "crossover": "one_point",
        "elitism": 0,
        "repair": "none",
        "motion_samples": 0,
        "mutation_sigma": 0.0,
        "elbow_flip": False,
        "two_opt": 0,
        "islands": 1,
        "migration_every": 10,
        "migrants": 2,
        "constraint": "penalty",
        "violation_price": 0.0,
        "euclidean_start": False,
        "cluster_seed": 0,
        "polish": 0,
    },
    "default": {
        # Session 11: 300 against 500 per run, seeds 0-9 (README "Session 11"): Scene III
        # median 6.146 -> 6.030 s, wall 86-97 -> 64-78 s; Scene II median 4.262 -> 4.455 s
        # (worst 4.763 both), wall 41-81 -> 32-50 s. The polish finishes what the GA leaves.
        "generations": 300,
        "encoding": "keyed",
        "selection": "tournament",
        "mutation": "gaussian",
        "crossover": "blocks",
        "elitism": 2,
        "repair": "ik",
        "motion_samples": 16,
        "mutation_sigma": 0.3,
        "elbow_flip": True,
        "two_opt": 2,
        "islands": 1,
        "migration_every": 10,
        "migrants": 2,
        "constraint": "penalty",
        "violation_price": 300.0,
        "euclidean_start": False,
        "cluster_seed": 128,
        "polish": 16,
    },
}

CONSTRAINTS = ("penalty", "deb", "feasible_first")
# Deb's feasibility rule: an individual is feasible when its violation (Flat summed over every
# configuration and motion sample the search looks at, unit heights) is at most this. Flat is
# exactly 0 where no raised control point is within a basis function's support, so this admits
# only vanishing touches of a bump's outer fringe; the exact checker stays the truth.
FEASIBLE_VIOLATION = 1e-4


class GAConfig(NamedTuple):
    """Static settings: changing one recompiles.

    population:       number of individuals P.
    num_intermediate: r, intermediate configurations per leg.
    encoding:         "paper" or "keyed" (see chromosome.py).
    selection:        "roulette" (the paper: probability proportional to 1/E) or "tournament"
                      (the best of 3 drawn at random; insensitive to how E is scaled).
    mutation:         "reset" (the paper: with probability mutation_rate one angle gene is
                      replaced by a uniform value in its range) or "gaussian" (that, and also
                      every angle gene with probability mutation_rate gets N(0, sigma) added,
                      sigma shrinking linearly to a tenth over the run).
    crossover:        angle genes: "one_point" (the paper) or "blocks" (keyed encoding only:
                      each task's configuration and leg offsets come whole from either parent,
                      uniformly, so good configurations of different tasks can be combined).
    elitism:          the best k of a generation replace the worst k children (0: off).
    repair:           re-solve the last two joints of task configurations analytically.
    motion_samples:   configurations inside every move where the search also measures Flat
                      (0: the paper's eq. 9 alone).
    elbow_flip:       mutation also mirrors the elbow (the last joint's angle negated) of each
                      task configuration with probability mutation_rate; with repair the last two
                      joints are then solved on the other IK branch.
    two_opt:          keyed encoding: up to this many best-improvement 2-opt moves on every
                      child's tour, judged by their exact change of the cycle time (two_opt.py;
                      0: off).
    refine_every:     memetic variant: every this many generations the best `refine_top`
                      individuals are refined by gradient (gradient.py, `refine_steps` Adam steps)
                      inside the compiled step and written back (0: off, the pure GA).
    islands:          1: one population, parents drawn from all of it (the paper). I > 1: the
                      population is I islands of population / I individuals; selection and
                      elitism stay inside an island, and every `migration_every` generations
                      the best `migrants` of each island replace the worst of the next one
                      (a ring). Independent islands keep several basins of a multimodal problem
                      alive where one population converges on one.
    constraint:       "penalty" (collisions are the Flat term of E; see violation_price) or
                      "deb" (Deb's constraint domination: a feasible individual, whose violation
                      is at most FEASIBLE_VIOLATION, beats an infeasible one; feasible ones
                      compare by E, infeasible ones by violation, then E), used by selection,
                      elitism, migration, the best-so-far and the memetic write-back.
                      "feasible_first": feasible ones first, then everyone by E. Both measured
                      worse than "penalty" on Scene II (README), so opt-in.
    violation_price:  seconds of cycle time the search charges, at the least, per unit of
                      violation: the weight of Flat (and of the motion samples) in the search
                      energy is max(w2, w1 violation_price), so the weights can raise the price
                      of touching an obstacle but not lower it (0: w2 as given, the paper).
                      Reported objectives stay eq. 9.
    devices:          the population axis is sharded over the first `devices` devices (a Mesh
                      with the axis "pop"): every individual's variation runs where it lives and
                      the evaluation is a shard_map, each device evaluating its own shard.
                      Selection gathers parents across the shards (islands = 1) or, with
                      islands a multiple of devices, within a device's islands. Changes where
                      the numbers are computed, not the random draws (threefry is partitionable).
    """

    population: int
    num_intermediate: int
    encoding: str = "keyed"
    selection: str = "tournament"
    mutation: str = "gaussian"
    crossover: str = "blocks"
    elitism: int = 2
    repair: bool = True
    motion_samples: int = 16
    elbow_flip: bool = True
    two_opt: int = 2
    refine_every: int = 0
    refine_top: int = 4
    refine_steps: int = 20
    islands: int = 1
    migration_every: int = 10
    migrants: int = 2
    devices: int = 1
    constraint: str = "penalty"
    violation_price: float = 300.0


class ConfigError(ValueError):
    """Settings that do not fit together (the message says which and why)."""


def check_config(config: GAConfig) -> None:
    """Raise ConfigError for settings no population can have (called by `init`)."""
    p, i, d = config.population, config.islands, config.devices
    if i < 1 or p % i or p // i < 2:
        raise ConfigError(
            f"islands {i} must divide the population {p} into islands of 2 or more individuals"
        )
    if i > 1 and not 1 <= config.migrants < p // i:
        raise ConfigError(
            f"migrants {config.migrants} must be 1..{p // i - 1} (island size {p // i})"
        )
    if i > 1 and config.migration_every < 1:
        raise ConfigError(f"migration_every must be >= 1, got {config.migration_every}")
    if config.constraint not in CONSTRAINTS:
        raise ConfigError(f"constraint must be one of {CONSTRAINTS}, got {config.constraint!r}")
    if d < 1 or p % d:
        raise ConfigError(f"devices {d} must divide the population {p}")
    if d > 1 and len(jax.devices()) < d:
        raise ConfigError(
            f"devices {d}: this process sees {len(jax.devices())} "
            f"{jax.devices()[0].platform.upper()} device(s) (on a CPU, "
            f"XLA_FLAGS=--xla_force_host_platform_device_count={d} gives {d})"
        )


def mesh(config: GAConfig) -> jax.sharding.Mesh:
    """The 1-D mesh ("pop",) over the first config.devices devices."""
    return jax.sharding.Mesh(np.asarray(jax.devices()[: config.devices]), ("pop",))


def shard(tree, config: GAConfig):
    """Constrain every leaf's leading (population) axis to be split over the mesh (no-op on
    one device)."""
    if config.devices == 1:
        return tree
    spec = jax.sharding.NamedSharding(mesh(config), jax.sharding.PartitionSpec("pop"))
    return jax.tree_util.tree_map(lambda x: jax.lax.with_sharding_constraint(x, spec), tree)


class GAParams(NamedTuple):
    """Traced hyperparameters: () float32 each.

    crossover_rate, mutation_rate: probabilities (section 5.3).
    mutation_sigma: rad, initial step of the gaussian mutation.
    horizon: generations over which the gaussian step shrinks (the run's generation limit).
    free_tour: 1 the tours evolve; 0 every individual keeps the tour it has (no inversion, no
        2-opt; Order Crossover of equal tours is that tour): the GA over configurations only,
        the decoupled approach the paper compares against, and the run after a cluster seed.
        Traced, so that a run with a free tour and one with a fixed tour share one compiled
        chunk (solve.py runs both).
    """

    crossover_rate: jax.Array
    mutation_rate: jax.Array
    mutation_sigma: jax.Array
    horizon: jax.Array
    free_tour: jax.Array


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


def make_params(
    crossover_rate=0.75, mutation_rate=0.035, mutation_sigma=0.3, horizon=500, free_tour=True
):
    return GAParams(
        jnp.float32(crossover_rate),
        jnp.float32(mutation_rate),
        jnp.float32(mutation_sigma),
        jnp.float32(horizon),
        jnp.float32(free_tour),
    )


def search_terms(problem: Problem, chrom: Chromosome, config: GAConfig):
    """(E, violation) of one chromosome. E is what the search minimizes: eq. 9, plus w2 times
    the Flat of the moves when config.motion_samples > 0. The violation is the Flat part alone
    (eq. 5 over the M (1 + r) configurations plus the motion samples). With
    config.violation_price, Flat weighs `objective.flat_weight` instead of w2. NaN becomes +inf so
    it never wins."""
    plan = chrom_lib.decode(problem, chrom, config.encoding)
    return objective.search_terms(problem, plan, config.motion_samples, config.violation_price)


def search_energy(problem: Problem, chrom: Chromosome, config: GAConfig) -> jax.Array:
    """E the search minimizes (`search_terms`)."""
    return search_terms(problem, chrom, config)[0]


def order_key(energy, violation, config: GAConfig) -> jax.Array:
    """(P,) keys whose ascending order is best first: E itself with constraint "penalty"; with
    "deb" the rank under constraint domination (feasible by E, then infeasible by violation,
    ties by E), int32."""
    if config.constraint == "penalty":
        return energy
    order = jnp.lexsort((energy, _shortfall(violation, config)))
    return jnp.zeros(order.shape, jnp.int32).at[order].set(jnp.arange(order.shape[0]))


def _shortfall(violation, config: GAConfig) -> jax.Array:
    """What ranks an individual before E does: 0 when feasible; else its violation ("deb") or
    1 ("feasible_first": infeasible ones then compare by E, whose w2 Flat term still counts
    their collisions)."""
    infeasible = violation > FEASIBLE_VIOLATION
    if config.constraint == "feasible_first":
        return infeasible.astype(violation.dtype)
    return jnp.where(infeasible, violation, 0.0)


def better(energy, violation, other_energy, other_violation, config: GAConfig) -> jax.Array:
    """Whether (energy, violation) beats (other_energy, other_violation): strictly lower E with
    "penalty"; constraint domination with "deb"."""
    if config.constraint == "penalty":
        return energy < other_energy
    mine, theirs = _shortfall(violation, config), _shortfall(other_violation, config)
    return (mine < theirs) | ((mine == theirs) & (energy < other_energy))


def fitness_of(energy, violation, config: GAConfig) -> jax.Array:
    """(P,) what selection maximizes: 1 / E (0 where E is not finite or not positive) with
    "penalty" (the paper's roulette wheel), P - rank with "deb" (a tournament then applies
    constraint domination; a roulette wheel becomes linear ranking)."""
    if config.constraint == "penalty":
        return jnp.where(jnp.isfinite(energy) & (energy > 0), 1.0 / energy, 0.0)
    key = order_key(energy, violation, config)
    return (energy.shape[0] - key).astype(jnp.float32)


# Individuals evaluated per batch: the population is evaluated as lax.map over batches of
# this many, each batch vmapped, so the intermediate arrays of one batch stay in cache and
# memory stays bounded for large populations (README "Performance": 1.3-1.5x at P = 10^4).
EVAL_BATCH = 1024


def evaluate_population(problem: Problem, population: Chromosome, config: GAConfig):
    """(P,) search energies of a population (the first half of `evaluate_terms`)."""
    return evaluate_terms(problem, population, config)[0]


def evaluate_terms(problem: Problem, population: Chromosome, config: GAConfig):
    """(P,) search energies and (P,) violations of a population (`search_terms`): a lax.map
    over equal batches of at most EVAL_BATCH individuals, each batch vmapped (the last batch
    padded with copies of the last individual, so the objective is compiled once, not once more
    for a remainder)."""
    size = population.tour.shape[0]
    energy = jax.vmap(partial(search_terms, problem, config=config))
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


def _evaluate(problem, population, config):
    """(energy, violation) of every individual, (P,) each."""
    return population_terms(problem, population, config)


def take(tree, idx):
    """Index the leading (population) axis of every leaf."""
    return jax.tree_util.tree_map(lambda x: x[idx], tree)


def as_rows(tree):
    """One individual (or any pytree) as a stack of one: a leading axis of length 1 on every
    leaf, the inverse of `take(stack, 0)`."""
    return jax.tree_util.tree_map(lambda x: x[None], tree)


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
    energy, violation = _evaluate(problem, population, config)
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


def _crossover_pair(key, a: Chromosome, b: Chromosome, rate, blocks: bool):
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


def _flip_elbows(key, task, rate, lo, hi):
    """Each task configuration's last joint negated (the mirrored elbow) with probability rate,
    kept in the joint's range."""
    flip = jax.random.uniform(key, task.shape[:-1]) < rate
    mirrored = jnp.clip(kinematics.wrap_angle(-task[..., -1], lo[-1]), lo[-1], hi[-1])
    return task.at[..., -1].set(jnp.where(flip, mirrored, task[..., -1]))


def _mutate(
    key, c: Chromosome, rate, sigma, gene_lo, gene_hi, limits, gaussian: bool, invert, flip: bool
):
    """`invert`: traced bool, the tour may be inverted."""
    key_inv, key_cut, key_reset, key_gene, key_gauss, key_flip = jax.random.split(key, 6)
    lo, hi = operators.cut_points(key_cut, c.tour.shape[0])
    inverted = invert & (jax.random.uniform(key_inv) < rate)
    tour = jnp.where(inverted, operators.inversion(c.tour, lo, hi), c.tour)
    if flip:
        c = c._replace(task=_flip_elbows(key_flip, c.task, rate, *limits))
    genes = chrom_lib.flat_angles(c)
    genes = jnp.where(
        jax.random.uniform(key_reset) < rate,
        operators.random_reset(key_gene, genes, gene_lo, gene_hi),
        genes,
    )
    if gaussian:
        genes = operators.gaussian_mutation(key_gauss, genes, rate, sigma, gene_lo, gene_hi)
    return chrom_lib.with_flat_angles(c._replace(tour=tour), genes)


def step(state: GAState, problem: Problem, params: GAParams, config: GAConfig):
    """One generation. Returns (state, Metrics)."""
    key, key_select, key_cross, key_mutate = jax.random.split(state.key, 4)
    size, num_islands = config.population, config.islands
    island = size // num_islands
    pairs = (island + 1) // 2
    parents = _select(key_select, state.fitness, 2 * pairs, config)  # (islands, 2 pairs)
    mothers = take(state.population, parents[:, 0::2].reshape(-1))
    fathers = take(state.population, parents[:, 1::2].reshape(-1))
    kids1, kids2 = jax.vmap(_crossover_pair, in_axes=(0, 0, 0, None, None))(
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
    children = jax.vmap(_mutate, in_axes=(0, 0) + (None,) * 8)(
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
    energy, violation = _evaluate(problem, children, config)
    if config.elitism:
        # the best k of each island's parents replace the worst k of its children
        k = config.elitism
        parents_key = order_key(state.energy, state.violation, config)
        elite = _per_island(jnp.argsort, parents_key, k, config)
        worst = _per_island(jnp.argsort, -order_key(energy, violation, config), k, config)
        children = jax.tree_util.tree_map(
            lambda c, p: c.at[worst].set(p[elite]), children, state.population
        )
        energy = energy.at[worst].set(state.energy[elite])
        violation = violation.at[worst].set(state.violation[elite])
    if config.refine_every:
        children, energy, violation = _memetic(problem, children, energy, violation, state, config)

    if num_islands > 1:
        children, energy, violation = _migrate(children, energy, violation, state, config)
    children, energy, violation = shard((children, energy, violation), config)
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


def _select(key, fitness, num: int, config: GAConfig) -> jax.Array:
    """(islands, num) parent indices into the population, each island's drawn from itself."""

    def draw(key, fitness):
        if config.selection == "tournament":
            return operators.tournament_selection(key, fitness, num, 3)
        return operators.roulette_selection(key, fitness, num)

    if config.islands == 1:
        return draw(key, fitness)[None]
    island = config.population // config.islands
    local = jax.vmap(draw)(
        jax.random.split(key, config.islands), fitness.reshape(config.islands, island)
    )
    return local + (jnp.arange(config.islands, dtype=jnp.int32) * island)[:, None]


def _per_island(order, values, k: int, config: GAConfig) -> jax.Array:
    """(islands * k,) population indices: the first k of each island by `order` (argsort)."""
    island = config.population // config.islands
    first = order(values.reshape(config.islands, island), axis=1)[:, :k]
    return (first + jnp.arange(config.islands, dtype=jnp.int32)[:, None] * island).reshape(-1)


def _migrate(children, energy, violation, state, config: GAConfig):
    """Every config.migration_every generations the best config.migrants of island i replace
    the worst of island i + 1 (mod islands), copies carried with their energy and violation (a
    lax.cond: the other generations skip it)."""
    m = config.migrants

    def move(args):
        children, energy, violation = args
        key = order_key(energy, violation, config)
        best = _per_island(jnp.argsort, key, m, config).reshape(config.islands, m)
        src = jnp.roll(best, 1, axis=0).reshape(-1)  # island i + 1 receives island i's best
        dst = _per_island(jnp.argsort, -key, m, config)
        children = jax.tree_util.tree_map(lambda c: c.at[dst].set(c[src]), children)
        return children, energy.at[dst].set(energy[src]), violation.at[dst].set(violation[src])

    due = (state.generation + 1) % config.migration_every == 0
    return jax.lax.cond(due, move, lambda a: a, (children, energy, violation))


def refine_config(config: GAConfig):
    """The refinement the memetic variant runs (same encoding and motion samples as the GA)."""
    return RefineConfig(
        steps=config.refine_steps,
        encoding=config.encoding,
        motion_samples=config.motion_samples,
        violation_price=config.violation_price,
    )


def _memetic(problem, children, energy, violation, state, config: GAConfig):
    """Every config.refine_every generations: refine the best refine_top children (one
    vmapped refinement, a real branch of lax.cond: the other generations skip its cost). A
    refined individual replaces its original only where it is not worse by `better` on the
    search's own evaluation, so refinement never brings a collision into the population."""
    top = min(config.refine_top, config.population)
    rconfig = refine_config(config)

    def polish(args):
        children, energy, violation = args
        idx = jnp.argsort(order_key(energy, violation, config))[:top]
        out = jax.vmap(refine_one, in_axes=(None, 0, None))(problem, take(children, idx), rconfig)
        e, v = jax.vmap(search_terms, in_axes=(None, 0, None))(problem, out.chromosome, config)
        keep = ~better(energy[idx], violation[idx], e, v, config)
        chosen = jax.tree_util.tree_map(
            lambda r, c: jnp.where(keep.reshape((-1,) + (1,) * (r.ndim - 1)), r, c),
            out.chromosome,
            take(children, idx),
        )
        children = jax.tree_util.tree_map(lambda c, r: c.at[idx].set(r), children, chosen)
        energy = energy.at[idx].set(jnp.where(keep, e, energy[idx]))
        violation = violation.at[idx].set(jnp.where(keep, v, violation[idx]))
        return children, energy, violation

    due = (state.generation + 1) % config.refine_every == 0
    return jax.lax.cond(due, polish, lambda a: a, (children, energy, violation))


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


run_chunk = jax.jit(chunk_generations, static_argnames=("config", "length"))
run_chunk.__doc__ = """`length` generations as one lax.scan; steps after termination are no-ops.

Returns (state, Metrics stacked over the chunk). Compiled once per (config, length, shapes)."""

_init_program = jax.jit(init, static_argnames=("config",))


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
    return _init_program(key, problem, config, seeds, start_tour, k)


def lower_init(key, problem: Problem, config: GAConfig, seeds=None, start_tour=None):
    """The lowered program `init_jit` runs (for its memory analysis, or a timed compile)."""
    seeds, start_tour, k = init_inputs(problem, config, seeds, start_tour)
    return _init_program.lower(key, problem, config, seeds, start_tour, k)


class MemoryNeeded(RuntimeError):
    """A population too large for this machine's memory; the message names what it needs."""


def memory_needed(problem: Problem, config: GAConfig, chunk: int, start_tour=None) -> int:
    """Bytes one compiled chunk of generations needs: its arguments, outputs and temporaries,
    by XLA's own account of the compiled program (nothing is allocated to find out, and the
    compiled chunk is the one `run` then calls, from the compilation cache)."""
    state = jax.eval_shape(lambda k: init(k, problem, config, None, start_tour), jax.random.key(0))
    params = make_params()
    stats = []
    for lowered in (
        lower_init(jax.random.key(0), problem, config, None, start_tour),
        run_chunk.lower(
            state, problem, params, jnp.int32(1), jnp.int32(1), config=config, length=chunk
        ),
    ):
        m = lowered.compile().memory_analysis()
        if m is None:
            return 0
        stats.append(program_bytes(m))
    return max(stats)


def program_bytes(memory_analysis) -> int:
    """Bytes a compiled program needs by XLA's account (`Compiled.memory_analysis()`):
    arguments, outputs and temporaries, less what outputs share with arguments."""
    m = memory_analysis
    return (
        m.argument_size_in_bytes
        + m.output_size_in_bytes
        + m.temp_size_in_bytes
        - m.alias_size_in_bytes
    )


def available_memory() -> int | None:
    """Bytes the OS says a new allocation can get (Linux MemAvailable), or None if unknown."""
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        return None
    return None


def check_memory(problem: Problem, config: GAConfig, chunk: int, start_tour=None) -> int:
    """Raise MemoryNeeded, before any generation runs, when the compiled chunk needs more than
    90% of the available memory. Returns the bytes needed."""
    need = memory_needed(problem, config, chunk, start_tour)
    have = available_memory()
    if have is not None and need > 0.9 * have:
        gib = 2.0**30
        raise MemoryNeeded(
            f"population {config.population} needs about {need / gib:.1f} GiB for one compiled "
            f"chunk of {chunk} generations (XLA's estimate) and {have / gib:.1f} GiB are "
            "available: use a smaller population"
        )
    return need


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
    history = []
    max_gen, max_stall = jnp.int32(generations), jnp.int32(stall_generations)
    while not bool(finished(state, max_gen, max_stall)):
        state, metrics = run_chunk(
            state, problem, params, max_gen, max_stall, config=config, length=chunk
        )
        metrics = jax.tree_util.tree_map(np.asarray, metrics)
        history.append(metrics)
        if on_chunk is not None:
            on_chunk(state, metrics)
    if history:
        stacked = Metrics(*(np.concatenate(f) for f in zip(*history, strict=True)))
        active = stacked.active
        stacked = Metrics(*(f[active] for f in stacked))
    else:
        stacked = Metrics(*(np.zeros(0) for _ in Metrics._fields))
    return state, stacked


def top_individuals(state: GAState, k: int) -> Chromosome:
    """The best-ever individual followed by the k - 1 best of the final population (highest
    fitness first: lowest E with "penalty", constraint domination with "deb")."""
    order = jnp.argsort(-state.fitness, stable=True)[: max(k - 1, 0)]
    rest = take(state.population, order)
    best = as_rows(state.best)
    return jax.tree_util.tree_map(lambda b, r: jnp.concatenate([b, r])[:k], best, rest)
