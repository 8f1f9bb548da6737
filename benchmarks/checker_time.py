"""The exact checker's time on stored results, against another commit's checker in the same run.

    python benchmarks/checker_time.py [--against REV] [--repeats 5]

Checks the default settings' pinned Scene I-III results (benchmarks/pinned_default.json, seeds
0-2) with `jaxbump.verify` and, with --against, with the checker of commit REV (its
jaxbump/model/checker.py loaded beside the current one), alternating the two, and prints the
median time of each per result, its verdict and its clearances.
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import subprocess
import sys
import tempfile
from pathlib import Path

from jaxbump import load_scene
from jaxbump.model import checker
from jaxbump.tools.bench import median_time

ROOT = Path(__file__).resolve().parent.parent


def checker_at(rev: str):
    """The module jaxbump/model/checker.py as it is at `rev` (its own imports: today's)."""
    text = subprocess.run(
        ["git", "show", f"{rev}:jaxbump/model/checker.py"],
        cwd=ROOT, capture_output=True, text=True, check=True,
    ).stdout  # fmt: skip
    path = Path(tempfile.mkdtemp()) / "checker_then.py"
    path.write_text(text)
    spec = importlib.util.spec_from_file_location("checker_then", path)
    module = importlib.util.module_from_spec(spec)
    sys.modules["checker_then"] = module  # dataclasses look their module up there
    spec.loader.exec_module(module)
    return module


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--against", metavar="REV", help="also time this commit's checker")
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args(argv)
    then = checker_at(args.against) if args.against else None
    results = json.loads((ROOT / "benchmarks" / "pinned_default.json").read_text())["results"]
    print("| result | checker | median s | verdict | min clearance | certified | poses |")
    print("|---|---|---|---|---|---|---|")
    for name, doc in results.items():
        scene = load_scene(ROOT / "configs" / f"{name.split('/')[0]}.toml")
        pairs = [("now", checker)] + ([(args.against, then)] if then else [])
        for label, module in pairs:
            check = module.verify(scene, doc)
            seconds = median_time(lambda m=module, s=scene, d=doc: m.verify(s, d), args.repeats)
            status = getattr(check, "status", "free" if check.collision_free else "collides")
            certified = getattr(check, "certified_clearance", None)
            print(
                f"| {name} | {label} | {seconds:.3f} | {status} | {check.min_clearance:.5g} | "
                f"{'-' if certified is None else f'{certified:.5g}'} | {check.num_samples} |"
            )
    return 0


if __name__ == "__main__":
    sys.exit(main())
