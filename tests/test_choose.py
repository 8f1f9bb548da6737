"""`pool.choose`, the plan a solve returns from its candidates, against an oracle that shares
none of its code: shapely for collisions, NumPy for the cycle time (eq. 6-7) and the tip
positions, brute force over the pool."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from collision_oracle import arm_points, collides

from jaxbump import load_scene
from jaxbump.evolution import constraint, evaluation, ga
from jaxbump.evolution import settings as settings_lib
from jaxbump.model import chromosome as chrom_lib
from jaxbump.model import objective
from jaxbump.model.checker import POSITION_TOLERANCE
from jaxbump.model.chromosome import decode
from jaxbump.search import cluster, mirror
from jaxbump.search import pool as pool_lib
from jaxbump.world.problem import Plan, make_problem


def _oracle(scene, plan):
    """(collision-free, on every task point, cycle time) of a Plan, in NumPy and shapely."""
    tour = np.asarray(plan.tour)
    task = np.asarray(plan.task_configs, float)
    inter = np.asarray(plan.intermediate_configs, float)
    result = {"task_configs": task, "intermediate_configs": inter}
    seq = np.concatenate([task[:, None, :], inter], axis=1).reshape(-1, task.shape[-1])
    delta = np.roll(seq, -1, axis=0) - seq
    if scene.continuous:
        delta = (delta + np.pi) % (2 * np.pi) - np.pi
    time = float(np.sum(np.max(np.abs(delta) / scene.joint_velocity, axis=-1)))
    tips = arm_points(scene, task)[:, -1]
    miss = np.linalg.norm(tips - scene.tasks[tour], axis=-1)
    on = bool(np.all(miss <= POSITION_TOLERANCE * scene.size))
    return not collides(scene, result, 1e-2), on, time


@pytest.fixture(scope="module")
def pool_and_scene(configs):
    """Scene II, 48 random repaired chromosomes (the first 8 moved off their task points), and
    the oracle's facts of each."""
    scene = load_scene(configs / "scene2.toml")
    problem = make_problem(scene)
    config = ga.GAConfig(population=48, num_intermediate=scene.intermediate, motion_samples=4)
    pool = jax.jit(lambda k: ga.init(k, problem, config).population)(jax.random.key(0))
    pool = pool._replace(task=pool.task.at[:8].add(0.4))
    plans = jax.jit(jax.vmap(lambda c: decode(problem, c, "keyed")))(pool)
    facts = [_oracle(scene, chrom_lib.take(plans, i)) for i in range(48)]
    return scene, problem, config, pool, facts


def test_choose_returns_the_fastest_collision_free_candidate_on_the_task_points(pool_and_scene):
    scene, problem, config, pool, facts = pool_and_scene
    facts = list(facts)
    fastest = min((t, i) for i, (free, on, t) in enumerate(facts) if free and on)[1]
    # and one that stands still in the fastest feasible candidate's first pose: collision-free,
    # cycle time 0, on one task point only
    still = chrom_lib.take(pool, fastest)
    still = still._replace(
        task=jnp.broadcast_to(still.task[still.tour[0]], still.task.shape),
        inter=jnp.zeros_like(still.inter),
    )
    pool = jax.tree_util.tree_map(lambda a, b: jnp.concatenate([a, b[None]]), pool, still)
    facts.append(_oracle(scene, decode(problem, still, "keyed")))
    feasible = [t for free, on, t in facts if free and on]
    # the pool must hold what the rule decides between, or the test proves nothing: feasible
    # candidates, and faster ones that collide or miss a task point
    assert len(feasible) >= 2, "too few feasible candidates: pick another key"
    assert any(not free for free, _, t in facts if t < min(feasible))
    assert any(free and not on for free, on, t in facts if t < min(feasible))
    plan, check, index = pool_lib.choose(scene, problem, config, pool)
    assert check.collision_free
    free, on, time = facts[int(index)]
    assert free and on
    assert time == pytest.approx(min(feasible), rel=1e-5)


def test_choose_without_a_collision_free_candidate_returns_the_searchs_first(pool_and_scene):
    scene, problem, config, pool, facts = pool_and_scene
    colliding = np.array([i for i, (free, _, _) in enumerate(facts) if not free])
    assert len(colliding) >= 2
    sub = chrom_lib.take(pool, colliding)
    energy, violation = jax.jit(evaluation.population_terms, static_argnums=2)(problem, sub, config)
    first = int(np.argmin(np.asarray(constraint.order_key(energy, violation, config))))
    _, check, index = pool_lib.choose(scene, problem, config, sub)
    assert not check.collision_free
    assert int(index) == first


def test_refine_pool_refines_the_fastest_distinct_candidates_the_search_finds_clear(pool_and_scene):
    scene, problem, config, pool, facts = pool_and_scene
    k = 4
    how = pool_lib.refinement_of(settings_lib.of_scene(scene))._replace(steps=25)
    # a duplicate of the fastest clear candidate: refined once, not twice
    energy, violation = (
        np.asarray(x)
        for x in jax.jit(evaluation.population_terms, static_argnums=2)(problem, pool, config)
    )
    times = np.array([t for _, _, t in facts])  # the oracle's (NumPy) cycle times
    clear = violation <= how.violation
    assert clear.sum() > k and (~clear).any() and (times[~clear] < times[clear].max()).any()
    expected = [int(i) for i in np.argsort(np.where(clear, times, np.inf))[:k]]
    doubled = jax.tree_util.tree_map(lambda x: jnp.concatenate([x, x[expected[0]][None]]), pool)
    out = pool_lib.refine_pool(problem, config, doubled, k, how)
    size = doubled.tour.shape[0]
    assert out.tour.shape[0] == size + k
    for leaf, given in zip(out, doubled, strict=True):
        np.testing.assert_array_equal(np.asarray(leaf[:size]), np.asarray(given))
    refined = chrom_lib.take(out, jnp.arange(size, size + k))
    np.testing.assert_array_equal(np.asarray(refined.tour), np.asarray(pool.tour)[expected])
    # k not a multiple of REFINE_BATCH: k rows come back, the first batch the same as above
    six = pool_lib.refine_pool(problem, config, doubled, 6, how)
    assert pool_lib.REFINE_BATCH == 4 and six.tour.shape[0] == size + 6
    for a, b in zip(six, out, strict=True):
        np.testing.assert_array_equal(np.asarray(a[: size + k]), np.asarray(b))
    e_new, _ = jax.jit(evaluation.population_terms, static_argnums=2)(problem, refined, config)
    # the refinement returns its best iterate by the true search energy, the start included
    assert np.all(np.asarray(e_new) <= energy[expected] * (1 + 1e-6))
    assert np.any(np.asarray(e_new) < energy[expected])
    tips = np.asarray(jax.vmap(lambda c: decode(problem, c, "keyed").task_configs)(refined))
    for chrom_tips, start in zip(arm_tips(scene, tips), expected, strict=True):
        start_plan = decode(problem, chrom_lib.take(pool, start), "keyed")
        start_miss = np.linalg.norm(
            arm_tips(scene, np.asarray(start_plan.task_configs)[None])[0]
            - scene.tasks[np.asarray(start_plan.tour)],
            axis=-1,
        ).max()
        miss = np.linalg.norm(chrom_tips - scene.tasks[np.asarray(start_plan.tour)], axis=-1)
        assert miss.max() <= max(start_miss, 5e-5 * scene.size) + 1e-6


def arm_tips(scene, task_configs):
    """(k, M, 2) tip positions of (k, M, n) configurations, by the oracle's kinematics."""
    return np.stack([arm_points(scene, t)[:, -1] for t in task_configs])


def test_final_dp_plans_join_the_pool_refined(pool_and_scene):
    """with_dp_plans without fold plans: the pool unchanged, then [ga] final_dp_plans DP plans
    on the best candidate's tour and the same plans refined: every tip on its point (the
    oracle's kinematics), the refined ones at or below their starts by the search energy."""
    scene, problem, config, pool, _ = pool_and_scene
    # refinement: the short steps
    s = settings_lib.of_scene(scene, generations=10, cluster_seed=8, final_dp_plans=3, fold_plans=0)
    out = pool_lib.with_dp_plans(jax.random.key(1), problem, config, pool, s)
    size = pool.tour.shape[0]
    assert out.tour.shape[0] == size + 6
    for leaf, given in zip(out, pool, strict=True):
        np.testing.assert_array_equal(np.asarray(leaf[:size]), np.asarray(given))
    terms = jax.jit(evaluation.population_terms, static_argnums=2)
    energy, violation = (np.asarray(x) for x in terms(problem, pool, config))
    best = int(np.argmin(np.asarray(constraint.order_key(energy, violation, config))))
    new = chrom_lib.take(out, jnp.arange(size, size + 6))
    assert (np.asarray(new.tour) == np.asarray(pool.tour[best])).all()
    plans = jax.vmap(lambda c: decode(problem, c, "keyed"))(new)
    miss = np.linalg.norm(
        arm_tips(scene, np.asarray(plans.task_configs)) - scene.tasks[np.asarray(plans.tour)],
        axis=-1,
    )
    assert miss.max() <= 1e-4 * scene.size
    e_new, violation_new = (np.asarray(x) for x in terms(problem, new, config))
    # refine_pool() takes its starts fastest-clear first: the refined row j refines start order[j]
    times = np.array([_oracle(scene, chrom_lib.take(plans, i))[2] for i in range(3)])
    order = np.lexsort((times, violation_new[:3] > s.refine_pool_violation))
    np.testing.assert_array_less(e_new[3:], e_new[:3][order] * (1 + 1e-6) + 1e-9)


def test_final_dp_plans_of_a_given_candidate(pool_and_scene):
    """with_dp_plans(best=row): the DP plans that row's tour, not the pool's best's, with every
    tip on its point (the oracle's kinematics)."""
    scene, problem, config, pool, _ = pool_and_scene
    s = settings_lib.of_scene(scene, generations=10, cluster_seed=8, final_dp_plans=3, fold_plans=0)
    terms = jax.jit(evaluation.population_terms, static_argnums=2)
    energy, violation = (np.asarray(x) for x in terms(problem, pool, config))
    best = int(np.argmin(np.asarray(constraint.order_key(energy, violation, config))))
    tours = np.asarray(pool.tour)
    other = next(i for i in range(len(tours)) if not (tours[i] == tours[best]).all())
    given = chrom_lib.take(pool, other)
    out = pool_lib.with_dp_plans(jax.random.key(1), problem, config, pool, s, given)
    size = pool.tour.shape[0]
    assert out.tour.shape[0] == size + 6
    new = chrom_lib.take(out, jnp.arange(size, size + 6))
    assert (np.asarray(new.tour) == tours[other]).all()
    plans = jax.vmap(lambda c: decode(problem, c, "keyed"))(new)
    miss = np.linalg.norm(
        arm_tips(scene, np.asarray(plans.task_configs)) - scene.tasks[np.asarray(plans.tour)],
        axis=-1,
    )
    assert miss.max() <= 1e-4 * scene.size


def test_fold_plans_join_the_pool_refined(pool_and_scene):
    """_with_fold_plans: the pool unchanged, then one plan per fold signature that has a
    candidate at every position (cluster.fold_plans) and the same plans refined, all on the
    given chromosome's tour with every tip on its point (the oracle's kinematics)."""
    scene, problem, config, pool, _ = pool_and_scene
    s = settings_lib.of_scene(scene, generations=10, cluster_seed=8)
    best = chrom_lib.take(pool, 8)  # on its points (rows 0-7 are moved off theirs)
    key = jax.random.key(2)
    out = pool_lib.with_fold_plans(key, problem, config, pool, best, s)
    cluster = pool_lib.cluster
    _, costs = cluster.fold_plans_jit(key, problem, best, 8, cluster.legs_of(s))
    found = int(np.isfinite(np.asarray(costs)).sum())
    size = pool.tour.shape[0]
    assert found >= 1 and out.tour.shape[0] == size + 2 * found
    for leaf, given in zip(out, pool, strict=True):
        np.testing.assert_array_equal(np.asarray(leaf[:size]), np.asarray(given))
    new = chrom_lib.take(out, jnp.arange(size, size + 2 * found))
    assert (np.asarray(new.tour) == np.asarray(best.tour)).all()
    plans = jax.vmap(lambda c: decode(problem, c, "keyed"))(new)
    miss = np.linalg.norm(
        arm_tips(scene, np.asarray(plans.task_configs)) - scene.tasks[np.asarray(plans.tour)],
        axis=-1,
    )
    assert miss.max() <= 1e-4 * scene.size


def test_fold_plans_keep_the_cheapest_within_the_limit(pool_and_scene):
    """_fold_plans with a limit: the `limit` signatures the DP costs least (of those it found),
    in signature order, each followed by its refined copy; without one, every finite one."""
    scene, problem, config, pool, _ = pool_and_scene
    s = settings_lib.of_scene(scene, generations=10, cluster_seed=8)
    best = chrom_lib.take(pool, 8)
    key = jax.random.key(2)
    cluster = pool_lib.cluster
    every, costs = cluster.fold_plans_jit(key, problem, best, 8, cluster.legs_of(s))
    costs = np.asarray(costs)
    finite = np.flatnonzero(np.isfinite(costs))
    assert finite.size >= 3
    cheapest = np.sort(finite[np.argsort(costs[finite])[:2]])
    plans, refined = pool_lib.fold_plans(key, problem, config, best, s, 2)
    assert plans.tour.shape[0] == refined.tour.shape[0] == 2
    for leaf, full in zip(plans, every, strict=True):
        np.testing.assert_array_equal(np.asarray(leaf), np.asarray(full)[cheapest])
    assert (np.asarray(refined.tour) == np.asarray(best.tour)).all()
    plans, _ = pool_lib.fold_plans(key, problem, config, best, s, 100)
    assert plans.tour.shape[0] == finite.size


def test_mirror_plans_are_the_fastest_candidates_reflections_refined(pool_and_scene):
    """pool.mirror_plans: for the pool's fastest candidate of the least violation class (the
    oracle's cycle times, the search's violation), at most [ga] mirror_plans plans on its tour,
    every tip on its point (the oracle's kinematics), each refined from one of that
    candidate's reflections (jaxbump.search.mirror) and no worse than it by the search energy.
    The pool: three coherent plans (one posture each, projected onto every task point by
    damped least squares), whose reflections fit Scene II's limits where random plans'
    seldom do."""
    scene, problem, config, random_pool, _ = pool_and_scene
    postures = jnp.asarray([[1.2, 1.6, 5.2, 5.4], [2.0, 4.2, 0.6, 0.8], [1.0, 1.0, 4.3, 1.4]])
    projection = cluster.projection_of(settings_lib.of_scene(scene))
    project = jax.vmap(  # (3, M, n): every posture onto every task point
        jax.vmap(
            lambda q, t: cluster.project_onto(problem, q, t, projection)[0], in_axes=(None, 0)
        ),
        in_axes=(0, None),
    )
    coherent = chrom_lib.take(random_pool, jnp.arange(3))
    task = project(postures.astype(coherent.task.dtype), problem.tasks)
    coherent = coherent._replace(task=task, inter=jnp.zeros_like(coherent.inter))
    pool = coherent
    plans = jax.vmap(lambda c: decode(problem, c, "keyed"))(pool)
    times = np.array([_oracle(scene, chrom_lib.take(plans, i))[2] for i in range(len(plans.tour))])
    s = settings_lib.of_scene(scene, generations=10, mirror_plans=5)
    terms = jax.jit(evaluation.population_terms, static_argnums=2)
    _, violation = (np.asarray(x) for x in terms(problem, pool, config))
    source = int(np.lexsort((times, violation > s.refine_pool_violation))[0])
    out = pool_lib.mirror_plans(scene, problem, config, pool, s)
    plan = chrom_lib.take(plans, source)
    starts = mirror.mirror_plans(
        scene,
        np.asarray(plan.tour),
        np.asarray(plan.task_configs, float),
        np.asarray(plan.intermediate_configs, float),
        5,
    )
    assert 1 <= out.tour.shape[0] == len(starts) <= 5
    assert (np.asarray(out.tour) == np.asarray(pool.tour[source])).all()
    refined_plans = jax.vmap(lambda c: decode(problem, c, "keyed"))(out)
    tips = arm_tips(scene, np.asarray(refined_plans.task_configs))
    miss = np.linalg.norm(tips - scene.tasks[np.asarray(refined_plans.tour)], axis=-1)
    assert miss.max() <= 1e-4 * scene.size
    # each refined row is at or below the search energy of the reflection it started from:
    # then, whatever the pairing, the sorted energies are at or below the sorted starts'
    start_energy = []
    for _, task, inter in starts:
        start = Plan(plan.tour, jnp.asarray(task, jnp.float32), jnp.asarray(inter, jnp.float32))
        e, _ = objective.search_terms(problem, start, config.motion_samples, config.violation_price)
        start_energy.append(float(e))
    refined, _ = (np.asarray(x) for x in terms(problem, out, config))
    np.testing.assert_array_less(np.sort(refined), np.sort(start_energy) * (1 + 1e-5) + 1e-9)
