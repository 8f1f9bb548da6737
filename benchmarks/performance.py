"""The performance page: `jaxbump bench` on Scene III's size against both peers, written to
docs/performance.md and the README (the tables between their markers) and
docs/performance/bench.json.

    python benchmarks/performance.py [--native-limit ../shared/bench/native_limit.py]
    python benchmarks/performance.py --render   # the page again from docs/performance/bench.json

Also on the page: the cycle DP decoder (`jaxbump bench`'s dp_* figures: M = 7, K = 64, 10,000
tours) against its numba peer, the compilation of bench's three programs cold (an empty
compilation cache of its own) and warm (the same cache again), each the median of 3 such
pairs of processes, and, when docs/performance/memory.json exists (benchmarks/memory.py), the
population 10^6 run's peak RSS.

Runs, one after the other in this process's machine: `jaxbump bench configs/scene3.toml
--population 10000 --preset paper --intermediate 3 --link-samples 8 --json` (the JAX objective,
a whole generation, the NumPy peer and the package's numba peer, medians of 5 repeats) and,
when given, the hand-written numba loop at the same size (its own median of 5), so that every
ratio in the table comes from one run on one machine.
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import platform
import re
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
PAGE = ROOT / "docs" / "performance.md"
README = ROOT / "README.md"
JSON_OUT = ROOT / "docs" / "performance" / "bench.json"
BENCH = [
    "bench", str(ROOT / "configs" / "scene3.toml"), "--population", "10000", "--preset",
    "paper", "--intermediate", "3", "--link-samples", "8", "--json",
]  # fmt: skip
BEGIN, END = "<!-- performance.py: begin -->", "<!-- performance.py: end -->"


MEMORY_JSON = ROOT / "docs" / "performance" / "memory.json"
# what the compile-only processes skip: the peers, the DP, all but one timed repeat
QUICK = ["--no-numpy", "--no-native", "--dp-k", "0", "--repeats", "1"]


def run_bench(extra=(), env=None) -> dict:
    done = subprocess.run(
        [sys.executable, "-m", "jaxbump.tools.cli", *BENCH, *extra],
        capture_output=True, text=True, check=True, cwd=ROOT, env=env,
    )  # fmt: skip
    return json.loads(done.stdout.strip().splitlines()[-1])


def interleaved(path: Path, pairs: int) -> dict:
    """`pairs` rounds of the JAX objective (a bench process of its own, medians of 3) right
    after the hand-written numba loop: the host's speed drifts by up to 2x over minutes here
    (shared cores), so the ratio is taken within each round, and its median reported."""
    ratios, jax_rates, limits = [], [], []
    for _ in range(pairs):
        limits.append(run_native_limit(path))
        jax_rates.append(run_bench(QUICK[:-1] + ["3"])["evaluations_per_s"])
        ratios.append(jax_rates[-1] / limits[-1])
    return {
        "interleaved_ratio_median": statistics.median(ratios),
        "interleaved_ratios": ratios,
        "interleaved_jax_evaluations_per_s": jax_rates,
        "interleaved_native_limit_evaluations_per_s": limits,
    }


def compile_seconds(pairs: int = 3) -> dict:
    """Medians over `pairs` of (cold, warm) compilations of bench's three programs: each pair a
    fresh, empty compilation cache, one process that fills it and one that reads it."""
    cold, warm = [], []
    for _ in range(pairs):
        with tempfile.TemporaryDirectory() as cache_dir:
            env = dict(os.environ, JAXBUMP_CACHE_DIR=cache_dir)
            cold.append(run_bench(QUICK, env)["compile_s"])
            warm.append(run_bench(QUICK, env)["compile_s"])
    return {
        "compile_cold_s": statistics.median(cold),
        "compile_warm_s": statistics.median(warm),
        "compile_cold_runs_s": cold,
        "compile_warm_runs_s": warm,
    }


def run_native_limit(path: Path) -> float:
    done = subprocess.run([sys.executable, str(path)], capture_output=True, text=True, check=True)
    match = re.search(r"([\d,]+) evals/s", done.stdout)
    if match is None:
        raise SystemExit(f"{path}: no 'evals/s' figure in its output: {done.stdout!r}")
    return float(match.group(1).replace(",", ""))


def table(b: dict, limit: float | None) -> str:
    def rate(x):
        return "-" if x is None else f"{x:,.0f}"

    rows = [
        "| what | evaluations/s | JAX objective against it |",
        "|---|---|---|",
        f"| JAX search objective (`evaluations_per_s`) | {rate(b['evaluations_per_s'])} | 1.00x |",
        f"| JAX whole generation (`individuals_per_s`) | {rate(b['individuals_per_s'])} | - |",
    ]
    if b.get("native_evaluations_per_s"):
        rows.append(
            f"| numba peer, jaxbump/tools/native_peer.py ({b['native_threads']} threads) | "
            f"{rate(b['native_evaluations_per_s'])} | {b['speedup_vs_native']:.2f}x |"
        )
    if b.get("numpy_evaluations_per_s"):
        rows.append(
            f"| NumPy peer, jaxbump/tools/numpy_peer.py | {rate(b['numpy_evaluations_per_s'])} | "
            f"{b['speedup_vs_numpy']:.1f}x |"
        )
    if limit is not None:
        rows.append(
            f"| hand-written numba loop (native_limit.py) | {rate(limit)} | "
            f"{b['evaluations_per_s'] / limit:.2f}x |"
        )
    if b.get("interleaved_ratios"):
        ratios = ", ".join(f"{x:.2f}x" for x in b["interleaved_ratios"])
        rows += [
            "",
            f"The JAX objective against the hand-written loop in {len(b['interleaved_ratios'])} "
            f"rounds, each the loop then a JAX process right after it: median "
            f"**{b['interleaved_ratio_median']:.2f}x** (rounds {ratios}). The host's speed drifts "
            "between the runs of the table above, so this median is the ratio to quote.",
        ]
    if b.get("dp_tours_per_s"):
        rows += [
            "",
            f"| cycle DP, M = {b['dp_tasks']}, K = {b['dp_k']} | tours/s | JAX against it |",
            "|---|---|---|",
            f"| JAX (`jaxbump.search.tours.cycle_times`, `dp_tours_per_s`) | "
            f"{rate(b['dp_tours_per_s'])} | 1.00x |",
        ]
        if b.get("native_dp_tours_per_s"):
            rows.append(
                f"| numba peer, `native_peer.cycle_times` | {rate(b['native_dp_tours_per_s'])} | "
                f"{b['dp_speedup_vs_native']:.2f}x |"
            )
        rows.append("")
        rows.append(
            f"The JAX decoder does {b['dp_minplus_per_s'] / 1e9:.2f} G min-plus pairs "
            "(an add and a min) a second."
        )
    rows.append("")
    if b.get("compile_cold_s") is not None:
        runs = ", ".join(f"{x:.1f}" for x in b["compile_cold_runs_s"])
        warm = ", ".join(f"{x:.2f}" for x in b["compile_warm_runs_s"])
        rows.append(
            f"Compilation of init, one chunk and the objective: {b['compile_cold_s']:.1f} s cold "
            f"(an empty cache; runs {runs}) and {b['compile_warm_s']:.2f} s warm (the same "
            f"cache read back; runs {warm}), medians of 3 pairs of processes."
        )
    rows.append(
        f"Peak RSS of the bench process {b['peak_rss_mb']:,.0f} MiB; population "
        f"{b['population']:,}, {b['points_per_evaluation']} surface points per evaluation."
    )
    if b.get("memory"):
        m = b["memory"]
        rows.append("")
        rows.append(
            f"Population {m['population']:,} on {m['scene']} ({m['preset']} preset, "
            f"{m['generations']} generations, `python benchmarks/memory.py`): peak RSS "
            f"{m['peak_rss_mib']:,.0f} MiB ({m['peak_rss_mib'] / 1024:.2f} GiB); XLA's estimate "
            f"of the larger program {m['xla_estimate_mib']:,.0f} MiB; "
            f"{m['individuals_per_s']:,.0f} individuals/s."
        )
    return "\n".join(rows)


def write_between(path: Path, text: str) -> None:
    """Replace what lies between BEGIN and END in `path` with `text`."""
    page = path.read_text(encoding="utf-8")
    head, rest = page.split(BEGIN)
    _, tail = rest.split(END)
    path.write_text(f"{head}{BEGIN}\n{text}\n{END}{tail}", encoding="utf-8")


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--native-limit", type=Path, help="the hand-written numba loop to run too")
    parser.add_argument(
        "--render",
        action="store_true",
        help="only rewrite the page from docs/performance/bench.json",
    )
    parser.add_argument(
        "--pairs",
        type=int,
        default=3,
        help="rounds of the numba loop and the JAX objective, one right after the other",
    )
    parser.add_argument(
        "--no-compile", action="store_true", help="skip the cold and warm compilation pairs"
    )
    args = parser.parse_args(argv)
    if args.render:
        b = json.loads(JSON_OUT.read_text())
        limit = b["native_limit_evaluations_per_s"]
    else:
        b = run_bench()
        limit = run_native_limit(args.native_limit) if args.native_limit else None
        b["native_limit_evaluations_per_s"] = limit
        if args.native_limit and args.pairs:
            b.update(interleaved(args.native_limit, args.pairs))
        if not args.no_compile:
            b.update(compile_seconds())
        b["machine"] = f"{platform.machine()}, {os.cpu_count()} cores"
        b["date"] = datetime.date.today().isoformat()
        JSON_OUT.parent.mkdir(parents=True, exist_ok=True)
        JSON_OUT.write_text(json.dumps(b, indent=2) + "\n")
    if MEMORY_JSON.exists():
        b["memory"] = json.loads(MEMORY_JSON.read_text())
    text = table(b, limit)
    stamp = f"Measured {b['date']} on {b['machine']}.\n\n"
    for path in (PAGE, README):  # the same table on both, between the markers
        write_between(path, stamp + text)
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
