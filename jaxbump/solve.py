"""`solve`: a scene to a verified Result, with `runs` successive GA runs (paper section 5.4).

Run k + 1 starts from a random population whose first `seeding_fraction` share is taken from
run k's best (the best-ever chromosome, then the best of its final population). When all runs
are done, the best distinct candidates (every run's best-ever and the best of its final
population) are checked by the exact checker, and the fastest one that is collision-free and
on every task point is returned (`choose`); if none is collision-free, the lowest-E one,
reported as such. With `[ga] cluster_seed` (the default) run k + 1 instead starts from a
cluster seed on a fixed tour (`_with_cluster_seed`: the DP's SEED_PLANS cheapest cycles and
the run's best). With `[ga] polish = K` (the default 16) the K fastest distinct candidates are
refined by gradient (`polish`) before the choice, and each run's before its cluster seed; before
the final polish, rounds of the DP on the best candidate so far (up to FINAL_DP_ROUNDS) give
FINAL_DP_PLANS cycles each, polished, that join the candidates (`_with_dp_plans`), with the
first round's cheapest cycle in every fold signature (FINAL_FOLD_PLANS, `_fold_plans`: one
posture family each), polished too; the refined ones join the candidates, and the exact
checker decides as for any other.
"""

from __future__ import annotations

import time
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from jaxbump import checkpoint as checkpoint_lib
from jaxbump import chromosome as chrom_lib
from jaxbump import cluster, ga, objective
from jaxbump.checker import Verification, missed_tasks, verify
from jaxbump.problem import Plan, make_problem
from jaxbump.result import Result
from jaxbump.scene import GA_KEYS, Scene, check_ga_table


class ObjectiveError(RuntimeError):
    """The objective of the best plan is NaN or infinite; nothing is written. The message names
    the term."""


def check_objective(scene: Scene, problem, plan: Plan, config: ga.GAConfig, where: str):
    """Raise ObjectiveError naming every term of E that is not finite for `plan`."""
    t = objective.terms(problem, plan)
    values = [
        ("cycle time tc (eq. 7)", t.cycle_time),
        ("Flat (eq. 5)", t.flatness),
        ("position error D (eq. 8)", t.position_error),
    ]
    if config.motion_samples:
        values.append(
            ("motion Flat", objective.motion_flatness(problem, plan, config.motion_samples))
        )
    bad = [f"{name} = {float(v)}" for name, v in values if not np.isfinite(float(v))]
    if not bad and np.isfinite(float(t.energy)):
        return
    if not bad:
        bad = [f"E (eq. 9) = {float(t.energy)} (the weighted sum overflows)"]
    raise ObjectiveError(
        f"{scene.name}: the objective is not finite {where}: {', '.join(bad)}; no result written "
        "(look for extreme magnitudes in the scene: joint_velocity, link_lengths, size)"
    )


# Each run's best individuals that join the candidates (`choose` checks them exactly, fastest
# first, until one is collision-free and on every task point): the fastest feasible plan of a
# run is often not its lowest E.
NUM_CANDIDATES = 32
# When the chosen plan collides (exact check), one more run with this many times the motion
# samples (at least 8 before, at most MAX_MOTION_SAMPLES after), seeded from the best candidates
# (0: no retry). Its generations count in the result's `generations`.
RETRY_MOTION_FACTOR = 2
MAX_MOTION_SAMPLES = 64


class Settings(NamedTuple):
    """Every [ga] value, presets resolved (see ga.PRESETS)."""

    population: int
    generations: int
    stall_generations: int
    crossover_rate: float
    mutation_rate: float
    seeding_fraction: float
    runs: int
    seed: int
    preset: str
    encoding: str
    selection: str
    mutation: str
    crossover: str
    elitism: int
    repair: str
    motion_samples: int
    mutation_sigma: float
    elbow_flip: bool
    two_opt: int
    islands: int
    migration_every: int
    migrants: int
    constraint: str
    violation_price: float
    euclidean_start: bool
    cluster_seed: int
    polish: int
    variant: str
    refine_every: int
    refine_top: int
    refine_steps: int
    refine_optimizer: str


def settings(scene: Scene, **overrides) -> Settings:
    """The scene's [ga] table with its preset filled in and `overrides` (not None) applied,
    each checked by the scene schema (SceneError, one line, on a bad value or unknown key)."""
    given = {k: v for k, v in scene.ga.items() if v is not None}
    overrides = {k: v for k, v in overrides.items() if v is not None}
    # the preset-only fields (selection, mutation, ...: not [ga] keys) pass as given
    internal = {k: v for k, v in overrides.items() if k in Settings._fields and k not in GA_KEYS}
    table = {k: v for k, v in overrides.items() if k not in internal}
    given.update(check_ga_table(table, "option", ""), **internal)
    values = dict(ga.PRESETS[given.get("preset", "default")])
    values.update(given)
    values.setdefault("preset", "default")
    if values["encoding"] != "keyed":
        # blocks and 2-opt's carried legs belong to task ids: keyed encoding only
        if values["crossover"] == "blocks":
            values["crossover"] = "one_point"
        values["two_opt"] = 0
    return Settings(**{f: values[f] for f in Settings._fields})


def config_of(scene: Scene, s: Settings) -> ga.GAConfig:
    return ga.GAConfig(
        population=s.population,
        num_intermediate=scene.intermediate,
        encoding=s.encoding,
        selection=s.selection,
        mutation=s.mutation,
        crossover=s.crossover,
        elitism=min(s.elitism, s.population // s.islands - 1),
        repair=s.repair == "ik",
        motion_samples=s.motion_samples,
        elbow_flip=s.elbow_flip,
        two_opt=s.two_opt,
        islands=s.islands,
        migration_every=s.migration_every,
        migrants=s.migrants,
        constraint=s.constraint,
        violation_price=s.violation_price,
        refine_every=s.refine_every if s.variant == "memetic" else 0,
        refine_top=s.refine_top,
        refine_steps=s.refine_steps,
    )


# The polish before the choice ([ga] polish = K candidates): POLISH_STEPS Adam steps
# (POLISH_SHORT_STEPS when the GA's generations are fewer) of the gradient refinement
# (gradient.refine) at POLISH_LEARNING_RATE (rad, decayed to a tenth).
# Measured on Scene II's ten default plans (session 10): 100 steps at 0.01 took them 4.2% down
# (median), 300 at 0.03 6.9%, 1000 at 0.003 7.3%.
POLISH_STEPS = 300
POLISH_SHORT_STEPS = 20
POLISH_LEARNING_RATE = 0.03
# The candidates the polish takes first: search violation at most this (10 x ga's
# FEASIBLE_VIOLATION: plans the exact checker finds clear can touch a bump's fringe).
POLISH_VIOLATION = 1e-3
# Polish every run's candidates before the cluster seed re-plans its best, too: the
# POLISH_BETWEEN_RUNS_K fastest (at most [ga] polish). Measured (session 12, seeds 0-9, 300
# generations): K = 4 against 16 took Scene II's median 4.455 -> 4.270 s and Scene III's
# 6.030 -> 5.664 s, worst 4.763 -> 4.763 and 6.467 -> 6.378, for 5-9 s less a solve.
POLISH_BETWEEN_RUNS = True
POLISH_BETWEEN_RUNS_K = 4
# The polish refines its K candidates POLISH_BATCH at a time (vmapped), so that one compiled
# refinement serves both polishes (K = 4 and 16), whatever K: 7 s less compilation a scene.
POLISH_BATCH = 4


# Steps of the final refinement of the ga+refine variant (its [ga] refine_steps is the memetic
# per-call budget; the final polish of one chromosome can afford many more).
FINAL_REFINE_STEPS = 300


class History(NamedTuple):
    """Per-generation figures over all runs, NumPy arrays of equal length."""

    wall_s: np.ndarray  # seconds since solve started (compilation included), per generation
    run: np.ndarray
    best_energy: np.ndarray
    mean_energy: np.ndarray
    cycle_time: np.ndarray


class Solution(NamedTuple):
    """result: what result.json holds. ga_result: for the ga+refine variant, the Result of the
    same GA run before refinement (its wall time stops there), else None."""

    result: Result
    plan: Plan
    verification: Verification
    history: History
    settings: Settings
    ga_result: Result | None = None


def _distinct(chroms: ga.Chromosome, energies):
    """Indices of distinct candidates (by tour and genes), in the order given."""
    seen, keep = set(), []
    leaves = [np.asarray(x) for x in chroms]
    for i in range(len(energies)):
        sig = b"".join(x[i].tobytes() for x in leaves)
        if sig not in seen:
            seen.add(sig)
            keep.append(i)
    return keep


def solve(
    scene: Scene,
    *,
    seed: int | None = None,
    population: int | None = None,
    generations: int | None = None,
    progress: bool = False,
    chunk: int = 25,
    tour=None,
    checkpoint=None,
    checkpoint_every: int = 4,
    resume=None,
    devices: int = 1,
    **overrides,
) -> Solution:
    """Solve a scene with the GA; every figure of the Result is from the exact checker or eq. 9.

    Keyword overrides take any [ga] key (preset, encoding, elitism, runs, ...). `tour` (1-based
    task ids) fixes the tour: the GA then searches the configurations only.
    `checkpoint` (a folder): save the loop's state there every `checkpoint_every` chunks
    (jaxbump/checkpoint.py). `resume` (a folder): continue from its newest checkpoint; the
    settings are the checkpoint's (any given here must equal them), and the Result equals that
    of an uninterrupted solve except `wall_time_s`, which adds the time spent before the stop.
    `devices`: shard the population over this many devices (ga.GAConfig.devices).
    """
    if checkpoint_every < 1:
        raise ValueError(f"checkpoint_every must be >= 1, got {checkpoint_every}")
    given = dict(seed=seed, population=population, generations=generations, **overrides)
    if resume is not None:
        saved = checkpoint_lib.read_settings(resume)
        _check_saved_settings(saved, settings(scene), resume)
        given = {**saved, **{k: v for k, v in given.items() if v is not None}}
    s = settings(scene, **given)
    config = config_of(scene, s)._replace(devices=devices)
    ga.check_config(config)
    if tour is not None:
        ids = np.asarray(tour, int) - 1
        if sorted(ids.tolist()) != list(range(scene.num_tasks)):
            raise ValueError(f"tour must be a permutation of 1..{scene.num_tasks}, got {tour}")
        tour = jnp.asarray(ids, jnp.int32)
    problem = make_problem(scene)
    params = ga.make_params(s.crossover_rate, s.mutation_rate, s.mutation_sigma, s.generations)
    # a fixed tour is a traced parameter: the runs with and without one share one program
    fixed_params = params._replace(free_tour=jnp.float32(0.0))
    base_params = params if tour is None else fixed_params  # the first run's, and the retry's
    fixed = None if tour is None else np.asarray(tour).tolist()
    starts = start_tours(scene, s) if tour is None else (tour, tour)
    ck = None
    if resume is not None:
        template = jax.eval_shape(
            lambda k: ga.init(k, problem, config, None, starts[0]), jax.random.key(0)
        )
        ck = checkpoint_lib.load(resume, problem=problem, settings=s, template=template, tour=fixed)
    # compiles the chunk `run` calls, and the first run's init (cached)
    ga.check_memory(problem, config, chunk, starts[0])
    key = jax.random.key(s.seed) if ck is None else ck.key
    first_run = 0 if ck is None else ck.run
    candidates = [] if ck is None or ck.candidates.tour.shape[0] == 0 else [ck.candidates]
    hist = {f: [] if ck is None else [ck.history[f]] for f in checkpoint_lib.HISTORY_FIELDS}
    total_generations = 0 if ck is None else ck.generations
    start = time.perf_counter() - (0.0 if ck is None else ck.elapsed_s)
    bar = _progress(scene, s) if progress else None
    seeds = None
    num_seeds = int(s.seeding_fraction * s.population)
    run_params, run_tour = base_params, tour
    for run in range(first_run, s.runs):
        resumed = ck is not None and run == ck.run
        key_run = None
        if not resumed:
            key, key_run = jax.random.split(key)
        state0 = ck.state if resumed else None
        if resumed and run > 0 and _cluster_seeding(s, tour):
            # the run after a cluster seed keeps the tour it was given (every individual's)
            run_params, run_tour = fixed_params, ck.state.best.tour
        bar_update = _bar_update(bar, scene, problem, config, run, s) if bar is not None else None
        mark = [0 if state0 is None else int(state0.generation), time.perf_counter() - start, 0]

        def on_chunk(
            state,
            metrics,
            run=run,
            key=key,
            mark=mark,
            bar_update=bar_update,
            done_before=total_generations,
        ):
            now = time.perf_counter() - start
            active = np.asarray(metrics.active)
            done = int(active.sum())
            hist["run"].append(np.full(done, run))
            hist["wall_s"].append(mark[1] + (now - mark[1]) * np.arange(1, done + 1) / done)
            for f in ("best_energy", "mean_energy", "cycle_time"):
                hist[f].append(np.asarray(getattr(metrics, f))[active])
            mark[:] = [int(state.generation), now, mark[2] + 1]
            if not np.isfinite(float(state.best_energy)):
                plan = chrom_lib.decode(problem, state.best, config.encoding)
                where = f"for every individual (run {run + 1}, generation {mark[0]})"
                check_objective(scene, problem, plan, config, where)
            if bar_update is not None:
                bar_update(state, metrics)
            if checkpoint is not None and mark[2] % checkpoint_every == 0:
                saved = _stack_candidates(candidates, state)
                checkpoint_lib.save(
                    checkpoint,
                    checkpoint_lib.Checkpoint(
                        run=run,
                        key=key,
                        state=state,
                        candidates=saved,
                        history={f: np.concatenate(v) for f, v in hist.items()},
                        generations=done_before,
                        elapsed_s=now,
                    ),
                    problem=problem,
                    settings=s,
                    tour=fixed,
                )

        state, _ = ga.run(
            key_run,
            problem,
            run_params,
            config,
            generations=s.generations,
            stall_generations=s.stall_generations,
            chunk=chunk,
            seeds=seeds,
            on_chunk=on_chunk,
            state=state0,
            start_tour=starts[min(run, 1)] if run_tour is None else run_tour,
        )
        total_generations += int(state.generation)
        candidates.append(ga.top_individuals(state, NUM_CANDIDATES))
        if _cluster_seeding(s, tour) and run + 1 < s.runs:
            key_seed = jax.random.fold_in(key, 1000 + run)  # the same after a resume
            if s.polish and POLISH_BETWEEN_RUNS:
                k = min(s.polish, POLISH_BETWEEN_RUNS_K)
                candidates[-1], best = _polished_best(
                    problem, config, candidates[-1], k, _polish_steps(s)
                )
                state = state._replace(best=best)
            seeds, run_tour = _with_cluster_seed(
                key_seed, problem, config, state, s, min(SEED_PLANS, s.population - 1)
            )
            run_params = fixed_params
        elif num_seeds > 0 and run + 1 < s.runs:
            seeds = ga.top_individuals(state, num_seeds)
    if bar is not None:
        bar.close()
    pool = _joined(*candidates)
    if s.polish and FINAL_DP_PLANS and _cluster_seeding(s, tour) and s.runs > 1:
        pool = _with_dp_plans(jax.random.fold_in(key, 2000), problem, config, pool, s)
    if s.polish:
        pool = polish(problem, config, pool, s.polish, _polish_steps(s))
    plan, check, index = choose(scene, problem, config, pool)
    runs_done = s.runs
    if not check.collision_free and RETRY_MOTION_FACTOR and s.preset != "paper":
        # Before giving up: one more run, as long as one of the others, that samples every move
        # RETRY_MOTION_FACTOR times as densely, seeded from the best candidates.
        key, key_retry = jax.random.split(key)
        denser = RETRY_MOTION_FACTOR * max(config.motion_samples, 8)
        retry = config._replace(motion_samples=min(MAX_MOTION_SAMPLES, denser))
        energies, violations, _ = _pool_terms(problem, pool, config)
        best_first = jnp.argsort(ga.order_key(energies, violations, config))
        k = min(max(num_seeds, 1), pool.tour.shape[0])
        state, _ = ga.run(
            key_retry,
            problem,
            base_params,
            retry,
            generations=s.generations,
            stall_generations=s.stall_generations,
            chunk=chunk,
            seeds=ga.take(pool, best_first[:k]),
            start_tour=tour,
        )
        total_generations += int(state.generation)
        runs_done += 1
        pool = _joined(pool, ga.top_individuals(state, NUM_CANDIDATES))
        plan, check, index = choose(scene, problem, retry, pool)
    check_objective(scene, problem, plan, config, "for the plan found")
    counts = dict(
        generations=total_generations,
        evaluations=s.population * (total_generations + runs_done),
        seed=s.seed,
    )
    info, ga_result = {}, None
    if s.variant != "ga":
        info["variant"] = s.variant
    if s.variant == "ga+refine":
        wall_ga = time.perf_counter() - start
        ga_result = make_result(scene, problem, plan, check, wall_time_s=wall_ga, **counts)
        plan, check, info["refinement"] = _final_refine(
            scene, problem, config, s, ga.take(pool, index), plan, check
        )
        eq9 = config._replace(motion_samples=0)  # the refined plan is judged by eq. 9
        check_objective(scene, problem, plan, eq9, "after refinement")
    elif s.variant == "memetic":
        info.update(memetic_info(s))
    wall = time.perf_counter() - start
    result = make_result(scene, problem, plan, check, wall_time_s=wall, **counts, **info)
    hist = History(**{f: np.concatenate(v) for f, v in hist.items()})
    return Solution(result, plan, check, hist, s, ga_result)


def _cluster_seeding(s: Settings, tour) -> bool:
    """Whether runs after the first start from a cluster seed on a fixed tour (the keyed
    encoding, the tour not given by the caller)."""
    return bool(s.cluster_seed) and s.encoding == "keyed" and tour is None


# How many of the cluster DP's cheapest cycles (each through a different candidate at tour
# position 0, `cluster.seed_plans`) seed the next run, beside the run's best moved onto the tour
# (at most population - 1). The DP costs its legs with sampled detours, so its cheapest cycle
# is not always the basin that ends fastest once the GA and the polish have worked on it: the
# next run compares eight. Measured with FINAL_DP_PLANS = 8 (session 13, README): Scene II
# seeds 0-9 median / worst 4.325 / 4.763 -> 4.015 / 4.365 s.
SEED_PLANS = 8


def _with_cluster_seed(key, problem, config: ga.GAConfig, state, s: Settings, top: int = 1):
    """(seeds, tour) for the next run. The run's best tour and the other screened tours
    (cluster.screened_tours: every tour up to M = 7, else 2-opt and or-opt neighbours) are
    costed (cluster.screen_tours); on each of the cluster.SCREEN_FINALISTS cheapest the best
    individual is re-planned by the cluster DP (cluster.seed_plans, [ga] cluster_seed coherent
    candidates per task plus its own, legs with detours and its own offsets), and the finalist
    whose cheapest plan the DP costs least is the tour. Seeds: the DP's `top` cheapest cycles
    there (each through another candidate at tour position 0: other basins for the next run to
    compare, not only the one the DP's sampled legs cost least), the best individual itself
    moved onto the tour and, with SEED_FOLD_PLANS, the polished fold plans (`_fold_plans`: one
    posture family each, for the run to finish what the polish starts), as many as the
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
    seeds = _joined(planned, ga.as_rows(moved))
    room = s.population - seeds.tour.shape[0]
    if SEED_FOLD_PLANS and room > 0:
        folds = _fold_plans(jax.random.fold_in(key_plan, 99), problem, config, moved, s, room)
        if folds is not None:
            seeds = _joined(seeds, folds[1])
    return seeds, tour


# Before the final polish of a solve whose runs were cluster-seeded (runs >= 2, the tour not
# fixed): rounds of the same DP on the best candidate's tour (`cluster.seed_plans`, [ga]
# cluster_seed candidates per task; the seeds' compiled program), its FINAL_DP_PLANS cheapest
# cycles each polished and joined to the candidates (0: none). Round i > 0 starts from the best
# so far (the search's order) with new coherent candidates and detours, a basin hop that keeps
# what it finds; up to FINAL_DP_ROUNDS rounds, stopping after FINAL_DP_PATIENCE in a row that
# find nothing better (E lower by FINAL_DP_GAIN of itself, or feasible where the best was not).
# Measured (README, session 14), Scene II seeds 0-9 in the solve: one round (session 13) six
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
# one posture family each, 2^(n - 1)), polished and joined: the other basins on the same tour,
# which the DP's cheapest cycles overall never reach. Measured in the solve, seeds 0-9 (README,
# sessions 14-15): Scene II median / worst 4.015 / 4.365 -> 3.897 / 4.362 s, Scene III
# 5.568 / 6.125 -> 5.535 / 5.869 s, none of the 20 worse by more than 0.02%; +10-20 s a solve.
FINAL_FOLD_PLANS = True
# Fold plans from this many keys (other coherent candidates and detours each): what the polish
# makes of a family's plan depends on them. Offline on session 15's Scene II pools (README
# "Session 15"), two keys: worst seed 4.363 -> 4.144 s, median unchanged, +15-25 s a solve.
FINAL_FOLD_KEYS = 1
# The same fold plans, polished, seed every cluster-seeded run after the first too
# (`_with_cluster_seed`), so that the run's generations finish the posture families the polish
# starts, instead of only the final polish.
SEED_FOLD_PLANS = False


def _with_dp_plans(key, problem, config: ga.GAConfig, pool: ga.Chromosome, s: Settings):
    """`pool` followed by each round's 2 FINAL_DP_PLANS rows (the DP's plans, then the same
    plans polished, `polish`): basins that no run's population settled in, compared after the
    same polish as the GA's own. Round i re-plans the best candidate so far."""
    best = _search_best(problem, config, pool)
    idle = 0
    for i in range(FINAL_DP_ROUNDS):
        plans, _ = cluster.seed_plans_jit(
            key if i == 0 else jax.random.fold_in(key, i),  # one round: session 13's plans
            problem,
            best,
            s.cluster_seed,
            cluster.SEED_MOTION_SAMPLES,
            cluster.SCREEN_DETOURS,
            FINAL_DP_PLANS,
        )
        polished = polish(problem, config, plans, FINAL_DP_PLANS, _polish_steps(s))
        pool = _joined(pool, polished)
        if i == 0 and FINAL_FOLD_PLANS:
            key_fold = jax.random.fold_in(key, 99)
            for j in range(FINAL_FOLD_KEYS):  # j = 0: session 15's plans
                key_j = key_fold if j == 0 else jax.random.fold_in(key_fold, j)
                pool = _with_fold_plans(key_j, problem, config, pool, best, s)
        if i + 1 == FINAL_DP_ROUNDS:
            break  # no round after this one: nothing to compare for
        rows = _joined(ga.as_rows(best), polished)
        energies, violations = (np.asarray(x) for x in _pool_terms(problem, rows, config)[:2])
        first = int(np.argmin(np.asarray(ga.order_key(energies, violations, config))))
        cleared = violations[first] <= ga.FEASIBLE_VIOLATION < violations[0]
        faster = energies[first] < energies[0] - FINAL_DP_GAIN * abs(energies[0])
        idle = 0 if first != 0 and (cleared or faster) else idle + 1
        best = ga.take(rows, first)
        if idle >= FINAL_DP_PATIENCE:
            break
    return pool


def _with_fold_plans(key, problem, config: ga.GAConfig, pool, best, s: Settings):
    """`pool` followed by `_fold_plans`' plans for `best`'s tour, then the same plans
    polished."""
    folds = _fold_plans(key, problem, config, best, s, FOLD_PLANS_MAX)
    return pool if folds is None else _joined(pool, *folds)


# At most this many fold plans (the DP's cheapest) are polished: all 2^(n - 1) signatures up
# to n = 4 joints, the cheapest 8 for longer arms.
FOLD_PLANS_MAX = 8


def _fold_plans(key, problem, config: ga.GAConfig, best, s: Settings, limit: int):
    """(plans, the same plans polished) or None: `cluster.fold_plans` for `best`'s tour, the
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
    plans = ga.take(plans, jnp.asarray(np.sort(found)))  # signature order, as before
    k = int(found.size)
    polished = polish(problem, config, plans, k, _polish_steps(s))
    return plans, ga.take(polished, jnp.arange(k, 2 * k))


def _joined(*stacks: ga.Chromosome) -> ga.Chromosome:
    """Stacks of chromosomes (a leading axis each), one after the other."""
    return jax.tree_util.tree_map(lambda *x: jnp.concatenate(x), *stacks)


def _polish_steps(s: Settings) -> int:
    """POLISH_STEPS, or POLISH_SHORT_STEPS when the GA runs fewer generations than that: a
    short search gets a short polish (a quick look at 10 generations should not wait for 300
    steps of 16 refinements). Two lengths, so two compiled programs at most per scene."""
    return POLISH_STEPS if s.generations >= POLISH_STEPS else POLISH_SHORT_STEPS


def polish(problem, config: ga.GAConfig, pool: ga.Chromosome, k: int, steps: int = POLISH_STEPS):
    """`pool` followed by k of its candidates refined by gradient for their tours
    (gradient.refine: `steps` Adam steps on the smooth surrogate of the search energy,
    tips kept on their points, the best iterate by the true search energy). The k are the
    fastest distinct ones (eq. 7 cycle time) among those the search finds collision-free
    (violation <= POLISH_VIOLATION), then the fastest of the rest: the choice is by cycle time,
    and E can rank a slower plan first (see `choose`). `choose` then checks the polished ones
    exactly like any other candidate, so a polished plan that collides is never returned.
    Refined POLISH_BATCH at a time, vmapped (one compiled program whatever k; fewer distinct
    candidates than k repeat)."""
    from jaxbump.gradient import refine

    energies, violations, times = (np.asarray(x) for x in _pool_terms(problem, pool, config))
    ok = np.isfinite(energies) & np.isfinite(times)
    if not ok.any():
        return pool
    order = np.lexsort((times, violations > POLISH_VIOLATION))
    order = order[ok[order]]
    order = order[_distinct(jax.tree_util.tree_map(lambda x: np.asarray(x)[order], pool), order)]
    batches = -(-k // POLISH_BATCH)
    chosen = np.resize(order[:k], batches * POLISH_BATCH)
    rconfig = ga.refine_config(config)._replace(steps=steps, learning_rate=POLISH_LEARNING_RATE)
    refined = [
        refine(problem, ga.take(pool, jnp.asarray(part)), rconfig).chromosome
        for part in np.split(chosen, batches)
    ]
    return jax.tree_util.tree_map(
        lambda a, *b: jnp.concatenate([a, *b])[: a.shape[0] + k], pool, *refined
    )


def _polished_best(problem, config: ga.GAConfig, top: ga.Chromosome, k: int, steps: int):
    """(top and k polished candidates, the best of them in the search's order): a run's
    candidates polished before the cluster seed re-plans its best (`polish`)."""
    pool = polish(problem, config, top, k, steps)
    return pool, _search_best(problem, config, pool)


def _search_best(problem, config: ga.GAConfig, pool: ga.Chromosome) -> ga.Chromosome:
    """The first candidate of `pool` in the search's order (E, or constraint domination)."""
    energies, violations, _ = _pool_terms(problem, pool, config)
    return ga.take(pool, int(np.argmin(np.asarray(ga.order_key(energies, violations, config)))))


def _terms_and_time(problem, chrom: ga.Chromosome, config: ga.GAConfig):
    """(search E, violation, eq. 7 cycle time) of one chromosome (one decode once jitted)."""
    plan = chrom_lib.decode(problem, chrom, config.encoding)
    return *ga.search_terms(problem, chrom, config), objective.cycle_time(problem, plan)


_terms_batch = jax.jit(jax.vmap(_terms_and_time, in_axes=(None, 0, None)), static_argnums=2)
# Candidates evaluated per call of `_pool_terms`' one compiled program: pools of every size (a
# run's 32, 48 with its polished ones, all runs' at the end) share it.
TERMS_BATCH = 16


def _pool_terms(problem, pool: ga.Chromosome, config: ga.GAConfig):
    """(search E (k,), violation (k,), eq. 7 cycle time (k,)) of a pool of k candidates, in
    batches of TERMS_BATCH (the last one padded with copies of the last candidate)."""
    size = pool.tour.shape[0]
    idx = np.minimum(np.arange(size + (-size % TERMS_BATCH)), size - 1)
    parts = [
        _terms_batch(problem, ga.take(pool, jnp.asarray(idx[i : i + TERMS_BATCH])), config)
        for i in range(0, idx.size, TERMS_BATCH)
    ]
    return tuple(jnp.concatenate(x)[:size] for x in zip(*parts, strict=True))


def start_tours(scene: Scene, s: Settings):
    """(first run's, later runs') `start_tour` arrays for ga.init: with euclidean_start the
    first run's population all starts on the shortest Euclidean tour (baseline.euclidean_tour),
    so the joint search begins where the decoupled one does and goes on from there; later runs
    (and every run without the option) start on random tours (-1s)."""
    from jaxbump.baseline import euclidean_tour

    none = jnp.full((scene.num_tasks,), -1, jnp.int32)
    if not s.euclidean_start:
        return none, none
    return jnp.asarray(np.asarray(euclidean_tour(scene)) - 1, jnp.int32), none


def choose(scene: Scene, problem, config: ga.GAConfig, pool: ga.Chromosome):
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
    energies, violations, times = (np.asarray(x) for x in _pool_terms(problem, pool, config))
    keys = np.asarray(ga.order_key(jnp.asarray(energies), jnp.asarray(violations), config))
    order = np.argsort(keys, kind="stable")
    order = order[np.isfinite(energies[order])] if np.isfinite(energies).any() else order
    order = order[_distinct(jax.tree_util.tree_map(lambda x: np.asarray(x)[order], pool), order)]
    times = np.where(np.isfinite(times[order]), times[order], np.inf)
    checked, first_free = {}, None
    for i in order[np.argsort(times, kind="stable")]:
        plan = chrom_lib.decode(problem, ga.take(pool, i), config.encoding)
        checked[i] = (plan, verify(scene, plan), i)
        if not checked[i][1].collision_free:
            continue
        if not missed_tasks(scene, plan, checked[i][1]):
            return checked[i]
        first_free = first_free or checked[i]
    return first_free or checked[order[0]]


def memetic_info(s: Settings) -> dict:
    """What a memetic Result says about its refinement."""
    return {
        "variant": "memetic",
        "refinement": f"memetic: best {s.refine_top} refined every {s.refine_every} generations",
    }


def _check_saved_settings(saved: dict, base: Settings, folder) -> None:
    """A checkpoint's settings must name every Settings field with a value of its type (they
    are compared in full, with the scene's fingerprint, when the checkpoint is loaded)."""
    for field in Settings._fields:
        want = type(getattr(base, field))
        value = saved.get(field)
        ok = isinstance(value, want) and not (want is not bool and isinstance(value, bool))
        if want is float and isinstance(value, int) and not isinstance(value, bool):
            ok = True
        if not ok:
            raise checkpoint_lib.CheckpointError(
                f"{checkpoint_lib.latest(folder)}: settings: {field}: expected "
                f"{want.__name__}, got {value!r}"
            )


def _stack_candidates(candidates, state):
    """The finished runs' best individuals as one Chromosome (k,), k = 0 before the first."""
    if candidates:
        return _joined(*candidates)
    return ga.take(ga.as_rows(state.best), slice(0, 0))


def _final_refine(scene, problem, config, s: Settings, chrom, plan, check):
    """The ga+refine variant: refine the chosen chromosome; keep the refined plan only if the
    exact checker finds it collision-free (when the unrefined one was) and its eq. 9 E is not
    higher. Returns (plan, check, what happened)."""
    from jaxbump.gradient import refine

    rconfig = ga.refine_config(config)._replace(
        steps=FINAL_REFINE_STEPS, optimizer=s.refine_optimizer
    )
    out = refine(problem, ga.as_rows(chrom), rconfig)
    new_plan = chrom_lib.decode(problem, ga.take(out.chromosome, 0), config.encoding)
    old_e = float(objective.energy(problem, plan))
    new_e = float(objective.energy(problem, new_plan))
    new_check = verify(scene, new_plan)
    if check.collision_free and not new_check.collision_free:
        return plan, check, "rejected: the refined plan collides (exact check); GA plan kept"
    if not new_e <= old_e and not (new_check.collision_free and not check.collision_free):
        return plan, check, f"rejected: refined E {new_e:.6g} > GA E {old_e:.6g}; GA plan kept"
    if new_e == old_e:
        return plan, check, "no change: no refined iterate was better; GA plan kept"
    return new_plan, new_check, f"accepted: E {old_e:.6g} -> {new_e:.6g}"


def make_result(scene, problem, plan: Plan, check: Verification, **info) -> Result:
    """A Result from a Plan: eq. 5-9 terms in float32 as the optimizer sees them, the rest from
    the exact check."""
    terms = objective.terms(problem, plan)
    return Result(
        scene=scene.name,
        tour=[int(t) + 1 for t in np.asarray(plan.tour)],
        task_configs=np.asarray(plan.task_configs, float).tolist(),
        intermediate_configs=np.asarray(plan.intermediate_configs, float).tolist(),
        cycle_time=float(terms.cycle_time),
        flat=float(terms.flatness),
        position_error=float(terms.position_error),
        max_position_error=check.max_position_error,
        objective=float(terms.energy),
        collision_free=check.collision_free,
        min_clearance=check.min_clearance,
        generations=int(info["generations"]),
        evaluations=int(info["evaluations"]),
        wall_time_s=round(float(info["wall_time_s"]), 3),
        seed=int(info["seed"]),
        variant=info.get("variant"),
        refinement=info.get("refinement"),
    )


def _progress(scene, s: Settings):
    from tqdm.auto import tqdm

    return tqdm(
        total=s.generations * s.runs,
        desc=f"{scene.name}",
        unit="gen",
        dynamic_ncols=True,
        leave=True,
    )


def _bar_update(bar, scene, problem, config, run, s: Settings):
    """A callback that moves the bar and shows best E, cycle time and the exact feasibility of
    the current best (checked only when the best changed)."""
    cache = {}
    offset = run * s.generations

    def update(state, metrics):
        done = int(state.generation)
        bar.n = offset + done
        key = float(state.best_energy)
        if key not in cache:
            plan = chrom_lib.decode(problem, state.best, config.encoding)
            cache.clear()
            cache[key] = verify(scene, plan).collision_free
        bar.set_postfix(
            run=run + 1,
            E=f"{key:.4g}",
            tc=f"{float(metrics.cycle_time[-1]):.3f}s",
            feasible="yes" if cache[key] else "no",
        )
        bar.refresh()

    return update
