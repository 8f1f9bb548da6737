"""What the roadmap's pruning saves: the same roadmap (same key, settings and scene) built
unpruned and pruned at (1 + roadmap_slack) x the time of a plan known free, in one process,
the pruned one built twice so that its second build's wall is warm. The plan is a default solve's
(without the roadmap) of the same seed when the exact checker finds it free and on its points,
as in a solve with `[ga] roadmap` (`solver.known_free_time`).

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
from jaxbump.model.checker import missed_tasks
from jaxbump.search import discrete
from jaxbump.world.problem import make_problem

ROOT = Path(__file__).resolve().parent.parent


def cpu_ticks() -> tuple[int, int]:
    """(steal, all) CPU ticks of the machine so far (/proc/stat; zeros where there is none):
    on a shared virtual machine the host's other guests take the stolen share."""
    try:
        fields = [int(x) for x in Path("/proc/stat").read_text().split("\n")[0].split()[1:]]
    except (OSError, ValueError):
        return 0, 0
    return (fields[7] if len(fields) > 7 else 0), sum(fields[:8])


def build(scene, problem, rs, key, upper: float, times: int) -> dict:
    walls = []
    for _ in range(times):
        steal, total = cpu_ticks()
        start = time.perf_counter()
        found = discrete.discrete_plans(key, scene, problem, rs, upper)
        walls.append(time.perf_counter() - start)
        steal_after, total_after = cpu_ticks()
    stolen = (steal_after - steal) / max(total_after - total, 1)
    return {
        "wall_s": round(walls[-1], 2),
        "steal": round(stolen, 3),
        "certified_edges": found.edges,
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
            free = sol.result.collision_free and not missed_tasks(scene, sol.plan, sol.verification)
            known = sol.result.cycle_time if free else np.inf
            key = jax.random.fold_in(jax.random.key(seed), 3000)
            for upper in (np.inf, (1 + s.roadmap_slack) * known):
                row = {"scene": name, "seed": seed, "known_free_s": known, "upper_s": upper}
                row.update(build(scene, problem, rs, key, upper, 2 if np.isfinite(upper) else 1))
                print(json.dumps(row), flush=True)
                rows.append(row)
                write(args, rows)


def write(args, rows) -> None:
    lines = [
        "# The roadmap's pruning",
        "",
        "Written by `python benchmarks/roadmap_cost.py "
        f"--scenes {args.scenes} --seeds {','.join(map(str, args.seeds))} "
        f"--roadmap {args.roadmap}` (2 cores; the table is rewritten after every build, so it "
        "holds the builds done). Upper: (1 + roadmap_slack) x the default solve's plan, "
        "free by the exact checker; inf: unpruned, built once (its wall is its edges' "
        "checks, hardly its compilation). A pruned roadmap is built twice, the wall the "
        "second's. CPU stolen: the share of the machine's CPU time the host gave to other guests "
        "during that build (/proc/stat), which slows the wall by about 1 / (1 - it).",
        "",
        "| scene | seed | upper (s) | wall (s) | CPU stolen | certified edges "
        "| fastest cycle (s) |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        fastest = "-" if r["fastest_cycle"] is None else f"{r['fastest_cycle']:.4f}"
        lines.append(
            f"| {r['scene']} | {r['seed']} | {r['upper_s']:.4f} | {r['wall_s']:.2f} | "
            f"{r['steal']:.0%} | {r['certified_edges']} | {fastest} |"
        )
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text("\n".join(lines) + "\n")


if __name__ == "__main__":
    main()
