"""What the roadmap's pruning saves: the same roadmap (same key, settings and scene) built
unpruned and pruned at (1 + roadmap_slack) x the time of a plan known free, in one process,
each built twice so that the second build's wall is warm. The plan is a default solve's
(without the roadmap) of the same seed, as in a solve with `[ga] roadmap`, its time certified
by the roadmap's own check (`solver.known_free_time`).

    python benchmarks/roadmap_cost.py [--scenes scene1,scene2,scene3] [--seeds 0-2]
        [--roadmap 64] [--out docs/roadmap/roadmap_cost.md]

Prints one JSON line per build (scene, seed, pruned, warm wall, certified edges, the fastest
cycle of the best tours) and writes the table to --out.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import jax
import numpy as np

from jaxbump import load_scene, solve
from jaxbump.evolution import settings as settings_lib
from jaxbump.evolution.settings import parse_seeds
from jaxbump.search import discrete
from jaxbump.search import roadmap as roadmap_lib
from jaxbump.search.solver import known_free_time
from jaxbump.world.problem import make_problem

ROOT = Path(__file__).resolve().parent.parent


def build(scene, problem, rs, key, upper: float) -> dict:
    walls = []
    for _ in range(2):
        start = time.perf_counter()
        found = discrete.discrete_plans(key, scene, problem, rs, upper)
        walls.append(time.perf_counter() - start)
    roadmap, _ = discrete.build_roadmap(key, scene, problem, rs, upper)
    return {
        "warm_wall_s": round(walls[1], 2),
        "cold_wall_s": round(walls[0], 2),
        "certified_edges": int(np.isfinite(np.asarray(roadmap.time)).sum() // 2),
        "fastest_cycle": float(found.times[0]) if found.times.size else None,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenes", default="scene1,scene2,scene3")
    parser.add_argument("--seeds", type=parse_seeds, default=[0, 1, 2])
    parser.add_argument("--roadmap", type=int, default=64)
    parser.add_argument("--out", type=Path, default=ROOT / "docs" / "roadmap" / "roadmap_cost.md")
    args = parser.parse_args()
    rows = []
    for name in args.scenes.split(","):
        scene = load_scene(ROOT / "configs" / f"{name}.toml")
        problem = make_problem(scene)
        for seed in args.seeds:
            s, config, _ = settings_lib.resolve(scene, seed=seed, roadmap=args.roadmap)
            rs = discrete.settings_of(s)
            sol = solve(scene, seed=seed)
            plan = jax.tree_util.tree_map(lambda x: x[None], sol.plan)
            known = known_free_time(problem, roadmap_lib.obstacles_of(scene), plan, rs.edge_samples)
            key = jax.random.fold_in(jax.random.key(seed), 3000)
            for upper in (np.inf, (1 + s.roadmap_slack) * known):
                row = {"scene": name, "seed": seed, "known_free_s": known, "upper_s": upper}
                row.update(build(scene, problem, rs, key, upper))
                print(json.dumps(row), flush=True)
                rows.append(row)
    lines = [
        "# The roadmap's pruning",
        "",
        "Written by `python benchmarks/roadmap_cost.py "
        f"--scenes {args.scenes} --seeds {','.join(map(str, args.seeds))} "
        f"--roadmap {args.roadmap}` (2 cores). Upper: (1 + roadmap_slack) x the default "
        "solve's plan, certified by the roadmap's check; inf: unpruned. Walls: the second "
        "build in the process.",
        "",
        "| scene | seed | upper (s) | warm wall (s) | certified edges | fastest cycle (s) |",
        "|---|---|---|---|---|---|",
    ]
    for r in rows:
        fastest = "-" if r["fastest_cycle"] is None else f"{r['fastest_cycle']:.4f}"
        lines.append(
            f"| {r['scene']} | {r['seed']} | {r['upper_s']:.4f} | {r['warm_wall_s']:.2f} | "
            f"{r['certified_edges']} | {fastest} |"
        )
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text("\n".join(lines) + "\n")


if __name__ == "__main__":
    main()
