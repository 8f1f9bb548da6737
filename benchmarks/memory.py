"""Peak memory of a real GA run at a large population, beside XLA's estimate.

    python benchmarks/memory.py                      # Scene III, population 10^6, 5 generations
    python benchmarks/memory.py --population 200000 --generations 5 --scene configs/scene2.toml

Runs, in a child process of its own (so that the peak resident set is that run's alone): the
compiled init of a population, then `--generations` generations as one compiled chunk
(`ga.run_chunk`, the chunk a solve runs: selection, crossover, mutation, IK repair,
evaluation, elitism), with the default preset at Scene III's size (r = 3, 8 samples a link,
`--motion-samples 0`: the figures of jaxbump bench). It prints one JSON line: the child's peak
RSS (ru_maxrss), XLA's estimate of what the larger of the two programs needs
(`evolution.memory.memory_needed`, the figure a solve checks against the machine's free memory
before it starts), the wall of the chunk and its individuals a second. `--out` also writes the
line to a file (docs/performance/memory.json)."""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def child(scene_path: str, population: int, generations: int, motion_samples: int) -> dict:
    import resource
    import time

    import jax
    import jax.numpy as jnp

    from jaxbump.evolution import ga, memory
    from jaxbump.evolution import settings as settings_lib
    from jaxbump.world.problem import make_problem
    from jaxbump.world.scene import load_scene

    scene = load_scene(scene_path).replace(intermediate=3, link_samples=8)
    s, config, _ = settings_lib.resolve(scene, population=population, motion_samples=motion_samples)
    problem = make_problem(scene)
    params = settings_lib.params_of(s, horizon=10**9)
    estimate = memory.memory_needed(problem, config, generations)
    never = jnp.int32(2**30)
    start = time.perf_counter()
    state = jax.block_until_ready(ga.init_jit(jax.random.key(0), problem, config))
    init_s = time.perf_counter() - start
    start = time.perf_counter()
    state, metrics = ga.run_chunk(
        state, problem, params, never, never, config=config, length=generations
    )
    jax.block_until_ready(state)
    chunk_s = time.perf_counter() - start
    return {
        "scene": scene.name,
        "population": population,
        "generations": int(state.generation),
        "preset": s.preset,
        "motion_samples": s.motion_samples,
        "peak_rss_mib": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0,
        "xla_estimate_mib": estimate / 2**20,
        "init_s": init_s,
        "chunk_s": chunk_s,
        "individuals_per_s": population * generations / chunk_s,
        "best_energy": float(state.best_energy),
    }


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scene", default=str(ROOT / "configs" / "scene3.toml"))
    parser.add_argument("--population", type=int, default=1_000_000)
    parser.add_argument("--generations", type=int, default=5)
    parser.add_argument("--motion-samples", type=int, default=0)
    parser.add_argument("--out", type=Path, help="also write the JSON line here")
    parser.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.population < 2 or args.generations < 1:
        parser.error("--population must be >= 2 and --generations >= 1")
    if args.child:
        figures = child(args.scene, args.population, args.generations, args.motion_samples)
        print(json.dumps(figures))
        return 0
    command = [sys.executable, __file__, "--child", "--scene", args.scene]
    command += ["--population", str(args.population), "--generations", str(args.generations)]
    command += ["--motion-samples", str(args.motion_samples)]
    done = subprocess.run(command, capture_output=True, text=True, cwd=ROOT)
    if done.returncode != 0:
        print(done.stderr, file=sys.stderr)
        return done.returncode
    line = done.stdout.strip().splitlines()[-1]
    figures = json.loads(line)
    print(
        f"{figures['scene']}: population {figures['population']:,}, "
        f"{figures['generations']} generations ({figures['preset']} preset): peak RSS "
        f"{figures['peak_rss_mib']:,.0f} MiB, XLA's estimate {figures['xla_estimate_mib']:,.0f} "
        f"MiB; {figures['individuals_per_s']:,.0f} individuals/s"
    )
    if args.out is not None:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps(figures, indent=2) + "\n")
    print(line)
    return 0


if __name__ == "__main__":
    sys.exit(main())
