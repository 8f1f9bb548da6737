"""`Problem`: the scene as arrays for the traced objective, and `Plan`: a solution in tour order.

Everything in a Problem is an array, so problems of one shape batch with vmap (a sweep over
weights or over scenes of one size). What fixes shapes (grid size, degrees, number of link
samples) is read off the array shapes, never passed as a Python number.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from jaxbump.world import surface
from jaxbump.world.scene import TWO_PI, Scene


class Problem(NamedTuple):
    """The arrays the objective needs. Lengths are in the unit square (world / size).

    patches:        (N - p, N - q, p + 1, q + 1) float32, the bump surface (eq. 3) as one
                    polynomial per knot cell (surface.patch_table, computed in float64 from the
                    z-values, surface.z_values).
    base:           (2,) float32, joint 0, unit square.
    link_lengths:   (n,) float32, unit square.
    link_t:         (L,) float32, fractions of a link where Flat samples it (midpoint rule).
    tasks:          (M, 2) float32, task points, unit square; row k is task id k + 1.
    joint_velocity: (n,) float32, rad/s.
    joint_lo:       (n,) float32, rad, lower joint limit.
    joint_hi:       (n,) float32, rad, upper limit (lo + 2 pi for continuous joints).
    continuous:     () bool, joints turn the shorter way and have no limits.
    weights:        (3,) float32, w1 (cycle time), w2 (Flat), w3 (D) of eq. 9.
    wall_height:    () float32, S_z given to points outside the unit square (the walls).
    """

    patches: jax.Array
    base: jax.Array
    link_lengths: jax.Array
    link_t: jax.Array
    tasks: jax.Array
    joint_velocity: jax.Array
    joint_lo: jax.Array
    joint_hi: jax.Array
    continuous: jax.Array
    weights: jax.Array
    wall_height: jax.Array

    @property
    def num_tasks(self) -> int:
        return self.tasks.shape[-2]

    @property
    def num_joints(self) -> int:
        return self.link_lengths.shape[-1]


class Plan(NamedTuple):
    """A solution in tour order (the paper's chromosome, decoded).

    tour:                 (M,) int32, 0-based task ids in visiting order (back to tour[0]).
    task_configs:         (M, n) float, rad: the configuration at task tour[i].
    intermediate_configs: (M, r, n) float, rad: between tour[i] and tour[(i + 1) % M].
    """

    tour: jax.Array
    task_configs: jax.Array
    intermediate_configs: jax.Array


def make_problem(scene: Scene, dtype=jnp.float32) -> Problem:
    """Build the traced arrays of a scene: rasterize the obstacles, tabulate the basis."""
    p, q = scene.degree
    lo = scene.joint_limits[:, 0]
    hi = np.where(scene.continuous, lo + TWO_PI, scene.joint_limits[:, 1])
    arr = lambda x: jnp.asarray(np.asarray(x, np.float64), dtype)  # noqa: E731
    table_u, table_v = surface.basis_table(scene.grid, p), surface.basis_table(scene.grid, q)
    return Problem(
        patches=arr(surface.patch_table(surface.z_values(scene), table_u, table_v)),
        base=arr(scene.to_unit(scene.base)),
        link_lengths=arr(scene.link_lengths / scene.size),
        link_t=arr((np.arange(scene.link_samples) + 0.5) / scene.link_samples),
        tasks=arr(scene.to_unit(scene.tasks)),
        joint_velocity=arr(scene.joint_velocity),
        joint_lo=arr(lo),
        joint_hi=arr(hi),
        continuous=jnp.asarray(scene.continuous),
        weights=arr(scene.weights),
        wall_height=arr(scene.obstacle_height),
    )


def plan_from_arrays(tour, task_configs, intermediate_configs) -> Plan:
    """A Plan from array-likes; `tour` is 0-based."""
    return Plan(
        jnp.asarray(tour, jnp.int32),
        jnp.asarray(task_configs, jnp.float32),
        jnp.asarray(intermediate_configs, jnp.float32),
    )
