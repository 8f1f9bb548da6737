"""Solution quality against the exact optimum (two-link free space) or the best known (cluttered).

    python benchmarks/quality.py [--seeds 0-9] [--presets paper,default] [--sets free2,clutter]
                                 [--set KEY=VALUE ...] [--out docs/quality] [--schema-weights]
                                 [--scenes NAME,...]  # only scenes whose names contain one
                                                      # (=NAME: exactly that one)
    python benchmarks/quality.py --long [--sets clutter] [--seeds 0-1] [--again]
                                        # long runs for the best known (where none is yet)

Scenes are generated from fixed seeds (jaxbump.tools.generate) and written to OUT/scenes/. For each
scene, preset and seed: the cycle time, its gap to the reference, whether the plan is ok
(collision-free by the exact checker, max position error <= 1e-3 of the workspace size), and
the wall time. `--schema-weights` drops each scene's [objective] weights, so the schema's
defaults [0.4, 0.3, 0.3] apply (a scene written without an [objective] table); rows then say
weights "schema". The set "paper" is the shipped configs/scene1-3.toml. References:
jaxbump.tools.oracle.two_link_optimum for "free2"; for "clutter" and "paper" the best ok cycle time
in benchmarks/quality_best_known.json (from --long runs or other verified runs), lowered
whenever a run here finds better (the file is then updated and says so). OUT gets quality.csv
(one row a run, written as it goes), quality.md (the summary table) and quality.png.
"""

from __future__ import annotations

import argparse
import csv
import json
import statistics
import time
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
from cli_args import parse_seeds, parse_sets  # noqa: E402  (benchmarks/, the script's folder)

from jaxbump import solve  # noqa: E402
from jaxbump.model.objective import cycle_time  # noqa: E402
from jaxbump.search.baseline import candidate_dp, euclidean_tour  # noqa: E402
from jaxbump.tools import generate, oracle
from jaxbump.world.problem import make_problem  # noqa: E402
from jaxbump.world.scene import parse_scene  # noqa: E402

HERE = Path(__file__).resolve().parent
BEST_KNOWN = HERE / "quality_best_known.json"

# (set, generator seed, keyword arguments): fixed, so every run measures the same scenes.
SCENES = {
    "free2": [
        (101, dict(num_tasks=5)),
        (102, dict(num_tasks=6, continuous=True)),
        (103, dict(num_tasks=7)),
        (104, dict(num_tasks=7, continuous=True)),
    ],
    "clutter": [
        (201, dict(num_joints=3, num_tasks=6, num_obstacles=4)),
        (203, dict(num_joints=4, num_tasks=6, num_obstacles=4)),
        # 4-5 joints, 7-10 task points (above 7 the seed screens 2-opt
        # and or-opt neighbours, not every tour), capsule links on the 5-joint arm
        (205, dict(num_joints=5, num_tasks=7, num_obstacles=4, link_width=0.3)),
        (206, dict(num_joints=4, num_tasks=10, num_obstacles=4)),
        (207, dict(num_joints=4, num_tasks=8, num_obstacles=3)),
    ],
    # The paper's scenes as shipped (configs/), best known in quality_best_known.json.
    "paper": [("scene1", {}), ("scene2", {}), ("scene3", {})],
    # Not in the default sets: no run has found a collision-free plan; two long runs
    # (population 1000, ga+refine) ended at 34.1 and 34.5 s, colliding.
    "hard": [
        (202, dict(num_joints=4, num_tasks=7, num_obstacles=5)),
        # every default plan collides (seeds 0-2: 56-70 s, 136-205 s a solve);
        # whether a collision-free cycle exists is not known (a 3-link arm among 5 obstacles:
        # each task point has a free configuration, but the free space may be in pieces)
        (204, dict(num_joints=3, num_tasks=8, num_obstacles=5)),
    ],
}
# The long runs that set the best known cycle times of the cluttered scenes.
LONG = dict(population=1000, generations=1000, stall_generations=200, runs=2, variant="ga+refine")


def scene_text(kind, seed, kw):
    if kind == "paper":
        return (HERE.parent / "configs" / f"{seed}.toml").read_text()
    if kind == "free2":
        return generate.free_space_scene(seed, **kw)
    # "clutter" and "hard"
    return generate.cluttered_scene(seed, **kw)


def load_best():
    return json.loads(BEST_KNOWN.read_text()) if BEST_KNOWN.exists() else {}


def save_best(best):
    BEST_KNOWN.write_text(json.dumps(best, indent=2, sort_keys=True) + "\n")


def _selected(name: str, parts) -> bool:
    """Whether --scenes selects a scene: a part is in its name, or "=NAME" is its name."""
    return any(name == p[1:] if p.startswith("=") else p in name for p in parts)


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=parse_seeds, default=list(range(10)))
    parser.add_argument("--presets", default="paper,default")
    parser.add_argument("--sets", default="free2,clutter")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    parser.add_argument(
        "--scenes",
        default="",
        help="only the scenes whose names contain one of these (a,b,...); =NAME: that name only",
    )
    parser.add_argument("--out", default=str(HERE.parent / "docs" / "quality"))
    parser.add_argument("--long", action="store_true", help="long runs for the best known")
    parser.add_argument("--again", action="store_true", help="--long also where one is known")
    parser.add_argument(
        "--schema-weights", action="store_true", help="drop the scenes' weights (schema defaults)"
    )
    parser.add_argument(
        "--decoupled",
        action="store_true",
        help="also the decoupled baselines on the shortest Euclidean tour (candidate DP, and the "
        "configuration-only GA with the same preset and seed)",
    )
    args = parser.parse_args()
    overrides = parse_sets(args.set)
    out = Path(args.out)
    (out / "scenes").mkdir(parents=True, exist_ok=True)
    best = load_best()
    scenes = []
    for kind in args.sets.split(","):
        for seed, kw in SCENES[kind]:
            text = scene_text(kind, seed, kw)
            if args.schema_weights:
                text = "\n".join(
                    line for line in text.splitlines() if not line.startswith("weights =")
                )
            scene = parse_scene(text, source=kind)
            if args.scenes and not _selected(scene.name, args.scenes.split(",")):
                continue
            (out / "scenes" / f"{scene.name}.toml").write_text(text)
            if kind == "free2":
                ref, how = oracle.two_link_optimum(scene).cycle_time, "exact"
            else:
                ref, how = best.get(scene.name, {}).get("cycle_time", float("inf")), "best known"
            scenes.append((kind, scene, ref, how))

    if args.long:
        for _kind, scene, ref, _ in scenes:
            if ref < float("inf") and not args.again:
                continue  # has a best known already
            for seed in args.seeds[:2]:
                t = time.perf_counter()
                r = solve(scene, seed=seed, **{**LONG, **overrides}).result
                ok = r.collision_free and r.max_position_error <= 1e-3 * scene.size
                print(
                    f"{scene.name} long seed {seed}: tc {r.cycle_time:.4f} ok {ok} "
                    f"({time.perf_counter() - t:.0f} s)",
                    flush=True,
                )
                _lower(best, scene.name, r.cycle_time, ok, f"long run seed {seed} {LONG}")
        save_best(best)
        return

    rows = []
    weights = "schema" if args.schema_weights else "scene"
    tag = "" if not args.schema_weights else "_schema_weights"
    path = out / (f"quality{tag}.csv" if not overrides else f"quality{tag}_overrides.csv")
    fields = [
        "set",
        "scene",
        "preset",
        "weights",
        "seed",
        "cycle_time",
        "reference",
        "reference_kind",
        "gap",
        "ok",
        "collision_free",
        "max_position_error",
        "within_0.1%",
        "wall_time_s",
        "generations",
        "decoupled_dp",
        "decoupled_dp_ok",
        "decoupled_ga",
        "decoupled_ga_ok",
    ]
    with open(path, "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=fields)
        writer.writeheader()
        for kind, scene, ref, how in scenes:
            for preset in args.presets.split(","):
                for seed in args.seeds:
                    r = solve(scene, seed=seed, preset=preset, **overrides).result
                    ok = r.collision_free and r.max_position_error <= 1e-3 * scene.size
                    if how == "best known" and _lower(
                        best, scene.name, r.cycle_time, ok, f"quality run {preset} seed {seed}"
                    ):
                        save_best(best)
                    row = dict(
                        set=kind,
                        scene=scene.name,
                        preset=preset,
                        weights=weights,
                        seed=seed,
                        cycle_time=r.cycle_time,
                        reference=ref,
                        reference_kind=how,
                        gap=None,
                        ok=ok,
                        collision_free=r.collision_free,
                        max_position_error=r.max_position_error,
                        wall_time_s=r.wall_time_s,
                        generations=r.generations,
                    )
                    if args.decoupled and kind != "free2":
                        row.update(decoupled(scene, preset, seed, overrides, best))
                    rows.append(row)
                    writer.writerow(row)
                    f.flush()
                    print(json.dumps(row), flush=True)
    # gaps against the final references (a run may have lowered the best known)
    for row in rows:
        ref = row["reference"]
        if row["reference_kind"] == "best known":
            ref = best.get(row["scene"], {}).get("cycle_time", float("inf"))
        row["reference"] = ref
        row["gap"] = row["cycle_time"] / ref - 1.0
        row["within_0.1%"] = row["ok"] and row["gap"] <= 1e-3
    with open(path, "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=fields)
        writer.writeheader()
        writer.writerows(rows)
    table = summary(rows)
    print(table)
    if not overrides:
        (out / f"quality{tag}.md").write_text(table + "\n")
        figure(rows, out / f"quality{tag}.png")


def decoupled(scene, preset, seed, overrides, best) -> dict:
    """The two decoupled baselines on the shortest Euclidean tour: their cycle times and
    whether each is ok (they may lower the best known too)."""
    tour = euclidean_tour(scene)
    plan, check = candidate_dp(scene, tour, seed=seed)
    dp = float(cycle_time(make_problem(scene), plan))
    dp_ok = check.collision_free and check.max_position_error <= 1e-3 * scene.size
    g = solve(scene, seed=seed, preset=preset, tour=tour, **overrides).result
    ga_ok = g.collision_free and g.max_position_error <= 1e-3 * scene.size
    for value, ok, how in ((dp, dp_ok, "candidate DP"), (g.cycle_time, ga_ok, "config GA")):
        if _lower(best, scene.name, value, ok, f"decoupled {how} seed {seed}, tour {tour}"):
            save_best(best)
    return dict(
        decoupled_dp=dp, decoupled_dp_ok=dp_ok, decoupled_ga=g.cycle_time, decoupled_ga_ok=ga_ok
    )


def _lower(best, name, cycle_time, ok, source) -> bool:
    value = round(float(cycle_time), 6)  # as stored: equal after rounding is not lower
    if not ok or value >= best.get(name, {}).get("cycle_time", float("inf")):
        return False
    best[name] = {"cycle_time": value, "source": source}
    return True


def summary(rows) -> str:
    lines = [
        "| scene | reference | preset | ok | within 0.1% | gap median / max | cycle time min / "
        "median / max (s) | decoupled DP median (s) | decoupled GA median (s) | median wall (s) |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for key in dict.fromkeys((r["scene"], r["preset"]) for r in rows):
        sub = [r for r in rows if (r["scene"], r["preset"]) == key]
        gaps = [r["gap"] for r in sub if r["ok"]]
        gap = f"{100 * statistics.median(gaps):.2f}% / {100 * max(gaps):.2f}%" if gaps else "-"
        ref = sub[0]
        tcs = [r["cycle_time"] for r in sub if r["ok"]]
        spread = f"{min(tcs):.3f} / {statistics.median(tcs):.3f} / {max(tcs):.3f}" if tcs else "-"

        def median_of(field, ok_field, sub=sub):
            vals = [r[field] for r in sub if r.get(field) is not None and r.get(ok_field)]
            return f"{statistics.median(vals):.3f}" if vals else "-"

        lines.append(
            f"| {key[0]} | {ref['reference']:.4f} s ({ref['reference_kind']}) | {key[1]} | "
            f"{sum(r['ok'] for r in sub)}/{len(sub)} | "
            f"{sum(r['within_0.1%'] for r in sub)}/{len(sub)} | {gap} | {spread} | "
            f"{median_of('decoupled_dp', 'decoupled_dp_ok')} | "
            f"{median_of('decoupled_ga', 'decoupled_ga_ok')} | "
            f"{statistics.median(r['wall_time_s'] for r in sub):.1f} |"
        )
    return "\n".join(lines)


def seeds_text(seeds) -> str:
    """'0-4' for [0, 1, 2, 3, 4], '0-2,5' for [0, 1, 2, 5]: the seed grammar's text."""
    runs, start = [], None
    for i, s in enumerate(seeds):
        if start is None:
            start = s
        if i + 1 == len(seeds) or seeds[i + 1] != s + 1:
            runs.append(f"{start}" if start == s else f"{start}-{s}")
            start = None
    return ",".join(runs)


def figure(rows, path):
    names = list(dict.fromkeys(r["scene"] for r in rows))
    presets = list(dict.fromkeys(r["preset"] for r in rows))
    fig, ax = plt.subplots(figsize=(8, 4))
    for j, preset in enumerate(presets):
        for i, name in enumerate(names):
            sub = [r for r in rows if r["scene"] == name and r["preset"] == preset]
            x = [i + 0.2 * (j - (len(presets) - 1) / 2)] * len(sub)
            for ok, marker in ((True, "o"), (False, "x")):
                pts = [max(100 * r["gap"], 1e-4) for r in sub if r["ok"] == ok]
                label = f"{preset}{'' if ok else ' (not ok)'}" if i == 0 else None
                ax.scatter(x[: len(pts)], pts, c=f"C{j}", marker=marker, s=22, label=label)
    ax.set_yscale("log")
    ax.axhline(0.1, color="gray", ls=":", lw=1)
    ax.set_xticks(range(len(names)), names, rotation=20)
    ax.set_ylabel("gap to the reference (%; 1e-4: at it or below)")
    seeds = sorted({int(r["seed"]) for r in rows})
    ax.set_title(
        f"jaxbump quality, seeds {seeds_text(seeds)} (x: not ok: collides or misses a point)"
    )
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=120)


if __name__ == "__main__":
    main()
