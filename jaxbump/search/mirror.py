"""Mirror plans: a plan's cycle carried into other posture families by reflection.

For a planar chain, reflecting links k..n-1 about the line from joint k to the tip leaves the
tip where it is: another solution of the inverse kinematics, with the arm folded the other way
at every joint after k (`cluster.fold_signature`). Reflect every configuration of a plan (its
task and intermediate configurations) so, and the cycle becomes a cycle of another posture
family: joints after k make the same moves negated, joint k moves by twice the turn of its
mirror line less its own move. The GA's population settles in one family; a plan that is fast
there is the best start the others get, for the refinement (pool.refine_pool) to finish. On
Scene II the whole-arm reflection of a plan in the 4.14 s basin refines to 3.93 s, the basin
of the fastest plans known.

A reflection composes: `masks` are the non-empty sets of reflection joints {0..n-2} (the last
link alone has no other side), fewest first. Angles are unwrapped along the cycle and moved by
whole turns into the joint limits; a mask under which some joint's cycle cannot lie within
its limits without crossing them (it would have to go round the long way) gives no plan.
NumPy, float64, on the host: a handful of plans, as the exact checker works.
"""

from __future__ import annotations

import itertools

import numpy as np

from jaxbump.model.checker import sequence

TWO_PI = 2.0 * np.pi


def masks(num_joints: int, limit: int) -> list[tuple[int, ...]]:
    """The first `limit` non-empty sets of reflection joints (subsets of 0..n-2), fewest
    joints first, then in joint order."""
    joints = range(num_joints - 1)
    every = [m for size in range(1, num_joints) for m in itertools.combinations(joints, size)]
    return every[:limit]


def reflect(theta, k: int, link_lengths, base) -> np.ndarray:
    """Configurations (..., n) with links k..n-1 reflected about the line from joint k to
    the tip: the same tip, the absolute direction a_j of every link j >= k replaced by
    2 phi - a_j (phi: the mirror line's direction), so theta_k becomes 2 phi - a_k - a_(k-1)
    and every later joint angle changes sign."""
    theta = np.asarray(theta, float)
    absolute = np.cumsum(theta, axis=-1)
    steps = np.asarray(link_lengths, float)[:, None] * np.stack(
        [np.cos(absolute), np.sin(absolute)], axis=-1
    )
    joints = np.asarray(base, float) + np.concatenate(
        [np.zeros_like(steps[..., :1, :]), np.cumsum(steps, axis=-2)], axis=-2
    )
    line = joints[..., -1, :] - joints[..., k, :]
    phi = np.arctan2(line[..., 1], line[..., 0])
    mirrored = absolute.copy()
    mirrored[..., k:] = 2.0 * phi[..., None] - absolute[..., k:]
    previous = np.concatenate([np.zeros_like(mirrored[..., :1]), mirrored[..., :-1]], axis=-1)
    return mirrored - previous


def into_limits(sequence, lo, hi, continuous: bool):
    """A closed cycle's configurations (K, n), unwrapped along the cycle and each joint moved
    by one whole number of turns so that its cycle lies in [lo, hi]; None when some joint's
    cycle spans too much to fit (a continuous joint always fits: it is wrapped)."""
    seq = np.unwrap(np.asarray(sequence, float), axis=0)
    if continuous:
        return lo + np.mod(seq - lo, TWO_PI)
    turns = np.ceil((lo - seq.min(axis=0)) / TWO_PI)
    seq = seq + TWO_PI * turns
    if np.any(seq.max(axis=0) > hi):
        return None
    return seq


def mirror_plans(scene, tour, task_configs, intermediate_configs, limit: int):
    """Mirror plans of one plan (tour (M,) 0-based, task_configs (M, n) and
    intermediate_configs (M, r, n) in tour order): for each of the first `limit` masks whose
    cycle fits the joint limits, (task_configs, intermediate_configs) reflected by every joint
    of the mask in turn, in tour order. Returns a list of (mask, task (M, n), inter (M, r, n))."""
    task = np.asarray(task_configs, float)
    inter = np.asarray(intermediate_configs, float)
    m, r, n = inter.shape
    seq = sequence(task, inter)
    limits = np.asarray(scene.joint_limits, float)
    lo, hi = limits[:, 0], limits[:, 1]
    found = []
    for mask in masks(n, limit):
        out = seq
        for k in mask:
            out = reflect(out, k, scene.link_lengths, scene.base)
        out = into_limits(out, lo, hi, scene.continuous)
        if out is None:
            continue
        out = out.reshape(m, r + 1, n)
        found.append((mask, out[:, 0], out[:, 1:]))
    return found
