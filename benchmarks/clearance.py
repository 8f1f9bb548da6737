"""Throughput of the certified clearance that every roadmap and descent edge check runs:
`roadmap.pose_clearance` (poses a second) and `roadmap.certify_once` (moves a second, at a few
pose counts), on a scene's obstacles with uniform random configurations, compiled first, the
median of `--repeats` timed calls.

    python benchmarks/clearance.py [--scenes configs/scene3.toml,...] [--count 65536]
        [--repeats 3]

Prints one JSON line per scene and figure.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from jaxbump import load_scene
from jaxbump.search import roadmap
from jaxbump.tools.bench import median_time
from jaxbump.world.problem import make_problem

ROOT = Path(__file__).resolve().parent.parent


def median_wall(fn, repeats: int) -> float:
    """`bench.median_time` of `fn`, run once before timing (compiled)."""
    fn()
    return median_time(fn, repeats)


def figures(scene, count: int, repeats: int, rng) -> list[dict]:
    """The figures of one scene, as JSON rows."""
    problem, obs = make_problem(scene), roadmap.obstacles_of(scene)
    lo, hi = np.asarray(problem.joint_lo), np.asarray(problem.joint_hi)
    a, b = (rng.uniform(lo, hi, (count, lo.shape[0])).astype(np.float32) for _ in "ab")
    clearance = jax.jit(lambda t: roadmap.pose_clearance(problem, obs, t))
    x = jnp.asarray(a)
    row = {"scene": scene.name, "obstacle_edges": int(obs.start.shape[0])}
    wall = median_wall(lambda: clearance(x).block_until_ready(), repeats)
    rows = [{**row, "figure": "pose_clearance", "poses_per_s": round(count / wall)}]
    for samples in (2, 8, 32):
        wall = median_wall(lambda s=samples: roadmap.certify_once(problem, obs, a, b, s), repeats)
        figure = {
            "figure": "certify_once",
            "poses": samples + 1,
            "moves_per_s": round(count / wall),
        }
        rows.append({**row, **figure, "poses_per_s": round(count * (samples + 1) / wall)})
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenes", default="configs/scene3.toml")
    ap.add_argument("--count", type=int, default=65536, help="poses, and moves, a call")
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()
    rng = np.random.default_rng(0)
    for path in args.scenes.split(","):
        scene = load_scene(path if Path(path).is_absolute() else ROOT / path)
        for row in figures(scene, args.count, args.repeats, rng):
            print(json.dumps(row))


if __name__ == "__main__":
    main()
