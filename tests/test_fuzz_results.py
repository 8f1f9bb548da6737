"""Fuzz `jaxbump verify`'s input: any bytes, byte mutations of a valid result.json, and value
mutations of its keys either load and check (a Verification) or raise ResultError /
SolutionError with a one-line message; no other exception escapes, and the CLI exits 2.
HYPOTHESIS_PROFILE=long runs more examples."""

import json
import os
import tempfile
from pathlib import Path

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from jaxbump.model.checker import SolutionError, Verification, verify
from jaxbump.search.result import FIELDS, ResultError, load_result
from jaxbump.tools.cli import main
from jaxbump.world.scene import load_scene

EXAMPLES = 2000 if os.environ.get("HYPOTHESIS_PROFILE") == "long" else 60
CONFIGS = Path(__file__).resolve().parents[1] / "configs"
SCENE = load_scene(CONFIGS / "scene1.toml")

rng = np.random.default_rng(0)
m, n, r = SCENE.num_tasks, SCENE.num_joints, SCENE.intermediate
VALID = {
    "scene": SCENE.name,
    "tour": [2, 3, 1],
    "task_configs": rng.uniform(0, 6, (m, n)).round(3).tolist(),
    "intermediate_configs": rng.uniform(0, 6, (m, r, n)).round(3).tolist(),
    "cycle_time": 12.0,
    "flat": 0.1,
    "position_error": 0.01,
    "max_position_error": 0.5,
    "objective": 0.03,
    "collision_free": False,
    "min_clearance": -0.1,
    "generations": 10,
    "evaluations": 100,
    "wall_time_s": 1.0,
    "seed": 0,
}
TEXT = json.dumps(VALID).encode()
ODD = st.one_of(
    st.none(),
    st.booleans(),
    st.integers(-10, 10),
    st.floats(allow_nan=True),
    st.text(max_size=5),
    st.lists(st.integers(-3, 5), max_size=5),
    st.lists(st.lists(st.floats(-10, 10), max_size=4), max_size=4),
)


def _check(data: bytes):
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "result.json"
        path.write_bytes(data)
        try:
            result = load_result(path)
        except ResultError as err:
            assert "\n" not in str(err) and str(err).startswith(str(path))
            return
        try:
            assert isinstance(verify(SCENE, result), Verification)
        except SolutionError as err:
            assert "\n" not in str(err)


def test_the_valid_result_checks():
    _check(TEXT)
    assert load_result_ok(TEXT)


def load_result_ok(data):
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "r.json"
        path.write_bytes(data)
        return load_result(path).tour == [2, 3, 1]


@settings(max_examples=EXAMPLES, deadline=None)
@given(st.binary(max_size=300))
def test_any_bytes(data):
    _check(data)


@settings(max_examples=EXAMPLES, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.data())
def test_byte_mutations(data):
    raw = bytearray(TEXT)
    for _ in range(data.draw(st.integers(1, 3))):
        i = data.draw(st.integers(0, len(raw) - 1))
        raw[i] = data.draw(st.integers(0, 255))
    _check(bytes(raw))


@settings(max_examples=EXAMPLES, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.sampled_from(FIELDS + ("variant", "refinement", "extra")), ODD, st.booleans())
def test_value_mutations(key, value, delete):
    doc = dict(VALID)
    if delete and key in doc:
        del doc[key]
    else:
        doc[key] = value
    _check(json.dumps(doc).encode())


def test_cli_exit_codes_on_malformed_results(tmp_path, capsys):
    scene = str(CONFIGS / "scene1.toml")
    bad = tmp_path / "bad.json"
    for text in (
        "{",
        "[]",
        json.dumps({**VALID, "tour": [1, 1, 2]}),
        json.dumps({**VALID, "task_configs": [[0.0] * n] * (m - 1)}),
    ):
        bad.write_text(text)
        assert main(["verify", scene, str(bad)]) == 2
        err = capsys.readouterr().err
        assert err.startswith("jaxbump: ") and err.count("\n") == 1
