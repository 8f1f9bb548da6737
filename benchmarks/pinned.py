"""Pinned results: the shipped scenes' result.json, less the wall time, for a set of seeds, so
that a change that should not change behaviour (a restructuring) can be shown to change no bit.

    python benchmarks/pinned.py --write FILE [--small] [--seeds 0-2] [--scenes scene1,...]
    python benchmarks/pinned.py --check FILE

--write solves every scene and seed and writes their result documents (Result.to_dict() without
`wall_time_s`, the one field that depends on the machine's load) to FILE, with the settings used.
--check solves again with FILE's settings and reports every document that differs, key by key;
it exits 1 on any difference. --small: the test suite's settings (SMALL, a population of 16 for
4 generations, 16 cluster candidates per task, a descent of 2 rounds on 16 nodes a layer, every
stage of the default solve after the GA still run); without it, the scenes' own defaults
(`jaxbump solve`), about 1-2 min a solve on 2 cores.

tests/data/pinned_small.json holds the --small documents of seeds 0-2 (tests/test_pinned.py
holds the suite's solves to tolerances of them on any machine; this script compares every bit,
in the environment they were pinned in); benchmarks/pinned_default.json holds the default
settings' documents, seeds 0-2: `python benchmarks/pinned.py --check
benchmarks/pinned_default.json` takes about 10-15 min on 2 cores.
"""

from __future__ import annotations

import argparse
import json
import platform
import sys
from pathlib import Path

from cli_args import parse_seeds  # benchmarks/, the script's folder

ROOT = Path(__file__).resolve().parent.parent
SCENES = ("scene1", "scene2", "scene3")
# cluster_seed 16 (the default 128), roadmap 16 and roadmap_vias 120 (64 and 1600): the cluster
# DP's and the roadmap's stages run as in the default solve, on fewer candidates per task, so
# that the suite's three scenes x three seeds take less time. The test suite's small solve is
# this dict (tests/conftest.py loads it from here).
SMALL = {
    "population": 16,
    "generations": 4,
    "cluster_seed": 16,
    "roadmap": 16,
    "roadmap_vias": 120,
    "descent_nodes": 16,
    "descent_local": 8,
    "descent_rounds": 2,
}


def document(scene_name: str, seed: int, overrides: dict) -> dict:
    """The result document of one solve of configs/<scene_name>.toml, less `wall_time_s`."""
    from jaxbump import solve
    from jaxbump.world.scene import load_scene

    scene = load_scene(ROOT / "configs" / f"{scene_name}.toml")
    doc = solve(scene, seed=seed, **overrides).result.to_dict()
    del doc["wall_time_s"]
    return doc


def environment() -> dict:
    """What bit-for-bit equality holds under: the same JAX, jaxlib and NumPy, the same CPU
    model (XLA compiles for the host's instruction set)."""
    import jax
    import jaxlib
    import numpy

    cpu = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo") as f:
            cpu = next(line.split(":", 1)[1].strip() for line in f if line.startswith("model name"))
    except (OSError, StopIteration):
        pass
    return {
        "jax": jax.__version__,
        "jaxlib": jaxlib.__version__,
        "numpy": numpy.__version__,
        "cpu": cpu,
    }


def pinned(scenes, seeds, overrides: dict) -> dict:
    return {
        "environment": environment(),
        "settings": overrides,
        "results": {
            f"{name}/seed{seed}": document(name, seed, overrides)
            for name in scenes
            for seed in seeds
        },
    }


def differences(want: dict, got: dict) -> list[str]:
    """One line per result (scene/seed) and key whose value differs, bit for bit."""
    lines = []
    for run, doc in want["results"].items():
        other = got["results"].get(run)
        if other is None:
            lines.append(f"{run}: not solved")
            continue
        for key in sorted(set(doc) | set(other)):
            if doc.get(key) != other.get(key):
                was, now = str(doc.get(key))[:60], str(other.get(key))[:60]
                lines.append(f"{run}: {key}: pinned {was}, now {now}")
    return lines


def check(path) -> list[str]:
    """Solve again with the pinned file's settings; the differences (none: identical). Under
    another environment (`environment`) the first line says so: bits may differ there."""
    want = json.loads(Path(path).read_text())
    here = environment()
    other = [
        f"environment: {k} pinned {v}, here {here.get(k)}"
        for k, v in want.get("environment", {}).items()
        if here.get(k) != v
    ]
    runs = [r.split("/seed") for r in want["results"]]
    scenes = sorted({name for name, _ in runs})
    seeds = sorted({int(seed) for _, seed in runs})
    diff = differences(want, pinned(scenes, seeds, want["settings"]))
    return other + diff if diff else diff


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    mode = ap.add_mutually_exclusive_group(required=True)
    mode.add_argument("--write", metavar="FILE")
    mode.add_argument("--check", metavar="FILE")
    ap.add_argument("--small", action="store_true", help="the test suite's settings")
    ap.add_argument("--seeds", default="0-2")
    ap.add_argument("--scenes", default=",".join(SCENES))
    args = ap.parse_args(argv)
    if args.check:
        diff = check(args.check)
        print("\n".join(diff) if diff else f"{args.check}: every result identical")
        return 1 if diff else 0
    scenes = [s.strip() for s in args.scenes.split(",") if s.strip()]
    bad = [s for s in scenes if s not in SCENES]
    if bad:
        ap.error(f"--scenes: expected some of {', '.join(SCENES)}, got {bad}")
    doc = pinned(scenes, parse_seeds(args.seeds), SMALL if args.small else {})
    Path(args.write).parent.mkdir(parents=True, exist_ok=True)
    Path(args.write).write_text(json.dumps(doc, indent=1) + "\n")
    print(f"{args.write}: {len(doc['results'])} results")
    return 0


if __name__ == "__main__":
    sys.exit(main())
