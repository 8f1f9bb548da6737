"""The objective against a NumPy reimplementation (scipy for the surface) and hand-worked cases."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.interpolate import NdBSpline

from jaxbump.model import objective
from jaxbump.world.problem import Plan, make_problem
from jaxbump.world.scene import load_scene, parse_scene
from jaxbump.world.surface import knot_vector, z_values

FREE = """
name = "free"
[workspace]
origin = [-5.0, -5.0]
size = 10.0
[robot]
base = [0.0, 0.0]
link_lengths = [1.0, 1.0]
joint_velocity = [0.5, 1.0]
[[task]]
point = [2.0, 0.0]
[[task]]
point = [0.0, 2.0]
[[task]]
point = [-1.0, 1.0]
[objective]
intermediate = 1
"""


def numpy_objective(scene, tour, task, inter):
    """Eqs. 5-9 written independently: float64, scipy's B-spline, explicit loops."""
    spl = NdBSpline(
        (knot_vector(scene.grid, scene.degree[0]), knot_vector(scene.grid, scene.degree[1])),
        z_values(scene),
        scene.degree,
    )
    m, r, n = inter.shape
    seq = []
    for i in range(m):
        seq.append(task[i])
        seq.extend(inter[i])
    seq = np.array(seq)
    tc = 0.0
    for k in range(len(seq)):
        d = seq[(k + 1) % len(seq)] - seq[k]
        if scene.continuous:
            d = (d + np.pi) % (2 * np.pi) - np.pi
        tc += np.max(np.abs(d) / scene.joint_velocity)
    flat = 0.0
    ls = scene.link_samples
    for cfg in seq:
        pts = [scene.base.copy()]
        phi = 0.0
        for j in range(n):
            phi += cfg[j]
            pts.append(pts[-1] + scene.link_lengths[j] * np.array([np.cos(phi), np.sin(phi)]))
        total = 0.0
        for j in range(n):
            for s in range(ls):
                t = (s + 0.5) / ls
                uv = (pts[j] + t * (pts[j + 1] - pts[j]) - scene.origin) / scene.size
                inside = np.all((uv >= 0) & (uv <= 1))
                total += spl([uv])[0] if inside else scene.obstacle_height
        flat += total / (n * ls)
    d = 0.0
    for i in range(m):
        pts = scene.base.copy()
        phi = 0.0
        for j in range(n):
            phi += task[i][j]
            pts = pts + scene.link_lengths[j] * np.array([np.cos(phi), np.sin(phi)])
        d += np.sum(((pts - scene.tasks[tour[i]]) / scene.size) ** 2)
    w = scene.weights
    return w[0] * tc + w[1] * flat + w[2] * d, tc, flat, d


def _random_plan(scene, key):
    m, n, r = scene.num_tasks, scene.num_joints, scene.intermediate
    k1, k2, k3 = jax.random.split(key, 3)
    return Plan(
        jax.random.permutation(k1, m).astype(jnp.int32),
        jax.random.uniform(k2, (m, n), maxval=2 * np.pi),
        jax.random.uniform(k3, (m, r, n), maxval=2 * np.pi),
    )


@pytest.mark.parametrize("name, r", [("scene1", None), ("scene3", None), ("scene3", 0)])
def test_matches_numpy(configs, name, r):
    # r = 0 too: D takes the task tips as every (1 + r)-th row of the sequence's kinematics
    scene = load_scene(configs / f"{name}.toml")
    scene = scene if r is None else scene.replace(intermediate=r)
    problem = make_problem(scene)
    fn = jax.jit(objective.terms)
    for seed in range(4):
        plan = _random_plan(scene, jax.random.key(seed))
        got = fn(problem, plan)
        ref = numpy_objective(
            scene,
            np.asarray(plan.tour),
            np.asarray(plan.task_configs, float),
            np.asarray(plan.intermediate_configs, float),
        )
        np.testing.assert_allclose(
            [got.energy, got.cycle_time, got.flatness, got.position_error],
            ref,
            rtol=2e-4,
            atol=2e-5,
        )


def test_cycle_time_hand_worked():
    scene = parse_scene(FREE)
    problem = make_problem(scene)
    # velocities 0.5 and 1.0 rad/s; M = 3, r = 1: six configurations, six moves
    task = jnp.array([[0.0, 0.0], [1.0, 0.5], [1.0, 2.5]])
    inter = jnp.array([[[0.5, 0.0]], [[1.0, 1.0]], [[0.5, 1.0]]])
    plan = Plan(jnp.array([0, 1, 2], jnp.int32), task, inter)
    # moves: (0,0)->(.5,0): max(.5/.5, 0) = 1; ->(1,.5): max(1, .5) = 1; ->(1,1): .5;
    # ->(1,2.5): 1.5; ->(.5,1): max(1, 1.5) = 1.5; ->(0,0): max(1, 1) = 1.  Total 6.5 s.
    assert float(objective.cycle_time(problem, plan)) == pytest.approx(6.5, abs=1e-5)


def test_continuous_takes_shorter_way():
    scene = parse_scene(
        FREE.replace("joint_velocity = [0.5, 1.0]", "joint_velocity = 1.0\ncontinuous = true")
    )
    problem = make_problem(scene)
    task = jnp.array([[0.1, 0.0], [6.2, 0.0], [0.1, 0.0]])
    plan = Plan(jnp.array([0, 1, 2], jnp.int32), task, jnp.broadcast_to(task[:, None], (3, 1, 2)))
    # 0.1 -> 6.2 the short way is 2 pi - 6.1 = 0.1832; twice across, the rest zero
    assert float(objective.cycle_time(problem, plan)) == pytest.approx(
        2 * (2 * np.pi - 6.1), abs=1e-4
    )
    limited = make_problem(parse_scene(FREE.replace("[0.5, 1.0]", "1.0")))
    assert float(objective.cycle_time(limited, plan)) == pytest.approx(2 * 6.1, abs=1e-4)


def test_flat_and_position_error():
    scene = parse_scene(FREE + "\n[[obstacle]]\npolygon = [[0.5, -1.0], [1.5, -1.0], [1.0, 1.0]]\n")
    problem = make_problem(scene)
    # arm straight along +x crosses the triangle; straight along -x is in free space
    along_x = jnp.zeros((1, 2))
    away = jnp.array([[np.pi, 0.0]])
    assert float(objective.config_flatness(problem, along_x)[0]) > 0.05
    assert float(objective.config_flatness(problem, away)[0]) == 0.0
    task = jnp.array([[0.0, 0.0], [np.pi / 2, 0.0], [np.pi / 2, np.pi / 2]])
    plan = Plan(jnp.array([0, 1, 2], jnp.int32), task, jnp.zeros((3, 1, 2)))
    # tips: (2,0) on task 1, (0,2) on task 2, (-1,1) on task 3: D = 0
    assert float(objective.position_error(problem, plan)) < 1e-12
    plan = plan._replace(tour=jnp.array([1, 0, 2], jnp.int32))
    # now tips (2,0),(0,2) are swapped against targets: 2 * |(2,-2)|^2 / 10^2
    assert float(objective.position_error(problem, plan)) == pytest.approx(0.16, rel=1e-5)


def test_no_configurations_have_no_flatness_and_a_leg_without_intermediates_costs_its_move():
    """r = 0 (`objective.intermediate = 0`) hands Flat zero configurations: an empty result,
    and the cluster DP's leg cost is the single move's eq. 6 time with no violation."""
    from jaxbump.search.cluster import leg_cost

    scene = parse_scene(FREE + "\n[[obstacle]]\npolygon = [[0.5, -1.0], [1.5, -1.0], [1.0, 1.0]]\n")
    problem = make_problem(scene)
    assert objective.config_flatness(problem, jnp.zeros((3, 0, 2))).shape == (3, 0)
    a, b = jnp.array([np.pi, 0.0]), jnp.array([np.pi / 2, 0.3])
    time, violation = leg_cost(problem, a, b, jnp.zeros((0, 2)), 0)
    want = np.max(np.abs(np.array([np.pi / 2, 0.3])) / np.asarray(scene.joint_velocity))
    assert float(time) == pytest.approx(want, rel=1e-6) and float(violation) == 0.0


def test_jit_equals_eager_and_vmap_equals_loop(configs):
    scene = load_scene(configs / "scene2.toml")
    problem = make_problem(scene)
    plans = [_random_plan(scene, jax.random.key(s)) for s in range(5)]
    batch = jax.tree_util.tree_map(lambda *x: jnp.stack(x), *plans)
    batched = jax.jit(jax.vmap(objective.energy, in_axes=(None, 0)))(problem, batch)
    loop = jnp.stack([objective.energy(problem, p) for p in plans])
    np.testing.assert_allclose(batched, loop, rtol=1e-6)


# compiled once each (eagerly every op of them compiles on its own, a second or more a test)
config_flatness = jax.jit(objective.config_flatness)
motion_flatness = jax.jit(objective.motion_flatness, static_argnums=2)


def test_motion_flatness_sees_a_sweep_between_configurations():
    # A block on the +x axis, both configurations clear of it; with continuous joints the move
    # from theta_0 = 0.6 to 2 pi - 0.6 takes the short way across theta_0 = 0, through the block.
    # Eq. 5 sees no bump; the search's motion term does.
    text = FREE.replace("joint_velocity = [0.5, 1.0]", "joint_velocity = 1.0\ncontinuous = true")
    text += "\n[[obstacle]]\npolygon = [[1.2, -0.3], [1.8, -0.3], [1.8, 0.3], [1.2, 0.3]]\n"
    problem = make_problem(parse_scene(text.replace("intermediate = 1", "intermediate = 0")))
    task = jnp.array([[0.6, 0.0], [2 * np.pi - 0.6, 0.0], [np.pi, 0.0]])
    plan = Plan(jnp.array([0, 1, 2], jnp.int32), task, jnp.zeros((3, 0, 2)))
    assert float(objective.flatness(problem, plan)) == 0.0
    assert float(motion_flatness(problem, plan, 8)) > 0.01
    assert float(motion_flatness(problem, plan, 0)) == 0.0


def test_shifted_motion_samples_sit_where_the_shift_puts_them():
    # objective.motion_flatness against an explicit loop over moves and samples: fixed samples
    # at k / (K + 1), shifted ones at (k - 1 + shift) / K with one shift per move (the
    # refinement's jitter), and a scalar shift is that shift on every move.
    text = FREE.replace("joint_velocity = [0.5, 1.0]", "joint_velocity = 1.0\ncontinuous = true")
    text += "\n[[obstacle]]\npolygon = [[1.2, -0.3], [1.8, -0.3], [1.8, 0.3], [1.2, 0.3]]\n"
    problem = make_problem(parse_scene(text))
    task = jnp.array([[0.6, 0.3], [2 * np.pi - 0.6, -0.2], [np.pi, 0.1]])
    inter = jnp.array([[[0.1, 0.2]], [[6.0, 0.4]], [[2.0, -0.5]]])
    plan = Plan(jnp.array([2, 0, 1], jnp.int32), task, inter)
    seq = np.asarray(objective.configuration_sequence(plan))
    delta = np.asarray(objective.move_deltas(jnp.asarray(seq), problem.continuous))
    shifts = np.array([0.0, 0.9, 0.25, 0.5, 0.75, 0.1])

    def loop(fracs_of_move):
        total = 0.0
        for i in range(seq.shape[0]):
            for f in fracs_of_move(i):
                q = jnp.asarray(seq[i] + f * delta[i])
                total += float(config_flatness(problem, q))
        return total

    k = 5
    fixed = loop(lambda i: [j / (k + 1) for j in range(1, k + 1)])
    shifted = loop(lambda i: [(j + shifts[i]) / k for j in range(k)])
    assert shifted > 0.01 and fixed > 0.01  # both sweep through the block
    np.testing.assert_allclose(float(motion_flatness(problem, plan, k)), fixed, rtol=1e-5)
    got = motion_flatness(problem, plan, k, jnp.asarray(shifts, jnp.float32))
    np.testing.assert_allclose(float(got), shifted, rtol=1e-5)
    same = loop(lambda i: [(j + 0.3) / k for j in range(k)])
    np.testing.assert_allclose(
        float(objective.motion_flatness(problem, plan, k, 0.3)), same, rtol=1e-5
    )
