"""The exact optimum of obstacle-free two-link scenes, and a generator of such scenes.

For a non-redundant arm (n = 2) in a workspace without obstacles, every task point has at most
two inverse-kinematics solutions (elbow up and elbow down), and the straight joint-space move
between two configurations is the fastest there is (eq. 7 is a weighted max-norm: detours
through intermediate configurations cannot shorten a move), and it never touches an obstacle.
So the optimal cycle time is the minimum, over closed tours and one IK branch per task point,
of the sum of the direct move times. `two_link_optimum` finds it by enumeration: every tour
that starts at task 1 (vectorized over tours in NumPy), and for each tour a dynamic program
over the branches (2 states a task, so 4 transitions a move). M = 8 takes well under a second.

This is plain NumPy and shares no code with the solver: it is the test suite's oracle for the
GA (tests/test_oracle.py) and the reference of benchmarks/quality.py. Scenes it solves come
from `jaxbump.tools.generate.free_space`.
"""

from __future__ import annotations

import itertools
import math
from typing import NamedTuple

import numpy as np

from jaxbump.world.scene import Scene

TWO_PI = 2.0 * math.pi

# Largest M enumerated ((M - 1)! tours): 9 is 40,320 tours, still about a second.
MAX_TASKS = 9


class Optimum(NamedTuple):
    """The exact optimum of a two-link obstacle-free scene.

    cycle_time: s, eq. 7 of the best tour with direct moves.
    tour:       (M,) 0-based task ids, starting with 0.
    configs:    (M, 2) rad, the configuration at each tour position.
    num_tours:  tours enumerated ((M - 1)!).
    """

    cycle_time: float
    tour: np.ndarray
    configs: np.ndarray
    num_tours: int


def ik_branches(scene: Scene) -> tuple[np.ndarray, np.ndarray]:
    """Both analytic IK solutions of every task point, within the joint limits.

    Returns (configs (M, 2, 2) rad, valid (M, 2) bool): configs[k, b] is task k's configuration
    on branch b (b = 0: elbow angle in [0, pi], b = 1: its mirror), wrapped into
    [lo, lo + 2 pi); a branch outside the limits, or a repeat of branch 0 (a stretched or folded
    arm has one solution), is not valid. Raises ValueError for a point out of reach.
    """
    if scene.num_joints != 2:
        raise ValueError(
            f"the two-link oracle needs n = 2 joints, the scene has {scene.num_joints}"
        )
    l1, l2 = (float(x) for x in scene.link_lengths)
    rel = np.asarray(scene.tasks, float) - scene.base
    dist2 = np.sum(rel * rel, axis=1)
    cos_elbow = (dist2 - l1 * l1 - l2 * l2) / (2.0 * l1 * l2)
    if np.any(np.abs(cos_elbow) > 1.0 + 1e-9):
        bad = int(np.argmax(np.abs(cos_elbow) > 1.0 + 1e-9)) + 1
        raise ValueError(f"task point {bad} is out of the arm's reach")
    elbow = np.arccos(np.clip(cos_elbow, -1.0, 1.0))
    configs = np.empty((len(rel), 2, 2))
    for b, sign in enumerate((1.0, -1.0)):
        e = sign * elbow
        shoulder = np.arctan2(rel[:, 1], rel[:, 0]) - np.arctan2(
            l2 * np.sin(e), l1 + l2 * np.cos(e)
        )
        configs[:, b] = np.stack([shoulder, e], axis=1)
    lo, hi = scene.joint_limits[:, 0], scene.joint_limits[:, 1]
    configs = lo + np.mod(configs - lo, TWO_PI)
    valid = np.ones((len(rel), 2), bool)
    if not scene.continuous:
        eps = 1e-9
        valid &= np.all((configs >= lo - eps) & (configs <= hi + eps), axis=-1)
    same = np.all(np.abs(_delta(scene, configs[:, 0], configs[:, 1])) < 1e-12, axis=-1)
    valid[:, 1] &= ~(same & valid[:, 0])
    if not np.all(np.any(valid, axis=1)):
        bad = int(np.argmin(np.any(valid, axis=1))) + 1
        raise ValueError(f"task point {bad} has no IK solution within the joint limits")
    return configs, valid


def _delta(scene: Scene, a, b):
    """Joint displacement a -> b: wrapped into [-pi, pi) for continuous joints (as eq. 6)."""
    d = np.asarray(b) - np.asarray(a)
    if scene.continuous:
        d = np.mod(d + math.pi, TWO_PI) - math.pi
    return d


def move_time(scene: Scene, a, b) -> np.ndarray:
    """Time of the direct move a -> b (eq. 6): max_j |dtheta_j| / thetadot_j, s."""
    return np.max(np.abs(_delta(scene, a, b)) / scene.joint_velocity, axis=-1)


def branch_costs(scene: Scene) -> np.ndarray:
    """(M, 2, M, 2) direct move times between the IK branches; inf where a branch is not valid."""
    configs, valid = ik_branches(scene)
    m = len(configs)
    a = configs[:, :, None, None, :]
    b = configs[None, None, :, :, :]
    cost = move_time(
        scene, np.broadcast_to(a, (m, 2, m, 2, 2)), np.broadcast_to(b, (m, 2, m, 2, 2))
    )
    ok = valid[:, :, None, None] & valid[None, None, :, :]
    return np.where(ok, cost, np.inf)


def two_link_optimum(scene: Scene) -> Optimum:
    """The exact minimum cycle time of a two-link obstacle-free scene (see the module doc)."""
    if scene.num_joints != 2:
        raise ValueError(
            f"the two-link oracle needs n = 2 joints, the scene has {scene.num_joints}"
        )
    if len(scene.obstacles):
        raise ValueError("the two-link oracle is exact only without obstacles")
    m = scene.num_tasks
    if m > MAX_TASKS:
        raise ValueError(f"the oracle enumerates (M - 1)! tours: M <= {MAX_TASKS}, got {m}")
    configs, _ = ik_branches(scene)
    cost = branch_costs(scene)
    if m == 1:
        b = int(np.argmin(np.diag(cost[0, :, 0, :])))
        return Optimum(0.0, np.zeros(1, int), configs[0, b][None], 1)
    rest = np.array(list(itertools.permutations(range(1, m))), int).reshape(-1, m - 1)
    tours = np.concatenate([np.zeros((len(rest), 1), int), rest], axis=1)  # (T, M)
    num = len(tours)
    best_time = np.full(num, np.inf)
    best_branches = np.zeros((num, m), int)
    for b0 in range(2):
        # f[t, b]: cheapest path over the first i tasks of tour t ending on branch b.
        f = np.full((num, 2), np.inf)
        f[:, b0] = 0.0
        back = np.zeros((m, num, 2), int)
        for i in range(1, m):
            step = cost[tours[:, i - 1], :, tours[:, i], :]  # (T, 2 from, 2 to)
            total = f[:, :, None] + step
            back[i] = np.argmin(total, axis=1)
            f = np.min(total, axis=1)
        close = f + cost[tours[:, -1], :, 0, b0]  # (T, 2): back to task 0 on branch b0
        last = np.argmin(close, axis=1)
        time = close[np.arange(num), last]
        better = time < best_time
        branches = np.zeros((num, m), int)
        branches[:, -1] = last
        for i in range(m - 1, 0, -1):
            branches[:, i - 1] = back[i][np.arange(num), branches[:, i]]
        best_time = np.where(better, time, best_time)
        best_branches = np.where(better[:, None], branches, best_branches)
    t = int(np.argmin(best_time))
    tour = tours[t]
    return Optimum(float(best_time[t]), tour, configs[tour, best_branches[t]], num)


def brute_force_optimum(scene: Scene) -> float:
    """The same minimum by plain enumeration of tours and all 2^M branch choices (small M):
    the oracle's own check."""
    cost = branch_costs(scene)
    m = scene.num_tasks
    best = np.inf
    for rest in itertools.permutations(range(1, m)):
        tour = (0,) + rest
        for branches in itertools.product((0, 1), repeat=m):
            time = sum(
                cost[tour[i], branches[i], tour[(i + 1) % m], branches[(i + 1) % m]]
                for i in range(m)
            )
            best = min(best, time)
    return float(best)
