"""Discrete plans from the roadmap: roadmap -> legs -> tours -> plans, each a stage of its own
module (`roadmap`, `legs`, `tours`), run here in that order for one scene.

    found = discrete_plans(key, scene, problem, settings.roadmap_settings(s))

The plans are the fastest cycles the roadmap holds: for the best `plans` distinct tours, the
exact cycle DP's choice of one candidate per task point and, for every leg, its fastest
certified path with at most r vias, filled to r intermediates (`legs.fill`). Every move of
every plan is an edge the roadmap certified free, so the plans are collision-free up to the
float32 margin (`roadmap.FLOAT32_MARGIN`); the exact checker (float64) still decides, as for
every candidate of a solve (`jaxbump.search.pool.choose`).
"""

from __future__ import annotations

import time
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from jaxbump.model import chromosome as chrom_lib
from jaxbump.model import objective
from jaxbump.search import legs as legs_lib
from jaxbump.search import roadmap as roadmap_lib
from jaxbump.search import tours as tours_lib
from jaxbump.world import programs
from jaxbump.world.problem import Problem
from jaxbump.world.scene import Scene


class RoadmapSettings(NamedTuple):
    """The discrete stage's settings: the [ga] keys roadmap* (docs/formats.md), read by
    `settings_of`."""

    candidates: int  # K IK candidates a task point
    vias: int  # V via configurations
    oversample: int  # IK solutions / via samples drawn per one kept
    via_sigma: float  # rad, the Gaussian sampler's step near obstacles
    edge_samples: tuple[int, ...]  # poses an edge is tried with, increasing
    enumerate_tours: int  # every tour when (M - 1)!/2 is at most this, else the GA over tours
    tours: tours_lib.TourSearch
    plans: int  # distinct tours whose best cycles become candidates
    edges: int  # the most edges tried past the first pose count, fastest bounds first (0: all)


def settings_of(s) -> RoadmapSettings:
    """The RoadmapSettings of a solve's Settings (`jaxbump.evolution.settings`). The tour GA
    uses the run's crossover rate and elitism."""
    return RoadmapSettings(
        candidates=s.roadmap,
        vias=s.roadmap_vias,
        oversample=s.roadmap_oversample,
        via_sigma=s.roadmap_via_sigma,
        edge_samples=roadmap_lib.edge_stages(s.roadmap_edge_samples),
        enumerate_tours=s.roadmap_enumerate,
        tours=tours_lib.TourSearch(
            population=s.roadmap_tour_population,
            generations=s.roadmap_tour_generations,
            crossover_rate=s.crossover_rate,
            mutation_rate=s.roadmap_tour_inversion,
            elite=min(s.elitism, s.roadmap_tour_population - 1),
        ),
        plans=s.roadmap_plans,
        edges=s.roadmap_edges,
    )


class DiscretePlans(NamedTuple):
    """plans: keyed chromosomes (P, ...) best first; times: (P,) s, their eq. 6 cycle times as
    the legs add them (inf: no certified cycle for that tour); stage_s: seconds per stage;
    edges: how many edges the roadmap certified."""

    plans: chrom_lib.Chromosome
    times: np.ndarray
    stage_s: dict
    edges: int = 0


def build_roadmap(key, scene: Scene, problem: Problem, rs: RoadmapSettings, upper=np.inf):
    """(Roadmap, Obstacles): task candidates, vias and their certified edges; with a finite
    `upper` (s, a plan known free), only the edges that may be in a faster cycle; at most `rs.edges`
    of them go past the first pose count, the fastest bounds first (`roadmap.edge_table`)."""
    obs = roadmap_lib.obstacles_of(scene)
    key_c, key_v = jax.random.split(key)
    cands, _ = _candidates_jit(key_c, problem, obs, rs.candidates, rs.oversample)
    vias, ok_v = _vias_jit(key_v, problem, obs, rs.vias, rs.oversample, rs.via_sigma)
    m, k = scene.num_tasks, rs.candidates
    nodes = jnp.concatenate([cands.reshape(m * k, -1), vias])
    # a task with fewer free IK solutions than K repeats one: still a usable node
    ok = jnp.concatenate([jnp.ones(m * k, bool), ok_v])
    pairs = roadmap_lib.edge_pairs(nodes.shape[0], m * k, k)
    time_table, below = roadmap_lib.edge_table(
        problem,
        obs,
        nodes,
        ok,
        pairs,
        rs.edge_samples,
        1024,
        num_tasks=m,
        k=k,
        r=scene.intermediate,
        upper=upper,
        budget=rs.edges,
    )
    return roadmap_lib.Roadmap(nodes, time_table, below), obs


_candidates_jit = programs.jit(roadmap_lib.task_candidates, static_argnums=(3, 4))
_vias_jit = programs.jit(roadmap_lib.vias, static_argnums=(3, 4))
_legs_jit = programs.jit(legs_lib.leg_table, static_argnums=(1, 2, 3))
_cycle_times_jit = programs.jit(tours_lib.cycle_times, static_argnums=2)
_evolve_jit = programs.jit(tours_lib.evolve, static_argnums=(2, 3, 4))


def best_tours(key, leg_time, m: int, k: int, rs: RoadmapSettings):
    """((T, M) tours, (T,) cycle times) best first: every tour, or the GA's final population."""
    if tours_lib.num_tours(m) <= rs.enumerate_tours:
        tours = jnp.asarray(tours_lib.enumerated_tours(m))
        times = _cycle_times_jit(leg_time, tours, k)
        order = jnp.argsort(times)
        return np.asarray(tours[order]), np.asarray(times[order])
    tours, times, _ = _evolve_jit(key, leg_time, k, m, rs.tours)
    return np.asarray(tours), np.asarray(times)


def distinct_tours(tours, times, count: int) -> list[int]:
    """The rows of the first `count` distinct tours (T, M) in order, up to the first
    non-finite time."""
    seen, keep = set(), []
    for i, tour in enumerate(tours):
        if not np.isfinite(times[i]):
            break
        key = tuple(tour.tolist())
        if key not in seen:
            seen.add(key)
            keep.append(i)
        if len(keep) == count:
            break
    return keep


def plan_of(scene: Scene, roadmap, legs, tour, k: int):
    """(task (M, n) by task id, inter (M, r, n) by leaving task id, cycle time) of a tour's
    best cycle: the DP's candidates and each leg's fastest path, filled to r intermediates."""
    m, r = scene.num_tasks, scene.intermediate
    leg_time, hops = np.asarray(legs.time), np.asarray(legs.hops)
    t, picks = tours_lib.choice(leg_time, tour, k)
    nodes = np.asarray(roadmap.nodes, np.float64)
    task = np.zeros((m, nodes.shape[1]))
    inter = np.zeros((m, r, nodes.shape[1]))
    for i in range(m):
        a = int(tour[i] * k + picks[i])
        b = int(tour[(i + 1) % m] * k + picks[(i + 1) % m])
        path = legs_lib.leg_path(roadmap, m * k, a, b, int(hops[a, b]))
        task[tour[i]] = nodes[a]
        inter[tour[i]] = legs_lib.fill(bool(scene.continuous), nodes[path], r, scene.joint_velocity)
    return task, inter, t


def keyed(problem: Problem, tour, task, inter) -> chrom_lib.Chromosome:
    """The keyed chromosome of a plan (task and inter by task id): intermediates as offsets
    from the straight joint-space line of their leg, so that it decodes to the same plan."""
    tour = jnp.asarray(tour, jnp.int32)
    task = jnp.asarray(task, jnp.float32)
    inter = jnp.asarray(inter, jnp.float32)
    ordered = task[tour]
    delta = objective.move_deltas(ordered, problem.continuous)
    r = inter.shape[-2]
    frac = (jnp.arange(1, r + 1, dtype=task.dtype) / (r + 1))[None, :, None]
    line = ordered[:, None, :] + frac * delta[:, None, :]
    offsets = jnp.zeros_like(inter).at[tour].set(inter[tour] - line)
    if problem.continuous:  # the shorter way from the line, as decode wraps it back
        offsets = jnp.mod(offsets + jnp.pi, 2 * jnp.pi) - jnp.pi
    return chrom_lib.Chromosome(tour, task, offsets)


def in_encoding(problem: Problem, plans: chrom_lib.Chromosome, encoding: str):
    """Keyed chromosomes (P, ...) in `encoding`: themselves, or for "paper" the decoded plans'
    angle blocks by tour position."""
    if encoding == "keyed":
        return plans
    decoded = jax.vmap(lambda c: chrom_lib.decode(problem, c, "keyed"))(plans)
    return chrom_lib.Chromosome(decoded.tour, decoded.task_configs, decoded.intermediate_configs)


def discrete_plans(
    key, scene: Scene, problem: Problem, rs: RoadmapSettings, upper: float = np.inf
) -> DiscretePlans:
    """The best `rs.plans` distinct tours' best cycles on a fresh roadmap, as keyed
    chromosomes (an empty stack when the roadmap holds no certified cycle). With a finite
    `upper` (s: the time of a plan known free) the roadmap holds exactly the cycles faster
    than that (`roadmap.cycle_bounds`), and those slower as far as its pruned edges allow."""
    key_map, key_tours = jax.random.split(key)
    m, k = scene.num_tasks, rs.candidates
    clock = time.perf_counter()
    stage_s = {}

    def lap(name):
        nonlocal clock
        now = time.perf_counter()
        stage_s[name] = round(now - clock, 3)
        clock = now

    roadmap, _ = build_roadmap(key_map, scene, problem, rs, upper)
    edges = int(np.isfinite(np.asarray(roadmap.time)).sum()) // 2
    lap("roadmap")
    legs = _legs_jit(roadmap, m, k, scene.intermediate)
    jax.block_until_ready(legs.time)
    lap("legs")
    tours, times = best_tours(key_tours, legs.time, m, k, rs)
    lap("tours")
    chroms, found = [], []
    for i in distinct_tours(tours, times, rs.plans):
        task, inter, t = plan_of(scene, roadmap, legs, tours[i], k)
        chroms.append(keyed(problem, tours[i], task, inter))
        found.append(t)
    lap("plans")
    if not chroms:
        n, r = scene.num_joints, scene.intermediate
        empty = chrom_lib.Chromosome(
            jnp.zeros((0, m), jnp.int32), jnp.zeros((0, m, n)), jnp.zeros((0, m, r, n))
        )
        return DiscretePlans(empty, np.zeros(0), stage_s, edges)
    stack = jax.tree_util.tree_map(lambda *x: jnp.stack(x), *chroms)
    return DiscretePlans(stack, np.asarray(found), stage_s, edges)
