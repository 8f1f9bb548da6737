"""The island model and the population sharded over devices (ga.GAConfig.islands / devices).

Islands: selection and elitism stay inside an island; migration moves each island's best into
the next one's worst slots. Devices: a solve on two (forced host) CPU devices, in a
subprocess, gives a result the exact checker accepts, equal to the one-device result.
"""

import json
import os
import subprocess
import sys

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from collision_oracle import collides
from conftest import scene_with_ga

from jaxbump import load_result, load_scene, verify
from jaxbump.evolution import ga, islands
from jaxbump.search.solver import solve
from jaxbump.world.problem import make_problem

jit_step = jax.jit(ga.step, static_argnames="config")


@pytest.fixture(scope="module")
def scene1(configs):
    return load_scene(configs / "scene1.toml")


def _config(scene, **kw):
    return ga.GAConfig(population=48, num_intermediate=scene.intermediate, **kw)


def _three_islands(scene):
    """Three islands of 16, migration every 5 generations, no repair or 2-opt: the next two
    tests' config (one compiled init for both)."""
    return _config(scene, islands=3, repair=False, two_opt=0, migrants=2, migration_every=5)


def _rows(population):
    """Every individual as bytes (tour and genes), to find copies."""
    leaves = [np.asarray(x) for x in population]
    return [b"".join(x[i].tobytes() for x in leaves) for i in range(leaves[0].shape[0])]


@pytest.mark.parametrize("selection", ["tournament", "roulette"])
def test_parents_come_from_their_own_island(selection):
    config = ga.GAConfig(population=60, num_intermediate=1, islands=4, selection=selection)
    fitness = jax.random.uniform(jax.random.key(1), (60,))
    for seed in range(5):
        parents = np.asarray(islands.select(jax.random.key(seed), fitness, 16, config))
        assert parents.shape == (4, 16)
        for i, row in enumerate(parents):
            assert np.all((row >= 15 * i) & (row < 15 * (i + 1)))


def test_a_generation_without_variation_copies_within_islands(scene1):
    """Crossover and mutation off, no repair or 2-opt: every child is a copy of a parent of
    its own island (elitism included), so nothing crosses between islands but migrants (the
    step from generation 0 to 1 migrates nothing: migration_every is 5)."""
    config = _three_islands(scene1)
    problem = make_problem(scene1)
    state = ga.init_jit(jax.random.key(0), problem, config)
    params = ga.make_params(0.0, 0.0, 0.3, 50)
    new, _ = jit_step(state, problem, params, config)
    old_rows, new_rows = _rows(state.population), _rows(new.population)
    for i in range(3):
        own = set(old_rows[16 * i : 16 * (i + 1)])
        assert set(new_rows[16 * i : 16 * (i + 1)]) <= own
    # and the islands' elites survived: each island keeps its own best
    old_e, new_e = np.asarray(state.energy), np.asarray(new.energy)
    for i in range(3):
        assert new_e[16 * i : 16 * (i + 1)].min() == old_e[16 * i : 16 * (i + 1)].min()


def test_migration_moves_the_best_of_each_island_to_the_next(scene1):
    config = _three_islands(scene1)
    problem = make_problem(scene1)
    state = ga.init_jit(jax.random.key(3), problem, config)
    children, energy, fitness = state.population, state.energy, state.fitness
    due = state._replace(generation=jnp.int32(4))  # generation 4 -> 5: a migration
    moved = islands.migrate(children, energy, fitness, due, config)
    e, e2 = np.asarray(energy), np.asarray(moved[1])
    rows, rows2 = _rows(children), _rows(moved[0])
    for i in range(3):
        src = slice(16 * i, 16 * (i + 1))
        dst = slice(16 * ((i + 1) % 3), 16 * ((i + 1) % 3 + 1))
        best = np.argsort(e[src])[:2] + src.start
        worst = np.argsort(-e[dst])[:2] + dst.start
        assert [rows2[j] for j in worst] == [rows[j] for j in best]
        np.testing.assert_array_equal(e2[worst], e[best])
        rest = sorted(set(range(dst.start, dst.stop)) - set(worst))
        assert [rows2[j] for j in rest] == [rows[j] for j in rest]
    np.testing.assert_array_equal(np.asarray(moved[2])[:], np.where(e2 > 0, 1 / e2, 0))
    quiet = islands.migrate(
        children, energy, fitness, state._replace(generation=jnp.int32(5)), config
    )
    assert _rows(quiet[0]) == rows  # not a migration generation: nothing moves


@pytest.mark.parametrize(
    "kw, message",
    [
        (dict(islands=5), "islands 5 must divide the population 48"),
        (dict(islands=48), "islands 48 must divide"),
        (dict(islands=4, migrants=12), "migrants 12 must be 1..11"),
        (dict(devices=5), "devices 5 must divide the population 48"),
        (dict(devices=2), "XLA_FLAGS=--xla_force_host_platform_device_count=2"),
    ],
)
def test_settings_that_cannot_fit_are_refused(scene1, kw, message):
    with pytest.raises(ga.ConfigError, match=message.replace(".", r"\.")):
        ga.check_config(_config(scene1, **kw))


SCRIPT = """
import json, sys
import jax
import jax.monitoring

chunk_programs = []  # one entry per executable of the chunk a solve gets (compiled or cached)


def count(event, seconds, fun_name="", **_):
    if event.endswith("backend_compile_duration") and fun_name == "jit(chunk_generations)":
        chunk_programs[-1] += 1


jax.monitoring.register_event_duration_secs_listener(count)
from jaxbump import load_scene
from jaxbump.evolution import ga
from jaxbump.tools.cli import main
from jaxbump.world.problem import make_problem
from jaxbump.evolution.settings import config_of, of_scene

scene_path, out = sys.argv[1], sys.argv[2]
small = ["--population", "16", "--generations", "4", "--runs", "1", "--quiet"]
codes = []
for name, extra in (("global", []), ("islands", ["--islands", "4"])):
    chunk_programs.append(0)
    codes.append(main(["solve", scene_path, "--out", f"{out}/{name}", "--devices", "2", *extra,
                       *small]))
scene = load_scene(scene_path)
config = config_of(scene, of_scene(scene, population=16), devices=2)
state = ga.init_jit(jax.random.key(0), make_problem(scene), config)
print(json.dumps({
    "codes": codes,
    "chunk_programs": chunk_programs,
    "visible": jax.device_count(),
    "population_on": len(state.population.task.sharding.device_set),
    "energy_on": len(state.energy.sharding.device_set),
    "shard_rows": sorted(s.data.shape[0] for s in state.energy.addressable_shards),
}))
"""


# The sharded GA is under test here, not the stages after it (they run on one device and are
# tested elsewhere): without the pool refinement and the roadmap, the subprocess, which
# compiles every program afresh for its two devices, compiles only the GA's.
GA_ONLY = {"refine_pool": 0, "roadmap": 0}


def test_sharded_solve_is_valid_verified_and_equals_one_device(tmp_path):
    scene_path = scene_with_ga(tmp_path, "scene1", GA_ONLY)
    env = dict(os.environ)
    env["XLA_FLAGS"] = env.get("XLA_FLAGS", "") + " --xla_force_host_platform_device_count=2"
    proc = subprocess.run(
        [sys.executable, "-c", SCRIPT, str(scene_path), str(tmp_path)],
        capture_output=True,
        text=True,
        env=env,
        timeout=900,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    info = json.loads(proc.stdout.strip().splitlines()[-1])
    assert info["codes"] == [0, 0] and info["visible"] == 2
    # the memory check compiles the chunk the run then calls, for the state on the mesh: one
    # program a solve (it once lowered a second one, for the state on one device)
    assert info["chunk_programs"] == [1, 1]
    # the population really lives on both devices, half each
    assert info["population_on"] == 2 and info["energy_on"] == 2
    assert info["shard_rows"] == [8, 8]
    scene = load_scene(scene_path)
    for name in ("global", "islands"):
        result = load_result(tmp_path / name / "result.json")
        check = verify(scene, result)
        assert result.collision_free and check.status == "free"
        assert not collides(scene, result.to_dict(), max_step=1e-3)  # shapely agrees
        assert check.max_position_error == pytest.approx(result.max_position_error)
        assert result.max_position_error < 0.01 * scene.size
        assert sorted(result.tour) == [1, 2, 3]
    # one device, same seed and settings: the same run (threefry draws do not depend on the
    # sharding, and every individual is evaluated by the same code) up to the order of float
    # reductions (a refinement's Adam steps amplify them: up to 4e-6 relative on an AMD EPYC
    # host)
    # (a GA of the pinned test's shapes: its compiled programs come from the cache)
    one = solve(scene, population=16, generations=4, runs=1).result
    sharded = load_result(tmp_path / "global" / "result.json")
    assert sharded.tour == one.tour
    assert sharded.cycle_time == pytest.approx(one.cycle_time, rel=1e-4)
    assert sharded.generations == one.generations
