"""The paper's section 6.2 scaling figures: CPU time of a fixed-length GA run against the number
of task points (3..13, a 3-DOF arm, Scene II's obstacles) and against the DOF (3..9, Scene II's
4 task points), with our default GA.

    python benchmarks/scaling.py [--out docs/scaling] [--generations 100] [--population 300]

Writes OUT/scaling.csv (one row per problem: sweep, value, run_s, compile_s, ms_per_generation)
and OUT/scaling.png (both sweeps with least-squares lines and R^2). Each problem is compiled
first (timed apart: compile_s), then the run is timed with termination by stall disabled, so
every run does exactly `generations` generations. The task points and arms are generated, not
the paper's (it gives none): points on an arc in front of the arm, kept clear of the obstacles,
and links of equal length with the total reach of Scene II's arm.
"""

from __future__ import annotations

import argparse
import csv
import time
from pathlib import Path

import jax
import numpy as np

from jaxbump.evolution import ga
from jaxbump.evolution.settings import config_of, of_scene, params_of
from jaxbump.world.geometry import point_in_polygon, polygon_boundary_distance
from jaxbump.world.problem import make_problem
from jaxbump.world.scene import load_scene, parse_scene

ROOT = Path(__file__).resolve().parents[1]


def _toml_list(xs) -> str:
    return "[" + ", ".join(f"{float(x):.6f}" for x in xs) + "]"


def task_points(scene, count: int, radius: float) -> np.ndarray:
    """`count` points on an arc of `radius` around the base, spread over 200 degrees, each moved
    outward or inward until it is at least 0.8 from every obstacle."""
    angles = np.deg2rad(np.linspace(-10.0, 190.0, count))
    points = []
    for a in angles:
        for r in radius + np.array([0.0, -0.7, 0.7, -1.4, 1.4, -2.1]):
            p = scene.base + r * np.array([np.cos(a), np.sin(a)])
            clear = all(
                not point_in_polygon(p[None], poly)[0]
                and polygon_boundary_distance(p[None], poly)[0] >= 0.8
                for poly in scene.obstacles
            )
            if clear:
                points.append(p)
                break
        else:
            raise RuntimeError(f"no clear point at angle {np.rad2deg(a):.0f}")
    return np.array(points)


def make_scene(base_scene, num_joints: int, tasks: np.ndarray):
    """Scene II's workspace and obstacles with an n-link arm (equal links, same total reach)."""
    reach = float(np.sum(base_scene.link_lengths))
    lines = [
        f'name = "scaling-n{num_joints}-m{len(tasks)}"',
        "[workspace]",
        f"origin = {_toml_list(base_scene.origin)}",
        f"size = {base_scene.size}",
        "[robot]",
        f"base = {_toml_list(base_scene.base)}",
        f"link_lengths = {_toml_list([reach / num_joints] * num_joints)}",
        "joint_velocity = 0.6",
    ]
    for poly in base_scene.obstacles:
        lines += ["[[obstacle]]", "polygon = [" + ", ".join(_toml_list(p) for p in poly) + "]"]
    for p in tasks:
        lines += ["[[task]]", f"point = {_toml_list(p)}"]
    lines += [
        "[objective]",
        f"weights = {_toml_list(base_scene.weights)}",
        f"intermediate = {base_scene.intermediate}",
        f"link_samples = {base_scene.link_samples}",
    ]
    return parse_scene("\n".join(lines), "scaling.toml")


def time_run(scene, population: int, generations: int, seed: int = 0):
    """(compile_s, run_s) of one GA run of exactly `generations` generations."""
    s = of_scene(scene, population=population)
    config = config_of(scene, s)
    problem = make_problem(scene)
    params = params_of(s, horizon=generations)
    chunk = 20
    key = jax.random.key(seed)
    start = time.perf_counter()
    ga.run(key, problem, params, config, generations=chunk, stall_generations=10**9, chunk=chunk)
    compile_s = time.perf_counter() - start  # compile and one chunk
    start = time.perf_counter()
    state, _ = ga.run(
        key, problem, params, config, generations=generations, stall_generations=10**9, chunk=chunk
    )
    jax.block_until_ready(state)
    run_s = time.perf_counter() - start
    one_chunk = run_s * chunk / generations
    return max(compile_s - one_chunk, 0.0), run_s


def fit(x, y):
    """Least-squares line y = a + b x and its R^2."""
    b, a = np.polyfit(x, y, 1)
    pred = a + b * np.asarray(x)
    ss = np.sum((np.asarray(y) - np.mean(y)) ** 2)
    return a, b, 1.0 - np.sum((np.asarray(y) - pred) ** 2) / ss if ss > 0 else 1.0


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", default=str(ROOT / "docs" / "scaling"))
    parser.add_argument("--population", type=int, default=300)
    parser.add_argument("--generations", type=int, default=100)
    parser.add_argument("--tasks", default="3-13", help="range of task counts (3-DOF sweep)")
    parser.add_argument("--dofs", default="3-9", help="range of DOF (4-task sweep)")
    args = parser.parse_args()
    rng = lambda text: range(int(text.split("-")[0]), int(text.split("-")[1]) + 1)  # noqa: E731
    base = load_scene(ROOT / "configs" / "scene2.toml")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    rows = []
    reach = float(np.sum(base.link_lengths))
    for m in rng(args.tasks):
        scene = make_scene(base, 3, task_points(base, m, 0.65 * reach))
        rows.append(("tasks", m, *time_run(scene, args.population, args.generations)))
        print(f"tasks {m:2d} (3-DOF): compile {rows[-1][2]:5.1f} s, run {rows[-1][3]:6.2f} s")
    for n in rng(args.dofs):
        scene = make_scene(base, n, base.tasks)
        rows.append(("dof", n, *time_run(scene, args.population, args.generations)))
        print(f"dof {n:2d} (4 tasks): compile {rows[-1][2]:5.1f} s, run {rows[-1][3]:6.2f} s")
    with open(out / "scaling.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["sweep", "value", "compile_s", "run_s", "ms_per_generation"])
        for sweep, value, compile_s, run_s in rows:
            w.writerow(
                [
                    sweep,
                    value,
                    f"{compile_s:.3f}",
                    f"{run_s:.3f}",
                    f"{1e3 * run_s / args.generations:.2f}",
                ]
            )

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(10, 4))
    for ax, sweep, label in (
        (axes[0], "tasks", "number of task points M (3-DOF arm)"),
        (axes[1], "dof", "degrees of freedom n (4 task points)"),
    ):
        x = np.array([r[1] for r in rows if r[0] == sweep], float)
        y = np.array([r[3] for r in rows if r[0] == sweep])
        if len(x) < 2:
            continue
        a, b, r2 = fit(x, y)
        ax.plot(x, y, "o", label="measured")
        ax.plot(x, a + b * x, "-", label=f"least squares, R$^2$ = {r2:.3f}")
        ax.set_xlabel(label)
        ax.set_ylabel(f"run time, {args.generations} generations (s)")
        ax.set_ylim(bottom=0)
        ax.grid(alpha=0.3)
        ax.legend()
        print(f"{sweep}: run_s = {a:.3f} + {b:.3f} x, R^2 = {r2:.4f}")
    fig.suptitle(f"GA run time, population {args.population} (paper section 6.2)")
    fig.tight_layout()
    fig.savefig(out / "scaling.png", dpi=110)
    print(f"wrote {out / 'scaling.csv'} and {out / 'scaling.png'}")


if __name__ == "__main__":
    main()
