"""jaxbump sweep (jaxbump/tools/sweep.py): seeds x rates as one compiled program, each run drawing
what `solve` draws for its seed, every row backed by a result file the exact checker accepts."""

import csv

import jax
import numpy as np
import pytest
from collision_oracle import collides
from conftest import SMALL, SWEEP_GA

from jaxbump import load_result, load_scene, verify
from jaxbump.evolution import ga
from jaxbump.evolution.settings import config_of
from jaxbump.search.runs import start_tours
from jaxbump.tools import sweep as sweep_lib
from jaxbump.tools.cli import main
from jaxbump.world.problem import make_problem


def spec_text(configs, body):
    return f'scenes = ["{configs / "scene1.toml"}"]\n' + body


def test_two_seeds_by_two_rates_in_one_program(configs, tmp_path, capsys):
    spec = tmp_path / "spec.toml"
    spec.write_text(spec_text(configs, "seeds = [0, 1]\nmutation_rate = [0.02, 0.08]\n" + SWEEP_GA))
    before = sweep_lib.chunk_batch._cache_size()
    assert main(["sweep", str(spec), "--out", str(tmp_path / "out"), "--quiet"]) == 0
    # one program for the 4 runs (none new where test_dask_sweep.py ran it in this process)
    assert sweep_lib.chunk_batch._cache_size() - before in (0, 1)
    assert "4 runs in 1 compiled batch" in capsys.readouterr().out
    with open(tmp_path / "out" / "sweep.csv") as f:
        rows = list(csv.DictReader(f))
    assert [(int(r["seed"]), float(r["mutation_rate"])) for r in rows] == [
        (0, 0.02),
        (0, 0.08),
        (1, 0.02),
        (1, 0.08),
    ]
    assert list(rows[0]) == list(sweep_lib.COLUMNS)
    assert {r["batch"] for r in rows} == {"0"} and {r["batch_runs"] for r in rows} == {"4"}
    assert (tmp_path / "out" / "sweep.png").stat().st_size > 10_000
    scene = load_scene(configs / "scene1.toml")
    for r in rows:
        result = load_result(tmp_path / "out" / r["result"])
        check = verify(scene, result)
        # the row's flag against shapely (collision_oracle), which shares no code with the checker
        assert (r["feasible"] == "True") == (not collides(scene, result.to_dict(), 1e-3))
        assert abs(check.max_position_error - float(r["max_position_error"])) < 1e-9
        assert "-".join(map(str, result.tour)) == r["tour"]
        assert float(r["cycle_time"]) == result.cycle_time
    # Each run draws what solve draws for its seed: the batched initial populations are
    # solve's (same tours; angles and energies up to float32 rounding, which the batched
    # program does in another order; over hundreds of generations the GA amplifies that, so
    # the final plans are not solve's, only as good).
    spec_obj = sweep_lib.load_spec(spec)
    (batch,) = sweep_lib.batches(spec_obj)
    states = sweep_lib.initial_states(batch, spec_obj)
    problem = make_problem(scene)
    for b, run in enumerate(batch):
        s = sweep_lib._resolved(run, spec_obj).settings
        _, key_run = jax.random.split(jax.random.key(s.seed))
        start = start_tours(scene, s)[0]  # the first run starts on the Euclidean tour
        one = ga.init_jit(key_run, problem, config_of(scene, s), None, start)
        np.testing.assert_array_equal(states.population.tour[b], one.population.tour)
        np.testing.assert_allclose(states.population.task[b], one.population.task, atol=1e-5)
        np.testing.assert_allclose(states.energy[b], one.energy, rtol=1e-4)
    assert not np.array_equal(states.population.task[0], states.population.task[2])


def test_each_run_is_the_solves_search(configs, tmp_path, monkeypatch):
    """With cluster seeds: every run of the batch gets the solve's cluster seed
    between its GA runs (a fixed tour for its second run) and the solve's stages after them,
    and its plan is collision-free by shapely."""
    finished, seeded = [], []
    finish, next_start = sweep_lib.finish, sweep_lib.runs_lib.next_start

    def spy_finish(j, runs, where):
        sol = finish(j, runs, where)
        finished.append((len(runs.candidates), [s.name for s in sol.stages]))
        return sol

    def spy_next_start(j, candidates, run, key, state):
        start = next_start(j, candidates, run, key, state)
        seeded.append(np.asarray(start.params.free_tour))
        return start

    monkeypatch.setattr(sweep_lib, "finish", spy_finish)
    monkeypatch.setattr(sweep_lib.runs_lib, "next_start", spy_next_start)
    # the batch of test_two_seeds_by_two_rates_in_one_program (its compiled GA) in two runs,
    # with the cluster DP's, the roadmap's and the descent's sizes of conftest.SMALL (the pinned
    # solve's compiled programs) and the refinement of one batch of candidates (pool.REFINE_BATCH)
    ga_table = SWEEP_GA.replace("runs = 1", "runs = 2").replace(
        "refine_pool = 0", "refine_pool = 4"
    )
    ga_table = ga_table.replace("roadmap = 0\n", "").replace("descent = 0\n", "")
    small_keys = ("cluster_seed", "roadmap", "roadmap_vias", "descent_nodes", "descent_local")
    ga_table += "".join(f"{k} = {SMALL[k]}\n" for k in (*small_keys, "descent_rounds"))
    spec = tmp_path / "spec.toml"
    spec.write_text(spec_text(configs, "seeds = [0, 1]\nmutation_rate = [0.02, 0.08]\n" + ga_table))
    assert main(["sweep", str(spec), "--out", str(tmp_path / "out"), "--quiet"]) == 0
    assert (
        finished
        == [(2, ["runs", "mirror", "final_dp", "refine_pool", "roadmap", "descent", "choice"])] * 4
    )
    assert len(seeded) == 4 and all(float(f) == 0.0 for f in seeded)  # the seed fixes the tour
    scene = load_scene(configs / "scene1.toml")
    with open(tmp_path / "out" / "sweep.csv") as f:
        for r in csv.DictReader(f):
            result = load_result(tmp_path / "out" / r["result"])
            assert r["feasible"] == "True" and not collides(scene, result.to_dict(), 1e-3)


@pytest.mark.parametrize(
    "body, message",
    [
        ("seeds = [0]\nfoo = 1\n", "foo: unknown key"),
        ("seeds = '0-x'\n", "seeds: expected e.g. 0-9"),
        ("seeds = [0, 0]\n", "seeds: seeds repeat"),
        ("seeds = [0]\nmutation_rate = [1.5]\n", "mutation_rate: a probability must be in [0, 1]"),
        ("seeds = [0]\ncrossover_rate = []\n", "crossover_rate: expected a non-empty list"),
        ("seeds = [0]\n[ga]\nseed = 3\n", "ga.seed: set seed at the top level"),
        ("seeds = [0]\n[ga]\npopulaton = 3\n", "ga.populaton: unknown key (did you mean"),
        ("seeds = [0]\n[ga]\npopulation = 10\nislands = 3\n", "islands 3 must divide"),
        ("seeds = [0]\n[ga]\nvariant = 'ga+refine'\n", "ga.variant: a sweep runs"),
        ("seeds = [0]\nbatch = -1\n", "batch: expected an integer >= 0"),
        ("seeds = [0", "invalid TOML"),
    ],
)
def test_malformed_specs_exit_2_with_one_line(configs, tmp_path, capsys, body, message):
    spec = tmp_path / "bad.toml"
    spec.write_text(spec_text(configs, body))
    assert main(["sweep", str(spec), "--out", str(tmp_path / "out"), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert message in err and len(err.strip().splitlines()) == 1, err
    assert not (tmp_path / "out" / "sweep.csv").exists()


def test_a_missing_scene_is_named(tmp_path, capsys):
    spec = tmp_path / "bad.toml"
    spec.write_text('scenes = ["nope.toml"]\nseeds = [0]\n')
    assert main(["sweep", str(spec), "--out", str(tmp_path / "out")]) == 2
    assert "scenes: " in capsys.readouterr().err


def test_batches_group_by_shape_and_static_settings(configs, tmp_path):
    text = (
        f'scenes = ["{configs / "scene1.toml"}", "{configs / "scene2.toml"}"]\n'
        "seeds = [0, 1, 2]\ncrossover_rate = [0.5, 0.9]\nbatch = 4\n"
    )
    spec = sweep_lib.parse_spec(text, "spec", tmp_path)
    groups = sweep_lib.batches(spec)
    # two scenes of different shapes: 6 runs each, at most 4 per program
    assert sorted(len(g) for g in groups) == [2, 2, 4, 4]
    assert all(len({r.scene.name for r in g}) == 1 for g in groups)
    assert sorted(r.index for g in groups for r in g) == list(range(12))
