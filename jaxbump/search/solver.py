"""`solve`: a scene to a verified Result, read top to bottom: settings (settings.py), the
successive GA runs (runs.py), the candidate pool (pool.py: every run's best, the cluster DP's
and fold plans, the refinement), the choice (pool.choose, by the exact checker; one retry run
with denser motion samples when every candidate collides), the result (eq. 5-9 terms and the
exact check), refined by gradient for the ga+refine variant.
"""

from __future__ import annotations

import time
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from jaxbump.evolution import constraint, ga, memetic, memory
from jaxbump.evolution import settings as settings_lib
from jaxbump.evolution.settings import Settings
from jaxbump.model import chromosome as chrom_lib
from jaxbump.model import objective
from jaxbump.model.checker import Verification, missed_tasks, verify
from jaxbump.search import checkpoint as checkpoint_lib
from jaxbump.search import discrete, layered
from jaxbump.search import history as history_lib
from jaxbump.search import pool as cand
from jaxbump.search import roadmap as roadmap_lib
from jaxbump.search import runs as runs_lib
from jaxbump.search.guard import check_objective
from jaxbump.search.history import History, Stage
from jaxbump.search.pool import choose
from jaxbump.search.result import Result
from jaxbump.world.problem import Plan, make_problem
from jaxbump.world.scene import Scene


class Solution(NamedTuple):
    """result: what result.json holds. history: the GA's generations; stages: what each
    stage after the runs left (the anytime view; history.csv holds both). ga_result: for the
    ga+refine variant, the Result of the same GA run before refinement (its wall time stops
    there), else None."""

    result: Result
    plan: Plan
    verification: Verification
    history: History
    settings: Settings
    ga_result: Result | None = None
    stages: tuple[Stage, ...] = ()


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
    (jaxbump/search/checkpoint.py). `resume` (a folder): continue from its newest checkpoint; the
    settings are the checkpoint's (any given here must equal them), and the Result equals that
    of an uninterrupted solve except `wall_time_s`, which adds the time spent before the stop.
    `devices`: shard the population over this many devices (ga.GAConfig.devices).
    """
    if checkpoint_every < 1:
        raise ValueError(f"checkpoint_every must be >= 1, got {checkpoint_every}")
    given = dict(seed=seed, population=population, generations=generations, **overrides)
    s, config, params = _settings(scene, resume, devices, given)
    ids = _tour_ids(scene, tour)
    j = runs_lib.job(scene, make_problem(scene), s, config, params, ids, chunk)
    ck = None if resume is None else runs_lib.load_checkpoint(resume, j)
    # compiles the chunk `run` calls, and the first run's init (cached)
    memory.check_memory(j.problem, config, chunk, j.starts[0])
    runs = runs_lib.run_all(
        j, ck, progress=progress, checkpoint=checkpoint, checkpoint_every=checkpoint_every
    )
    return finish(j, runs)


def finish(j: runs_lib.Job, runs: runs_lib.Runs, where: str = "for the plan found") -> Solution:
    """What a solve does after its GA runs (`solve`; a sweep's every run, after its batch's
    runs): the final pool (`_final_pool`), the exact choice, the retry when every candidate
    collides, and the Solution. `where`: how a non-finite objective names the plan."""
    scene, s, config = j.scene, j.settings, j.config
    pool, stages = _final_pool(runs, j)
    plan, check, index = choose(scene, j.problem, config, pool)
    generations, runs_done = runs.generations, s.runs
    if not check.collision_free and s.retry_motion_factor and s.preset != "paper":
        since, before = pool.tour.shape[0], stages[-1].cycle_time
        plan, check, index, pool, more = _retry(runs.key, j, pool)
        generations, runs_done = generations + more, runs_done + 1
        stages.append(_stage("retry", j, runs, pool, since, before, 0, generations, runs_done))
    check_objective(scene, j.problem, plan, config, where)
    counts = dict(
        generations=generations,
        evaluations=s.population * (generations + runs_done),
        seed=s.seed,
    )
    sol = _solution(j, runs, plan, check, cand.rows(pool, int(index)), counts)
    r = sol.result
    choice = Stage("choice", r.wall_time_s, generations, r.evaluations, r.cycle_time)
    return sol._replace(stages=(*stages, choice))


def _settings(scene: Scene, resume, devices: int, given: dict):
    """settings.resolve, with a checkpoint's settings (checked) under the given ones."""
    if resume is not None:
        saved = checkpoint_lib.read_settings(resume)
        _check_saved_settings(saved, settings_lib.of_scene(scene), resume)
        given = {**saved, **{k: v for k, v in given.items() if v is not None}}
    return settings_lib.resolve(scene, devices=devices, **given)


def _tour_ids(scene: Scene, tour):
    """A caller's fixed tour (1-based ids) as (M,) int32 0-based, or None."""
    if tour is None:
        return None
    ids = np.asarray(tour, int) - 1
    if sorted(ids.tolist()) != list(range(scene.num_tasks)):
        raise ValueError(f"tour must be a permutation of 1..{scene.num_tasks}, got {tour}")
    return jnp.asarray(ids, jnp.int32)


def _final_pool(runs: runs_lib.Runs, j: runs_lib.Job):
    """(pool, stages): every run's candidates, the DP's and fold plans for the best
    (cluster-seeded runs), the fastest refined; then the roadmap's plans, refined apart ([ga]
    roadmap > 0, the tour not fixed), and the layered descent's plans of the pool's fastest
    tours ([ga] descent > 0). They join last, so they take no place among the candidates
    refined before them: with the roadmap or the descent a solve's pool holds every candidate
    it holds without. `stages`: a `Stage` after the runs and after each stage that ran."""
    s, problem, config = j.settings, j.problem, j.config
    pool = cand.joined(*runs.candidates)
    stages = [_stage("runs", j, runs, pool, 0, float("nan"))]

    def mark(name, since, certified=0):  # the pool only grows: only its new rows are costed
        stages.append(_stage(name, j, runs, pool, since, stages[-1].cycle_time, certified))

    final_dp = s.refine_pool and s.final_dp_plans and cand.cluster_seeding(s, j.tour)
    final_dp = final_dp and s.runs > 1
    runs_best = cand.search_best(problem, config, pool) if final_dp else None
    if s.mirror_plans and s.refine_pool:
        since = pool.tour.shape[0]
        pool = cand.joined(pool, cand.mirror_plans(j.scene, problem, config, pool, s))
        mark("mirror", since)

    if final_dp:
        # A reflection that becomes the pool's best may lie in a basin where the DP's plans
        # refine worse than those of the runs' best: the DP plans from both.
        since, key = pool.tour.shape[0], jax.random.fold_in(runs.key, 2000)
        best = cand.search_best(problem, config, pool)
        pool = cand.with_dp_plans(key, problem, config, pool, s, best)
        if not _same(best, runs_best):
            pool = cand.with_dp_plans(key, problem, config, pool, s, runs_best)
        mark("final_dp", since)
    if s.refine_pool:
        since = pool.tour.shape[0]
        pool = cand.refine_pool(problem, config, pool, s.refine_pool, cand.refinement_of(s))
        mark("refine_pool", since)
    if s.roadmap and j.tour is None:
        plans, certified = _roadmap_plans(jax.random.fold_in(runs.key, 3000), j, pool)
        since = pool.tour.shape[0]
        pool = cand.joined(pool, plans)
        mark("roadmap", since, certified)
    if s.descent and s.descent_rounds:
        since = pool.tour.shape[0]
        pool = cand.joined(pool, _descent_plans(jax.random.fold_in(runs.key, 4000), j, pool))
        mark("descent", since, pool.tour.shape[0] - since)
    return pool, stages


def _same(a, b) -> bool:
    """Whether two pytrees of arrays hold the same values."""
    left, right = jax.tree.leaves(a), jax.tree.leaves(b)
    return len(left) == len(right) and all(
        np.array_equal(x, y) for x, y in zip(left, right, strict=True)
    )


def _stage(
    name: str,
    j: runs_lib.Job,
    runs: runs_lib.Runs,
    pool,
    since: int,
    before: float,
    certified: int = 0,
    generations=None,
    done=None,
):
    """The `Stage` a pool shows now, from its rows `since` on (those before showed `before`):
    the fastest candidate of search violation at most [ga] refine_pool_violation or among the
    first `certified` new rows (plans the stage certified free, which a bump's fringe can
    show a violation on; NaN if none), the wall time since the solve started, and the GA's
    generations and evaluations (the runs', unless given)."""
    s = j.settings
    fastest = before
    if pool.tour.shape[0] > since:
        new = cand.rows(pool, slice(since, None))
        _, violations, times = (np.asarray(x) for x in cand.pool_terms(j.problem, new, j.config))
        clear = violations <= s.refine_pool_violation
        clear[:certified] = True
        clear &= np.isfinite(times)
        if clear.any():
            fastest = float(np.fmin(before, times[clear].min()))
    generations = runs.generations if generations is None else generations
    evaluations = s.population * (generations + (s.runs if done is None else done))
    wall = time.perf_counter() - runs.start
    return Stage(name, wall, generations, evaluations, fastest)


def _descent_plans(key, j: runs_lib.Job, pool):
    """The layered descent (jaxbump.search.layered) of the pool's `descent` fastest distinct
    tours, each from its fastest candidate with the least violation, as chromosomes in the
    solve's encoding (only those that found a certified cycle)."""
    s, problem, config = j.settings, j.problem, j.config
    order, times = cand.fastest_first(problem, config, pool, s.refine_pool_violation)
    tours = np.asarray(pool.tour)[order]
    picks = order[discrete.distinct_tours(tours, times[order], s.descent)]
    if not picks.size:
        return cand.rows(pool, np.zeros(0, int))
    plans = jax.vmap(lambda c: chrom_lib.decode(problem, c, config.encoding))(
        cand.rows(pool, np.asarray(picks))
    )
    obs = roadmap_lib.obstacles_of(j.scene)
    found = layered.descend(
        key,
        problem,
        obs,
        plans.tour,
        plans.task_configs,
        plans.intermediate_configs,
        layered.settings_of(s),
    )
    keep = np.flatnonzero(np.isfinite(found.times))
    chroms = []
    for i in keep:
        tour = np.asarray(plans.tour[i])
        task, inter = np.zeros_like(found.task[i]), np.zeros_like(found.inter[i])
        task[tour], inter[tour] = found.task[i], found.inter[i]
        chroms.append(discrete.keyed(problem, tour, task, inter))
    if not chroms:
        return cand.rows(pool, np.zeros(0, int))
    stack = jax.tree_util.tree_map(lambda *x: jnp.stack(x), *chroms)
    return discrete.in_encoding(problem, stack, config.encoding)


def known_free_time(scene: Scene, problem, config, pool) -> float:
    """s: the eq. 7 cycle time of the plan a solve would return from `pool` now (`choose`), if
    the exact checker finds it collision-free and on every task point; inf otherwise."""
    plan, check, _ = choose(scene, problem, config, pool)
    if not check.collision_free or missed_tasks(scene, plan, check):
        return float("inf")
    return float(objective.cycle_time(problem, plan))


def _roadmap_plans(key, j: runs_lib.Job, pool):
    """(plans, k): the roadmap's k certified plans (jaxbump.search.discrete) in the solve's
    encoding, then their gradient refinements when the solve refines (refine_pool > 0):
    refined apart, since the pool's refinement ranks by the surface's violation, which a
    certified plan close to an obstacle's bump can still show. An empty stack when the roadmap
    holds no cycle. The roadmap certifies only the edges of cycles up to [ga] roadmap_slack
    slower than the plan the pool holds now (`known_free_time`). When the pool holds none that
    is free and on its points, a probe roadmap ([ga] roadmap_probe candidates a task,
    roadmap_probe_vias vias, every edge certified) comes first: its plans join, and the bound
    is the plan the pool holds then; the full roadmap unpruned costs minutes on such scenes."""
    s, problem, config = j.settings, j.problem, j.config
    rs = discrete.settings_of(s)
    free = known_free_time(j.scene, problem, config, pool)
    found = []
    if not np.isfinite(free) and s.roadmap_probe:
        probe = rs._replace(
            candidates=min(s.roadmap_probe, rs.candidates), vias=min(s.roadmap_probe_vias, rs.vias)
        )
        found.append(_certified_plans(jax.random.fold_in(key, 1), j, probe, np.inf))
        free = known_free_time(j.scene, problem, config, cand.joined(pool, *found[0]))
    found.insert(0, _certified_plans(key, j, rs, (1 + s.roadmap_slack) * free))
    certified = [c for c, _ in found]
    count = sum(c.tour.shape[0] for c in certified)
    return cand.joined(*certified, *(r for _, r in found)), count


def _certified_plans(key, j: runs_lib.Job, rs: discrete.RoadmapSettings, upper: float):
    """(certified, refined): one roadmap's certified plans in the solve's encoding, and their
    gradient refinements when the solve refines (refine_pool > 0; else an empty stack)."""
    s, problem, config = j.settings, j.problem, j.config
    found = discrete.discrete_plans(key, j.scene, problem, rs, upper)
    plans = discrete.in_encoding(problem, found.plans, config.encoding)
    k = found.times.size
    if not (s.refine_pool and k):
        return plans, cand.rows(plans, np.zeros(0, int))
    refined = cand.refine_pool(problem, config, plans, k, cand.refinement_of(s))
    return plans, cand.rows(refined, slice(k, None))


def _retry(key, j: runs_lib.Job, pool):
    """Before giving up ([ga] retry_motion_factor > 0, not the paper's preset): one more run, as
    long as one of the others, that samples every move retry_motion_factor times as densely (at
    least 8 before, at most retry_motion_samples after), seeded from the best candidates. Its
    generations count in the result's `generations`. Returns (plan, check, index, the pool with
    its candidates, its generations)."""
    s, problem, config = j.settings, j.problem, j.config
    key, key_retry = jax.random.split(key)
    denser = s.retry_motion_factor * max(config.motion_samples, 8)
    retry = config._replace(motion_samples=min(s.retry_motion_samples, denser))
    energies, violations, _ = cand.pool_terms(problem, pool, config)
    best_first = jnp.argsort(constraint.order_key(energies, violations, config))
    num_seeds = int(s.seeding_fraction * s.population)
    k = min(max(num_seeds, 1), pool.tour.shape[0])
    state, _ = ga.run(
        key_retry,
        problem,
        runs_lib.first_params(j),
        retry,
        generations=s.generations,
        stall_generations=s.stall_generations,
        chunk=j.chunk,
        seeds=cand.rows(pool, best_first[:k]),
        start_tour=j.tour,
    )
    pool = cand.joined(pool, cand.top_individuals_jit(state, s.candidates))
    plan, check, index = choose(j.scene, problem, retry, pool)
    return plan, check, index, pool, int(state.generation)


def _solution(j: runs_lib.Job, runs: runs_lib.Runs, plan, check, chosen, counts) -> Solution:
    """The Result (refined by gradient for ga+refine, `_final_refine`) and the Solution."""
    scene, problem, s, config = j.scene, j.problem, j.settings, j.config
    info, ga_result = {}, None
    if s.variant != "ga":
        info["variant"] = s.variant
    if s.variant == "ga+refine":
        wall_ga = time.perf_counter() - runs.start
        ga_result = make_result(scene, problem, plan, check, wall_time_s=wall_ga, **counts)
        plan, check, info["refinement"] = _final_refine(
            scene, problem, config, s, chosen, plan, check
        )
        eq9 = config._replace(motion_samples=0)  # the refined plan is judged by eq. 9
        check_objective(scene, problem, plan, eq9, "after refinement")
    elif s.variant == "memetic":
        info.update(memetic_info(s))
    wall = time.perf_counter() - runs.start
    result = make_result(scene, problem, plan, check, wall_time_s=wall, **counts, **info)
    return Solution(result, plan, check, history_lib.joined(runs.history), s, ga_result)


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


def _final_refine(scene, problem, config, s: Settings, chrom, plan, check):
    """The ga+refine variant: refine the chosen chromosome; keep the refined plan only if the
    exact checker finds it collision-free (when the unrefined one was) and its eq. 9 E is not
    higher. Returns (plan, check, what happened)."""
    from jaxbump.evolution.gradient import refine

    rconfig = memetic.refine_config(config)._replace(
        steps=s.final_refine_steps, optimizer=s.refine_optimizer
    )
    out = refine(problem, chrom_lib.as_rows(chrom), rconfig)
    new_plan = chrom_lib.decode(problem, chrom_lib.take(out.chromosome, 0), config.encoding)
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
