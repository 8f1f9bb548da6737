"""The layered descent (jaxbump/search/layered.py): the leg DP and the cycle DP against brute
force over every path and every choice of nodes, the descended plans against shapely (dense
sampling of every move) and a NumPy eq. 6, and a solve with it never slower than without."""

import itertools

import jax
import numpy as np
import pytest
from collision_oracle import arm_points, collides
from conftest import CONFIGS
from hypothesis import given, settings
from hypothesis import strategies as st

from jaxbump import load_scene, verify
from jaxbump.evolution import settings as settings_lib
from jaxbump.search import layered, roadmap
from jaxbump.world.problem import Plan, make_problem


def random_weights(rng, shape, inf_fraction):
    w = rng.uniform(0.1, 3.0, shape)
    return np.where(rng.uniform(size=shape) < inf_fraction, np.inf, w).astype(np.float32)


@settings(max_examples=20, deadline=None, derandomize=True)
@given(st.integers(0, 3), st.integers(1, 4), st.floats(0.0, 0.6), st.integers(0, 10**6))
def test_the_leg_dp_is_the_fastest_path_through_the_layers(r, k, inf_fraction, seed):
    """Brute force: every subset of the intermediate layers, in order, and every node of each."""
    rng = np.random.default_rng(seed)
    pairs = layered.layer_pairs(r)
    w = random_weights(rng, (len(pairs), k, k), inf_fraction)
    index = {pair: i for i, pair in enumerate(pairs)}
    dp = layered.leg_dp(w, r)
    times, back = np.asarray(dp.table), dp.back
    for a, b in itertools.product(range(k), range(k)):
        best = np.inf
        for size in range(r + 1):
            for via_layers in itertools.combinations(range(1, r + 1), size):
                for via_nodes in itertools.product(range(k), repeat=size):
                    seq = [(0, a), *zip(via_layers, via_nodes, strict=True), (r + 1, b)]
                    total = sum(
                        float(w[index[(p, q)]][u, v])
                        for (p, u), (q, v) in zip(seq[:-1], seq[1:], strict=True)
                    )
                    best = min(best, total)
        assert times[a, b] == pytest.approx(best, rel=1e-5) or (best == times[a, b] == np.inf)
        if np.isfinite(best):
            path = layered.leg_path(back, a, b)
            assert path[0] == (0, a) and path[-1] == (r + 1, b)
            assert [p for p, _ in path] == sorted({p for p, _ in path})
            total = sum(
                float(w[index[(p, q)]][u, v])
                for (p, u), (q, v) in zip(path[:-1], path[1:], strict=True)
            )
            assert total == pytest.approx(best, rel=1e-5)


@settings(max_examples=20, deadline=None, derandomize=True)
@given(st.integers(1, 5), st.integers(1, 4), st.floats(0.0, 0.5), st.integers(0, 10**6))
def test_the_cycle_dp_is_the_fastest_choice_of_one_node_per_position(m, k, inf_fraction, seed):
    """Brute force over every choice of nodes, for every start node of position 0."""
    rng = np.random.default_rng(seed)
    legs = random_weights(rng, (m, k, k), inf_fraction)
    best = np.full(k, np.inf)
    for picks in itertools.product(range(k), repeat=m):
        total = sum(float(legs[i][picks[i], picks[(i + 1) % m]]) for i in range(m))
        best[picks[0]] = min(best[picks[0]], total)
    times, picks = (np.asarray(x) for x in layered.cycle_dp(legs))
    assert times.shape == (k,) and picks.shape == (k, m)
    for s in range(k):
        if not np.isfinite(best[s]):
            assert times[s] == np.inf
            continue
        assert times[s] == pytest.approx(best[s], rel=1e-5)
        assert picks[s, 0] == s
        total = sum(float(legs[i][picks[s, i], picks[s, (i + 1) % m]]) for i in range(m))
        assert total == pytest.approx(best[s], rel=1e-5)


@pytest.mark.parametrize("m, r, k", [(1, 2, 3), (2, 1, 3), (3, 2, 2), (4, 1, 2), (3, 0, 3)])
@settings(max_examples=4, deadline=None, derandomize=True)
@given(st.floats(0.0, 0.5), st.integers(0, 10**6))
def test_the_bound_of_an_edge_is_the_fastest_cycle_through_it(m, r, k, inf_fraction, seed):
    """Brute force: every cycle (a node per task layer, a path through every leg's layers)
    that uses the edge."""
    rng = np.random.default_rng(seed)
    pairs = layered.layer_pairs(r)
    w = random_weights(rng, (m, len(pairs), k, k), inf_fraction)
    got = np.asarray(layered.through_bounds(w, r))
    index = {pair: i for i, pair in enumerate(pairs)}

    def leg_paths(a, b):
        for size in range(r + 1):
            for via_layers in itertools.combinations(range(1, r + 1), size):
                for via_nodes in itertools.product(range(k), repeat=size):
                    yield [(0, a), *zip(via_layers, via_nodes, strict=True), (r + 1, b)]

    want = np.full(w.shape, np.inf)
    for picks in itertools.product(range(k), repeat=m):
        options = [list(leg_paths(picks[i], picks[(i + 1) % m])) for i in range(m)]
        for paths in itertools.product(*options):
            edges = [
                (i, index[(p, q)], u, v)
                for i, path in enumerate(paths)
                for (p, u), (q, v) in zip(path[:-1], path[1:], strict=True)
            ]
            total = sum(float(w[e]) for e in edges)
            for e in edges:
                want[e] = min(want[e], total)
    finite = np.isfinite(want)
    assert np.array_equal(finite, np.isfinite(got))
    np.testing.assert_allclose(got[finite], want[finite], rtol=1e-5)


def numpy_cycle_time(scene, task, inter) -> float:
    """eq. 6 over every move of a plan (tour order), NumPy float64, limited joints."""
    seq = []
    for i in range(len(task)):
        seq += [task[i], *inter[i]]
    seq = np.asarray(seq + [task[0]], float)
    velocity = np.broadcast_to(np.asarray(scene.joint_velocity, float), seq.shape[1:])
    return float(np.sum(np.max(np.abs(np.diff(seq, axis=0)) / velocity, axis=1)))


@pytest.mark.parametrize("name", ["scene1.toml", "scene2.toml"])
def test_a_descended_plan_is_collision_free_on_its_points_and_as_fast_as_its_dp(name):
    """From a plan on the right tour with every configuration at the straight-up pose (which
    is not on the points), the descent finds certified cycles: tips on the points, shapely
    finds no collision at poses far denser than the certificate's, the eq. 6 time (NumPy) is
    the DP's, and it does not grow over rounds (the incumbent's path stays in the graph)."""
    scene = load_scene(CONFIGS / name)
    problem, obs = make_problem(scene), roadmap.obstacles_of(scene)
    m, n, r = scene.num_tasks, scene.num_joints, scene.intermediate
    tour = np.arange(m)[None]
    task, inter = np.zeros((1, m, n)), np.zeros((1, m, r, n))
    ds = layered.settings_of(settings_lib.of_scene(scene))._replace(
        plans=1, nodes=24, local=12, rounds=1, sigma=0.5, shrink=0.5, edge_samples=(8, 32)
    )
    first = layered.descend(jax.random.PRNGKey(0), problem, obs, tour, task, inter, ds)
    assert np.isfinite(first.times[0])
    more = layered.descend(
        jax.random.PRNGKey(1), problem, obs, tour, first.task, first.inter, ds._replace(rounds=3)
    )
    assert more.times[0] <= first.times[0] + 1e-5
    for found in (first, more):
        t, q, v = float(found.times[0]), found.task[0], found.inter[0]
        assert numpy_cycle_time(scene, q, v) == pytest.approx(t, rel=1e-5)
        tips = arm_points(scene, q)[:, -1]
        assert np.abs(tips - scene.tasks[tour[0]]).max() < 1e-4 * scene.size
        doc = {"task_configs": q.tolist(), "intermediate_configs": v.tolist()}
        assert not collides(scene, doc, max_step=5e-4)
        assert verify(scene, Plan(tour[0], q, v)).collision_free


def test_a_solve_with_the_descent_is_never_slower_than_without_and_stays_free():
    """The descent's plans join the pool after everything else: the choice is over a superset
    of the candidates, so the plan is at least as fast (same seed, same machine), and
    collision-free by shapely."""
    from conftest import SMALL

    from jaxbump import solve

    scene = load_scene(CONFIGS / "scene1.toml")  # the SMALL programs other files compile
    assert SMALL.get("descent", 4) > 0  # the default preset's descent, on a small graph
    without = solve(scene, seed=0, **{**SMALL, "descent": 0}).result.to_dict()
    with_it = solve(scene, seed=0, **SMALL).result.to_dict()
    assert with_it["collision_free"] and not collides(scene, with_it, max_step=5e-4)
    assert with_it["cycle_time"] <= without["cycle_time"]
