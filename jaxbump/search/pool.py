"""A solve's candidates and the choice among them.

Every run's best individuals are candidates (NUM_CANDIDATES a run). A cluster-seeded run k + 1
starts from the cluster DP's plans for run k's best on a screened tour (`with_cluster_seed`),
after run k's candidates are refined (`refined_best`). Before the choice, the DP's plans for
the best candidate and its fold plans (one posture family each) join the pool
(`with_dp_plans`), and the fastest candidates are refined by gradient (`refine_pool`). `choose`
then checks candidates with the exact checker, fastest first, and returns the fastest that is
collision-free and on every task point.
"""

from __future__ import annotations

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
from jaxbump.search import cluster
from jaxbump.world.scene import Scene

# Each run's best individuals that join the candidates (`choose` checks them exactly, fastest
# first, until one is collision-free and on every task point): the fastest feasible plan of a
# run is often not its lowest E.
NUM_CANDIDATES = 32
# The refinement before the choice ([ga] refine_pool = K candidates): REFINE_STEPS Adam steps
# (REFINE_SHORT_STEPS when the GA's generations are fewer) of the gradient refinement
# (gradient.refine) at REFINE_LEARNING_RATE (rad, decayed to a tenth).
# On Scene II's ten default plans 100 steps at 0.01 took them 4.2% down
# (median), 300 at 0.03 6.9%, 1000 at 0.003 7.3%.
REFINE_STEPS = 300
REFINE_SHORT_STEPS = 20
REFINE_LEARNING_RATE = 0.03
# The candidates the refinement takes first: search violation at most this (10 x ga's
# FEASIBLE_VIOLATION: plans the exact checker finds clear can touch a bump's fringe).
REFINE_VIOLATION = 1e-3
# Polish every run's candidates before the cluster seed re-plans its best, too: the
# REFINE_BETWEEN_RUNS_K fastest (at most [ga] refine_pool). Seeds 0-9 at 300 generations:
# K = 4 against 16 takes Scene II's median 4.455 -> 4.270 s and Scene III's
# 6.030 -> 5.664 s, worst 4.763 -> 4.763 and 6.467 -> 6.378, for 5-9 s less a solve.
REFINE_BETWEEN_RUNS = True
REFINE_BETWEEN_RUNS_K = 4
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


def pool_refine_steps(s: Settings) -> int:
    """REFINE_STEPS, or REFINE_SHORT_STEPS when the GA runs fewer generations than that: a
    short search gets a short refinement (a quick look at 10 generations should not wait for 300
    steps of 16 refinements). Two lengths, so two compiled programs at most per scene."""
    return REFINE_STEPS if s.generations >= REFINE_STEPS else REFINE_SHORT_STEPS


def pool_refine_config(config: GAConfig, steps: int = REFINE_STEPS):
    """The refinement `refine_pool` runs: the memetic one's (encoding, motion samples, price) with
    `steps` Adam steps at REFINE_LEARNING_RATE."""
    return memetic.refine_config(config)._replace(steps=steps, learning_rate=REFINE_LEARNING_RATE)


def refine_pool(
    problem, config: GAConfig, pool: chrom_lib.Chromosome, k: int, steps: int = REFINE_STEPS
):
    """`pool` followed by k of its candidates refined by gradient for their tours
    (gradient.refine: `steps` Adam steps on the smooth surrogate of the search energy,
    tips kept on their points, the best iterate by the true search energy). The k are the
    fastest distinct ones (eq. 7 cycle time) among those the search finds collision-free
    (violation <= REFINE_VIOLATION), then the fastest of the rest: the choice is by cycle time,
    and E can rank a slower plan first (see `choose`). `choose` then checks the refined ones
    exactly like any other candidate, so a refined plan that collides is never returned.
    Refined REFINE_BATCH at a time, vmapped (one compiled program whatever k; fewer distinct
    candidates than k repeat)."""
    from jaxbump.evolution.gradient import refine

    energies, violations, times = (np.asarray(x) for x in pool_terms(problem, pool, config))
    ok = np.isfinite(energies) & np.isfinite(times)
    if not ok.any():
        return pool
    order = np.lexsort((times, violations > REFINE_VIOLATION))
    order = order[ok[order]]
    order = order[distinct(jax.tree_util.tree_map(lambda x: np.asarray(x)[order], pool), order)]
    batches = -(-k // REFINE_BATCH)
    chosen = np.resize(order[:k], batches * REFINE_BATCH)
    rconfig = pool_refine_config(config, steps)
    refined = [
        refine(problem, rows(pool, part), rconfig).chromosome for part in np.split(chosen, batches)
    ]
    return rows(joined(pool, *refined), slice(0, pool.tour.shape[0] + k))


def refined_best(problem, config: GAConfig, top: chrom_lib.Chromosome, k: int, steps: int):
    """(top and k refined candidates, the best of them in the search's order): a run's
    candidates refined before the cluster seed re-plans its best (`refine_pool`)."""
    pool = refine_pool(problem, config, top, k, steps)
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


_terms_batch = jax.jit(jax.vmap(terms_and_time, in_axes=(None, 0, None)), static_argnums=2)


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
    best NUM_CANDIDATES); candidates are checked in order of cycle time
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


# How many of the cluster DP's cheapest cycles (each through a different candidate at tour
# position 0, `cluster.seed_plans`) seed the next run, beside the run's best moved onto the tour
# (at most population - 1). The DP costs its legs with sampled detours, so its cheapest cycle
# is not always the basin that ends fastest once the GA and the refinement have worked on it: the
# next run compares eight. Eight against one: Scene II seeds 0-9 median / worst
# 4.325 / 4.763 -> 4.015 / 4.365 s.
SEED_PLANS = 8


def with_cluster_seed(key, problem, config: GAConfig, state, s: Settings, top: int = 1):
    """(seeds, tour) for the next run. The run's best tour and the other screened tours
    (cluster.screened_tours: every tour up to M = 7, else 2-opt and or-opt neighbours) are
    costed (cluster.screen_tours); on each of the cluster.SCREEN_FINALISTS cheapest the best
    individual is re-planned by the cluster DP (cluster.seed_plans, [ga] cluster_seed coherent
    candidates per task plus its own, legs with detours and its own offsets), and the finalist
    whose cheapest plan the DP costs least is the tour. Seeds: the DP's `top` cheapest cycles
    there (each through another candidate at tour position 0: other basins for the next run to
    compare, not only the one the DP's sampled legs cost least), the best individual itself
    moved onto the tour and, with SEED_FOLD_PLANS, the refined fold plans (`fold_plans`: one
    posture family each, for the run to finish what the refinement starts), as many as the
    population has room for."""
    key_screen, key_plan = jax.random.split(key)
    tours, costs = cluster.screen_tours_jit(key_screen, problem, state.best)
    finalists = np.argsort(np.asarray(costs), kind="stable")[: cluster.SCREEN_FINALISTS]
    plans = [
        cluster.seed_plans_jit(
            key_plan,
            problem,
            state.best._replace(tour=tours[i]),
            s.cluster_seed,
            cluster.SEED_MOTION_SAMPLES,
            cluster.SCREEN_DETOURS,
            top,
        )
        for i in finalists
    ]
    planned, _ = min(plans, key=lambda p: float(p[1][0]))  # the first of equals
    tour = planned.tour[0]
    moved = state.best._replace(tour=tour)
    seeds = joined(planned, one_row(moved))
    room = s.population - seeds.tour.shape[0]
    if SEED_FOLD_PLANS and room > 0:
        folds = fold_plans(jax.random.fold_in(key_plan, 99), problem, config, moved, s, room)
        if folds is not None:
            seeds = joined(seeds, folds[1])
    return seeds, tour


# Before the final refinement of a solve whose runs were cluster-seeded (runs >= 2, the tour not
# fixed): rounds of the same DP on the best candidate's tour (`cluster.seed_plans`, [ga]
# cluster_seed candidates per task; the seeds' compiled program), its FINAL_DP_PLANS cheapest
# cycles each refined and joined to the candidates (0: none). Round i > 0 starts from the best
# so far (the search's order) with new coherent candidates and detours, a basin hop that keeps
# what it finds; up to FINAL_DP_ROUNDS rounds, stopping after FINAL_DP_PATIENCE in a row that
# find nothing better (E lower by FINAL_DP_GAIN of itself, or feasible where the best was not).
# Scene II seeds 0-9 in the solve: one round puts six
# seeds in the 3.89 s basin, median / worst 4.015 / 4.365 s, walls 46-92 s; up to 6 rounds
# (gain 0) seven, 3.891 / 4.355, 67-117 s; up to 4 (gain 5e-3) six, 3.891 / 4.364, 65-99 s.
# Scene III seeds 0-2, 4 rounds: 0.1% faster, +57 s. The hops are too rare to pay for their
# time (the DP's sampled detours price the other basin's legs far above what the GA makes of
# them), so the default is one round.
FINAL_DP_PLANS = 8
FINAL_DP_ROUNDS = 1
FINAL_DP_PATIENCE = 2
FINAL_DP_GAIN = 5e-3
# With the first round, the DP's cheapest cycle in every fold signature (`cluster.fold_plans`:
# one posture family each, 2^(n - 1)), refined and joined: the other basins on the same tour,
# which the DP's cheapest cycles overall never reach. In the solve, seeds 0-9:
# Scene II median / worst 4.015 / 4.365 -> 3.897 / 4.362 s, Scene III
# 5.568 / 6.125 -> 5.535 / 5.869 s, none of the 20 worse by more than 0.02%; +10-20 s a solve.
FINAL_FOLD_PLANS = True
# Fold plans from this many keys (other coherent candidates and detours each): what the refinement
# makes of a family's plan depends on them. On Scene II's final pools, two keys
# instead of one: worst seed 4.363 -> 4.144 s, median unchanged, +15-25 s a solve.
FINAL_FOLD_KEYS = 1
# The same fold plans, refined, seed every cluster-seeded run after the first too
# (`with_cluster_seed`), so that the run's generations finish the posture families the refinement
# starts, instead of only the final refinement.
SEED_FOLD_PLANS = False


def with_dp_plans(key, problem, config: GAConfig, pool: chrom_lib.Chromosome, s: Settings):
    """`pool` followed by each round's 2 FINAL_DP_PLANS rows (the DP's plans, then the same
    plans refined, `refine_pool`): basins that no run's population settled in, compared after the
    same refinement as the GA's own. Round i re-plans the best candidate so far."""
    best = search_best(problem, config, pool)
    idle = 0
    for i in range(FINAL_DP_ROUNDS):
        plans, _ = cluster.seed_plans_jit(
            key if i == 0 else jax.random.fold_in(key, i),  # round 0: the key the runs' DP used
            problem,
            best,
            s.cluster_seed,
            cluster.SEED_MOTION_SAMPLES,
            cluster.SCREEN_DETOURS,
            FINAL_DP_PLANS,
        )
        refined = refine_pool(problem, config, plans, FINAL_DP_PLANS, pool_refine_steps(s))
        pool = joined(pool, refined)
        if i == 0 and FINAL_FOLD_PLANS:
            key_fold = jax.random.fold_in(key, 99)
            for j in range(FINAL_FOLD_KEYS):  # j = 0: the first round's key
                key_j = key_fold if j == 0 else jax.random.fold_in(key_fold, j)
                pool = with_fold_plans(key_j, problem, config, pool, best, s)
        if i + 1 == FINAL_DP_ROUNDS:
            break  # no round after this one: nothing to compare for
        stack = joined(one_row(best), refined)
        energies, violations = (np.asarray(x) for x in pool_terms(problem, stack, config)[:2])
        first = int(np.argmin(np.asarray(constraint.order_key(energies, violations, config))))
        cleared = violations[first] <= constraint.FEASIBLE_VIOLATION < violations[0]
        faster = energies[first] < energies[0] - FINAL_DP_GAIN * abs(energies[0])
        idle = 0 if first != 0 and (cleared or faster) else idle + 1
        best = rows(stack, first)
        if idle >= FINAL_DP_PATIENCE:
            break
    return pool


def with_fold_plans(key, problem, config: GAConfig, pool, best, s: Settings):
    """`pool` followed by `fold_plans`' plans for `best`'s tour, then the same plans
    refined."""
    folds = fold_plans(key, problem, config, best, s, FOLD_PLANS_MAX)
    return pool if folds is None else joined(pool, *folds)


# At most this many fold plans (the DP's cheapest) are refined: all 2^(n - 1) signatures up
# to n = 4 joints, the cheapest 8 for longer arms.
FOLD_PLANS_MAX = 8


def fold_plans(key, problem, config: GAConfig, best, s: Settings, limit: int):
    """(plans, the same plans refined) or None: `cluster.fold_plans` for `best`'s tour, the
    cheapest cycle in each fold signature that has a candidate at every position, the `limit`
    cheapest of them (by the DP's cost)."""
    plans, costs = cluster.fold_plans_jit(
        key, problem, best, s.cluster_seed, cluster.SEED_MOTION_SAMPLES, cluster.SCREEN_DETOURS
    )
    costs = np.asarray(costs)
    found = np.flatnonzero(np.isfinite(costs))
    found = found[np.argsort(costs[found], kind="stable")][:limit]
    if found.size == 0:
        return None
    plans = rows(plans, np.sort(found))  # signature order, as before
    k = int(found.size)
    refined = refine_pool(problem, config, plans, k, pool_refine_steps(s))
    return plans, rows(refined, np.arange(k, 2 * k))


def top_individuals(state: GAState, k: int) -> Chromosome:
    """The best-ever individual followed by the k - 1 best of the final population (highest
    fitness first: lowest E with "penalty", constraint domination with "deb")."""
    order = jnp.argsort(-state.fitness, stable=True)[: max(k - 1, 0)]
    rest = take(state.population, order)
    best = as_rows(state.best)
    return jax.tree_util.tree_map(lambda b, r: jnp.concatenate([b, r])[:k], best, rest)


# top_individuals as one compiled program for the host loop (op by op it compiles some 20 small
# programs for every new population shape).
top_individuals_jit = jax.jit(top_individuals, static_argnums=1)
