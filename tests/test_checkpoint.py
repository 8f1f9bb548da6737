"""Checkpoint and resume (search/checkpoint.py): a solve killed mid-run and resumed ends with
the result of an uninterrupted solve, bit for bit (wall time apart); damaged or mismatched
checkpoints are refused with one line."""

import hashlib
import json
import os
import signal
import subprocess
import sys
from pathlib import Path

import jax
import numpy as np
import pytest
from conftest import small_scene
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from jaxbump import load_scene
from jaxbump.evolution import ga
from jaxbump.evolution.settings import config_of
from jaxbump.evolution.settings import of_scene as solve_settings
from jaxbump.search import checkpoint
from jaxbump.tools.cli import main
from jaxbump.world.problem import make_problem

# conftest.SMALL's population (the pinned test's compiled GA), two chunks of generations a run;
# the scene is small_scene's copy of scene 1 (SMALL's cluster seed: the pinned test's DP)
FLAGS = ["--population", "16", "--generations", "50", "--seed", "4", "--quiet"]


def _result(path):
    data = json.loads(Path(path).read_text())
    data.pop("wall_time_s")
    return data


# The solve kills itself (SIGKILL) the moment its first checkpoint is complete: a kill at that
# point of the run on any machine, however fast, with no race against a watching process.
KILL_AFTER_FIRST_CHECKPOINT = """
import os, signal, sys
from jaxbump.search import checkpoint
real = checkpoint.save
def save(*args, **kwargs):
    real(*args, **kwargs)
    os.kill(os.getpid(), signal.SIGKILL)
checkpoint.save = save
from jaxbump.tools.cli import main
sys.exit(main(sys.argv[1:]))
"""


@pytest.fixture(scope="module")
def killed(configs, tmp_path_factory):
    """A solve of scene 1 killed (SIGKILL) right after its first checkpoint; its folder."""
    root = tmp_path_factory.mktemp("killed")
    ck = root / "ck"
    scene, _ = small_scene(root, "scene1")
    cmd = [sys.executable, "-c", KILL_AFTER_FIRST_CHECKPOINT, "solve", str(scene)]
    cmd += ["--out", str(root / "never"), "--checkpoint", str(ck), "--checkpoint-every", "1"]
    done = subprocess.run(cmd + FLAGS, capture_output=True, text=True, timeout=600)
    assert done.returncode == -signal.SIGKILL, done.stderr[-2000:]
    assert not (root / "never" / "result.json").exists()
    return ck


def test_resume_after_kill_is_bit_identical(configs, killed, tmp_path):
    meta = json.loads(checkpoint.latest(killed).read_text())
    assert meta["run"] == 0 and 0 < meta["generation"] < 50  # stopped inside the first run
    scene = str(killed.parent / "scene1.toml")  # the killed solve's scene file
    assert main(["solve", scene, "--out", str(tmp_path / "resumed"), "--resume", str(killed)]) == 0
    assert main(["solve", scene, "--out", str(tmp_path / "whole")] + FLAGS) == 0
    resumed, whole = (
        _result(tmp_path / "resumed/result.json"),
        _result(tmp_path / "whole/result.json"),
    )
    assert resumed == whole
    # the history goes on from the checkpoint: as many generations as the uninterrupted one
    rows = lambda d: (tmp_path / d / "history.csv").read_text().splitlines()  # noqa: E731
    assert len(rows("resumed")) == len(rows("whole"))
    assert [r.split(",")[3:] for r in rows("resumed")] == [r.split(",")[3:] for r in rows("whole")]


def _copy(src, dst):
    dst.mkdir()
    for p in src.iterdir():
        (dst / p.name).write_bytes(p.read_bytes())
    return dst


def _resume(configs, ck, tmp_path, capsys, *extra):
    scene = str(configs / "scene1.toml")
    code = main(["solve", scene, "--out", str(tmp_path / "o"), "--resume", str(ck), *extra])
    err = capsys.readouterr().err.strip()
    return code, err


def test_truncated_checkpoint_is_refused(configs, killed, tmp_path, capsys):
    ck = _copy(killed, tmp_path / "ck")
    npz = next(ck.glob("*.npz"))
    npz.write_bytes(npz.read_bytes()[: npz.stat().st_size // 2])
    code, err = _resume(configs, ck, tmp_path, capsys)
    assert code == 2 and "truncated or altered" in err and len(err.splitlines()) == 1


@pytest.mark.parametrize(
    "damage, message",
    [
        (lambda ck: next(ck.glob("*.npz")).unlink(), "cannot read its arrays"),
        (lambda ck: next(ck.glob("*.json")).write_text("{"), "not a readable JSON"),
        (lambda ck: next(ck.glob("*.json")).write_text("[]"), "expected a JSON object"),
        (lambda ck: [p.unlink() for p in ck.iterdir()], "no checkpoint"),
    ],
)
def test_damaged_checkpoints_are_refused(configs, killed, tmp_path, capsys, damage, message):
    ck = _copy(killed, tmp_path / "ck")
    damage(ck)
    code, err = _resume(configs, ck, tmp_path, capsys)
    assert code == 2 and message in err and len(err.splitlines()) == 1, err


def test_other_settings_or_scene_are_refused(configs, killed, tmp_path, capsys):
    code, err = _resume(configs, killed, tmp_path, capsys, "--population", "50")
    assert code == 2 and "other settings (population differ)" in err
    code, err = _resume(configs, tmp_path / "nowhere", tmp_path, capsys)
    assert code == 2 and "no such checkpoint folder" in err
    scene2 = str(configs / "scene2.toml")
    code = main(["solve", scene2, "--out", str(tmp_path / "o"), "--resume", str(killed)])
    err = capsys.readouterr().err.strip()
    assert code == 2 and "another scene" in err


@pytest.fixture(scope="module")
def loader(configs, killed):
    """load() against scene 1 with the killed run's settings (no solve, no compile)."""
    scene = load_scene(configs / "scene1.toml")
    s = solve_settings(scene, **checkpoint.read_settings(killed))
    problem = make_problem(scene)
    config = config_of(scene, s)
    template = jax.eval_shape(lambda k: ga.init(k, problem, config), jax.random.key(0))
    return lambda folder: checkpoint.load(folder, problem=problem, settings=s, template=template)


def test_a_saved_checkpoint_loads_back_exactly(configs, loader, killed, tmp_path):
    ck = loader(killed)
    meta = json.loads(checkpoint.latest(killed).read_text())
    assert ck.run == meta["run"] and int(ck.state.generation) == meta["generation"]
    scene = load_scene(configs / "scene1.toml")
    s = solve_settings(scene, **meta["settings"])
    checkpoint.save(tmp_path / "again", ck, problem=make_problem(scene), settings=s)
    checkpoint.save(tmp_path / "again", ck, problem=make_problem(scene), settings=s)
    names = sorted(p.name for p in (tmp_path / "again").iterdir())
    assert names == ["ckpt-000001.json", "ckpt-000001.npz"]  # the older one removed
    back = loader(tmp_path / "again")
    flat = lambda c: jax.tree_util.tree_leaves(c._replace(key=None))  # noqa: E731
    for a, b in zip(flat(ck.state), flat(back.state), strict=True):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    np.testing.assert_array_equal(
        jax.random.key_data(ck.state.key), jax.random.key_data(back.state.key)
    )
    assert back.history.keys() == ck.history.keys() and back.elapsed_s == ck.elapsed_s


@settings(
    max_examples=40,
    deadline=None,
    suppress_health_check=[HealthCheck.function_scoped_fixture],
)
@given(st.data())
def test_fuzzed_checkpoints_load_or_are_refused(loader, killed, tmp_path_factory, data):
    """Byte mutations of the .json, or of the .npz with its recorded SHA-256 updated (a crafted
    file), give a Checkpoint or a one-line CheckpointError, nothing else."""
    folder = _copy(killed, tmp_path_factory.mktemp("fuzz") / "ck")
    target = data.draw(st.sampled_from(["json", "npz"]))
    path = next(folder.glob(f"*.{target}"))
    raw = bytearray(path.read_bytes())
    for _ in range(data.draw(st.integers(1, 8))):
        i = data.draw(st.integers(0, len(raw) - 1))
        raw[i] = data.draw(st.integers(0, 255))
    if data.draw(st.booleans()):
        raw = raw[: data.draw(st.integers(0, len(raw)))]
    path.write_bytes(bytes(raw))
    if target == "npz":
        meta_path = next(folder.glob("*.json"))
        meta = json.loads(meta_path.read_text())
        meta["npz_sha256"] = hashlib.sha256(bytes(raw)).hexdigest()
        meta_path.write_text(json.dumps(meta))
    try:
        ck = loader(folder)
    except checkpoint.CheckpointError as err:
        assert "\n" not in str(err)
    else:
        assert ck.state.population.tour.shape[0] == 16
    for p in folder.iterdir():
        os.remove(p)


def test_settings_of_a_wrong_type_are_refused(configs, killed, tmp_path, capsys):
    ck = _copy(killed, tmp_path / "ck")
    meta_path = next(ck.glob("*.json"))
    meta = json.loads(meta_path.read_text())
    meta["settings"]["population"] = "sixteen"
    meta_path.write_text(json.dumps(meta))
    code, err = _resume(configs, ck, tmp_path, capsys)
    assert code == 2 and "settings: population: expected int" in err, err
