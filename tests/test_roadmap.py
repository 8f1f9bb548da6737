"""The configuration roadmap, the leg table and the tours on it (jaxbump/search/roadmap.py,
legs.py, tours.py, discrete.py), each against an independent oracle: shapely for the
clearances and the certified edges, brute force over paths and candidate choices for the
min-plus products and the cycle DP, every tour for the GA over tours."""

import itertools

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import shapely
from collision_oracle import arm_points, collides
from conftest import CONFIGS

from jaxbump import load_scene, parse_scene, verify
from jaxbump.model import chromosome as chrom_lib
from jaxbump.model import objective
from jaxbump.search import discrete, legs, roadmap, tours
from jaxbump.search.pool import rows
from jaxbump.world.problem import make_problem

CAPSULE = """
name = "capsule"
[workspace]
origin = [-5.0, -5.0]
size = 10.0
[robot]
base = [0.0, 0.0]
link_lengths = [2.0, 1.5, 1.0]
joint_velocity = [0.5, 0.8, 1.0]
joint_limits = [[-3.0, 3.0], [-2.5, 2.5], [-2.5, 2.5]]
link_width = 0.3
[[obstacle]]
polygon = [[1.5, 1.0], [3.5, 1.2], [2.5, 3.0]]
[[obstacle]]
polygon = [[-3.0, -1.0], [-2.0, -1.0], [-2.0, 2.5], [-3.0, 2.5]]
[[obstacle]]
polygon = [[0.2, -4.0], [0.35, -4.0], [0.35, -1.6], [0.2, -1.6]]
[[task]]
point = [3.0, -1.0]
[[task]]
point = [-1.0, 3.0]
[[task]]
point = [-3.5, -2.5]
"""


def shapely_clearance(scene, configs) -> np.ndarray:
    """(T,) world units: the least distance of the arm (LineString, minus half the width) to an
    obstacle or the workspace's boundary; <= -half where it touches or leaves."""
    arms = shapely.linestrings(arm_points(scene, configs))
    lo, size = scene.origin, scene.size
    box = shapely.box(lo[0], lo[1], lo[0] + size, lo[1] + size)
    out = np.where(shapely.within(arms, box), shapely.distance(arms, box.exterior), 0.0)
    for poly in scene.obstacles:
        out = np.minimum(out, shapely.distance(arms, shapely.Polygon(poly)))
    return out - 0.5 * scene.link_width


@pytest.mark.parametrize("which", ["scene2", "capsule"])
def test_pose_clearance_is_shapelys(which):
    scene = load_scene(CONFIGS / "scene2.toml") if which == "scene2" else parse_scene(CAPSULE, "t")
    problem, obs = make_problem(scene), roadmap.obstacles_of(scene)
    rng = np.random.default_rng(3)
    lo, hi = scene.joint_limits[:, 0], scene.joint_limits[:, 1]
    q = rng.uniform(lo, hi, (3000, scene.num_joints))
    want = shapely_clearance(scene, q) / scene.size
    got = np.asarray(roadmap.pose_clearance(problem, obs, jnp.asarray(q, jnp.float32)))
    half = 0.5 * scene.link_width / scene.size
    apart = want > -half + 1e-9  # the arm's axis touches nothing: the distance is exact
    assert 50 < np.sum(want > 0) < len(q) - 50  # free and not free are both tested
    np.testing.assert_allclose(got[apart], want[apart], atol=2e-6)
    assert np.all(got[~apart] <= -half + 2e-6)


def test_a_certified_edge_never_touches_an_obstacle_by_shapely():
    """Random edges of the capsule scene (the thin wall 0.15 wide among them): every edge the
    roadmap certifies is free at poses a hundred times denser than its samples, by shapely;
    and the certificate is not empty."""
    scene = parse_scene(CAPSULE, "t")
    problem, obs = make_problem(scene), roadmap.obstacles_of(scene)
    rng = np.random.default_rng(5)
    lo, hi = scene.joint_limits[:, 0], scene.joint_limits[:, 1]
    a = rng.uniform(lo, hi, (1500, 3))
    b = a + rng.normal(0.0, 0.6, a.shape)
    b = np.clip(b, lo, hi)
    free, blocked = roadmap.certify_moves(
        problem, obs, jnp.asarray(a, jnp.float32), jnp.asarray(b, jnp.float32), 32
    )
    free, blocked = np.asarray(free), np.asarray(blocked)
    assert 100 < free.sum() and 100 < blocked.sum() and not np.any(free & blocked)
    frac = np.linspace(0.0, 1.0, 32 * 100 + 1)[:, None]
    for i in np.flatnonzero(free):
        poses = a[i] + frac * (b[i] - a[i])
        assert shapely_clearance(scene, poses).min() > 0, i
    # a blocked edge has a pose that shapely finds touching
    for i in np.flatnonzero(blocked)[:50]:
        poses = a[i] + np.linspace(0.0, 1.0, 33)[:, None] * (b[i] - a[i])
        assert shapely_clearance(scene, poses).min() <= 1e-5 * scene.size, i


def test_min_plus_and_the_leg_table_are_brute_force():
    """On a random graph of 2 tasks x 3 candidates and 5 vias (some edges absent), every leg is
    the fastest path with at most r vias over every via sequence, and leg_path returns one that
    takes that long."""
    rng = np.random.default_rng(0)
    m, k, v, r = 2, 3, 5, 2
    n = m * k + v
    w = rng.uniform(0.5, 3.0, (n, n))
    w = np.minimum(w, w.T)
    w[rng.uniform(size=(n, n)) < 0.3] = np.inf
    w = np.minimum(w, w.T)
    np.fill_diagonal(w, np.inf)
    x, y = rng.uniform(size=(4, 6)), rng.uniform(size=(6, 3))
    want = (x[:, :, None] + y[None]).min(axis=1)
    np.testing.assert_allclose(
        np.asarray(roadmap.min_plus(jnp.asarray(x), jnp.asarray(y), 3)), want
    )
    rm = roadmap.Roadmap(jnp.zeros((n, 2)), jnp.asarray(w, jnp.float32))
    table = legs.leg_table(rm, m, k, r)
    c = m * k
    for a in range(c):
        for b in range(c):
            if a // k == b // k:
                assert np.isinf(table.time[a, b])
                continue
            best, best_h = w[a, b], 0
            for h in range(1, r + 1):
                for seq in itertools.product(range(c, n), repeat=h):
                    path = [a, *seq, b]
                    t = sum(w[p, q] for p, q in itertools.pairwise(path))
                    if t < best - 1e-9:
                        best, best_h = t, h
            np.testing.assert_allclose(float(table.time[a, b]), best, rtol=1e-6)
            if np.isfinite(best):
                path = legs.leg_path(rm, c, a, b, int(table.hops[a, b]))
                assert len(path) == int(table.hops[a, b]) + 2 == best_h + 2
                total = sum(w[p, q] for p, q in itertools.pairwise(path))
                np.testing.assert_allclose(total, best, rtol=1e-6)


@pytest.mark.parametrize("m,k,v,r", [(3, 2, 3, 2), (4, 2, 2, 1), (3, 1, 3, 3)])
def test_an_edges_bound_is_below_every_cycle_through_it(m, k, v, r):
    """Every cycle over every tour, candidate choice and via sequence (at most r a leg,
    repeats allowed): each of its edges' cycle_bounds is at most its time, and at least the
    edge's own time plus M - 1 times the fastest first move out of a candidate."""
    rng = np.random.default_rng(m * 100 + k * 10 + r)
    n, c = m * k + v, m * k
    w = rng.uniform(0.5, 3.0, (n, n))
    w[rng.uniform(size=(n, n)) < 0.25] = np.inf
    w = np.minimum(w, w.T)
    np.fill_diagonal(w, np.inf)
    bound = roadmap.cycle_bounds(w, m, k, r)
    np.testing.assert_array_equal(bound, bound.T)
    paths = [p for h in range(r + 1) for p in itertools.product(range(c, n), repeat=h)]
    through = np.full((n, n), np.inf)  # the fastest cycle through every edge, by enumeration
    for order in itertools.permutations(range(1, m)):
        tour = (0, *order)
        for picks in itertools.product(range(k), repeat=m):
            ends = [t * k + p for t, p in zip(tour, picks, strict=True)]
            legs_ = []
            for i in range(m):
                a, b = ends[i], ends[(i + 1) % m]
                options = []
                for seq in paths:
                    nodes = [a, *seq, b]
                    edges = list(itertools.pairwise(nodes))
                    options.append((sum(w[x, y] for x, y in edges), edges))
                legs_.append(options)
            for combo in itertools.product(*legs_):
                total = sum(t for t, _ in combo)
                if not np.isfinite(total):
                    continue
                for _, edges in combo:
                    for x, y in edges:
                        through[x, y] = through[y, x] = min(through[x, y], total)
    used = np.isfinite(through)
    assert used.any()
    assert np.all(bound[used] <= through[used] * (1 + roadmap.BOUND_ROUNDING))
    # and it counts the edge itself and the other task points' fastest legs
    leave = w[:c].min(axis=1)
    assert np.all(bound[used] >= (w[used] + (m - 1) * leave.min()) * (1 - roadmap.BOUND_ROUNDING))


def small_roadmap(candidates: int, vias: int) -> discrete.RoadmapSettings:
    """A roadmap small enough for a test: few candidates and vias, two pose counts."""
    return discrete.RoadmapSettings(
        candidates=candidates,
        vias=vias,
        oversample=4,
        via_sigma=0.3,
        edge_samples=(8, 32),
        enumerate_tours=100,
        tours=tours.TourSearch(8, 2, 0.75, 0.3, 1),
        plans=4,
        edges=0,
    )


def test_a_pruned_roadmap_keeps_every_cycle_faster_than_its_bound_and_checks_fewer_edges():
    """Scene I on a small roadmap, unpruned and pruned at 1.02 x its fastest cycle: the same
    fastest cycle (and the same tours below the bound), and fewer edges certified."""
    scene = load_scene(CONFIGS / "scene1.toml")
    problem = make_problem(scene)
    rs = small_roadmap(12, 80)
    key = jax.random.PRNGKey(3)
    full, _ = discrete.build_roadmap(key, scene, problem, rs)
    best = discrete.discrete_plans(key, scene, problem, rs).times
    assert best.size and np.isfinite(best[0])
    upper = 1.02 * float(best[0])
    pruned, _ = discrete.build_roadmap(key, scene, problem, rs, upper)
    got = discrete.discrete_plans(key, scene, problem, rs, upper).times
    np.testing.assert_allclose(got[0], best[0], rtol=1e-6)
    assert np.sum(np.isfinite(pruned.time)) < np.sum(np.isfinite(full.time))
    # every edge the pruned roadmap certified, the full one certified at the same time
    kept = np.isfinite(np.asarray(pruned.time))
    np.testing.assert_array_equal(np.asarray(pruned.time)[kept], np.asarray(full.time)[kept])


def test_a_roadmap_on_an_edge_budget_holds_every_cycle_faster_than_its_bound():
    """Scene II on a small roadmap, every edge tried and, budgeted, at most 3/5 as many as the
    full one certifies (most of the edges of the fastest bounds are blocked): the budgeted
    one certifies fewer, each as the full one does, and every
    tour's fastest cycle below its bound `below` is the full roadmap's (slower ones may be
    missing, never faster)."""
    scene = load_scene(CONFIGS / "scene2.toml")
    problem = make_problem(scene)
    rs = small_roadmap(12, 80)
    key = jax.random.PRNGKey(5)
    full, _ = discrete.build_roadmap(key, scene, problem, rs)
    assert full.below == np.inf
    budget = int(np.isfinite(np.asarray(full.time)).sum()) // 2 * 3 // 5
    part, _ = discrete.build_roadmap(key, scene, problem, rs._replace(edges=budget))
    kept = np.isfinite(np.asarray(part.time))
    assert 0 < kept.sum() < np.isfinite(np.asarray(full.time)).sum() and np.isfinite(part.below)
    np.testing.assert_array_equal(np.asarray(part.time)[kept], np.asarray(full.time)[kept])
    m, k, r = scene.num_tasks, rs.candidates, scene.intermediate
    every = jnp.asarray(tours.enumerated_tours(m))

    def cycles(rm):
        legs_of = discrete._legs_jit(rm, m, k, r)
        return np.asarray(tours.cycle_times(legs_of.time, every, k), np.float64)

    want, got = cycles(full), cycles(part)
    fast = want < part.below
    assert fast.any(), "the budget leaves no cycle below its bound: the test shows nothing"
    np.testing.assert_allclose(got[fast], want[fast], rtol=1e-6)
    assert np.all(got >= want * (1 - 1e-6))


def test_fill_subdivides_without_changing_the_motion_or_its_time():
    path = np.array([[0.0, 0.0], [1.0, -0.5], [1.5, 2.0]])
    vel = np.array([0.5, 1.0])
    out = legs.fill(False, path, 5, vel)
    seq = np.concatenate([path[:1], out, path[-1:]])
    assert out.shape == (5, 2) and any(np.allclose(out[i], path[1]) for i in range(5))

    def time(s):
        return float(np.sum(np.max(np.abs(np.diff(s, axis=0)) / vel, axis=1)))

    np.testing.assert_allclose(time(seq), time(path))


def test_the_cycle_dp_is_the_best_choice_over_every_candidate_combination():
    rng = np.random.default_rng(1)
    m, k = 4, 3
    lt = rng.uniform(0.1, 2.0, (m * k, m * k)).astype(np.float32)
    lt[rng.uniform(size=lt.shape) < 0.2] = np.inf
    tour = np.array([0, 2, 1, 3])
    want = np.inf
    for picks in itertools.product(range(k), repeat=m):
        nodes = [t * k + p for t, p in zip(tour, picks, strict=True)]
        want = min(want, sum(lt[nodes[i], nodes[(i + 1) % m]] for i in range(m)))
    got = float(tours.cycle_time(jnp.asarray(lt), jnp.asarray(tour), k))
    np.testing.assert_allclose(got, want, rtol=1e-6)
    t, picks = tours.choice(lt, tour, k)
    nodes = [tt * k + p for tt, p in zip(tour, picks, strict=True)]
    np.testing.assert_allclose(t, want, rtol=1e-6)
    np.testing.assert_allclose(sum(lt[nodes[i], nodes[(i + 1) % m]] for i in range(m)), want)


def test_every_tour_once_and_the_tour_ga_finds_the_best():
    for m in range(3, 8):
        all_tours = tours.enumerated_tours(m)
        assert len(all_tours) == tours.num_tours(m)
        cycles = set()
        for t in all_tours:
            t = list(t)
            rotations = [tuple(t[i:] + t[:i]) for i in range(m)]
            rev = t[::-1]
            rotations += [tuple(rev[i:] + rev[:i]) for i in range(m)]
            cycles.add(min(rotations))
        assert len(cycles) == len(all_tours)  # no cycle twice, up to rotation and reversal
    rng = np.random.default_rng(2)
    m, k = 7, 2
    pts = rng.uniform(size=(m * k, 2))
    lt = np.linalg.norm(pts[:, None] - pts[None], axis=-1).astype(np.float32)
    lt[np.arange(m * k)[:, None] // k == np.arange(m * k)[None] // k] = np.inf
    lt = jnp.asarray(lt)
    best = float(tours.cycle_times(lt, jnp.asarray(tours.enumerated_tours(m)), k).min())
    search = tours.TourSearch(
        population=64, generations=60, crossover_rate=0.75, mutation_rate=0.3, elite=2
    )
    pop, times, _ = tours.evolve(jax.random.PRNGKey(0), lt, k, m, search)
    assert sorted(np.asarray(pop[0]).tolist()) == list(range(m))
    np.testing.assert_allclose(float(times[0]), best, rtol=1e-6)


def test_discrete_plans_are_collision_free_on_their_points_and_as_fast_as_their_legs():
    """Scene I on a small roadmap: each plan decodes (keyed) to configurations whose tips are on
    the task points, that shapely finds collision-free, and whose eq. 6 cycle time is the
    DP's; the exact checker agrees."""
    scene = load_scene(CONFIGS / "scene1.toml")
    problem = make_problem(scene)
    rs = small_roadmap(16, 120)
    found = discrete.discrete_plans(jax.random.PRNGKey(0), scene, problem, rs)
    assert found.times.size >= 1 and set(found.stage_s) == {"roadmap", "legs", "tours", "plans"}
    for i, want in enumerate(found.times):
        plan = chrom_lib.decode(problem, rows(found.plans, i), "keyed")
        doc = {
            "task_configs": np.asarray(plan.task_configs, float).tolist(),
            "intermediate_configs": np.asarray(plan.intermediate_configs, float).tolist(),
        }
        assert not collides(scene, doc, max_step=5e-4), i
        tips = arm_points(scene, np.asarray(plan.task_configs, float))[:, -1]
        targets = scene.tasks[np.asarray(plan.tour)]
        assert np.abs(tips - targets).max() < 1e-4 * scene.size
        np.testing.assert_allclose(float(objective.cycle_time(problem, plan)), want, rtol=1e-4)
        assert verify(scene, plan).collision_free


def test_a_solve_with_the_roadmap_is_never_slower_than_without_and_stays_free():
    """The roadmap's plans join the pool after everything else: the choice is then over a
    superset of the candidates, so the plan is at least as fast (same seed, same machine), and
    collision-free by shapely."""
    from conftest import SMALL

    from jaxbump import solve

    scene = load_scene(CONFIGS / "scene1.toml")
    without = solve(scene, seed=0, **{**SMALL, "roadmap": 0}).result.to_dict()
    with_it = solve(scene, seed=0, **SMALL).result.to_dict()  # a small roadmap
    assert with_it["collision_free"] and not collides(scene, with_it, max_step=5e-4)
    assert with_it["cycle_time"] <= without["cycle_time"]


def test_with_no_free_plan_in_the_pool_a_probe_roadmap_gives_the_roadmap_its_bound(monkeypatch):
    """A GA too small to find a free plan on Scene I (4 individuals, one generation, no DP, no
    descent, no refinement): without the roadmap the plan collides; with it, the probe roadmap
    is built first with every edge tried, the full one after it with a finite bound, and the
    plan is collision-free by shapely with its tips on their points."""
    from conftest import SMALL

    from jaxbump import solve
    from jaxbump.search import solver

    scene = load_scene(CONFIGS / "scene1.toml")
    tiny = dict(population=4, generations=1, runs=1, cluster_seed=0, refine_pool=0, descent=0)
    tiny |= {k: SMALL[k] for k in ("roadmap", "roadmap_vias")}
    alone = solve(scene, seed=0, **{**tiny, "roadmap": 0}).result.to_dict()
    assert not alone["collision_free"]
    uppers = []
    plans_of = solver.discrete.discrete_plans

    def spy(key, scene, problem, rs, upper=np.inf):
        uppers.append(upper)
        return plans_of(key, scene, problem, rs, upper)

    monkeypatch.setattr(solver.discrete, "discrete_plans", spy)
    doc = solve(scene, seed=0, **tiny).result.to_dict()
    assert len(uppers) == 2 and uppers[0] == np.inf and np.isfinite(uppers[1])
    assert doc["collision_free"] and not collides(scene, doc, max_step=5e-4)
    tips = arm_points(scene, np.asarray(doc["task_configs"], float))[:, -1]
    assert np.abs(tips - scene.tasks[np.asarray(doc["tour"]) - 1]).max() < 1e-3 * scene.size
