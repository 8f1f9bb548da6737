"""Install as a user does: the wheel, built from the sources, installed (not editable) into a
fresh venv with its dependencies only, then the commands run from outside the source tree, so
nothing of the repository (benchmarks/, the editable path) can stand in for the package."""

import json
import os
import shutil
import subprocess
import sys
import venv
import zipfile

import pytest
from conftest import ROOT, small_scene

import jaxbump

pytestmark = pytest.mark.slow


def run(args, cwd, env=None, codes=(0,)):
    done = subprocess.run(
        args, cwd=cwd, capture_output=True, text=True, timeout=600, env=env, check=False
    )
    message = f"{args}: exit {done.returncode}\n{done.stdout}\n{done.stderr}"
    assert done.returncode in codes, message
    return done.stdout


def test_the_wheel_installs_and_runs_without_the_source_tree(tmp_path):
    source = tmp_path / "source"  # what the wheel is built from: the package, no checkout
    source.mkdir()
    for name in ("pyproject.toml", "README.md"):
        shutil.copy(ROOT / name, source / name)
    shutil.copytree(
        ROOT / "jaxbump", source / "jaxbump", ignore=shutil.ignore_patterns("__pycache__")
    )
    run(
        [sys.executable, "-m", "pip", "wheel", "--no-deps", "-q", "-w", "dist", str(source)],
        tmp_path,
    )
    (wheel,) = (tmp_path / "dist").glob("jaxbump-*.whl")
    names = zipfile.ZipFile(wheel).namelist()
    assert "jaxbump/tools/numpy_peer.py" in names and "jaxbump/tools/native_peer.py" in names
    assert not [n for n in names if n.startswith(("tests/", "benchmarks/", "configs/"))]

    env_dir = tmp_path / "venv"
    venv.create(env_dir, with_pip=True)
    bin_dir = env_dir / "bin"
    # --no-compile: no .pyc for all of jax and scipy up front (imports compile what they use)
    run([bin_dir / "python", "-m", "pip", "install", "-q", "--no-compile", str(wheel)], tmp_path)
    work = tmp_path / "work"  # not the repository: only the installed package is importable
    work.mkdir()
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV")}
    where = run(
        [bin_dir / "python", "-c", "import jaxbump; print(jaxbump.__file__)"], work, env=env
    )
    assert where.strip().startswith(str(env_dir)), where
    version = run([bin_dir / "jaxbump", "--version"], work, env=env)
    assert version.strip() == f"jaxbump {jaxbump.__version__}"

    # scenes are the user's input, not package data: a copy of scene 1 for the suite's small
    # solve (conftest.small_scene), whose programs the cache holds from the pinned test
    scene, small = small_scene(tmp_path, "scene1")
    solve = [bin_dir / "jaxbump", "solve", str(scene), "--out", "out", "--quiet", *small]
    run(solve, work, env=env)  # exit 0: the same solve as test_cli's, collision-free
    result = json.loads((work / "out" / "result.json").read_text())
    assert len(result["tour"]) == 3 and result["cycle_time"] > 0
    assert result["collision_free"] is True and (work / "out" / "trajectory.csv").exists()

    # the compiled init and chunk of 25 generations of the pinned test's solve (the cache)
    bench = ["bench", str(scene), "--population", "16", "--generations", "25", "--repeats", "1"]
    last = run([bin_dir / "jaxbump", *bench, "--json"], work, env=env).strip().splitlines()[-1]
    figures = json.loads(last)
    assert figures["numpy_peer"] == "run" and figures["numpy_evaluations_per_s"] > 0
    # numba is an optional extra, not in a plain install: the JSON says the peer did not run
    assert figures["native_peer"].startswith("not run: numba is not installed")
    assert figures["native_evaluations_per_s"] is None
