"""What the layered descent costs and gives: the same solve without and with `[ga] descent`,
alternating, in one process. Run it twice, or after any solve of the scenes with and without
the descent, so that the persistent compilation cache is warm and the walls are the search's.

    python benchmarks/descent_cost.py [--scenes scene2,scene3] [--seeds 1] [--descent 4]
        [--repeats 1]

Prints one JSON line per solve (scene, seed, descent, cycle time, the exact checker's verdict,
wall) and, per scene and seed, the median walls and the cycle times of both.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from jaxbump import load_scene, solve
from jaxbump.evolution.settings import parse_seeds

ROOT = Path(__file__).resolve().parent.parent


def one(scene, seed: int, descent: int) -> dict:
    start = time.perf_counter()
    r = solve(scene, seed=seed, descent=descent).result
    return {
        "scene": scene.name,
        "seed": seed,
        "descent": descent,
        "cycle_time": r.cycle_time,
        "collision_free": r.collision_free,
        "wall_s": round(time.perf_counter() - start, 2),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenes", default="scene2,scene3")
    parser.add_argument("--seeds", type=parse_seeds, default=[1])
    parser.add_argument("--descent", type=int, default=4)
    parser.add_argument("--repeats", type=int, default=1)
    args = parser.parse_args()
    for name in args.scenes.split(","):
        scene = load_scene(ROOT / "configs" / f"{name}.toml")
        for seed in args.seeds:
            rows = {0: [], args.descent: []}
            for _ in range(args.repeats):
                for d in rows:
                    row = one(scene, seed, d)
                    print(json.dumps(row), flush=True)
                    rows[d].append(row)
            summary = {
                f"descent={d}": {
                    "cycle_time": rs[0]["cycle_time"],
                    "median_wall_s": float(np.median([x["wall_s"] for x in rs])),
                }
                for d, rs in rows.items()
            }
            print(json.dumps({"scene": scene.name, "seed": seed, **summary}), flush=True)


if __name__ == "__main__":
    main()
