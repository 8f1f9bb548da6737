"""Solve the shipped scenes over seeds and print one line per solve plus a summary table.

    python benchmarks/scenes.py [--seeds 0-4] [--scenes configs/scene1.toml ...] [--out DIR]
                                [--preset paper] [--set encoding=paper ...]

Every figure is from the Result (exact checker for collision_free / max_position_error).
"""

from __future__ import annotations

import argparse
import json
import statistics
from pathlib import Path

from cli_args import parse_seeds, parse_sets  # benchmarks/, the script's folder

from jaxbump import load_scene, solve


def main():
    here = Path(__file__).resolve().parents[1]
    parser = argparse.ArgumentParser()
    parser.add_argument("--seeds", type=parse_seeds, default=list(range(5)))
    parser.add_argument(
        "--scenes", nargs="*", default=[str(here / "configs" / f"scene{i}.toml") for i in (1, 2, 3)]
    )
    parser.add_argument("--out", default=None, help="write each result.json here")
    parser.add_argument("--preset", default=None)
    parser.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="override a [ga] key, e.g. --set encoding=paper (ints and floats are parsed)",
    )
    args = parser.parse_args()
    overrides = parse_sets(args.set)
    rows = []
    for path in args.scenes:
        scene = load_scene(path)
        for seed in args.seeds:
            r = solve(scene, seed=seed, preset=args.preset, **overrides).result
            ok = r.collision_free and r.max_position_error < 0.01 * scene.size
            row = dict(
                scene=scene.name,
                seed=seed,
                tour="-".join(map(str, r.tour)),
                cycle_time=round(r.cycle_time, 4),
                collision_free=r.collision_free,
                min_clearance=round(r.min_clearance, 4),
                max_position_error=r.max_position_error,
                generations=r.generations,
                wall_time_s=r.wall_time_s,
                ok=ok,
            )
            rows.append(row)
            print(json.dumps(row), flush=True)
            if args.out:
                out = Path(args.out) / f"{scene.name}-seed{seed}.json"
                r.write(out)
    print(
        "\n| scene | seeds ok (collision-free, error < 1%) | cycle time min / median / max (s) "
        "| median wall (s) |"
    )
    print("|---|---|---|---|")
    for name in dict.fromkeys(r["scene"] for r in rows):
        sub = [r for r in rows if r["scene"] == name]
        tcs = [r["cycle_time"] for r in sub]
        print(
            f"| {name} | {sum(r['ok'] for r in sub)}/{len(sub)} | {min(tcs):.3f} / "
            f"{statistics.median(tcs):.3f} / {max(tcs):.3f} | "
            f"{statistics.median(r['wall_time_s'] for r in sub):.1f} |"
        )


if __name__ == "__main__":
    main()
