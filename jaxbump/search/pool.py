"""A solve's candidates and the choice among them.

Every run's best individuals are candidates ([ga] candidates a run). A cluster-seeded run k + 1
starts from the cluster DP's plans for run k's best on a screened tour (`with_cluster_seed`),
after run k's candidates are refined (`refined_best`). Before the choice, the DP's plans for
the best candidate and its fold plans (one posture family each) join the pool
(`with_dp_plans`), and the fastest candidates are refined by gradient (`refine_pool`). `choose`
then checks candidates with the exact checker, fastest first, and returns the fastest that is
collision-free and on every task point.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from jaxbump.evolution import constraint, memetic
from jaxbump.evolution.ga import GAState
from jaxbump.evolution.settings import GAConfig, Settings
from jaxbump.model import chromosome as chrom_lib
from jaxbump.model import objective
from jaxbump.model.checker import may_be_free, missed_tasks, verify
from jaxbump.model.chromosome import Chromosome, as_rows, take
from jaxbump.search import cluster, discrete
from jaxbump.search import mirror as mirror_lib
from jaxbump.world import programs
from jaxbump.world.scene import Scene

# The settings read here are [ga] keys (docs/formats.md; the measurements behind their
# defaults are in docs/algorithm.md, "What the default adds"):
# - candidates: each run's best individuals that join the pool (`choose` checks them exactly,
#   fastest first): the fastest feasible plan of a run is often not its lowest E;
# - refine_pool_steps / refine_pool_short_steps / refine_pool_rate: the refinement's Adam steps
#   (the short count when the GA runs fewer generations) and step (rad, decayed to a tenth);
# - refine_pool_violation: the refinement takes candidates at most this violation first (10 x
#   ga's FEASIBLE_VIOLATION: plans the exact checker finds clear can touch a bump's fringe);
# - refine_between_runs: every run's fastest this many (at most refine_pool) are refined before
#   the cluster seed re-plans its best (0: not);
# - cluster_seed_plans, final_dp_plans, fold_plans: how many of the cluster DP's plans seed a
#   run, join the pool at the end, and how many fold plans are refined.

# The refinement refines its K candidates REFINE_BATCH at a time (vmapped), so that one compiled
# refinement serves both refinements (K = 4 and 16), whatever K: 7 s less compilation a scene.
REFINE_BATCH = 4


def distinct(chroms: chrom_lib.Chromosome, energies):
    """Indices of distinct candidates (by tour and genes), in the order given."""
    seen, keep = set(), []
    leaves = [np.asarray(x) for x in chroms]
    for i in range(len(energies)):
        sig = b"".join(x[i].tobytes() for x in leaves)
        if sig not in seen:
            seen.add(sig)
            keep.append(i)
    return keep


# Pools are small and change size from run to run (32 a run, plus refined, DP and fold plans):
# their gathers and concatenations are done in NumPy, exactly as XLA would, and put back on the
# device, instead of an eager XLA program for every leaf and pool size (a cold Scene III solve
# at population 16 compiled 315 programs with them, 206 without; as many cache entries).


def joined(*stacks: chrom_lib.Chromosome) -> chrom_lib.Chromosome:
    """Stacks of chromosomes (a leading axis each), one after the other."""
    return jax.device_put(
        jax.tree_util.tree_map(lambda *x: np.concatenate([np.asarray(a) for a in x]), *stacks)
    )


def rows(pool: chrom_lib.Chromosome, idx) -> chrom_lib.Chromosome:
    """`chromosome.take` of a pool (host side): the rows `idx` (an int: one chromosome)."""
    idx = np.asarray(idx) if not isinstance(idx, int | slice) else idx
    return jax.device_put(jax.tree_util.tree_map(lambda x: np.asarray(x)[idx], pool))


def one_row(chrom: chrom_lib.Chromosome) -> chrom_lib.Chromosome:
    """`chromosome.as_rows` (host side): one chromosome as a pool of one."""
    return jax.device_put(jax.tree_util.tree_map(lambda x: np.asarray(x)[None], chrom))


class Refinement(NamedTuple):
    """What `refine_pool` runs (from Settings: `refinement_of`): `steps` Adam steps at `rate`
    (rad), the candidates at most `violation` taken first."""

    steps: int
    rate: float
    violation: float


def refinement_of(s: Settings) -> Refinement:
    """[ga] refine_pool_steps, or refine_pool_short_steps when the GA runs fewer generations
    than that: a short search gets a short refinement (a quick look at 10 generations should
    not wait for 300 steps of 16 refinements). Two lengths, so two compiled programs at most
    per scene."""
    long = s.generations >= s.refine_pool_steps
    steps = s.refine_pool_steps if long else s.refine_pool_short_steps
    return Refinement(int(steps), float(s.refine_pool_rate), float(s.refine_pool_violation))


def pool_refine_config(config: GAConfig, how: Refinement):
    """The refinement `refine_pool` runs: the memetic one's (encoding, motion samples, price) with
    `how.steps` Adam steps at `how.rate`."""
    return memetic.refine_config(config)._replace(steps=how.steps, learning_rate=how.rate)


def refine_pool(problem, config: GAConfig, pool: chrom_lib.Chromosome, k: int, how: Refinement):
    """`pool` followed by k of its candidates refined by gradient for their tours
    (gradient.refine: `how.steps` Adam steps on the smooth surrogate of the search energy,
    tips kept on their points, the best iterate by the true search energy). The k are the
    fastest distinct ones (eq. 7 cycle time) among those the search finds collision-free
    (violation <= how.violation), then the fastest of the rest: the choice is by cycle time,
    and E can rank a slower plan first (see `choose`). `choose` then checks the refined ones
    exactly like any other candidate, so a refined plan that collides is never returned.
    Refined REFINE_BATCH at a time, vmapped (one compiled program whatever k; fewer distinct
    candidates than k repeat)."""
    from jaxbump.evolution.gradient import refine

    energies, violations, times = (np.asarray(x) for x in pool_terms(problem, pool, config))
    ok = np.isfinite(energies) & np.isfinite(times)
    if not ok.any():
        return pool
    order = np.lexsort((times, violations > how.violation))
    order = order[ok[order]]
    order = order[distinct(jax.tree_util.tree_map(lambda x: np.asarray(x)[order], pool), order)]
    batches = -(-k // REFINE_BATCH)
    chosen = np.resize(order[:k], batches * REFINE_BATCH)
    rconfig = pool_refine_config(config, how)
    refined = [
        refine(problem, rows(pool, part), rconfig).chromosome for part in np.split(chosen, batches)
    ]
    return rows(joined(pool, *refined), slice(0, pool.tour.shape[0] + k))


def refined_best(problem, config: GAConfig, top: chrom_lib.Chromosome, k: int, how: Refinement):
    """(top and k refined candidates, the best of them in the search's order): a run's
    candidates refined before the cluster seed re-plans its best (`refine_pool`)."""
    pool = refine_pool(problem, config, top, k, how)
    return pool, search_best(problem, config, pool)


def search_best(problem, config: GAConfig, pool: chrom_lib.Chromosome) -> chrom_lib.Chromosome:
    """The first candidate of `pool` in the search's order (E, or constraint domination)."""
    energies, violations, _ = pool_terms(problem, pool, config)
    keys = constraint.order_key(energies, violations, config)
    return rows(pool, int(np.argmin(np.asarray(keys))))


def terms_and_time(problem, chrom: chrom_lib.Chromosome, config: GAConfig):
    """(search E, violation, eq. 7 cycle time) of one chromosome (one decode once jitted)."""
    plan = chrom_lib.decode(problem, chrom, config.encoding)
    return *chrom_lib.search_terms(problem, chrom, config), objective.cycle_time(problem, plan)


_terms_batch = programs.jit(jax.vmap(terms_and_time, in_axes=(None, 0, None)), static_argnums=2)


# Candidates evaluated per call of `pool_terms`' one compiled program: pools of every size (a
# run's 32, 48 with its refined ones, all runs' at the end) share it.
TERMS_BATCH = 16


def pool_terms(problem, pool: chrom_lib.Chromosome, config: GAConfig):
    """(search E (k,), violation (k,), eq. 7 cycle time (k,)) of a pool of k candidates, in
    batches of TERMS_BATCH (the last one padded with copies of the last candidate)."""
    size = pool.tour.shape[0]
    idx = np.minimum(np.arange(size + (-size % TERMS_BATCH)), size - 1)
    parts = [
        _terms_batch(problem, rows(pool, idx[i : i + TERMS_BATCH]), config)
        for i in range(0, idx.size, TERMS_BATCH)
    ]
    return tuple(
        jax.device_put(np.concatenate([np.asarray(p) for p in x])[:size])
        for x in zip(*parts, strict=True)
    )


def choose(scene: Scene, problem, config: GAConfig, pool: chrom_lib.Chromosome):
    """The plan a solve returns from its candidates `pool` (leading axis k): of the distinct
    ones, the shortest cycle time among those the exact checker finds collision-free and on
    every task point (within checker.POSITION_TOLERANCE), ties in the search's order (E, or
    constraint domination with "deb"); if none is both, the fastest collision-free one; if
    none is collision-free, the first in the search's order. The surface's weights rank plans
    during the search; once the exact check says which are feasible, the cycle time is what a
    user asked for, and E can rank a slower plan first (w2 Flat outweighs w1 tc by ~350x in
    the shipped weights, so a trace of surface height decides). The pool is small (each run's
    best [ga] candidates); candidates are checked in order of cycle time
    until the first feasible one, so no faster candidate is left unchecked.
    Returns (plan, Verification, index into pool)."""
    energies, violations, times = (np.asarray(x) for x in pool_terms(problem, pool, config))
    keys = np.asarray(constraint.order_key(jnp.asarray(energies), jnp.asarray(violations), config))
    order = np.argsort(keys, kind="stable")
    order = order[np.isfinite(energies[order])] if np.isfinite(energies).any() else order
    order = order[distinct(jax.tree_util.tree_map(lambda x: np.asarray(x)[order], pool), order)]
    times = np.where(np.isfinite(times[order]), times[order], np.inf)
    first_free = None
    for i in order[np.argsort(times, kind="stable")]:
        plan = chrom_lib.decode(problem, rows(pool, int(i)), config.encoding)
        if not may_be_free(scene, plan):  # a sampled pose collides: verify would not say free
            continue
        check = verify(scene, plan)
        if not check.collision_free:
            continue
        if not missed_tasks(scene, plan, check):
            return plan, check, i
        first_free = first_free or (plan, check, i)
    if first_free:
        return first_free
    plan = chrom_lib.decode(problem, rows(pool, int(order[0])), config.encoding)
    return plan, verify(scene, plan), order[0]


def cluster_seeding(s: Settings, tour) -> bool:
    """Whether runs after the first start from a cluster seed on a fixed tour (the keyed
    encoding, the tour not given by the caller)."""
    return bool(s.cluster_seed) and s.encoding == "keyed" and tour is None


def with_cluster_seed(key, problem, config: GAConfig, state, s: Settings, top: int = 1):
    """(seeds, tour) for the next run. The run's best tour and the other screened tours
    (cluster.screened_tours: every tour up to M = 7, else 2-opt and or-opt neighbours) are
    costed (cluster.screen_tours); on the cheapest the best individual is re-planned by the
    cluster DP (cluster.seed_plans, [ga] cluster_seed coherent candidates per task plus its
    own, legs with detours and its own offsets). Seeds: the DP's `top` cheapest cycles there
    (each through another candidate at tour position 0: other basins for the next run to
    compare, not only the one the DP's sampled legs cost least) and the best individual itself
    moved onto the tour."""
    key_screen, key_plan = jax.random.split(key)
    tours, costs = cluster.screen_tours_jit(key_screen, problem, state.best, cluster.screen_of(s))
    cheapest = int(np.argsort(np.asarray(costs), kind="stable")[0])  # the first of equals
    planned, _ = cluster.seed_plans_jit(
        key_plan,
        problem,
        state.best._replace(tour=tours[cheapest]),
        s.cluster_seed,
        cluster.legs_of(s),
        top,
    )
    tour = planned.tour[0]
    return joined(planned, one_row(state.best._replace(tour=tour))), tour


def with_dp_plans(
    key, problem, config: GAConfig, pool: chrom_lib.Chromosome, s: Settings, best=None
):
    """`pool` followed by [ga] final_dp_plans plans of the cluster DP for `best` (default: the
    pool's best candidate; the seeds' compiled program: its cheapest cycles through distinct
    starts), the same plans refined (`refine_pool`), and the fold plans (`with_fold_plans`;
    [ga] fold_plans > 0): basins that no run's population settled in, compared after the same
    refinement as the GA's own."""
    best = search_best(problem, config, pool) if best is None else best
    plans, _ = cluster.seed_plans_jit(
        key, problem, best, s.cluster_seed, cluster.legs_of(s), s.final_dp_plans
    )  # the key the runs' DP used
    pool = joined(pool, refine_pool(problem, config, plans, s.final_dp_plans, refinement_of(s)))
    if s.fold_plans:
        pool = with_fold_plans(jax.random.fold_in(key, 99), problem, config, pool, best, s)
    return pool


def with_fold_plans(key, problem, config: GAConfig, pool, best, s: Settings):
    """`pool` followed by `fold_plans`' plans for `best`'s tour (the [ga] fold_plans cheapest
    by the DP's cost: all 2^(n - 1) signatures up to n = 4 joints at 8), then the same plans
    refined."""
    folds = fold_plans(key, problem, config, best, s, s.fold_plans)
    return pool if folds is None else joined(pool, *folds)


def fold_plans(key, problem, config: GAConfig, best, s: Settings, limit: int):
    """(plans, the same plans refined) or None: `cluster.fold_plans` for `best`'s tour, the
    cheapest cycle in each fold signature that has a candidate at every position, the `limit`
    cheapest of them (by the DP's cost)."""
    plans, costs = cluster.fold_plans_jit(key, problem, best, s.cluster_seed, cluster.legs_of(s))
    costs = np.asarray(costs)
    found = np.flatnonzero(np.isfinite(costs))
    found = found[np.argsort(costs[found], kind="stable")][:limit]
    if found.size == 0:
        return None
    plans = rows(plans, np.sort(found))  # signature order, as before
    k = int(found.size)
    refined = refine_pool(problem, config, plans, k, refinement_of(s))
    return plans, rows(refined, np.arange(k, 2 * k))


def fastest_first(problem, config: GAConfig, pool, violation: float):
    """(order, times): the pool's candidates with a finite eq. 7 cycle time, those of
    violation at most `violation` first, each class fastest first (the order `refine_pool`
    takes them in), and every candidate's cycle time (k,)."""
    _, violations, times = (np.asarray(x) for x in pool_terms(problem, pool, config))
    order = np.lexsort((times, violations > violation))
    return order[np.isfinite(times[order])], times


def mirror_plans(scene: Scene, problem, config: GAConfig, pool, s: Settings):
    """The mirror plans (jaxbump.search.mirror) of the pool's fastest candidate of the least
    violation class (the order `refine_pool` takes them in), at most [ga] mirror_plans
    reflections, each refined by gradient (`refine_pool`, `refinement_of(s)`), in the pool's
    encoding: the refined rows only, in `refine_pool`'s order; an empty stack when no
    reflection fits the joint limits."""
    order, _ = fastest_first(problem, config, pool, s.refine_pool_violation)
    none = rows(pool, np.zeros(0, int))
    if not order.size:
        return none
    plan = chrom_lib.decode(problem, rows(pool, int(order[0])), config.encoding)
    tour = np.asarray(plan.tour)
    found = mirror_lib.mirror_plans(
        scene, tour, plan.task_configs, plan.intermediate_configs, s.mirror_plans
    )
    if not found:
        return none
    chroms = []
    for _, task, inter in found:  # by task id, as the keyed encoding holds them
        by_id_task, by_id_inter = np.zeros_like(task), np.zeros_like(inter)
        by_id_task[tour], by_id_inter[tour] = task, inter
        chroms.append(discrete.keyed(problem, tour, by_id_task, by_id_inter))
    stack = jax.tree_util.tree_map(lambda *x: jnp.stack(x), *chroms)
    plans = discrete.in_encoding(problem, stack, config.encoding)
    k = len(found)
    return rows(refine_pool(problem, config, plans, k, refinement_of(s)), slice(k, None))


def top_individuals(state: GAState, k: int) -> Chromosome:
    """The best-ever individual followed by the k - 1 best of the final population (highest
    fitness first: lowest E with "penalty", constraint domination with "deb")."""
    order = jnp.argsort(-state.fitness, stable=True)[: max(k - 1, 0)]
    rest = take(state.population, order)
    best = as_rows(state.best)
    return jax.tree_util.tree_map(lambda b, r: jnp.concatenate([b, r])[:k], best, rest)


# top_individuals as one compiled program for the host loop (op by op it compiles some 20 small
# programs for every new population shape).
top_individuals_jit = programs.jit(top_individuals, static_argnums=1)
