"""Forward kinematics of the planar arm (paper eqs. 1-2), the arm as a polyline (eq. 4), and
the analytic inverse kinematics of its last two links.

Conventions: theta_0 is measured from the x-axis, theta_j (j >= 1) relative to link j - 1;
joint k + 1 sits at joint k plus l_k (cos, sin)(theta_0 + ... + theta_k). Works in any length
unit: world units, or the unit square when lengths and base are divided by the workspace size.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

TWO_PI = 2.0 * jnp.pi


def forward_kinematics(theta, link_lengths, base) -> jax.Array:
    """Joint positions (eqs. 1-2).

    Args:
      theta: (..., n) joint angles, radians.
      link_lengths: (n,) link lengths.
      base: (2,) position of joint 0.
    Returns:
      (..., n + 1, 2): joint 0 (the base) to joint n (the tip).
    """
    phi = jnp.cumsum(theta, axis=-1)  # absolute link directions
    steps = link_lengths[:, None] * jnp.stack([jnp.cos(phi), jnp.sin(phi)], axis=-1)
    joints = base + jnp.cumsum(steps, axis=-2)
    return jnp.concatenate([jnp.broadcast_to(base, steps.shape[:-2] + (1, 2)), joints], axis=-2)


def tip(theta, link_lengths, base) -> jax.Array:
    """End-effector position (..., 2)."""
    return forward_kinematics(theta, link_lengths, base)[..., -1, :]


def link_points(joints, link_t) -> jax.Array:
    """Points on the polyline C(s) (eq. 4): (..., n, L, 2) at fractions link_t (L,) of each link."""
    start, end = joints[..., :-1, None, :], joints[..., 1:, None, :]
    return start + link_t[:, None] * (end - start)


def wrap_angle(x, lo):
    """x moved by whole turns into [lo, lo + 2 pi)."""
    return lo + jnp.mod(x - lo, TWO_PI)


def shorter_way(delta):
    """A joint displacement moved by whole turns into [-pi, pi): the shorter way round, as a
    continuous joint turns (eq. 6). (The exact checker and the test oracle keep NumPy copies of
    their own, apart from the JAX code by design.)"""
    return jnp.mod(delta + jnp.pi, TWO_PI) - jnp.pi


def _arccos(x):
    """arccos on [-1, 1] with a finite gradient everywhere (0 at the ends, where arccos' is
    infinite): the same values, and no NaN in jax.grad through a stretched or folded arm."""
    interior = jnp.abs(x) < 1.0
    safe = jnp.where(interior, x, 0.0)
    return jnp.where(interior, jnp.arccos(safe), jax.lax.stop_gradient(jnp.arccos(x)))


def solve_last_two(theta, target, link_lengths, base, lo, hi) -> jax.Array:
    """Re-solve the last two joints so the tip reaches `target`, keeping the others.

    The proximal joints theta_0 .. theta_{n-3} fix where link n - 2 starts; the last two links
    are a 2-link arm with the analytic solution. The elbow branch is the one the current
    theta_{n-1} is on (sign of its sine), so a mutation of the last joint can flip it. A target
    out of the 2-link reach is approached as closely as possible (the arm stretched or folded
    toward it). Angles are wrapped into [lo, lo + 2 pi) and clipped to [lo, hi].

    Args:
      theta: (n,) joint angles, radians.
      target: (2,) tip position.
      link_lengths: (n,).
      base: (2,).
      lo: (n,) lower joint limits, radians.
      hi: (n,) upper joint limits, radians.
    Returns:
      (n,) joint angles.
    """
    n = theta.shape[-1]
    l1, l2 = link_lengths[n - 2], link_lengths[n - 1]
    joints = forward_kinematics(theta, link_lengths, base)
    start = joints[n - 2]
    phi_before = jnp.sum(theta[: n - 2])
    delta = target - start
    dist = jnp.sqrt(jnp.sum(delta * delta) + 1e-30)
    dist = jnp.clip(dist, jnp.abs(l1 - l2), l1 + l2)
    cos_elbow = jnp.clip((dist**2 - l1**2 - l2**2) / (2.0 * l1 * l2), -1.0, 1.0)
    branch = jnp.where(jnp.sin(theta[n - 1]) < 0, -1.0, 1.0)
    elbow = branch * _arccos(cos_elbow)
    shoulder = jnp.arctan2(delta[1], delta[0]) - jnp.arctan2(
        l2 * jnp.sin(elbow), l1 + l2 * jnp.cos(elbow)
    )
    new = theta.at[n - 2].set(shoulder - phi_before).at[n - 1].set(elbow)
    new = wrap_angle(new, lo)
    return jnp.clip(new, lo, hi)


def fabrik(theta, target, link_lengths, base, iterations: int = 12) -> jax.Array:
    """FABRIK inverse kinematics (Aristidou & Lasenby 2011) started from `theta`.

    Alternating passes drag the chain's joints toward the target from the tip and back to the
    base, each pass keeping the link lengths; it converges in a few iterations and stays close
    to the starting configuration. (n,) in, (n,) out; angles not wrapped, limits ignored.
    """
    n = theta.shape[-1]
    joints = forward_kinematics(theta, link_lengths, base)  # (n + 1, 2)
    # The chain as a tuple of n + 1 points (x, y scalars each): no scatters in the loop body
    # (5x faster on the CPU than updating an (n + 1, 2) array with .at[].set).
    pts = tuple((joints[i, 0], joints[i, 1]) for i in range(n + 1))

    def toward(anchor, point, length):
        gx, gy = point[0] - anchor[0], point[1] - anchor[1]
        scale = length / jnp.sqrt(gx * gx + gy * gy + 1e-30)
        return anchor[0] + gx * scale, anchor[1] + gy * scale

    def iteration(_, pts):
        pts = list(pts)
        pts[n] = (target[0], target[1])
        for i in range(n - 1, -1, -1):
            pts[i] = toward(pts[i + 1], pts[i], link_lengths[i])
        pts[0] = (base[0], base[1])
        for i in range(n):
            pts[i + 1] = toward(pts[i], pts[i + 1], link_lengths[i])
        return tuple(pts)

    pts = jax.lax.fori_loop(0, iterations, iteration, pts)
    xy = jnp.array([[x, y] for x, y in pts])
    links = xy[1:] - xy[:-1]
    phi = jnp.arctan2(links[:, 1], links[:, 0])
    return jnp.concatenate([phi[:1], jnp.diff(phi)])


def reach_task(theta, target, link_lengths, base, lo, hi, tolerance=1e-6) -> jax.Array:
    """Put the tip on `target`, changing the configuration as little as it can.

    Tried in order, the first that lands within `tolerance` (length units) wins:
    1. the last two joints solved analytically, the others kept (`solve_last_two`);
    2. FABRIK on all joints from `theta`, then the last two solved again;
    3. FABRIK from a slightly bent arm pointing at the target (FABRIK can stall when the
       proximal links are folded onto each other), then the last two solved again.
    If none lands (the target is out of reach within the limits), the closest is returned.
    (n,) in, (n,) out, within [lo, hi].
    """

    def finish(start):
        start = jnp.clip(wrap_angle(start, lo), lo, hi)
        out = solve_last_two(start, target, link_lengths, base, lo, hi)
        return out, jnp.linalg.norm(tip(out, link_lengths, base) - target)

    gap = target - base
    bent = jnp.full_like(theta, 0.2).at[0].set(jnp.arctan2(gap[1], gap[0]))
    candidates = [
        finish(theta),
        finish(fabrik(theta, target, link_lengths, base)),
        finish(fabrik(bent, target, link_lengths, base)),
    ]
    best, best_miss = candidates[-1]
    for out, miss in reversed(candidates[:-1]):
        take = (miss <= tolerance) | (miss < best_miss)
        best = jnp.where(take, out, best)
        best_miss = jnp.where(take, miss, best_miss)
    return best
