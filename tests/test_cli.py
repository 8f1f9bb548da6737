import csv
import json
import subprocess
import sys

import numpy as np
from collision_oracle import collides
from conftest import SMALL, small_scene

from jaxbump import load_scene
from jaxbump.tools.cli import main


def test_solve_verify_and_errors(configs, tmp_path, capsys):
    out = tmp_path / "run"
    scene, small = small_scene(tmp_path, "scene1")  # the pinned test's solve of scene 1
    code = main(["solve", str(scene), "--out", str(out), *small, "--quiet"])
    assert code == 0
    doc = json.loads((out / "result.json").read_text())
    assert list(doc) == [
        "scene",
        "tour",
        "task_configs",
        "intermediate_configs",
        "cycle_time",
        "flat",
        "position_error",
        "max_position_error",
        "objective",
        "collision_free",
        "min_clearance",
        "generations",
        "evaluations",
        "wall_time_s",
        "seed",
    ]
    assert (out / "convergence.png").stat().st_size > 1000
    assert (out / "tour.png").stat().st_size > 1000
    assert (out / "anytime.png").stat().st_size > 1000
    _check_anytime_rows(load_scene(scene), doc, out / "history.csv")
    capsys.readouterr()
    code = main(["verify", str(configs / "scene1.toml"), str(out / "result.json"), "--json"])
    check = json.loads(capsys.readouterr().out)
    # the pinned test's solve of scene 1 is collision-free, and shapely agrees
    assert doc["collision_free"] is True and check["status"] == "free" and code == 0
    assert not collides(load_scene(scene), doc, max_step=1e-3)


def _eq7(scene, doc) -> float:
    """The cycle time of a result document by plain NumPy: eq. 6 summed over every move of
    the closed path through each task configuration and its leg's intermediates."""
    seq = []
    for q, inter in zip(doc["task_configs"], doc["intermediate_configs"], strict=True):
        seq += [q, *inter]
    seq = np.asarray(seq, float)
    delta = np.roll(seq, -1, axis=0) - seq
    if scene.continuous:
        delta = (delta + np.pi) % (2 * np.pi) - np.pi
    return float(np.sum(np.max(np.abs(delta) / scene.joint_velocity, axis=1)))


def _check_anytime_rows(scene, doc, path):
    """history.csv at SMALL: one "ga" row a generation, numbered 1..G, with the evaluations a
    population of 16 makes (its start in each of the 3 runs, then one a generation); then the
    stages of the default solve in order, wall times never falling, and last the returned plan
    at its eq. 7 cycle time."""
    with path.open() as f:
        rows = list(csv.DictReader(f))
    ga = [r for r in rows if r["stage"] == "ga"]
    after = rows[len(ga) :]
    assert rows[: len(ga)] == ga and [int(r["generation"]) for r in ga] == list(
        range(1, len(ga) + 1)
    )
    pop, runs = SMALL["population"], 3
    evals = [int(r["evaluations"]) for r in ga]
    started = [int(r["run"]) + 1 for r in ga]
    assert evals == [pop * (g + k) for g, k in zip(range(1, len(ga) + 1), started, strict=True)]
    assert [r["stage"] for r in after] == [
        "runs",
        "mirror",
        "final_dp",
        "refine_pool",
        "roadmap",
        "descent",
        "choice",
    ]
    assert all(int(r["evaluations"]) == pop * (len(ga) + runs) for r in after)
    walls = [float(r["wall_s"]) for r in rows]
    assert all(b >= a for a, b in zip(walls, walls[1:], strict=False))
    assert abs(float(after[-1]["cycle_time"]) - _eq7(scene, doc)) <= 1e-5 * _eq7(scene, doc)
    # the pool only grows: its fastest clear candidate never gets slower from stage to stage
    fastest = [float(r["cycle_time"]) for r in after[:-1]]
    fastest = [t for t in fastest if np.isfinite(t)]
    assert fastest and all(b <= a for a, b in zip(fastest, fastest[1:], strict=False))


def test_scene_error_exits_2_without_traceback(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text('name = "x"\n[workspace]\norigin = [0.0, 0.0]\nsize = 1.0\n')
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "jaxbump.tools.cli",
            "solve",
            str(bad),
            "--out",
            str(tmp_path / "o"),
        ],
        capture_output=True,
        text=True,
    )
    assert proc.returncode == 2
    assert "Traceback" not in proc.stderr
    assert proc.stderr.strip().count("\n") == 0
    assert "bad.toml: robot: missing required table" in proc.stderr


def test_bad_result_exits_2(configs, tmp_path):
    res = tmp_path / "r.json"
    res.write_text("{not json")
    assert main(["verify", str(configs / "scene1.toml"), str(res)]) == 2
    res.write_text(json.dumps({"scene": "x"}))
    assert main(["verify", str(configs / "scene1.toml"), str(res)]) == 2


def test_every_subcommand_has_help(capsys):
    import pytest

    from jaxbump.tools.cli import build_parser

    sub = next(a for a in build_parser()._actions if a.dest == "command")
    assert set(sub.choices) >= {"solve", "sweep", "compare", "plot", "verify", "export", "bench"}
    for cmd in sub.choices:
        with pytest.raises(SystemExit) as info:
            main([cmd, "--help"])
        assert info.value.code == 0
        assert "usage: jaxbump " + cmd in capsys.readouterr().out


def test_bench_json(configs, capsys):
    """`jaxbump bench --json`: its documented fields, on the last line, with sane values (the
    figures themselves are benchmark output, never checked against a speed). A population of
    16 and blocks of 25 generations: the compiled init and chunk of the pinned test's solve."""
    small = ["--population", "16", "--generations", "25", "--repeats", "1", "--dp-k", "8"]
    code = main(["bench", str(configs / "scene1.toml"), *small, "--json"])
    assert code == 0
    last = capsys.readouterr().out.strip().splitlines()[-1]
    figures = json.loads(last)
    for field in (
        "population",
        "evaluations_per_s",
        "generations_per_s",
        "individuals_per_s",
        "compile_s",
        "peak_rss_mb",
        "numpy_evaluations_per_s",
        "native_evaluations_per_s",  # numba is in the test extra
        "speedup_vs_native",
        "dp_tours_per_s",  # the cycle DP decoder and its numba peer
        "native_dp_tours_per_s",
        "dp_speedup_vs_native",
        "dp_minplus_per_s",
    ):
        assert field in figures, field
        assert figures[field] > 0, field
    assert figures["native_threads"] >= 1 and "compilation_cache" in figures
    assert figures["numpy_peer"] == "run" and figures["native_peer"] == "run"
    assert figures["population"] == 16 and figures["generations"] == 25
    assert (
        abs(figures["individuals_per_s"] - 16 * figures["generations_per_s"])
        < 1e-6 * (figures["individuals_per_s"])
    )
    assert figures["dp_k"] == 8 and figures["dp_tasks"] == 3  # scene 1's task points
    assert main(["bench", str(configs / "scene1.toml"), "--repeats", "0"]) == 2
    assert main(["bench", str(configs / "scene1.toml"), "--dp-k", "-1"]) == 2


def test_plot_writes_every_picture(configs, tmp_path, capsys):
    out = tmp_path / "run"
    scene, small = small_scene(tmp_path, "scene1")  # the pinned test's solve of scene 1
    assert main(["solve", str(scene), "--out", str(out), *small, "--quiet"]) == 0
    scene = str(scene)
    assert (out / "history.csv").read_text().startswith("generation,run,wall_s,best_energy")
    pics = tmp_path / "pics"
    assert (
        main(
            [
                "plot",
                scene,
                str(out / "result.json"),
                "--out",
                str(pics),
                "--frames",
                "4",
                "--leg",
                "2",
            ]
        )
        == 0
    )
    for name in (
        "surface.png",
        "configurations.png",
        "intermediates.png",
        "tour.png",
        "convergence.png",
        "anytime.png",
        "motion.gif",
    ):
        assert (pics / name).stat().st_size > 5_000, name
    from PIL import Image

    with Image.open(pics / "motion.gif") as gif:
        assert gif.n_frames == 4
    assert main(["plot", scene, str(out / "result.json"), "--out", str(pics), "--leg", "9"]) == 2
    assert (
        main(["plot", str(configs / "scene3.toml"), str(out / "result.json"), "--out", str(pics)])
        == 2
    )  # a scene-I result does not fit scene III
    capsys.readouterr()
