"""Fuzz the scene loader: any bytes, or any mutation of a valid scene, either load into a Scene
or raise SceneError; no other exception escapes. Bounded example counts keep this fast; for a
longer run: HYPOTHESIS_PROFILE=long python -m pytest tests/test_fuzz.py"""

import os
import tomllib

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from jaxbump import Scene, SceneError, parse_scene

EXAMPLES = 5000 if os.environ.get("HYPOTHESIS_PROFILE") == "long" else 200

with open(os.path.join(os.path.dirname(__file__), "..", "configs", "scene3.toml"), "rb") as f:
    VALID = f.read()
DOC = tomllib.loads(VALID.decode())


def _loads_or_scene_error(data):
    try:
        assert isinstance(parse_scene(data, "fuzz.toml"), Scene)
    except SceneError as err:
        assert "\n" not in str(err) and str(err).startswith("fuzz.toml: ")


@settings(max_examples=EXAMPLES, deadline=None)
@given(st.binary(max_size=400))
def test_any_bytes(data):
    _loads_or_scene_error(data)


@settings(max_examples=EXAMPLES, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.data())
def test_byte_mutations_of_a_valid_scene(data):
    raw = bytearray(VALID)
    for _ in range(data.draw(st.integers(1, 4))):
        i = data.draw(st.integers(0, len(raw) - 1))
        op = data.draw(st.sampled_from(["flip", "delete", "insert"]))
        if op == "flip":
            raw[i] = data.draw(st.integers(0, 255))
        elif op == "delete":
            del raw[i]
        else:
            raw.insert(i, data.draw(st.sampled_from(b'0123456789.-[],="e\n ')))
    _loads_or_scene_error(bytes(raw))


VALUES = st.one_of(
    st.none(),
    st.booleans(),
    st.integers(-(10**6), 10**6),
    st.floats(allow_nan=True, allow_infinity=True),
    st.text(max_size=5),
    st.lists(st.floats(-20, 20), max_size=4),
    st.lists(st.lists(st.floats(-20, 20), max_size=3), max_size=5),
)


def _dump(value):
    """A TOML literal for a fuzzed value (None: the key is removed)."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        if value != value:
            return "nan"
        return {float("inf"): "inf", float("-inf"): "-inf"}.get(value, repr(value))
    if isinstance(value, str):
        return '"' + value.replace("\\", "\\\\").replace('"', '\\"').replace("\n", "\\n") + '"'
    if isinstance(value, list):
        return "[" + ", ".join(_dump(v) for v in value) + "]"
    return repr(value)


SIMPLE_KEYS = [
    ("workspace", "origin"),
    ("workspace", "size"),
    ("robot", "base"),
    ("robot", "link_lengths"),
    ("robot", "joint_velocity"),
    ("robot", "joint_limits"),
    ("robot", "continuous"),
    ("robot", "link_width"),
    ("surface", "grid"),
    ("surface", "degree"),
    ("surface", "obstacle_height"),
    ("objective", "weights"),
    ("objective", "intermediate"),
    ("objective", "link_samples"),
    ("ga", "population"),
    ("ga", "mutation_rate"),
    ("ga", "encoding"),
    ("ga", "elitism"),
    ("ga", "motion_samples"),
]


@settings(max_examples=EXAMPLES, deadline=None)
@given(st.lists(st.tuples(st.sampled_from(SIMPLE_KEYS), VALUES), min_size=1, max_size=3))
def test_value_mutations(changes):
    tables = {s: dict(DOC.get(s, {})) for s in ("workspace", "robot", "surface", "objective", "ga")}
    for (section, key), value in changes:
        if value is None:
            tables[section].pop(key, None)
        else:
            tables[section][key] = value
    lines = [f"name = {_dump(DOC['name'])}"]
    for section, table in tables.items():
        lines.append(f"[{section}]")
        lines += [f"{k} = {_dump(v)}" for k, v in table.items()]
    for kind, key in (("obstacle", "polygon"), ("task", "point")):
        for item in DOC[kind]:
            lines += [f"[[{kind}]]", f"{key} = {_dump(item[key])}"]
    _loads_or_scene_error("\n".join(lines) + "\n")
