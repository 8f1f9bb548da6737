"""Time to quality: how long the default solve of each shipped scene takes to come within 1% of
its best known cycle time (benchmarks/quality_best_known.json), compilation included.

    python benchmarks/time_to_quality.py [--seeds 0-4] [--scenes scene1,scene2,scene3]
                                         [--within 0.01] [--no-cache] [--out docs/time_to_quality]

Every solve runs in a fresh Python process, as `jaxbump solve` does, so its wall time holds the
imports and the compilation (cold with --no-cache; otherwise from the persistent compilation
cache once the first seed of a scene has filled it). For each scene and seed:

- solve_s: the wall time of the `solve()` call (compilation, all runs, the exact checks);
- process_s: the whole process, imports included, as the parent measured it;
- to_quality_s: the time from the start of the `solve()` call to the first generation whose
  best individual's cycle time is within `--within` of the best known, when the plan the solve
  returns is also within it and ok (collision-free by the exact checker); else empty: not
  reached. (The history records the surface's view of the best individual; only the final plan
  is checked exactly, hence the second condition.)

OUT gets time_to_quality.csv (a row a solve, written as it goes) and time_to_quality.md (the
medians over seeds per scene).
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

from cli_args import parse_seeds  # benchmarks/, the script's folder

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
BEST_KNOWN = HERE / "quality_best_known.json"
FIELDS = [
    "scene",
    "seed",
    "cycle_time",
    "best_known",
    "gap",
    "ok",
    "to_quality_s",
    "solve_s",
    "process_s",
    "compilation_cache",
]


def one(scene_path: str, seed: int, within: float) -> dict:
    """Solve once in this process and return the row (less process_s)."""
    t0 = time.perf_counter()
    import numpy as np

    import jaxbump
    from jaxbump.world.scene import load_scene

    scene = load_scene(scene_path)
    best = json.loads(BEST_KNOWN.read_text())[scene.name]["cycle_time"]
    start = time.perf_counter()
    sol = jaxbump.solve(scene, seed=seed)
    solve_s = time.perf_counter() - start
    r = sol.result
    # History wall_s counts from the solve's own clock, which starts after the first
    # compilation; put that offset back so the figure is from the start of the call.
    offset = solve_s - float(r.wall_time_s)
    ok = bool(r.collision_free) and float(r.max_position_error) <= 1e-3 * scene.size
    target = best * (1.0 + within)
    to_quality = None
    if ok and r.cycle_time <= target:
        hit = np.flatnonzero(np.asarray(sol.history.cycle_time) <= target)
        end = float(r.wall_time_s)  # reached by the final choice (or refinement) at the latest
        to_quality = offset + (float(sol.history.wall_s[hit[0]]) if hit.size else end)
    cache = jaxbump._cache.directory()
    return {
        "scene": scene.name,
        "seed": seed,
        "cycle_time": round(float(r.cycle_time), 6),
        "best_known": best,
        "gap": round(float(r.cycle_time) / best - 1.0, 6),
        "ok": ok,
        "to_quality_s": None if to_quality is None else round(to_quality, 2),
        "solve_s": round(solve_s, 2),
        "import_s": round(start - t0, 2),
        "compilation_cache": "off" if cache is None else "on",
    }


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seeds", default="0-4", type=parse_seeds)
    parser.add_argument("--scenes", default="scene1,scene2,scene3")
    parser.add_argument("--within", type=float, default=0.01)
    parser.add_argument("--no-cache", action="store_true", help="cold compilation every solve")
    parser.add_argument("--out", default=str(ROOT / "docs" / "time_to_quality"))
    parser.add_argument("--one", nargs=2, metavar=("SCENE", "SEED"), help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.one:
        print(json.dumps(one(args.one[0], int(args.one[1]), args.within)))
        return
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    env = dict(os.environ)
    if args.no_cache:
        env["JAXBUMP_CACHE"] = "off"
    rows = []
    with open(out / "time_to_quality.csv", "w", newline="") as f:
        writer = csv.DictWriter(f, FIELDS, extrasaction="ignore")
        writer.writeheader()
        for name in args.scenes.split(","):
            path = ROOT / "configs" / f"{name}.toml"
            for seed in args.seeds:
                start = time.perf_counter()
                cmd = [sys.executable, __file__, "--one", str(path), str(seed)]
                cmd += ["--within", str(args.within)]
                done = subprocess.run(cmd, env=env, capture_output=True, text=True)
                if done.returncode != 0:
                    raise SystemExit(f"{name} seed {seed} failed:\n{done.stderr[-3000:]}")
                row = json.loads(done.stdout.strip().splitlines()[-1])
                row["process_s"] = round(time.perf_counter() - start, 2)
                rows.append(row)
                writer.writerow(row)
                f.flush()
                print(
                    f"{name} seed {seed}: {row['cycle_time']:.4f} s (gap {100 * row['gap']:.1f}%,"
                    f" ok {row['ok']}), to quality {row['to_quality_s']}, solve {row['solve_s']}"
                    f" s, process {row['process_s']} s, cache {row['compilation_cache']}",
                    flush=True,
                )
    lines = [
        f"Time to within {100 * args.within:g}% of the best known, default solve, seeds "
        f"{args.seeds[0]}-{args.seeds[-1]}, compilation cache "
        f"{'off' if args.no_cache else 'on (the first seed of each scene fills it)'}.",
        "",
        "| scene | best known (s) | median cycle time (s) | seeds within | median time to"
        " quality (s) | median solve (s) | median process (s) |",
        "|---|---|---|---|---|---|---|",
    ]
    for name in dict.fromkeys(r["scene"] for r in rows):
        mine = [r for r in rows if r["scene"] == name]
        reached = [r["to_quality_s"] for r in mine if r["to_quality_s"] is not None]
        med = statistics.median
        # a seed that never got there counts as infinitely slow
        to_quality = med(reached + [float("inf")] * (len(mine) - len(reached)))
        lines.append(
            f"| {name} | {mine[0]['best_known']:.3f} | {med(r['cycle_time'] for r in mine):.3f}"
            f" | {len(reached)}/{len(mine)} | "
            f"{'not reached' if to_quality == float('inf') else f'{to_quality:.1f}'}"
            f" | {med(r['solve_s'] for r in mine):.1f} | {med(r['process_s'] for r in mine):.1f} |"
        )
    (out / "time_to_quality.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
