"""Gradient refinement (jaxbump.refine, module jaxbump.evolution.gradient) and the variants."""

import dataclasses
import json
from functools import partial

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import SMALL, small_config, small_scene

from jaxbump.evolution import ga, gradient
from jaxbump.evolution.settings import resolve
from jaxbump.model import chromosome as chrom_lib
from jaxbump.search import pool, solver
from jaxbump.search.result import load_result
from jaxbump.tools.cli import main
from jaxbump.world.problem import make_problem
from jaxbump.world.scene import load_scene


@pytest.fixture(scope="module")
def scene3(configs):
    return load_scene(configs / "scene3.toml")


REPAIRED_ROWS = 64


def repaired(problem, scene, k, seed=0):
    """k random chromosomes on their task points: the first k of REPAIRED_ROWS (one compiled
    program for every k of a scene)."""
    rows = _repaired(jax.random.key(seed), problem, REPAIRED_ROWS, scene.intermediate)
    return jax.tree_util.tree_map(lambda x: x[:k], rows)


@partial(jax.jit, static_argnums=(2, 3))
def _repaired(key, problem, k, intermediate):
    """k random chromosomes put on their task points (compiled: eagerly, the repair's loops
    dispatch thousands of small programs)."""
    keys = jax.random.split(key, k)
    pop = jax.vmap(chrom_lib.random_chromosome, in_axes=(0, None, None, None))(
        keys, problem, intermediate, "keyed"
    )
    return chrom_lib.repair_population(problem, pop, "keyed")


def test_surrogate_gradient_matches_finite_differences(scene3):
    scene = scene3.replace(continuous=True)  # no limits: no clipping kinks
    problem = make_problem(scene)
    config = gradient.RefineConfig(motion_samples=4)
    pop = repaired(problem, scene, REPAIRED_ROWS)

    # Tips on their points and no stretched or folded elbow (the snap's clip is a kink).
    misses = jax.jit(jax.vmap(lambda c: gradient._misses(problem, c, config)))(pop)
    elbows = np.sin(np.asarray(pop.task)[:, :, -1])  # keyed: task configurations by id
    smooth = (np.asarray(misses) < 1e-6) & np.all(np.abs(elbows) > 0.2, axis=1)
    chrom = chrom_lib.take(pop, int(np.argmax(smooth)))
    assert smooth.any()

    @jax.jit
    def f(task, inter):
        return gradient.surrogate_energy(
            problem, chrom._replace(task=task, inter=inter), 0.02, config
        )

    g_task, g_inter = jax.jit(jax.grad(f, argnums=(0, 1)))(chrom.task, chrom.inter)
    rng = np.random.default_rng(0)
    for _ in range(3):
        d_task = jnp.asarray(rng.normal(size=chrom.task.shape), jnp.float32)
        d_inter = jnp.asarray(rng.normal(size=chrom.inter.shape), jnp.float32)
        norm = float(jnp.sqrt(jnp.sum(d_task**2) + jnp.sum(d_inter**2)))
        d_task, d_inter = d_task / norm, d_inter / norm
        h = 1e-3
        fd = (
            float(f(chrom.task + h * d_task, chrom.inter + h * d_inter))
            - float(f(chrom.task - h * d_task, chrom.inter - h * d_inter))
        ) / (2 * h)
        ad = float(jnp.sum(g_task * d_task) + jnp.sum(g_inter * d_inter))
        assert abs(fd - ad) <= 0.05 * abs(ad) + 1e-5, (fd, ad)


def test_smooth_cycle_time_bounds_the_true_one(scene3):
    """tau LSE >= max, within tau log n, so the surrogate tc is within M (1 + r) tau log n."""
    from jaxbump.model import objective

    problem = make_problem(scene3)
    chrom = chrom_lib.take(repaired(problem, scene3, 2), 0)
    plan = jax.jit(chrom_lib.decode, static_argnums=2)(problem, chrom, "keyed")
    tc = float(jax.jit(objective.cycle_time)(problem, plan))
    moves = scene3.num_tasks * (1 + scene3.intermediate)
    smooth_tc = jax.jit(gradient.smooth_cycle_time)
    for tau in (0.1, 0.01, 0.001):
        smooth = float(smooth_tc(problem, plan, tau, 1e-6))
        assert tc - 1e-3 <= smooth <= tc + moves * tau * np.log(scene3.num_joints) + 1e-3


@pytest.mark.parametrize("optimizer", ["adam", "lbfgs"])
def test_refinement_lowers_e_on_a_fixed_tour(scene3, optimizer):
    problem = make_problem(scene3)
    k = pool.REFINE_BATCH
    if optimizer == "adam":  # the solve's refinement at conftest.SMALL: the pinned test's program
        resolved = resolve(scene3, **SMALL)
        config = pool.pool_refine_config(resolved.config, pool.refinement_of(resolved.settings))
    else:
        config = gradient.RefineConfig(steps=30, optimizer=optimizer, motion_samples=4)
    chroms = repaired(problem, scene3, k, seed=1)
    out = gradient.refine(problem, chroms, config)
    assert out.history.shape == (k, config.steps)
    np.testing.assert_array_equal(out.chromosome.tour, chroms.tour)  # the tour is fixed
    assert np.all(np.asarray(out.energy) <= np.asarray(out.start_energy))
    assert np.all(np.asarray(out.energy) < 0.999 * np.asarray(out.start_energy))
    # The energy reported is the true one of the chromosome returned, not the surrogate.
    again = jax.jit(jax.vmap(lambda c: chrom_lib.search_energy(problem, c, config)))(out.chromosome)
    np.testing.assert_allclose(again, out.energy, rtol=1e-6)
    # Limits kept, tips still on their points.
    plans = jax.jit(jax.vmap(lambda c: chrom_lib.decode(problem, c, "keyed")))(out.chromosome)
    assert np.all(np.asarray(plans.task_configs) >= np.asarray(problem.joint_lo) - 1e-6)
    assert np.all(np.asarray(plans.task_configs) <= np.asarray(problem.joint_hi) + 1e-6)
    misses = jax.jit(jax.vmap(lambda c: gradient._misses(problem, c, config)))(out.chromosome)
    assert np.all(np.asarray(misses) <= gradient.MISS_TOLERANCE)


def test_refine_rejects_bad_options(scene3):
    problem = make_problem(scene3)
    chroms = repaired(problem, scene3, 1)
    with pytest.raises(ValueError, match="optimizer"):
        gradient.refine(problem, chroms, optimizer="sgd")
    with pytest.raises(ValueError, match="steps"):
        gradient.refine(problem, chroms, steps=0)


def test_exact_checker_guards_acceptance(configs, monkeypatch):
    """A refined plan the exact checker says collides is refused; the GA's plan is kept."""
    scene = load_scene(configs / "scene1.toml")
    real_verify, real_choose = solver.verify, solver.choose
    state = {"chosen": False, "refused": 0}

    def choose_then_refuse(*args):
        out = real_choose(*args)  # checks as many candidates as it needs, all truthfully
        state["chosen"] = True
        return out

    def verify_refusing_refined(scene_, plan):
        check = real_verify(scene_, plan)
        if state["chosen"]:  # after the choice: the refined plan's check
            state["refused"] += 1
            return dataclasses.replace(check, collision_free=False)
        return check

    kwargs = dict(seed=0, **SMALL, variant="ga+refine")  # the pinned test's GA of scene 1
    sol = solver.solve(scene, **kwargs)
    assert sol.ga_result is not None and sol.result.variant == "ga+refine"
    # the pinned test's GA of scene 1 ends collision-free; this guard test needs it to
    assert sol.ga_result.collision_free
    monkeypatch.setattr(solver, "verify", verify_refusing_refined)
    monkeypatch.setattr(solver, "choose", choose_then_refuse)
    guarded = solver.solve(scene, **kwargs)
    # The refined plan's check was refused, so the GA's plan stands.
    assert state["refused"] == 1
    assert guarded.result.refinement.startswith("rejected")
    assert guarded.result.collision_free
    assert guarded.result.tour == guarded.ga_result.tour
    assert guarded.result.task_configs == guarded.ga_result.task_configs


def test_memetic_compiles_once_and_refines_inside(configs):
    scene = load_scene(configs / "scene1.toml")
    problem = make_problem(scene)
    # the memetic solve's config at conftest.SMALL (test_cli_variant_and_compare's and
    # notebook 02's memetic run: one compiled chunk of 25 for all three); without the
    # refinement it is the pinned test's program
    config = resolve(scene, variant="memetic", **SMALL).config
    plain_config = small_config(scene)
    assert config.refine_every == 25 and config._replace(refine_every=0) == plain_config
    params = ga.make_params(horizon=50)
    before = ga.run_chunk._cache_size()
    state, metrics = ga.run(
        jax.random.key(0), problem, params, config, generations=50, stall_generations=100
    )
    # 2 chunks of 25, at most one compilation (none when an earlier test of this process
    # compiled the same chunk)
    assert ga.run_chunk._cache_size() <= before + 1
    assert int(state.generation) == 50 and np.all(np.isfinite(metrics.best_energy))
    # The refinement is really in the loop: the same run without it differs.
    plain, _ = ga.run(
        jax.random.key(0), problem, params, plain_config, generations=50, stall_generations=100
    )
    assert not np.array_equal(np.asarray(plain.population.task), np.asarray(state.population.task))


def test_cli_variant_and_compare(tmp_path, capsys):
    out = tmp_path / "solve"
    # the suite's small solve of scene 1 (conftest.small_scene): its GA and cluster programs
    # are the pinned test's, from the shared cache
    scene_file, args = small_scene(tmp_path, "scene1")
    args = [*args, "--quiet"]
    solve_args = ["solve", str(scene_file), "--out", str(out), "--variant", "ga+refine", *args]
    assert main(solve_args) == 0
    doc = json.loads((out / "result.json").read_text())
    assert doc["variant"] == "ga+refine" and isinstance(doc["refinement"], str)
    assert list(doc)[-2:] == ["variant", "refinement"]
    assert load_result(out / "result.json").refinement == doc["refinement"]
    cmp_dir = tmp_path / "cmp"
    assert main(["compare", str(scene_file), "--seeds", "0", "--out", str(cmp_dir), *args]) == 0
    table = capsys.readouterr().out
    for variant in ("ga", "ga+refine", "memetic"):
        assert variant in table
    lines = (cmp_dir / "compare.csv").read_text().splitlines()
    assert lines[0].startswith("variant,seed,tour,cycle_time") and len(lines) == 4
    assert (cmp_dir / "compare.png").stat().st_size > 10_000
    assert main(["compare", str(scene_file), "--seeds", "x", "--out", str(cmp_dir)]) == 2
    assert main(["compare", str(scene_file), "--variants", "gaa", "--out", str(cmp_dir)]) == 2
