"""The paper's point on its three scenes: optimizing the tour and the configurations together
beats the decoupled approach (the shortest Euclidean tour of the task points first, then the GA
over the configurations only, for that tour).

    python benchmarks/paper_scenes.py [--seeds 0] [--out docs/paper]

For every shipped scene and seed: the joint solve (`jaxbump.solve`, the scene's own settings)
and the decoupled solve (`solve(..., tour=shortest)`, same settings and seed), both verified by
the exact checker. Writes OUT/paper.csv, OUT/<scene>_joint.png and OUT/<scene>_decoupled.png
(tour plots), and prints a Markdown table.
"""

from __future__ import annotations

import argparse
import csv
import itertools
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from jaxbump import load_scene, solve  # noqa: E402
from jaxbump.tools import plot

ROOT = Path(__file__).resolve().parents[1]


def shortest_euclidean_tour(points) -> list[int]:
    """The shortest closed tour through the points by exhaustive enumeration (task 1 first;
    M <= 9 is instant), 1-based ids."""
    m = len(points)
    dist = np.linalg.norm(points[:, None] - points[None], axis=-1)
    best, best_len = None, np.inf
    for rest in itertools.permutations(range(1, m)):
        order = (0,) + rest
        length = sum(dist[order[i], order[(i + 1) % m]] for i in range(m))
        if length < best_len - 1e-12:
            best, best_len = order, length
    return [i + 1 for i in best]


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seeds", default="0", help="e.g. 0 or 0-2")
    parser.add_argument("--out", default=str(ROOT / "docs" / "paper"))
    args = parser.parse_args()
    a, _, b = args.seeds.partition("-")
    seeds = list(range(int(a), int(b or a) + 1))
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    rows = []
    for name in ("scene1", "scene2", "scene3"):
        scene = load_scene(ROOT / "configs" / f"{name}.toml")
        euclid = shortest_euclidean_tour(scene.tasks)
        for seed in seeds:
            joint = solve(scene, seed=seed).result
            decoupled = solve(scene, seed=seed, tour=euclid).result
            for kind, r in (("joint", joint), ("decoupled", decoupled)):
                if seed == seeds[0]:
                    fig = plot.tour(scene, r)
                    fig.savefig(out / f"{name}_{kind}.png", dpi=90, bbox_inches="tight")
                    plt.close(fig)
            rows.append(
                {
                    "scene": scene.name,
                    "seed": seed,
                    "joint_tour": "-".join(map(str, joint.tour + joint.tour[:1])),
                    "joint_cycle_time": joint.cycle_time,
                    "joint_collision_free": joint.collision_free,
                    "euclidean_tour": "-".join(map(str, euclid + euclid[:1])),
                    "decoupled_cycle_time": decoupled.cycle_time,
                    "decoupled_collision_free": decoupled.collision_free,
                    "gain_percent": 100.0 * (1.0 - joint.cycle_time / decoupled.cycle_time),
                }
            )
            print(rows[-1], flush=True)
    with open(out / "paper.csv", "w", newline="") as f:
        w = csv.DictWriter(f, list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    print()
    print(
        "| scene | seed | joint tour | tc (s) | shortest Euclidean tour | decoupled tc (s) | "
        "joint faster by |"
    )
    print("|---|---|---|---|---|---|---|")
    for r in rows:
        flag = lambda ok: "" if ok else " (collides)"  # noqa: E731
        print(
            f"| {r['scene']} | {r['seed']} | {r['joint_tour']} | {r['joint_cycle_time']:.3f}"
            f"{flag(r['joint_collision_free'])} | {r['euclidean_tour']} | "
            f"{r['decoupled_cycle_time']:.3f}{flag(r['decoupled_collision_free'])} | "
            f"{r['gain_percent']:.1f}% |"
        )


if __name__ == "__main__":
    main()
