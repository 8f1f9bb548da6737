"""A solve whose objective turns NaN or infinite stops with one line naming the term and
writes nothing. The NaN is injected into one term of eq. 9 at trace time; the
population sizes are unique to this file so that no program compiled elsewhere is reused, and
the search is the paper's (preset "paper": no motion samples, 2-opt, repair or elitism) to keep
the compiles short."""

import numpy as np
import pytest

from jaxbump import load_scene
from jaxbump.model import objective
from jaxbump.search import guard
from jaxbump.search.guard import ObjectiveError
from jaxbump.search.solver import solve
from jaxbump.tools.cli import main
from jaxbump.world import programs

PLAIN = '\npreset = "paper"\nruns = 1\n'


@pytest.fixture(autouse=True)
def _unpatched_guard():
    """The guard's terms are compiled once per plan shape, and a trace keeps the term patched
    when it ran: that program is dropped before and after every test, so that no test (here or
    later in this process) checks a plan with another test's patch; and no program traced here
    is stored (jaxbump.world.programs), so that no later process loads a patched one."""
    before = programs._backend
    programs.use(None)
    guard._terms.clear_cache()
    yield
    guard._terms.clear_cache()
    programs.use(before)


def test_a_nan_term_stops_the_solve_and_is_named(configs, monkeypatch):
    scene = load_scene(configs / "scene1.toml")
    real = objective.position_error
    monkeypatch.setattr(
        objective, "position_error", lambda p, plan, *joints: real(p, plan, *joints) * np.nan
    )
    with pytest.raises(ObjectiveError) as info:
        solve(scene, population=34, generations=30, runs=1, preset="paper")
    msg = str(info.value)
    assert "position error D (eq. 8) = nan" in msg
    assert "for every individual (run 1, generation 25)" in msg
    assert "cycle time" not in msg and "Flat" not in msg  # the finite terms are not blamed


def test_the_cli_exits_1_with_one_line_and_writes_nothing(configs, tmp_path, monkeypatch, capsys):
    scene = tmp_path / "scene.toml"
    scene.write_text((configs / "scene1.toml").read_text() + PLAIN)
    real = objective.flatness
    monkeypatch.setattr(
        objective, "flatness", lambda p, plan, *joints: real(p, plan, *joints) + np.inf
    )
    out = tmp_path / "out"
    argv = ["solve", str(scene), "--out", str(out), "--quiet"]
    assert main([*argv, "--population", "38", "--generations", "30"]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "Flat (eq. 5) = inf" in err[0] and "no result written" in err[0]
    assert not out.exists()


@pytest.mark.parametrize(
    "kw, message",
    [
        (dict(runs=0), "option: runs: must be >= 1, got 0"),
        (dict(populaton=50), "option: populaton: unknown key (did you mean 'population'?)"),
        (dict(mutation_rate=1.5), "option: mutation_rate: must be <= 1.0, got 1.5"),
    ],
)
def test_bad_options_are_refused_before_anything_compiles(configs, kw, message):
    from jaxbump.world.scene import SceneError

    with pytest.raises(SceneError) as info:
        solve(load_scene(configs / "scene1.toml"), **kw)
    assert str(info.value) == message


def test_the_cli_refuses_bad_runs_with_exit_2(configs, tmp_path, capsys):
    code = main(["solve", str(configs / "scene1.toml"), "--out", str(tmp_path), "--runs", "0"])
    assert code == 2
    assert capsys.readouterr().err.strip() == "jaxbump: option: runs: must be >= 1, got 0"
    assert not (tmp_path / "result.json").exists()
