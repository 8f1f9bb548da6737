import jax
import jax.numpy as jnp
import numpy as np
import pytest
from collision_oracle import collides
from conftest import SMALL, small_config

from jaxbump import load_scene, solve
from jaxbump.evolution import ga, memory
from jaxbump.model import chromosome as chrom_lib
from jaxbump.model.checker import verify
from jaxbump.search import pool
from jaxbump.world.problem import make_problem


@pytest.fixture(scope="module")
def scene1(configs):
    return load_scene(configs / "scene1.toml")


def _setup(scene, **kw):
    """The problem, the GA config of a solve with conftest.SMALL (so that init and the chunk of
    25 generations are the pinned test's compiled programs, from the shared cache) with `kw`
    replaced, and rates of our own."""
    problem = make_problem(scene)
    config = small_config(scene)._replace(**kw)
    return problem, config, ga.make_params(0.75, 0.035, 0.3, 50)


def _generations(state, problem, params, config, count):
    """`count` generations from `state` in the solve's compiled chunk (25 long, the steps
    after `count` no-ops)."""
    until = state.generation + count
    return ga.run_chunk(state, problem, params, until, jnp.int32(1000), config=config, length=25)


# The paper's GA (preset "paper"'s operators) on conftest.SMALL's shapes: one init and chunk of
# 25 for test_population_stays_valid[paper] and test_stall_termination.
PAPER = dict(
    encoding="paper",
    selection="roulette",
    mutation="reset",
    crossover="one_point",
    elitism=0,
    repair=False,
    motion_samples=0,
    elbow_flip=False,
    two_opt=0,
)


@pytest.mark.parametrize("preset", ["paper", "default"])
def test_population_stays_valid(scene1, preset):
    kw = {} if preset == "default" else PAPER
    problem, config, params = _setup(scene1, **kw)
    state = ga.init_jit(jax.random.key(0), problem, config)
    state, _ = _generations(state, problem, params, config, 5)
    assert int(state.generation) == 5
    tours = np.asarray(state.population.tour)
    assert all(sorted(t) == list(range(scene1.num_tasks)) for t in tours.tolist())
    assert state.population.tour.dtype == jnp.int32
    if config.encoding == "paper":  # genes stay in their ranges
        assert np.all(np.asarray(state.population.task) >= 0)
        assert np.all(np.asarray(state.population.task) <= 2 * np.pi + 1e-6)
    # best_energy is the minimum ever seen and matches a re-evaluation of `best`
    e = chrom_lib.search_energy(problem, state.best, config)
    assert float(e) == pytest.approx(float(state.best_energy), rel=1e-6)
    assert float(state.best_energy) <= float(np.min(state.energy)) + 1e-7


def test_one_compilation_per_chunk_shape(scene1):
    problem, config, params = _setup(scene1)
    state = ga.init_jit(jax.random.key(0), problem, config)
    args = (problem, params, jnp.int32(100), jnp.int32(100))
    before = ga.run_chunk._cache_size()
    state, _ = ga.run_chunk(state, *args, config=config, length=3)
    after_first = ga.run_chunk._cache_size()
    # new rates and limits are traced: no recompilation on later calls
    params2 = ga.make_params(0.5, 0.2, 0.1, 60)
    state, _ = ga.run_chunk(
        state, problem, params2, jnp.int32(50), jnp.int32(7), config=config, length=3
    )
    state, _ = ga.run_chunk(state, *args, config=config, length=3)
    assert after_first == before + 1
    assert ga.run_chunk._cache_size() == after_first


def test_determinism_and_chunk_independence(scene1):
    problem, config, params = _setup(scene1)
    # chunks of 25 and 3 generations: the programs test_seeding_puts_seeds_first (the default
    # chunk) and test_one_compilation_per_chunk_shape compile for the same shapes
    a, ha = ga.run(
        jax.random.key(7), problem, params, config, generations=30, stall_generations=1000, chunk=25
    )
    b, hb = ga.run(
        jax.random.key(7), problem, params, config, generations=30, stall_generations=1000, chunk=3
    )
    for x, y in zip(
        jax.tree_util.tree_leaves(a.best), jax.tree_util.tree_leaves(b.best), strict=True
    ):
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))
    np.testing.assert_array_equal(ha.best_energy, hb.best_energy)
    assert int(a.generation) == 30 and len(ha.best_energy) == 30


def test_stall_termination(scene1):
    # the paper's operators with no crossover and no mutation (and no elitism, repair or 2-opt
    # to change a child): children are copies of selected parents, never better
    problem, config, _ = _setup(scene1, **PAPER)
    frozen = ga.make_params(0.0, 0.0, 0.0, 100)
    state, hist = ga.run(
        jax.random.key(1), problem, frozen, config, generations=500, stall_generations=12
    )
    assert int(state.stall) == 12
    assert int(state.generation) == 12  # the chunk of 25's steps after termination are no-ops
    assert len(hist.best_energy) == 12


def test_seeding_puts_seeds_first(scene1):
    problem, config, params = _setup(scene1)
    state, _ = ga.run(
        jax.random.key(2), problem, params, config, generations=5, stall_generations=100
    )
    seeds = pool.top_individuals(state, 4)
    np.testing.assert_array_equal(np.asarray(seeds.tour[0]), np.asarray(state.best.tour))
    new = ga.init_jit(jax.random.key(3), problem, config, seeds)
    np.testing.assert_array_equal(np.asarray(new.population.task[:4]), np.asarray(seeds.task))
    assert float(new.best_energy) <= float(state.best_energy) + 1e-7
    # init_jit pads the seeds to P rows and counts them: with or without seeds, any number of
    # them, with or without a start tour, the program compiled above; the seeds first, then the
    # unseeded population's own rows (keyed: a start tour changes the tours only)
    before = ga.init_program._cache_size()
    plain = ga.init_jit(jax.random.key(3), problem, config).population
    tour = jnp.arange(scene1.num_tasks, dtype=jnp.int32)[::-1]
    for k, start in ((2, tour), (4, None), (0, tour)):
        got = ga.init_jit(
            jax.random.key(3), problem, config, chrom_lib.take(seeds, jnp.arange(k)), start
        )
        for a, b, c in zip(got.population, seeds, plain, strict=True):
            np.testing.assert_array_equal(np.asarray(a[:k]), np.asarray(b[:k]))
            if c.dtype != jnp.int32 or start is None:
                np.testing.assert_array_equal(np.asarray(a[k:]), np.asarray(c[k:]))
        if start is not None:
            assert np.all(np.asarray(got.population.tour[k:]) == np.asarray(tour))
    assert ga.init_program._cache_size() == before
    p = config.population
    with pytest.raises(ValueError, match=f"{p + 1} seeds for a population of {p}"):
        many = jax.tree_util.tree_map(lambda x: jnp.concatenate([x] * (p // 4 + 1))[: p + 1], seeds)
        ga.init_jit(jax.random.key(3), problem, config, many)


def test_keyed_decode_carries_configurations(scene1):
    problem, config, _ = _setup(scene1)
    c = chrom_lib.random_chromosome(jax.random.key(4), problem, scene1.intermediate, "keyed")
    plan = chrom_lib.decode(problem, c, "keyed")
    np.testing.assert_array_equal(np.asarray(plan.task_configs), np.asarray(c.task[c.tour]))
    zero = c._replace(inter=jnp.zeros_like(c.inter))
    line = chrom_lib.decode(problem, zero, "keyed")
    # zero offsets lie on the straight joint-space line between the two task configurations
    a, b = np.asarray(line.task_configs[0]), np.asarray(line.task_configs[1])
    np.testing.assert_allclose(line.intermediate_configs[0, 0], a + (b - a) / 3, atol=1e-5)


def test_solve_small_end_to_end(scene1):
    sol = solve(scene1, seed=0, **SMALL, runs=2)
    r = sol.result
    assert sorted(r.tour) == [1, 2, 3]
    # the pinned test's solve of scene 1 is collision-free: by the result, the exact checker and
    # shapely, which shares no code with it
    assert r.collision_free and verify(scene1, r).status == "free"
    assert not collides(scene1, r.to_dict(), max_step=1e-3)
    assert verify(scene1, r).max_position_error == pytest.approx(r.max_position_error)
    assert r.max_position_error < 0.01 * scene1.size
    assert r.evaluations == SMALL["population"] * (r.generations + 2)
    assert len(sol.history.best_energy) == r.generations


def test_a_sweep_over_rates_is_a_vmap(scene1):
    problem, config, _ = _setup(scene1)
    state = ga.init_jit(jax.random.key(5), problem, config)
    rates = [(0.2, 0.01), (0.9, 0.3)]
    stacked = ga.GAParams(
        crossover_rate=jnp.array([r[0] for r in rates], jnp.float32),
        mutation_rate=jnp.array([r[1] for r in rates], jnp.float32),
        mutation_sigma=jnp.full(2, 0.3, jnp.float32),
        horizon=jnp.full(2, 50.0, jnp.float32),
        free_tour=jnp.ones(2, jnp.float32),
    )
    swept = jax.jit(jax.vmap(lambda p: ga.step(state, problem, p, config)[0].energy))(stacked)
    for i, (cx, mu) in enumerate(rates):
        one = _generations(state, problem, ga.make_params(cx, mu, 0.3, 50), config, 1)[0].energy
        np.testing.assert_allclose(swept[i], one, rtol=1e-5)
    assert not np.allclose(swept[0], swept[1])  # the rates really differ in effect


def test_a_fixed_tour_is_a_parameter_of_the_same_compiled_step(configs):
    """params.free_tour = 0 keeps every individual's tour through crossover, inversion and
    2-opt (with rates that would change them), and the same compiled step serves both."""
    scene = load_scene(configs / "scene2.toml")
    problem, config, _ = _setup(scene)
    assert config.two_opt > 0
    tour = jnp.asarray([2, 0, 3, 1], jnp.int32)
    state = ga.init_jit(jax.random.key(4), problem, config, None, tour)
    assert (np.asarray(state.population.tour) == np.asarray(tour)).all()
    free, fixed = ga.make_params(1.0, 0.5, 0.3, 50), ga.make_params(1.0, 0.5, 0.3, 50, False)
    moved = _generations(state, problem, free, config, 4)[0]
    compiled = ga.run_chunk._cache_size()  # jit caches per function and static arguments
    kept = _generations(state, problem, fixed, config, 4)[0]
    assert ga.run_chunk._cache_size() == compiled
    assert (np.asarray(kept.population.tour) == np.asarray(tour)).all()
    assert (np.asarray(moved.population.tour) != np.asarray(tour)).any(axis=1).any()
    # the configurations still evolve on the fixed tour
    assert not np.allclose(kept.population.task, state.population.task)


def test_fixed_tour_searches_configurations_only(configs):
    """solve(tour=...): the decoupled approach; every individual keeps the tour."""
    import pytest

    from jaxbump import load_scene, solve

    scene = load_scene(configs / "scene1.toml")
    sol = solve(scene, seed=1, **SMALL, tour=[2, 3, 1])  # the pinned test's programs
    assert sol.result.tour == [2, 3, 1]
    with pytest.raises(ValueError, match="permutation"):
        solve(scene, **SMALL, tour=[1, 1, 2])


def test_repair_population_equals_vmapped_repair(configs):
    """The compacted repair (analytic solve for all, fallbacks only where needed, in chunks)
    gives the same bits as vmapping the per-chromosome repair."""
    import jax
    import numpy as np

    from jaxbump import load_scene
    from jaxbump.model import chromosome
    from jaxbump.world.problem import make_problem

    scene = load_scene(configs / "scene3.toml")
    problem = make_problem(scene)
    keys = jax.random.split(jax.random.key(3), 96)
    pop = jax.vmap(chromosome.random_chromosome, in_axes=(0, None, None, None))(
        keys, problem, scene.intermediate, "keyed"
    )
    plain = jax.jit(jax.vmap(chromosome.repair, in_axes=(None, 0, None)), static_argnums=2)(
        problem, pop, "keyed"
    )
    for chunk in (0, 16):  # default chunk, and several while_loop trips
        fast = jax.jit(chromosome.repair_population, static_argnums=(2, 3))(
            problem, pop, "keyed", chunk
        )
        # Both compiled: the same bits (eager op-by-op execution rounds differently).
        np.testing.assert_array_equal(np.asarray(fast.task), np.asarray(plain.task))


def test_a_population_too_large_fails_at_once(configs, monkeypatch, capsys, tmp_path):
    """Before any generation: the compiled chunk's own memory account against what the OS
    has; the CLI says it in one line (exit 2)."""
    from jaxbump.tools.cli import main

    monkeypatch.setattr(memory, "available_memory", lambda: 2**14)  # 16 KiB
    scene = str(configs / "scene1.toml")
    code = main(
        ["solve", scene, "--out", str(tmp_path), "--population", "16", "--generations", "4"]
    )
    err = capsys.readouterr().err.strip()
    assert code == 2 and len(err.splitlines()) == 1
    assert "population 16 needs about" in err and "GiB are available" in err
    # the estimate is the compiled programs' own (the solve's init and chunk, from the cache),
    # more than the 16 KiB above
    problem, config, _ = _setup(load_scene(configs / "scene1.toml"))
    need = memory.memory_needed(problem, config, 25)
    assert 0.9 * 2**14 < need
