"""The certified check against independent geometry on random motions.

    python benchmarks/certified_check.py [--motions 1000] [--seed 0] [--against REV]

Random two-link motions (a 5-long arm, workspace 20) past a random thin wall (1e-4 to 2.5e-3 of
the workspace thick), half of them straight arms turning about the base (the oracle: shapely on
the swept sector, exact up to a 2,048-point arc), half bent arms with both joints moving (the
oracle: shapely on poses a tenth of the wall's thickness of arm motion apart); segment and
capsule links. For each, `jaxbump.verify`'s status against the oracle; with --against, also the
checker of commit REV (benchmarks/checker_time.py loads it), to show what it would have said.
Prints the counts; a "free" where the oracle finds penetration is a failure (exit 1).
"""

from __future__ import annotations

import argparse
import sys
from collections import Counter

import numpy as np
import shapely
from checker_time import checker_at  # noqa: E402  (benchmarks/, the script's folder)

from jaxbump import parse_scene, verify
from jaxbump.world.problem import Plan

SCENE = """
name = "random-motion"
[workspace]
origin = [-10.0, -10.0]
size = 20.0
[robot]
base = [0.0, 0.0]
link_lengths = [2.5, 2.5]
joint_velocity = 1.0
link_width = {width}
[[obstacle]]
polygon = {wall}
[[task]]
point = [3.0, -3.0]
[[task]]
point = [-3.0, -3.0]
[objective]
intermediate = 0
"""


def wall(rng):
    """A thin rectangle in the upper half plane, 2 to 6 from the base, any direction."""
    thickness = 20.0 * rng.uniform(1e-4, 2.5e-3)
    centre = rng.uniform(2.0, 6.0) * np.array([np.cos(a := rng.uniform(0.3, 2.8)), np.sin(a)])
    along = np.array([np.cos(t := a + rng.uniform(-0.6, 0.6)), np.sin(t)])
    across = np.array([-along[1], along[0]])
    h, w = 0.4 * along, 0.5 * thickness * across
    return np.array([centre - h - w, centre + h - w, centre + h + w, centre - h + w]), thickness


def arm(theta):
    phi = np.cumsum(theta, axis=-1)
    steps = 2.5 * np.stack([np.cos(phi), np.sin(phi)], axis=-1)
    return np.concatenate([np.zeros(theta.shape[:-1] + (1, 2)), np.cumsum(steps, -2)], -2)


def sector_penetrates(a0, a1, half, poly) -> bool:
    angles = np.linspace(a0, a1, 2048)
    arc = 5.0 * np.stack([np.cos(angles), np.sin(angles)], -1)
    region = shapely.Polygon(np.vstack([[0.0, 0.0], arc]))
    region = region.buffer(half, quad_segs=64) if half > 0 else region
    return region.intersection(shapely.Polygon(poly)).area > 1e-12


def dense_penetrates(q0, q1, half, poly, thickness) -> bool:
    reach = np.array([5.0, 2.5])
    k = max(2, int(np.ceil(np.abs(q1 - q0) @ reach / (thickness / 10))))
    frac = np.linspace(0.0, 1.0, k)[:, None]
    lines = shapely.linestrings(arm(q0 + frac * (q1 - q0)))
    return bool(np.any(shapely.distance(lines, shapely.Polygon(poly)) < half - 1e-12)) or bool(
        np.any(shapely.intersects(lines, shapely.Polygon(poly)))
    )


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--motions", type=int, default=1000)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--against", metavar="REV", help="also run this commit's checker")
    args = parser.parse_args(argv)
    then = checker_at(args.against) if args.against else None
    rng = np.random.default_rng(args.seed)
    counts, old = Counter(), Counter()
    for i in range(args.motions):
        poly, thickness = wall(rng)
        width = float(rng.choice([0.0, 0.1]))
        text = ", ".join(f"[{float(x)!r}, {float(y)!r}]" for x, y in poly)
        scene = parse_scene(SCENE.format(width=width, wall=f"[{text}]"), "random")
        if i % 2 == 0:  # a straight arm turning about the base
            a0 = np.arctan2(*poly.mean(0)[::-1]) + rng.uniform(-0.8, 0.8)
            a1 = a0 + rng.uniform(0.01, 1.6)
            q0, q1 = np.array([a0, 0.0]), np.array([a1, 0.0])
            truth = sector_penetrates(a0, a1, width / 2, poly)
            kind = "swing"
        else:
            q0 = np.array([rng.uniform(0.0, np.pi), rng.uniform(-2.5, 2.5)])
            q1 = np.array([rng.uniform(0.0, np.pi), rng.uniform(-2.5, 2.5)])
            truth = dense_penetrates(q0, q1, width / 2, poly, thickness)
            kind = "bent"
        plan = Plan(np.array([0, 1]), np.stack([q0, q1]), np.zeros((2, 0, 2)))
        status = verify(scene, plan).status
        counts[(kind, "penetrates" if truth else "no penetration", status)] += 1
        if then is not None:
            free = then.verify(scene, plan).collision_free
            old[(kind, "penetrates" if truth else "no penetration", free)] += 1
    print(f"{args.motions} random motions, seed {args.seed}")
    print("| motion | oracle | jaxbump.verify | count |")
    print("|---|---|---|---|")
    for (kind, truth, status), n in sorted(counts.items()):
        print(f"| {kind} | {truth} | {status} | {n} |")
    if then is not None:
        print(f"\nthe checker of {args.against}:")
        print("| motion | oracle | collision_free | count |")
        print("|---|---|---|---|")
        for (kind, truth, free), n in sorted(old.items()):
            print(f"| {kind} | {truth} | {free} | {n} |")
    wrong = sum(
        n for (_, truth, status), n in counts.items() if truth == "penetrates" and status == "free"
    )
    print(f"\nfree where the oracle finds penetration: {wrong}")
    return 1 if wrong else 0


if __name__ == "__main__":
    sys.exit(main())
