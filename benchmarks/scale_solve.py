"""Scale figures: whole default solves as M (task points) and n (joints) grow.

    python benchmarks/scale_solve.py [--grid 4x7,5x10,6x10,5x15,6x15] [--seed 0]
                                     [--out docs/scale]

For each N x M in the grid, a cluttered scene from `jaxbump.tools.generate.cluttered_scene(seed, N,
M)` (4 convex obstacles, every task point with a collision-free configuration, weights as the
shipped scenes) is solved with the default settings (`jaxbump solve SCENE`, no option), each
in a process of its own so that its peak RSS is its own. Recorded: wall time (compilation
included, an empty compilation cache: `--no-cache`), peak RSS, XLA's estimate of the memory one
compiled chunk of generations needs (`memory.memory_needed`), generations run, the cycle time,
and the exact checker's verdict (collision-free, max position error). OUT gets scale.csv (a
row a solve, written as it goes) and scale.png (wall time and peak RSS against M, one line per n).
Nothing in the code changes with M or n: the scene file is all that differs.
"""

from __future__ import annotations

import argparse
import csv
import json
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
COLUMNS = (
    "num_joints",
    "num_tasks",
    "seed",
    "wall_s",
    "peak_rss_mib",
    "chunk_estimate_mib",
    "generations",
    "cycle_time",
    "collision_free",
    "max_position_error",
    "exit_code",
)

CHILD = r"""
import json, resource, sys, time
start = time.perf_counter()
from jaxbump.tools import cache
cache.disable()
from jaxbump import load_scene
from jaxbump.evolution import memory
from jaxbump.world.problem import make_problem
from jaxbump.evolution.settings import config_of, of_scene
from jaxbump.search.solver import solve
scene = load_scene(sys.argv[1])
s = of_scene(scene)
need = memory.memory_needed(make_problem(scene), config_of(scene, s), 25)
sol = solve(scene)
r = sol.result
print(json.dumps({
    "wall_s": time.perf_counter() - start,
    "peak_rss_mib": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0,
    "chunk_estimate_mib": need / 2**20,
    "generations": r.generations,
    "cycle_time": r.cycle_time,
    "collision_free": r.collision_free,
    "max_position_error": r.max_position_error,
}))
"""


def grid(text: str) -> list[tuple[int, int]]:
    out = []
    for item in text.split(","):
        n, m = item.lower().split("x")
        out.append((int(n), int(m)))
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument(
        "--grid", default="4x7,5x10,6x10,5x15,6x15", help="NxM,... (joints x tasks)"
    )
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", default=str(ROOT / "docs" / "scale"))
    args = parser.parse_args()
    from jaxbump.tools.generate import cluttered_scene

    out = Path(args.out)
    (out / "scenes").mkdir(parents=True, exist_ok=True)
    rows = []
    with open(out / "scale.csv", "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=COLUMNS)
        writer.writeheader()
        for n, m in grid(args.grid):
            path = out / "scenes" / f"clutter{n}-m{m}-s{args.seed}.toml"
            path.write_text(cluttered_scene(args.seed, n, m))
            start = time.perf_counter()
            done = subprocess.run(
                [sys.executable, "-c", CHILD, str(path)], capture_output=True, text=True
            )
            row = {"num_joints": n, "num_tasks": m, "seed": args.seed, "exit_code": done.returncode}
            if done.returncode == 0:
                row.update(json.loads(done.stdout.strip().splitlines()[-1]))
            else:
                row["wall_s"] = time.perf_counter() - start
                print(done.stderr[-2000:], file=sys.stderr)
            writer.writerow(row)
            f.flush()
            rows.append(row)
            g = row.get
            print(
                f"n={n} M={m}: {g('wall_s', 0):.1f} s, peak RSS {g('peak_rss_mib', 0):.0f} MiB, "
                f"chunk {g('chunk_estimate_mib', 0):.0f} MiB, tc {g('cycle_time', -1):.4g} s, "
                f"free {g('collision_free')}, err {g('max_position_error', 0):.2g}",
                flush=True,
            )
    plot(rows, out / "scale.png")


def plot(rows, path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(10, 4))
    for n in sorted({r["num_joints"] for r in rows}):
        mine = sorted(
            (r for r in rows if r["num_joints"] == n and "cycle_time" in r),
            key=lambda r: r["num_tasks"],
        )
        if not mine:
            continue
        ms = [r["num_tasks"] for r in mine]
        axes[0].plot(ms, [r["wall_s"] for r in mine], "o-", label=f"n = {n}")
        axes[1].plot(ms, [r["peak_rss_mib"] for r in mine], "o-", label=f"n = {n}")
    axes[0].set_ylabel("wall time of a default solve (s, compilation included)")
    axes[1].set_ylabel("peak RSS (MiB)")
    for ax in axes:
        ax.set_xlabel("task points M")
        ax.grid(alpha=0.3)
        ax.legend()
    fig.suptitle("default solve against M and n (generated cluttered scenes, 2 cores)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)


if __name__ == "__main__":
    main()
