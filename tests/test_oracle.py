"""The exact two-link oracle (jaxbump/tools/oracle.py), and the solver measured against it."""

import itertools

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from jaxbump import solve
from jaxbump.model import objective
from jaxbump.tools import generate, oracle
from jaxbump.world.problem import make_problem, plan_from_arrays


@pytest.mark.parametrize("continuous", [False, True])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_dynamic_program_equals_brute_force(seed, continuous):
    scene = generate.free_space(seed, 5, continuous=continuous)
    best = oracle.two_link_optimum(scene)
    assert best.num_tours == 24
    assert best.cycle_time == pytest.approx(oracle.brute_force_optimum(scene), rel=1e-12)


def test_brute_force_by_hand_on_three_points():
    """Three tasks: one cycle (either direction); the optimum is the best of 8 branch choices,
    written out here with the move time computed by hand."""
    scene = generate.free_space(7, 3)
    configs, valid = oracle.ik_branches(scene)
    v = scene.joint_velocity
    best = np.inf
    for b in itertools.product((0, 1), repeat=3):
        if not all(valid[k, b[k]] for k in range(3)):
            continue
        q = [configs[k, b[k]] for k in range(3)]
        best = min(best, sum(np.max(np.abs(q[(i + 1) % 3] - q[i]) / v) for i in range(3)))
    assert oracle.two_link_optimum(scene).cycle_time == pytest.approx(best, rel=1e-12)


@pytest.mark.parametrize("continuous", [False, True])
def test_optimum_reaches_the_points_and_matches_the_objective(continuous):
    """The oracle's configurations put the tip on every task point, stay in the workspace
    (no wall, so Flat = 0), and the JAX objective gives them the oracle's cycle time."""
    scene = generate.free_space(3, 6, continuous=continuous, intermediate=2)
    best = oracle.two_link_optimum(scene)
    l1, l2 = scene.link_lengths
    q = best.configs
    tip = scene.base + np.stack(
        [
            l1 * np.cos(q[:, 0]) + l2 * np.cos(q[:, 0] + q[:, 1]),
            l1 * np.sin(q[:, 0]) + l2 * np.sin(q[:, 0] + q[:, 1]),
        ],
        axis=1,
    )
    np.testing.assert_allclose(tip, scene.tasks[best.tour], atol=1e-9)
    # r = 2 intermediates on the straight moves (continuous joints: the short way)
    nxt = np.roll(q, -1, axis=0)
    delta = nxt - q
    if continuous:
        delta = np.mod(delta + np.pi, 2 * np.pi) - np.pi
    inter = q[:, None] + np.array([1 / 3, 2 / 3])[None, :, None] * delta[:, None]
    lo = scene.joint_limits[:, 0]
    inter = lo + np.mod(inter - lo, 2 * np.pi) if continuous else inter
    problem = make_problem(scene)
    terms = objective.terms(problem, plan_from_arrays(best.tour, q, inter))
    assert float(terms.cycle_time) == pytest.approx(best.cycle_time, rel=1e-5)
    assert float(terms.flatness) == 0.0
    assert float(terms.position_error) < 1e-10


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 10_000), st.booleans(), st.randoms(use_true_random=False))
def test_no_tour_and_branch_choice_beats_the_optimum(seed, continuous, rnd):
    scene = generate.free_space(seed, 6, continuous=continuous)
    best = oracle.two_link_optimum(scene)
    configs, valid = oracle.ik_branches(scene)
    tour = list(range(6))
    rnd.shuffle(tour)
    branch = [rnd.choice([b for b in (0, 1) if valid[k, b]]) for k in tour]
    q = configs[tour, branch]
    time = float(np.sum(oracle.move_time(scene, q, np.roll(q, -1, axis=0))))
    assert time >= best.cycle_time * (1 - 1e-12)


def test_oracle_refuses_what_it_cannot_solve(configs):
    from jaxbump import load_scene

    with pytest.raises(ValueError, match="n = 2"):
        oracle.two_link_optimum(load_scene(configs / "scene1.toml"))
    scene = generate.free_space(0, 4)
    far = scene.replace(tasks=scene.tasks * 10)
    with pytest.raises(ValueError, match="out of the arm's reach"):
        oracle.ik_branches(far)
    with pytest.raises(ValueError, match="M <= 9"):
        oracle.two_link_optimum(generate.free_space(0, 10))


@pytest.mark.slow
@pytest.mark.parametrize("continuous", [False, True])
def test_default_solver_finds_the_exact_optimum(continuous):
    """The default preset on a generated free-space scene (M = 6, unequal joint velocities):
    cycle time within 0.1% of the enumerated optimum."""
    scene = generate.free_space(11, 6, continuous=continuous)
    best = oracle.two_link_optimum(scene)
    sol = solve(scene, seed=0, population=200, generations=150, stall_generations=40, runs=1)
    assert sol.verification.collision_free
    assert sol.result.cycle_time <= best.cycle_time * 1.001
    assert sol.result.cycle_time >= best.cycle_time * (1 - 1e-5)  # the oracle is a bound
