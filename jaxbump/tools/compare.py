"""`jaxbump compare`: the GA variants (ga, ga+refine, memetic) over seeds, side by side.

Each seed's "ga" and "ga+refine" rows come from one run: the GA is deterministic for a seed,
so ga+refine is that run followed by the refinement, and the ga row is its result before the
refinement (its wall time stops there). Every figure is from a Result: cycle time and E are
eq. 7 and eq. 9, collision_free and max_position_error from the exact checker.
"""

from __future__ import annotations

import statistics
from pathlib import Path

import numpy as np

from jaxbump.search.result import write_atomic
from jaxbump.world import tabular
from jaxbump.world.scene import Scene

COLUMNS = (
    "variant",
    "seed",
    "tour",
    "cycle_time",
    "objective",
    "max_position_error",
    "collision_free",
    "min_clearance",
    "wall_time_s",
    "time_to_ga_final_s",
    "refinement",
)


def _time_to_reach(history, target: float) -> float:
    """Wall time at which a run's best search energy first reached `target` (NaN: never)."""
    hit = np.flatnonzero(history.best_energy <= target * (1 + 1e-6))
    return float(history.wall_s[hit[0]]) if len(hit) else float("nan")


def _row(variant, seed, result, extra_time=float("nan")):
    return {
        "variant": variant,
        "seed": seed,
        "tour": "-".join(map(str, result.tour + result.tour[:1])),
        "cycle_time": result.cycle_time,
        "objective": result.objective,
        "max_position_error": result.max_position_error,
        "collision_free": result.collision_free,
        "min_clearance": result.min_clearance,
        "wall_time_s": result.wall_time_s,
        "time_to_ga_final_s": extra_time,
        "refinement": result.refinement or "",
    }


def compare(
    scene: Scene,
    seeds,
    out: Path,
    *,
    variants=("ga", "ga+refine", "memetic"),
    population=None,
    generations=None,
    preset=None,
    progress=False,
    **overrides,
):
    """Run the variants over the seeds; write out/compare.csv and out/compare.png; return the
    rows (dicts with COLUMNS) and, in each, "history" (the run's History, not written).
    `overrides`: any other [ga] key, for every solve (e.g. runs=1 for a quick look)."""
    from jaxbump.search.solver import solve

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    rows = []
    common = dict(population=population, generations=generations, preset=preset, **overrides)
    for seed in seeds:
        ga_history, ga_final = None, None
        if "ga" in variants or "ga+refine" in variants:
            sol = solve(scene, seed=seed, variant="ga+refine", progress=progress, **common)
            ga_history = sol.history
            ga_final = float(np.min(sol.history.best_energy))
            if "ga" in variants:
                rows.append(_row("ga", seed, sol.ga_result) | {"history": sol.history})
            if "ga+refine" in variants:
                rows.append(_row("ga+refine", seed, sol.result) | {"history": sol.history})
        if "memetic" in variants:
            sol = solve(scene, seed=seed, variant="memetic", progress=progress, **common)
            reach = _time_to_reach(sol.history, ga_final) if ga_final is not None else np.nan
            rows.append(_row("memetic", seed, sol.result, reach) | {"history": sol.history})
        if ga_history is not None:
            for r in rows:
                if r["seed"] == seed and r["variant"] == "ga":
                    r["time_to_ga_final_s"] = _time_to_reach(ga_history, ga_final)
        _write(rows, out)  # after every seed: an interrupted comparison keeps what it has
    _plot(rows, out)
    return rows


def _write(rows, out: Path):
    """compare.csv: COLUMNS (a row's other keys, its history, left out), floats to 6 digits."""
    write_atomic(out / "compare.csv", tabular.to_csv(COLUMNS, rows, float_format=".6g"))


def summary(rows):
    """Per variant: seeds, collision-free share, medians of cycle time, max position error,
    E, wall time, and the median time to reach the pure GA's final E."""
    table = []
    for v in dict.fromkeys(r["variant"] for r in rows):
        rs = [r for r in rows if r["variant"] == v]
        med = lambda key, rs=rs: statistics.median(r[key] for r in rs)  # noqa: E731
        reach = [r["time_to_ga_final_s"] for r in rs if np.isfinite(r["time_to_ga_final_s"])]
        table.append(
            {
                "variant": v,
                "seeds": len(rs),
                "collision_free": sum(r["collision_free"] for r in rs) / len(rs),
                "cycle_time": med("cycle_time"),
                "max_position_error": max(r["max_position_error"] for r in rs),
                "objective": med("objective"),
                "wall_time_s": med("wall_time_s"),
                "reached": len(reach),
                "time_to_ga_final_s": statistics.median(reach) if reach else float("nan"),
            }
        )
    return table


def format_table(rows) -> str:
    head = (
        f"{'variant':10s} {'seeds':>5s} {'coll-free':>9s} {'med tc (s)':>10s} "
        f"{'max pos err':>11s} {'med E':>9s} {'med wall (s)':>12s} {'to GA final E (s)':>17s}"
    )
    lines = [head]
    for t in summary(rows):
        if t["variant"] == "ga+refine":
            reach = "n/a (ga's run)"
        elif t["reached"]:
            reach = f"{t['time_to_ga_final_s']:.1f} ({t['reached']}/{t['seeds']})"
        else:
            reach = f"never (0/{t['seeds']})"
        lines.append(
            f"{t['variant']:10s} {t['seeds']:5d} {t['collision_free']:9.0%} "
            f"{t['cycle_time']:10.4f} {t['max_position_error']:11.3g} {t['objective']:9.5f} "
            f"{t['wall_time_s']:12.1f} {reach:>17s}"
        )
    return "\n".join(lines)


def _plot(rows, out: Path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from jaxbump.tools import plot

    fig = plot.compare(rows, format_table(rows))
    fig.savefig(out / "compare.png", dpi=100)
    plt.close(fig)
