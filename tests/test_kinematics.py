import jax
import jax.numpy as jnp
import numpy as np

from jaxbump.model import kinematics

L = jnp.array([2.0, 1.0, 0.5])
BASE = jnp.array([1.0, -1.0])


def test_forward_kinematics_hand_poses():
    # straight along x
    j = kinematics.forward_kinematics(jnp.zeros(3), L, BASE)
    np.testing.assert_allclose(j, [[1, -1], [3, -1], [4, -1], [4.5, -1]], atol=1e-6)
    # 90 deg at the base, then -90 deg: up 2, then right 1, right 0.5
    j = kinematics.forward_kinematics(jnp.array([np.pi / 2, -np.pi / 2, 0.0]), L, BASE)
    np.testing.assert_allclose(j, [[1, -1], [1, 1], [2, 1], [2.5, 1]], atol=1e-6)
    # folded back: pi at joint 1 brings link 1 back over link 0
    j = kinematics.forward_kinematics(jnp.array([0.0, np.pi, 0.0]), L, BASE)
    np.testing.assert_allclose(j[-1], [1.5, -1.0], atol=1e-6)


def test_batched_fk_is_loop():
    th = jax.random.uniform(jax.random.key(0), (5, 3), maxval=6.28)
    batched = kinematics.forward_kinematics(th, L, BASE)
    loop = jnp.stack([kinematics.forward_kinematics(t, L, BASE) for t in th])
    np.testing.assert_allclose(batched, loop, atol=1e-6)
    # every link keeps its length
    np.testing.assert_allclose(
        jnp.linalg.norm(jnp.diff(batched, axis=1), axis=-1), jnp.broadcast_to(L, (5, 3)), atol=1e-5
    )


def test_reach_task_lands_on_reachable_points():
    lo, hi = jnp.zeros(3), jnp.full(3, 2 * np.pi)
    keys = jax.random.split(jax.random.key(1), 2)
    th = jax.random.uniform(keys[0], (400, 3), maxval=2 * np.pi)
    r = jax.random.uniform(keys[1], (400,), minval=0.6, maxval=3.4)
    ang = jnp.linspace(0, 2 * np.pi, 400)
    targets = BASE + r[:, None] * jnp.stack([jnp.cos(ang), jnp.sin(ang)], -1)
    # one compiled program (eagerly, every op of the vmapped solve compiles on its own)
    reach = jax.jit(jax.vmap(kinematics.reach_task, in_axes=(0, 0, None, None, None, None)))
    out = reach(th, targets, L, BASE, lo, hi)
    miss = jnp.linalg.norm(kinematics.tip(out, L, BASE) - targets, axis=-1)
    assert float(miss.max()) < 1e-4
    assert bool(jnp.all((out >= lo) & (out <= hi)))


def test_solve_last_two_keeps_proximal_joints():
    th = jnp.array([0.3, 0.4, 1.0])
    target = jnp.array([3.5, 0.4])
    out = kinematics.solve_last_two(th, target, L, BASE, jnp.zeros(3), jnp.full(3, 7.0))
    assert float(out[0]) == float(th[0])
    np.testing.assert_allclose(kinematics.tip(out, L, BASE), target, atol=1e-5)
