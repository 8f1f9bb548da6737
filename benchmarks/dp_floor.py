"""How low can the cluster DP go on one tour? A probe of a best known cycle time.

    python benchmarks/dp_floor.py configs/scene1.toml [--tour 1,2,3] [--candidates 256]
                                  [--detours 48] [--price-scale 1,1e-5] [--seeds 0-2]

For each seed and violation price: `candidates` configurations per task (half independent IK
samples over the whole joint range, `cluster.ik_samples`; half coherent ones,
`cluster.coherent_candidates`), every leg costed through `detours` sampled detours whose
offsets have standard deviations 0.15, 0.5, 1.0 and 2.0 rad in turn (detour 0 the direct move),
16 motion samples per move, and the cheapest cycle by `cluster.cycle_dp`. The violation price is
the scene's `dp_violation_price` (docs/formats.md) times each `--price-scale`. Each plan is
checked by the exact checker; the line says its eq. 6 cycle time, whether it is collision-free
and its minimum clearance.

On Scene I, with the search's price (scale 1), seeds 0-1 of these defaults give 13.336 and
13.352 s, collision-free with clearance 0.45 (16 detours of 0.15 rad only: 13.31-13.35, the
same); with the price cut to 1 s per unit of Flat (scale 1e-5) they give 7.57 and 6.89 s, and
every such plan collides (clearance -0.89). These detours stay near the straight joint-space
line, so this is not a floor: Scene I has collision-free plans below 13.3 s whose intermediate
configurations swing far from that line, out of the reach of these detours.
"""

from __future__ import annotations

import argparse
import time

import jax
import jax.numpy as jnp
import numpy as np
from cli_args import parse_seeds  # benchmarks/, the script's folder

from jaxbump.evolution import settings as settings_lib
from jaxbump.model import chromosome, objective
from jaxbump.model.checker import verify
from jaxbump.search import cluster
from jaxbump.world.problem import make_problem
from jaxbump.world.scene import load_scene

SIGMAS = (0.15, 0.5, 1.0, 2.0)
MOTION_SAMPLES = 16


def probe(key, problem, ids, num: int, detours: int, r: int, price, projection):
    """(Plan, DP cost) for the tour `ids` (M,) 0-based."""
    k_ind, k_coh, k_off = jax.random.split(key, 3)
    targets = problem.tasks[ids]
    ind, miss_i = cluster.ik_samples(k_ind, problem, targets, num // 2)
    coh, miss_c = cluster.coherent_candidates(k_coh, problem, targets, num - num // 2, projection)
    configs = jnp.concatenate([ind, coh], axis=1)
    miss = jnp.concatenate([miss_i, miss_c], axis=1)
    flat = objective.config_flatness(problem, configs)
    n = problem.num_joints
    sigma = jnp.asarray(SIGMAS, configs.dtype)[jnp.arange(detours) % len(SIGMAS)]
    offsets = sigma[:, None, None] * jax.random.normal(k_off, (detours, r, n), configs.dtype)
    offsets = offsets.at[0].set(0.0)
    edge, which = cluster.detour_edges(problem, configs, offsets, MOTION_SAMPLES, price)
    node = jnp.where(miss <= 1e-5, price * flat, cluster.BAD * price)
    choice, cost = cluster.cycle_dp(node, edge)
    m = ids.shape[0]
    task = configs[jnp.arange(m), choice]
    off = offsets[which[jnp.arange(m), choice, jnp.roll(choice, -1)]]
    # a keyed chromosome (genes by task id) decodes to the plan the DP costed
    chrom = chromosome.Chromosome(
        ids, jnp.zeros_like(task).at[ids].set(task), jnp.zeros_like(off).at[ids].set(off)
    )
    return chromosome.decode(problem, chrom, "keyed"), cost


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("scene")
    ap.add_argument("--tour", default=None, help="1-based task ids (default 1..M)")
    ap.add_argument("--candidates", type=int, default=256)
    ap.add_argument("--detours", type=int, default=48)
    ap.add_argument("--price-scale", default="1,1e-5")
    ap.add_argument("--seeds", default="0-2")
    a = ap.parse_args(argv)
    scene = load_scene(a.scene)
    problem = make_problem(scene)
    tour = [int(t) for t in a.tour.split(",")] if a.tour else list(range(1, scene.num_tasks + 1))
    ids = jnp.asarray(np.asarray(tour) - 1, jnp.int32)
    s = settings_lib.of_scene(scene)
    run = jax.jit(probe, static_argnums=(3, 4, 5, 7))
    for scale in (float(s) for s in a.price_scale.split(",")):
        price = jnp.asarray(s.dp_violation_price * scale, jnp.float32)
        for seed in parse_seeds(a.seeds):
            t0 = time.perf_counter()
            plan, _ = run(
                jax.random.key(seed),
                problem,
                ids,
                a.candidates,
                a.detours,
                scene.intermediate,
                price,
                cluster.projection_of(s),
            )
            v = verify(scene, plan)
            tc = float(objective.cycle_time(problem, plan))
            print(
                f"price_scale={scale:g} seed={seed} tour={'-'.join(map(str, tour))} "
                f"cycle_time={tc:.4f} collision_free={v.collision_free} "
                f"min_clearance={v.min_clearance:.4f} max_position_error="
                f"{v.max_position_error:.1e} wall={time.perf_counter() - t0:.1f}s",
                flush=True,
            )


if __name__ == "__main__":
    main()
