"""The shipped scenes' results, bit for bit: a restructuring must not change one.

tests/data/pinned_small.json holds result.json (less `wall_time_s`) of configs/scene1-3 at
seeds 0-2 with benchmarks/pinned.py's SMALL settings (every stage of the default solve, a small
GA), and the environment they were made in (JAX, jaxlib, NumPy, CPU model): elsewhere the test
skips, saying why. A change that is meant to change results re-pins them, and says so in its
commit:

    cd benchmarks && python pinned.py --write ../tests/data/pinned_small.json --small
"""

import importlib.util
import json
import math
import sys

import pytest
from conftest import ROOT, SMALL

PINNED = ROOT / "tests" / "data" / "pinned_small.json"


def _pinned_module():
    path = ROOT / "benchmarks" / "pinned.py"
    spec = importlib.util.spec_from_file_location("pinned", path)
    module = importlib.util.module_from_spec(spec)
    sys.path.insert(0, str(path.parent))  # its `cli_args`
    try:
        spec.loader.exec_module(module)
    finally:
        sys.path.remove(str(path.parent))
    return module


WANT = json.loads(PINNED.read_text())


def test_the_pinned_settings_are_the_suites_small_solve():
    """conftest.SMALL (other tests' small solves, sharing the compiled programs) is what the
    pinned file was made with, and what benchmarks/pinned.py --small writes."""
    assert WANT["settings"] == SMALL == _pinned_module().SMALL


@pytest.mark.parametrize("scene", ["scene1", "scene2", "scene3"])
def test_shipped_scenes_give_the_pinned_results(scene):
    pinned = _pinned_module()
    here = pinned.environment()
    other = {k: (v, here.get(k)) for k, v in WANT["environment"].items() if here.get(k) != v}
    if other:  # bit-for-bit equality holds for one toolchain and CPU, not across them
        pytest.skip(f"pinned under another environment (pinned, here): {other}; re-pin to use")
    want = {k: v for k, v in WANT["results"].items() if k.startswith(f"{scene}/")}
    assert sorted(want) == [f"{scene}/seed{s}" for s in range(3)]
    got = pinned.pinned([scene], [0, 1, 2], WANT["settings"])
    assert pinned.differences({"results": want}, got) == []
    # and the comparison itself sees a change of one bit of one angle
    first = got["results"][f"{scene}/seed0"]
    first["task_configs"][0][0] = math.nextafter(first["task_configs"][0][0], math.inf)
    assert pinned.differences({"results": want}, got) != []
