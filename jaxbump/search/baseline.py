"""Decoupled baselines: plan the tour first (the shortest Euclidean tour of the task points),
then the configurations for that tour.

The paper's point is that planning both together beats planning them apart; these are the
"apart" side it is measured against (benchmarks/quality.py, docs/paper.md):
- `candidate_dp`: RoboTSP's method. Draw K IK candidates per task point over the whole joint
  range, cost every leg between candidates of consecutive tasks exactly as the default search
  does (a direct move: eq. 6 time, plus its Flat at the search's price), and take the cheapest
  combination by the min-plus DP of jaxbump/search/cluster.py.
- the configuration-only GA is `solve(scene, tour=euclidean_tour(scene))`.
"""

from __future__ import annotations

import itertools

import jax
import jax.numpy as jnp
import numpy as np

from jaxbump.model import chromosome, objective
from jaxbump.model.checker import Verification, verify
from jaxbump.search import cluster
from jaxbump.world import programs
from jaxbump.world.problem import Plan, make_problem
from jaxbump.world.scene import Scene


def euclidean_tour(scene: Scene, *, exact_up_to: int = 9) -> list[int]:
    """The shortest closed tour of the task points by Euclidean length, 1-based ids starting at
    task 1: exact (every tour enumerated: (M - 1)! of them, 40,320 at 9 points) up to
    `exact_up_to` points, else nearest neighbour improved by 2-opt to a local optimum."""
    pts = np.asarray(scene.tasks, float)
    m = len(pts)
    dist = np.linalg.norm(pts[:, None] - pts[None], axis=-1)
    if m <= exact_up_to:
        rest = np.array(list(itertools.permutations(range(1, m))), int).reshape(-1, m - 1)
        tours = np.concatenate([np.zeros((len(rest), 1), int), rest], axis=1)
        lengths = dist[tours, np.roll(tours, -1, axis=1)].sum(axis=1)
        return [int(i) + 1 for i in tours[int(np.argmin(lengths))]]
    tour = [0]
    while len(tour) < m:
        left = [j for j in range(m) if j not in tour]
        tour.append(min(left, key=lambda j: dist[tour[-1], j]))
    improved = True
    while improved:
        improved = False
        for a in range(1, m - 1):
            for b in range(a + 1, m):
                i, j, k, nxt = tour[a - 1], tour[a], tour[b], tour[(b + 1) % m]
                if dist[i, k] + dist[j, nxt] < dist[i, j] + dist[k, nxt] - 1e-12:
                    tour[a : b + 1] = tour[a : b + 1][::-1]
                    improved = True
    return [i + 1 for i in tour]


@programs.jit(
    static_argnames=("violation_price", "num_candidates", "num_intermediate", "motion_samples")
)
def _dp(key, problem, tour, *, violation_price, num_candidates, num_intermediate, motion_samples):
    targets = problem.tasks[tour]
    configs, miss = cluster.ik_samples(key, problem, targets, num_candidates)  # (M, K, n)
    flat = jax.vmap(lambda c: objective.config_flatness(problem, c))(configs)
    node = jnp.where(miss <= 1e-5, flat, cluster.BAD + miss)
    offsets = jnp.zeros((tour.shape[0], num_intermediate, problem.num_joints), configs.dtype)
    # violation priced as the search prices it: seconds of cycle time per unit of Flat
    w = problem.weights
    price = objective.flat_weight(w, violation_price) / jnp.maximum(w[0], 1e-12)
    choice, _, cost = cluster.optimize(problem, offsets, configs, node, motion_samples, price)
    task = jnp.take_along_axis(configs, choice[:, None, None], axis=1)[:, 0]
    return task, cost


def candidate_dp(
    scene: Scene,
    tour=None,
    *,
    seed: int = 0,
    num_candidates: int = 64,
    motion_samples: int = 16,
    violation_price: float = 300.0,
) -> tuple[Plan, Verification]:
    """The decoupled plan for `tour` (1-based; default the shortest Euclidean tour): the best
    combination of `num_candidates` IK candidates per task by the DP, each leg a direct move
    (its r intermediates on the straight joint-space line), violation priced as the default
    preset's search prices it (`violation_price`, [ga] violation_price). Returns (Plan, the
    exact check)."""
    tour = euclidean_tour(scene) if tour is None else list(tour)
    problem = make_problem(scene)
    ids = jnp.asarray(np.asarray(tour) - 1, jnp.int32)
    task, _ = _dp(
        jax.random.key(seed),
        problem,
        ids,
        violation_price=float(violation_price),
        num_candidates=num_candidates,
        num_intermediate=scene.intermediate,
        motion_samples=motion_samples,
    )
    r = scene.intermediate
    delta = objective.move_deltas(task, problem.continuous)
    frac = (jnp.arange(1, r + 1, dtype=task.dtype) / (r + 1))[None, :, None]
    inter = task[:, None, :] + frac * delta[:, None, :]
    plan = Plan(ids, task, chromosome.in_limits(problem, inter))
    return plan, verify(scene, plan)
