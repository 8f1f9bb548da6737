"""The performance page: `jaxbump bench` on Scene III's size against both peers, written to
docs/performance.md (the table between its markers) and docs/performance/bench.json.

    python benchmarks/performance.py [--native-limit ../shared/bench/native_limit.py]
    python benchmarks/performance.py --render   # the page again from docs/performance/bench.json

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
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
PAGE = ROOT / "docs" / "performance.md"
JSON_OUT = ROOT / "docs" / "performance" / "bench.json"
BENCH = [
    "bench", str(ROOT / "configs" / "scene3.toml"), "--population", "10000", "--preset",
    "paper", "--intermediate", "3", "--link-samples", "8", "--json",
]  # fmt: skip
BEGIN, END = "<!-- performance.py: begin -->", "<!-- performance.py: end -->"


def run_bench() -> dict:
    done = subprocess.run(
        [sys.executable, "-m", "jaxbump.tools.cli", *BENCH],
        capture_output=True, text=True, check=True, cwd=ROOT,
    )  # fmt: skip
    return json.loads(done.stdout.strip().splitlines()[-1])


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
    rows.append("")
    rows.append(
        f"Compilation (init, one chunk, the objective): {b['compile_s']:.1f} s "
        f"(compilation cache {'on' if b.get('compilation_cache') else 'off'}); peak RSS "
        f"{b['peak_rss_mb']:,.0f} MiB; population {b['population']:,}, "
        f"{b['points_per_evaluation']} surface points per evaluation."
    )
    return "\n".join(rows)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--native-limit", type=Path, help="the hand-written numba loop to run too")
    parser.add_argument(
        "--render",
        action="store_true",
        help="only rewrite the page from docs/performance/bench.json",
    )
    args = parser.parse_args(argv)
    if args.render:
        b = json.loads(JSON_OUT.read_text())
        limit = b["native_limit_evaluations_per_s"]
    else:
        b = run_bench()
        limit = run_native_limit(args.native_limit) if args.native_limit else None
        b["native_limit_evaluations_per_s"] = limit
        b["machine"] = f"{platform.machine()}, {os.cpu_count()} cores"
        b["date"] = datetime.date.today().isoformat()
        JSON_OUT.parent.mkdir(parents=True, exist_ok=True)
        JSON_OUT.write_text(json.dumps(b, indent=2) + "\n")
    text = table(b, limit)
    page = PAGE.read_text(encoding="utf-8")
    head, rest = page.split(BEGIN)
    _, tail = rest.split(END)
    stamp = f"Measured {b['date']} on {b['machine']}.\n\n"
    PAGE.write_text(f"{head}{BEGIN}\n{stamp}{text}\n{END}{tail}", encoding="utf-8")
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
