"""The objective terms (paper eqs. 5-9) as pure functions of one Plan; vmap them over a batch.

The closed tour is the sequence of M (1 + r) configurations
    task tour[0], its r intermediates, task tour[1], ..., task tour[M-1], its r intermediates,
and the moves are between successive configurations, the last one closing back to the first.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from jaxbump.model import kinematics
from jaxbump.world import surface
from jaxbump.world.problem import Plan, Problem


class Terms(NamedTuple):
    """The terms of E for one plan (all scalars).

    energy:         E = w1 tc + w2 Flat + w3 D (eq. 9).
    cycle_time:     tc, seconds (eq. 7).
    flatness:       Flat summed over the M (1 + r) configurations (eq. 5), unit heights.
    position_error: D, squared tip misses summed over the task points, unit square (eq. 8).
    """

    energy: jax.Array
    cycle_time: jax.Array
    flatness: jax.Array
    position_error: jax.Array


def configuration_sequence(plan: Plan) -> jax.Array:
    """The closed tour's configurations in order, (M (1 + r), n) radians."""
    blocks = jnp.concatenate([plan.task_configs[:, None, :], plan.intermediate_configs], axis=1)
    return blocks.reshape(-1, blocks.shape[-1])


def joint_delta(a, b, continuous) -> jax.Array:
    """Joint displacement of the move a -> b, (..., n) radians (a and b broadcast).

    With continuous joints each joint turns the shorter way: the displacement is wrapped into
    [-pi, pi).
    """
    delta = b - a
    wrapped = kinematics.shorter_way(delta)
    return jnp.where(continuous, wrapped, delta)


def move_deltas(configs, continuous) -> jax.Array:
    """Joint displacement of every move, (K, n) radians; move k goes from config k to k + 1 mod K
    (`joint_delta`)."""
    return joint_delta(configs, jnp.roll(configs, -1, axis=0), continuous)


def cycle_time(problem: Problem, plan: Plan) -> jax.Array:
    """tc (eqs. 6-7): the sum over the M (1 + r) moves of max_j |dtheta_j| / thetadot_j, s."""
    delta = move_deltas(configuration_sequence(plan), problem.continuous)
    return jnp.sum(jnp.max(jnp.abs(delta) / problem.joint_velocity, axis=-1))


def bump_height(problem: Problem, points) -> jax.Array:
    """S_z at unit-square points (..., 2); points outside the square are in the wall."""
    u, v = points[..., 0], points[..., 1]
    inside = (u >= 0.0) & (u <= 1.0) & (v >= 0.0) & (v <= 1.0)
    height = surface.evaluate(problem.patches, u, v)
    return jnp.where(inside, height, problem.wall_height)


def config_flatness(problem: Problem, configs) -> jax.Array:
    """Flat of each configuration (eq. 5), (...,): the integral over s in [0, 1] of S_z(C(s)).

    C is the first-degree B-spline through the joints (eq. 4) with uniform knots, so each link
    spans 1/n of s; each link's integral is the midpoint rule on `link_t` (L points).
    """
    joints = kinematics.forward_kinematics(configs, problem.link_lengths, problem.base)
    return joints_flatness(problem, joints)


def joints_flatness(problem: Problem, joints) -> jax.Array:
    """Flat of each configuration (eq. 5), (...,), from its joint positions (..., n + 1, 2)
    (`config_flatness` once the kinematics are done)."""
    points = kinematics.link_points(joints, problem.link_t)  # (..., n, L, 2)
    heights = bump_height(problem, points)
    # the n L points of a configuration as one axis (no -1: zero configurations at r = 0)
    heights = heights.reshape(heights.shape[:-2] + (heights.shape[-2] * heights.shape[-1],))
    # The mean as a dot product: XLA on the CPU would fuse the surface's gathers into a sum
    # reduction and run several times slower (5x on its own: 17 against 77 Mpoints/s).
    return heights @ jnp.full(heights.shape[-1:], 1.0 / heights.shape[-1], heights.dtype)


def sequence_joints(problem: Problem, plan: Plan) -> jax.Array:
    """Joint positions of the closed tour's configurations, (M (1 + r), n + 1, 2)."""
    configs = configuration_sequence(plan)
    return kinematics.forward_kinematics(configs, problem.link_lengths, problem.base)


def task_tips(plan: Plan, joints) -> jax.Array:
    """(M, 2) tips of the task configurations, from `sequence_joints`: every (1 + r)-th row."""
    return joints[:: joints.shape[0] // plan.tour.shape[0], -1, :]


def flatness(problem: Problem, plan: Plan, joints=None) -> jax.Array:
    """Flat (eq. 5) summed over the M (1 + r) configurations of the tour; `joints`: their
    `sequence_joints`, when the caller has them already."""
    joints = sequence_joints(problem, plan) if joints is None else joints
    return jnp.sum(joints_flatness(problem, joints))


def position_error(problem: Problem, plan: Plan, joints=None) -> jax.Array:
    """D (eq. 8): sum over the task points of ||tip - P||^2 in the unit square; `joints` as in
    `flatness`."""
    if joints is None:
        tips = kinematics.tip(plan.task_configs, problem.link_lengths, problem.base)
    else:
        tips = task_tips(plan, joints)
    miss = tips - problem.tasks[plan.tour]
    return jnp.sum(miss * miss)


def terms(problem: Problem, plan: Plan) -> Terms:
    """All terms of E (eq. 9) for one plan.

    The kinematics of the sequence are done once and serve Flat and D both: the task
    configurations' tips are rows of the same joint positions, the same numbers bit for bit,
    and the search objective runs about 5% faster than with a second forward kinematics."""
    joints = sequence_joints(problem, plan)
    tc = cycle_time(problem, plan)
    flat = flatness(problem, plan, joints)
    d = position_error(problem, plan, joints)
    w = problem.weights
    return Terms(w[0] * tc + w[1] * flat + w[2] * d, tc, flat, d)


def energy(problem: Problem, plan: Plan) -> jax.Array:
    """E = w1 tc + w2 Flat + w3 D (eq. 9)."""
    return terms(problem, plan).energy


def flat_weight(weights, violation_price: float) -> jax.Array:
    """The weight the search gives Flat: max(w2, w1 violation_price) (seconds of cycle time per
    unit of Flat, at the least), or w2 itself when violation_price is 0 (the paper). The
    weights can then raise the price of touching an obstacle, never lower it."""
    if not violation_price:
        return weights[1]
    return jnp.maximum(weights[1], weights[0] * jnp.asarray(violation_price, weights.dtype))


def motion_flatness(problem: Problem, plan: Plan, num_samples: int, shift=None) -> jax.Array:
    """Flat summed over `num_samples` configurations inside every move (not in eq. 9).

    The paper's Flat sees only the M (1 + r) configurations; a link can sweep through an
    obstacle between two of them. The search adds this term (weighted like Flat) so that it also
    sees the moves; reported objectives stay eq. 9.

    The samples sit at fractions k / (K + 1), k = 1..K, of every move. With `shift` (a traced
    number in [0, 1), or (m,) one per move) they sit at (k - 1 + shift) / K instead: a
    refinement that draws a new shift every step sees the whole move over its steps, so it
    cannot park a link between two fixed samples (gradient.refine_one).
    """
    if num_samples == 0:
        return jnp.zeros((), problem.patches.dtype)
    configs = configuration_sequence(plan)
    delta = move_deltas(configs, problem.continuous)
    k = jnp.arange(num_samples, dtype=configs.dtype)[:, None, None]
    if shift is None:
        frac = (k + 1) / (num_samples + 1)
    else:
        frac = (k + jnp.reshape(shift, (1, -1, 1)).astype(configs.dtype)) / num_samples
    inner = configs[None] + frac * delta[None]  # (K, m, n)
    return jnp.sum(config_flatness(problem, inner))


def search_terms(problem: Problem, plan: Plan, motion_samples: int, violation_price: float):
    """(E, violation) of one plan as the search (chromosome.search_terms) sees it.

    E is eq. 9 plus the Flat of `motion_samples` configurations inside every move, Flat weighed
    by `flat_weight` instead of w2 when violation_price > 0; the violation is the Flat part
    alone (eq. 5 over the M (1 + r) configurations plus the motion samples). NaN becomes +inf
    so it never wins."""
    t = terms(problem, plan)
    e, v = t.energy, t.flatness
    w_flat = flat_weight(problem.weights, violation_price)
    if violation_price:
        e = e + (w_flat - problem.weights[1]) * v  # exactly 0 where w2 is the larger
    if motion_samples:
        motion = motion_flatness(problem, plan, motion_samples)
        e = e + w_flat * motion
        v = v + motion
    return jnp.where(jnp.isnan(e), jnp.inf, e), jnp.where(jnp.isnan(v), jnp.inf, v)
