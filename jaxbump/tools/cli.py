"""The command line: jaxbump solve | sweep | compare | plot | verify | export | show | bench."""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

from jaxbump.evolution.memory import MemoryNeeded
from jaxbump.evolution.settings import ConfigError
from jaxbump.model.checker import SolutionError
from jaxbump.search import history as history_lib
from jaxbump.search.checkpoint import CheckpointError
from jaxbump.search.guard import ObjectiveError
from jaxbump.search.history import HistoryError
from jaxbump.search.result import ResultError, load_result, write_atomic
from jaxbump.tools import cache
from jaxbump.tools.sweep import SweepError
from jaxbump.world.scene import SceneError, load_scene

# Exit codes: 0 a collision-free plan; 1 a numerical or internal failure; 2 bad input (scene,
# result, options, memory); 3 the plan collides by the exact check (solve writes result.json,
# marked so, and no trajectory.csv; export refuses it without --force); 4 the plan misses a
# task point by more than checker.POSITION_TOLERANCE of the workspace (result.json, no
# trajectory.csv).
EXIT_COLLIDES = 3
EXIT_MISSES = 4
# what `jaxbump solve` writes beside trajectory.csv
SOLVE_FILES = "result.json, history.csv, convergence.png, anytime.png, tour.png"


class CollidingPlan(RuntimeError):
    """A result that collides by the exact check, where a collision-free one is needed."""


class MissedTasks(RuntimeError):
    """A result whose tip misses a task point, where an accurate one is needed."""


def _print_summary(r) -> None:
    print(f"scene {r.scene}: tour {'-'.join(map(str, r.tour + r.tour[:1]))}")
    print(f"  cycle time {r.cycle_time:.4f} s, objective {r.objective:.6g}, flat {r.flat:.3g}")
    print(
        f"  exact check: {'collision-free' if r.collision_free else 'COLLIDES'}, "
        f"min clearance {r.min_clearance:.4g}, max position error {r.max_position_error:.3g}"
    )
    print(f"  {r.generations} generations, {r.evaluations} evaluations, {r.wall_time_s:.1f} s")
    if r.refinement:
        print(f"  {r.variant}: {r.refinement}")


def _solve(args) -> int:
    from jaxbump.search.solver import solve
    from jaxbump.tools import export, plot

    scene = load_scene(args.scene)
    out = Path(args.out)
    sol = solve(
        scene,
        seed=args.seed,
        population=args.population,
        generations=args.generations,
        preset=args.preset,
        variant=args.variant,
        progress=not args.quiet,
        checkpoint=args.checkpoint or args.resume,
        checkpoint_every=args.checkpoint_every,
        resume=args.resume,
        devices=args.devices,
        islands=args.islands,
        runs=args.runs,
    )
    from jaxbump.model.checker import POSITION_TOLERANCE, missed_tasks

    out.mkdir(parents=True, exist_ok=True)
    sol.result.write(out / "result.json")
    trajectory = out / "trajectory.csv"
    missed = missed_tasks(scene, sol.result, sol.verification)
    if sol.result.collision_free and not missed:
        write_atomic(trajectory, export.to_csv(export.trajectory(scene, sol.result)))
    elif trajectory.exists():
        trajectory.unlink()  # an earlier run's trajectory must not pass for this result's
    write_atomic(out / "history.csv", history_lib.to_csv(sol.history, sol.stages))
    import matplotlib.pyplot as plt

    for name, fig in (
        ("convergence.png", plot.convergence(sol.history)),
        ("anytime.png", plot.anytime(sol.history, sol.stages)),
        ("tour.png", plot.tour(scene, sol.result)),
    ):
        fig.savefig(out / name, dpi=110, bbox_inches="tight")
        plt.close(fig)
    r = sol.result
    _print_summary(r)
    if not r.collision_free:
        print(f"  wrote {SOLVE_FILES} in {out}")
        from jaxbump.model.checker import verdict
        from jaxbump.tools.reachability import blocked_summary

        print(
            f"jaxbump: {r.scene}: the best plan found {verdict(sol.verification)}; "
            f"{blocked_summary(scene)}; "
            "result.json is marked collision_free false and no trajectory.csv was written",
            file=sys.stderr,
        )
        return EXIT_COLLIDES
    if missed:
        from jaxbump.tools.reachability import probe

        print(f"  wrote {SOLVE_FILES} in {out}")
        reach = {t.task: t for t in probe(scene)}
        what = ", ".join(
            f"{reach[k].where} by {e:.3g}"
            + (" (out of the arm's reach within its joint limits)" if not reach[k].reached else "")
            for k, e in missed
        )
        print(
            f"jaxbump: {r.scene}: the best plan found misses {what} (tolerance "
            f"{POSITION_TOLERANCE * scene.size:.3g}, {POSITION_TOLERANCE:g} of the workspace); "
            "no trajectory.csv was written",
            file=sys.stderr,
        )
        return EXIT_MISSES
    print(f"  wrote {SOLVE_FILES}, trajectory.csv in {out}")
    return 0


def _plot(args) -> int:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from jaxbump.tools import plot

    scene = load_scene(args.scene)
    result = load_result(args.result)
    from jaxbump.model.checker import solution_arrays

    solution_arrays(scene, result)  # a result that does not fit the scene: exit 2 here
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    history_path = (
        Path(args.history) if args.history else Path(args.result).with_name("history.csv")
    )
    figures = [
        ("surface.png", lambda: plot.surface(scene, result)),
        ("configurations.png", lambda: plot.configurations(scene, result)),
        ("intermediates.png", lambda: plot.intermediates(scene, result, leg=args.leg - 1)),
        ("tour.png", lambda: plot.tour(scene, result)),
    ]
    if history_path.is_file():
        history = history_lib.read_csv(history_path)
        stages = history_lib.read_stages(history_path)
        figures.append(("convergence.png", lambda: plot.convergence(history)))
        figures.append(("anytime.png", lambda: plot.anytime(history, stages)))
    elif args.history:
        raise OptionError(f"--history: {history_path}: no such file")
    else:
        print(
            f"jaxbump: no {history_path} (written by solve): convergence.png and anytime.png "
            "skipped",
            file=sys.stderr,
        )
    if not 1 <= args.leg <= len(result.tour):
        raise OptionError(f"--leg must be in 1..{len(result.tour)}, got {args.leg}")
    written = []
    for name, make in figures:
        fig = make()
        fig.savefig(out / name, dpi=110, bbox_inches="tight")
        plt.close(fig)
        written.append(name)
    if not args.no_animation:
        plot.animate(scene, result, out / "motion.gif", fps=args.fps, frames=args.frames)
        written.append("motion.gif")
    print(f"wrote {', '.join(written)} in {out}")
    return 0


def _verify(args) -> int:
    from jaxbump.model.checker import missed_tasks, verify

    scene = load_scene(args.scene)
    result = load_result(args.result)
    check = verify(scene, result)
    missed = missed_tasks(scene, result, check)
    if args.json:
        print(json.dumps(check.as_dict()))
    else:
        print(f"collision_free: {check.collision_free} ({check.status})")
        print(
            f"certified_clearance: {check.certified_clearance:.6g} (required "
            f"{check.required_clearance:g}, tolerance {check.tolerance:.3g})"
        )
        print(
            f"min_clearance: {check.min_clearance:.6g} (move {check.worst_move + 1}, "
            f"fraction {check.worst_fraction:.3f})"
        )
        print(f"max_position_error: {check.max_position_error:.6g}")
        print(f"joint_limit_violations: {len(check.joint_limit_violations)}")
        print(f"missed_tasks: {' '.join(str(k) for k, _ in missed) or 'none'}")
        print(f"samples checked: {check.num_samples}")
    ok = check.collision_free and not check.joint_limit_violations and not missed
    return 0 if ok else 1


class ExportError(ValueError):
    """A bad export option (rate or dwell)."""


def _export(args) -> int:
    from jaxbump.tools import export

    scene = load_scene(args.scene)
    result = load_result(args.result)
    if args.rate is not None and not args.rate > 0:
        raise ExportError("--rate must be > 0")
    if not args.dwell >= 0:
        raise ExportError("--dwell must be >= 0")
    from jaxbump.model.checker import POSITION_TOLERANCE, missed_tasks, verdict, verify

    check = verify(scene, result)  # the exact checker decides, not the file's own flag
    if not check.collision_free and not args.force:
        raise CollidingPlan(
            f"{args.result}: the plan {verdict(check)}; nothing written (--force exports it anyway)"
        )
    missed = missed_tasks(scene, result, check)
    if missed and not args.force:
        what = ", ".join(f"task {k} by {e:.3g}" for k, e in missed)
        raise MissedTasks(
            f"{args.result}: the plan misses {what} (tolerance "
            f"{POSITION_TOLERANCE * scene.size:.3g}); nothing written (--force exports it anyway)"
        )
    traj = export.trajectory(scene, result, dwell=args.dwell, rate=args.rate)
    text = export.to_json(traj) + "\n" if args.format == "json" else export.to_csv(traj)
    write_atomic(args.out, text)
    print(f"wrote {args.out}: {len(traj.time)} points over {traj.duration:.4f} s")
    return 0


def _show(args) -> int:
    print(load_scene(args.scene).summary())
    return 0


VARIANTS = ("ga", "ga+refine", "memetic")


class OptionError(ValueError):
    """A bad command-line value that argparse cannot check."""


def parse_seeds(text: str) -> list[int]:
    """--seeds: the seed grammar of jaxbump.evolution.settings (OptionError when malformed)."""
    from jaxbump.evolution.settings import SeedError
    from jaxbump.evolution.settings import parse_seeds as parse

    try:
        return parse(text)
    except SeedError as err:
        raise OptionError(f"--seeds: {err}") from None


def _compare(args) -> int:
    from jaxbump.tools.compare import compare, format_table

    scene = load_scene(args.scene)
    variants = [v.strip() for v in args.variants.split(",") if v.strip()]
    bad = [v for v in variants if v not in VARIANTS]
    if bad or not variants:
        raise OptionError(f"--variants: expected some of {', '.join(VARIANTS)}, got {bad}")
    rows = compare(
        scene,
        parse_seeds(args.seeds),
        Path(args.out),
        variants=variants,
        population=args.population,
        generations=args.generations,
        preset=args.preset,
        progress=not args.quiet,
    )
    print(format_table(rows))
    print(f"wrote compare.csv and compare.png in {args.out}")
    return 0


def _sweep(args) -> int:
    from jaxbump.tools.sweep import load_spec, summary, sweep

    address = args.dask or args.cluster
    if address:
        from jaxbump.tools import dask_sweep

        # from the address text alone, before anything is read, connected or printed
        if dask_sweep.check_address(address, insecure=args.insecure) == "tls":
            security = dask_sweep.tls_security(args.tls_ca_file, args.tls_cert, args.tls_key)
        elif args.tls_ca_file or args.tls_cert or args.tls_key:
            raise SweepError(f"--dask {address}: --tls-* options are for a tls:// address")
        else:
            security = None
    elif args.insecure or args.tls_ca_file or args.tls_cert or args.tls_key:
        raise SweepError("--insecure and --tls-* options are for a --dask address")
    spec = load_spec(args.spec)
    if args.batch is not None:
        spec = spec._replace(batch=args.batch)
    failures = []
    if args.cluster and not args.dask:
        print("jaxbump: --cluster is deprecated, use --dask", file=sys.stderr)
    if address and args.insecure and not dask_sweep.is_loopback(dask_sweep.host_of(address)):
        print(
            f"jaxbump: warning: {address} is plain TCP (--insecure): anyone who reaches it can "
            "run code on its workers",
            file=sys.stderr,
        )
    if address:
        rows, failures = dask_sweep.sweep_on_dask(
            spec,
            args.out,
            address,
            progress=not args.quiet,
            security=security,
            insecure=args.insecure,
        )
    else:
        rows = sweep(spec, args.out, progress=not args.quiet)
    head = ("scene", "pc", "pm", "sigma", "feasible", "median tc", "best tc")
    print("{:<16} {:>6} {:>6} {:>6} {:>9} {:>10} {:>9}".format(*head))
    for g in summary(rows):
        print(
            f"{g['scene']:<16} {g['crossover_rate']:>6g} {g['mutation_rate']:>6g} "
            f"{g['mutation_sigma']:>6g} {g['feasible']:>4}/{g['runs']:<4} "
            f"{g['median_cycle_time']:>10.4f} {g['best_cycle_time']:>9.4f}"
        )
    batches = len({r["batch"] for r in rows})
    print(f"{len(rows)} runs in {batches} compiled batch(es)")
    print(f"wrote sweep.csv, sweep.png and runs/ in {args.out}")
    for f in failures:
        runs = f"runs {f.runs[0]}-{f.runs[-1]}" if len(f.runs) > 1 else f"run {f.runs[0]}"
        print(f"jaxbump: batch {f.batch} ({runs}) failed twice: {f.error}", file=sys.stderr)
    if failures:
        print(
            f"jaxbump: {len(failures)} batch(es) failed, their rows are missing "
            f"(listed in {Path(args.out) / dask_sweep.FAILED_FILE})",
            file=sys.stderr,
        )
        return 1
    return 0


def _bench(args) -> int:
    from jaxbump.tools.bench import bench

    scene = load_scene(args.scene)
    changes = {k: getattr(args, k) for k in ("intermediate", "link_samples")}
    scene = scene.replace(**{k: v for k, v in changes.items() if v is not None})
    figures = bench(
        scene,
        population=args.population or 10_000,
        generations=args.generations or 10,
        repeats=args.repeats,
        preset=args.preset,
        motion_samples=args.motion_samples,
        numpy_peer=not args.no_numpy,
        native_peer=not args.no_native,
        devices=args.devices,
        islands=args.islands,
        dp_k=args.dp_k,
    )
    f = figures
    print(
        f"scene {f['scene']}: population {f['population']}, preset {f['preset']}, "
        f"motion_samples {f['motion_samples']}, {f['points_per_evaluation']} surface points "
        f"per evaluation, islands {f['islands']}, population sharded over {f['devices']} of "
        f"{f['devices_visible']} {f['platform']} device(s)"
    )
    print(f"  compile          {f['compile_s']:.2f} s (init, generation chunk, objective)")
    print(f"  objective        {f['evaluations_per_s']:,.0f} evaluations/s")
    print(
        f"  generations      {f['generations_per_s']:.3g} generations/s, "
        f"{f['individuals_per_s']:,.0f} individuals/s"
    )
    if f["numpy_evaluations_per_s"] is not None:
        print(
            f"  numpy peer       {f['numpy_evaluations_per_s']:,.0f} evaluations/s "
            f"(jax {f['speedup_vs_numpy']:.1f}x)"
        )
    else:
        print(f"  numpy peer       {f['numpy_peer']}")
    if f["native_evaluations_per_s"] is not None:
        print(
            f"  native peer      {f['native_evaluations_per_s']:,.0f} evaluations/s "
            f"(numba, {f['native_threads']} threads; jax {f['speedup_vs_native']:.2f}x)"
        )
    else:
        print(f"  native peer      {f['native_peer']}")
    if "dp_tours_per_s" in f:
        native_dp = f["native_dp_tours_per_s"]
        versus = (
            ""
            if native_dp is None
            else (f"; numba peer {native_dp:,.0f} tours/s, jax {f['dp_speedup_vs_native']:.2f}x")
        )
        print(
            f"  cycle DP         {f['dp_tours_per_s']:,.0f} tours/s at M = {f['dp_tasks']}, "
            f"K = {f['dp_k']} ({f['dp_minplus_per_s'] / 1e9:.2f} G min-plus/s{versus})"
        )
    print(f"  compilation cache {f['compilation_cache'] or 'off'}")
    print(f"  peak RSS         {f['peak_rss_mb']:.0f} MiB; medians of {f['repeats']} repeats")
    if args.json:
        print(json.dumps(f))
    return 0


def _add_parallel_options(p) -> None:
    """--devices and --islands (solve and bench)."""
    p.add_argument(
        "--devices",
        type=int,
        default=1,
        metavar="K",
        help="shard the population over K devices (CPU: XLA_FLAGS="
        "--xla_force_host_platform_device_count=K); default 1",
    )
    p.add_argument(
        "--islands",
        type=int,
        metavar="I",
        help="I islands with migration instead of one population (default: the scene's [ga])",
    )


def _cache_command(args) -> int:
    path = cache.directory()
    if path is None:
        print("compilation cache: off")
        return 0
    files = [f for f in path.glob("*") if f.is_file()]
    print(f"compilation cache: {path}")
    print(f"  {len(files)} files, {sum(f.stat().st_size for f in files) / 1e6:.1f} MB")
    if args.clear:
        for f in files:
            f.unlink(missing_ok=True)
        print("  cleared")
    return 0


def _add_solve(sub) -> None:
    p = sub.add_parser("solve", help="solve a scene with the GA and write DIR/result.json")
    p.add_argument("scene", help="scene file (TOML)")
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--seed", type=int, help="random seed (default: the scene's [ga] seed)")
    p.add_argument("--population", type=int, help="population size")
    p.add_argument("--generations", type=int, help="generations per run")
    p.add_argument(
        "--runs", type=int, help="successive runs, each seeded by the one before (default 3)"
    )
    p.add_argument("--preset", choices=("default", "paper"), help="GA preset")
    p.add_argument("--variant", choices=VARIANTS, help="ga (default), ga+refine or memetic")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    _add_parallel_options(p)
    p.add_argument("--checkpoint", metavar="DIR", help="save the GA state in DIR every few chunks")
    p.add_argument(
        "--checkpoint-every",
        type=int,
        default=4,
        metavar="K",
        help="chunks (of 25 generations) between checkpoints (default 4)",
    )
    p.add_argument(
        "--resume",
        metavar="DIR",
        help="continue from DIR's newest checkpoint (and keep checkpointing there); options "
        "not given are the checkpoint's",
    )
    p.set_defaults(func=_solve)


def _add_compare(sub) -> None:
    p = sub.add_parser("compare", help="run the variants over seeds; DIR/compare.csv and .png")
    p.add_argument("scene")
    p.add_argument("--seeds", default="0-9", help="e.g. 0-9 or 0,3,5 (default 0-9)")
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--variants", default=",".join(VARIANTS), help="comma-separated")
    p.add_argument("--population", type=int, help="population size")
    p.add_argument("--generations", type=int, help="generations per run")
    p.add_argument("--preset", choices=("default", "paper"), help="GA preset")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=_compare)


def _add_sweep(sub) -> None:
    p = sub.add_parser(
        "sweep", help="many runs (scenes x seeds x rates) as few compiled programs; DIR/sweep.csv"
    )
    p.add_argument("spec", help="sweep spec (TOML: scenes, seeds, rates, [ga]; see docs/usage.md)")
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument(
        "--dask",
        metavar="ADDRESS",
        help="run the batches on Dask (extra `dask`): local:K (K local worker processes, "
        "mutual TLS with throwaway credentials), a scheduler tls://HOST:PORT (with --tls-*), "
        "or a plain tcp:// scheduler on this machine's loopback",
    )
    p.add_argument("--cluster", metavar="ADDRESS", help="deprecated name of --dask")
    p.add_argument("--tls-ca-file", metavar="PEM", help="the cluster's CA certificate (tls://)")
    p.add_argument("--tls-cert", metavar="PEM", help="this client's certificate (tls://)")
    p.add_argument(
        "--tls-key", metavar="PEM", help="this client's key, unless it is in the --tls-cert file"
    )
    p.add_argument(
        "--insecure",
        action="store_true",
        help="allow a plain tcp:// scheduler beyond loopback (unauthenticated, unencrypted: "
        "anyone who reaches it can run code on its workers)",
    )
    p.add_argument(
        "--batch",
        type=int,
        metavar="N",
        help="at most N runs per compiled program, overriding the spec's batch (0: no limit); "
        "smaller batches spread over more workers",
    )
    p.set_defaults(func=_sweep)


def _add_plot(sub) -> None:
    p = sub.add_parser("plot", help="write the pictures of a result (surface, arm, tour, GIF)")
    p.add_argument("scene")
    p.add_argument("result")
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--history", help="history.csv for convergence.png (default: beside RESULT)")
    p.add_argument("--leg", type=int, default=1, help="leg of the tour for intermediates.png")
    p.add_argument("--fps", type=int, default=20, help="frames per second of motion.gif")
    p.add_argument("--frames", type=int, default=160, help="frames in motion.gif")
    p.add_argument("--no-animation", action="store_true", help="skip motion.gif")
    p.set_defaults(func=_plot)


def _add_verify(sub) -> None:
    p = sub.add_parser("verify", help="re-run the exact checker on a stored result")
    p.add_argument("scene")
    p.add_argument("result")
    p.add_argument("--json", action="store_true", help="print the check as one JSON object")
    p.set_defaults(func=_verify)


def _add_export(sub) -> None:
    p = sub.add_parser("export", help="write the cycle as a joint trajectory (JSON or CSV)")
    p.add_argument("scene")
    p.add_argument("result")
    p.add_argument(
        "--format",
        choices=("json", "csv"),
        default="json",
        help="json: ROS JointTrajectory layout; csv: t,joint_1..n,x_tip,y_tip,task",
    )
    p.add_argument("--out", required=True, help="output file")
    p.add_argument("--rate", type=float, help="resample at this rate (Hz)")
    p.add_argument("--dwell", type=float, default=0.0, help="seconds to stop at each task point")
    p.add_argument(
        "--force", action="store_true", help="export a plan that collides (exact check) anyway"
    )
    p.set_defaults(func=_export)


def _add_bench(sub) -> None:
    p = sub.add_parser("bench", help="time the compiled objective and generations (and NumPy)")
    p.add_argument("scene")
    p.add_argument("--population", type=int, help="population size (default 10000)")
    p.add_argument("--generations", type=int, help="generations per timed block (default 10)")
    p.add_argument("--repeats", type=int, default=5, help="timed repeats; medians are reported")
    p.add_argument("--preset", choices=("default", "paper"), help="GA preset")
    p.add_argument("--motion-samples", type=int, help="override the preset's motion samples")
    p.add_argument("--intermediate", type=int, help="override the scene's r")
    p.add_argument("--link-samples", type=int, help="override the scene's link samples")
    p.add_argument("--no-numpy", action="store_true", help="skip the NumPy peer")
    p.add_argument("--no-native", action="store_true", help="skip the numba peers")
    p.add_argument(
        "--dp-k",
        type=int,
        default=64,
        help="candidates a task point for the cycle DP's figures (default 64; 0 skips them)",
    )
    _add_parallel_options(p)
    p.add_argument("--json", action="store_true", help="also print one JSON object, last line")
    p.set_defaults(func=_bench)


def _add_cache(sub) -> None:
    p = sub.add_parser("cache", help="where the compilation cache is and how big; --clear")
    p.add_argument("--clear", action="store_true", help="delete every cached executable")
    p.set_defaults(func=_cache_command)


def _add_show(sub) -> None:
    p = sub.add_parser("show", help="load a scene and print a summary")
    p.add_argument("scene")
    p.set_defaults(func=_show)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="jaxbump",
        description="Time-optimal task scheduling of planar arms on a B-spline bump surface.",
    )
    from jaxbump import __version__

    parser.add_argument("--version", action="version", version=f"jaxbump {__version__}")
    parser.add_argument(
        "--no-cache",
        action="store_true",
        help="no persistent compilation cache for this run (JAXBUMP_CACHE=off: never)",
    )
    sub = parser.add_subparsers(dest="command", required=True)
    _add_solve(sub)
    _add_compare(sub)
    _add_sweep(sub)
    _add_plot(sub)
    _add_verify(sub)
    _add_export(sub)
    _add_bench(sub)
    _add_cache(sub)
    _add_show(sub)
    return parser


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    if args.no_cache:
        cache.disable()
    minimum = {"population": 2, "generations": 1, "repeats": 1, "intermediate": 0}
    minimum.update({"checkpoint_every": 1, "devices": 1, "islands": 1, "batch": 0})
    minimum.update({"link_samples": 1, "motion_samples": 0, "fps": 1, "frames": 2, "dp_k": 0})
    for name, least in minimum.items():
        value = getattr(args, name, None)
        if value is not None and value < least:
            flag = name.replace("_", "-")
            print(f"jaxbump: --{flag} must be >= {least}", file=sys.stderr)
            return 2
    try:
        return args.func(args)
    except (
        SceneError,
        ResultError,
        SolutionError,
        ExportError,
        OptionError,
        HistoryError,
        CheckpointError,
        MemoryNeeded,
        ConfigError,
        SweepError,
    ) as err:
        print(f"jaxbump: {err}", file=sys.stderr)
        return 2
    except CollidingPlan as err:
        print(f"jaxbump: {err}", file=sys.stderr)
        return EXIT_COLLIDES
    except MissedTasks as err:
        print(f"jaxbump: {err}", file=sys.stderr)
        return EXIT_MISSES
    except ObjectiveError as err:  # a numerical failure, not bad input: exit 1, one line
        print(f"jaxbump: {err}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("jaxbump: interrupted", file=sys.stderr)
        return 130
    except Exception as err:  # an internal error: one line, exit 1 (JAXBUMP_DEBUG=1: traceback)
        if os.environ.get("JAXBUMP_DEBUG"):
            raise
        print(f"jaxbump: internal error: {type(err).__name__}: {err}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
