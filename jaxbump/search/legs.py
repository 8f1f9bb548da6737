"""The leg table: for every ordered pair of task candidates, the fastest certified path with at
most r vias through the roadmap (`jaxbump.search.roadmap`), by r min-plus products.

With the roadmap's edge times W split into candidate-candidate (C x C), candidate-via (C x V)
and via-via (V x V) blocks, the fastest path with exactly h vias is
W_cv (x) W_vv^(h-1) (x) W_vc, (x) the min-plus product; the leg table is the least of h = 0..r.
Eq. 6 adds over the moves, so a path's time is its sum of edge times, and a path with h < r
vias is a plan with r intermediates: the missing ones subdivide its moves (`fill`), which
changes neither the motion nor its time.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from jaxbump.search.roadmap import Roadmap, min_plus


class Legs(NamedTuple):
    """time: (C, C) s, the fastest certified path from candidate a to candidate b with at most
    r vias (inf when there is none, and between two candidates of one task). hops: (C, C) int32,
    how many vias it uses. C = M K, the candidates of task id 0 first."""

    time: jax.Array
    hops: jax.Array


def leg_table(roadmap: Roadmap, num_tasks: int, k: int, r: int) -> Legs:
    """The Legs of a roadmap with K candidates for each of `num_tasks` task points, for r
    intermediates."""
    c = num_tasks * k
    w = roadmap.time
    cc, cv, vv, vc = w[:c, :c], w[:c, c:], w[c:, c:], w[c:, :c]
    best, hops = cc, jnp.zeros((c, c), jnp.int32)
    reach = cv  # fastest path from a candidate to each via with h vias so far (the via last)
    for h in range(1, r + 1):
        if h > 1:
            reach = min_plus(reach, vv)
        t = min_plus(reach, vc)
        better = t < best
        best, hops = jnp.where(better, t, best), jnp.where(better, h, hops)
    task = jnp.arange(c) // k
    same = task[:, None] == task[None, :]
    return Legs(jnp.where(same, jnp.inf, best), jnp.where(same, 0, hops))


def leg_path(roadmap: Roadmap, c: int, a: int, b: int, hops: int) -> list[int]:
    """The node indices (into roadmap.nodes, whose first C are the task candidates) of the
    fastest path a -> b with exactly `hops` vias, a and b included (NumPy, for the few legs of
    the plans kept)."""
    w = np.asarray(roadmap.time, np.float64)
    if hops == 0:
        return [a, b]
    cost = w[a, c:].copy()  # (V,) best time to each via with 1 via
    back = []
    for _ in range(hops - 1):
        total = cost[:, None] + w[c:, c:]  # (V from, V to)
        back.append(np.argmin(total, axis=0))
        cost = total.min(axis=0)
    last = int(np.argmin(cost + w[c:, b]))
    path = [last]
    for prev in reversed(back):
        path.append(int(prev[path[-1]]))
    return [a, *(c + v for v in reversed(path)), b]


def fill(problem_continuous: bool, configs: np.ndarray, slots: int, velocity) -> np.ndarray:
    """The `slots` configurations strictly between the ends of a path configs (h + 2, n) with
    h <= slots: its h vias, and slots - h more that split its longest moves (by eq. 6 time)
    into equal parts, which moves the arm through the same poses in the same time."""
    delta = np.diff(configs, axis=0)
    if problem_continuous:
        delta = np.mod(delta + np.pi, 2 * np.pi) - np.pi
    time = np.max(np.abs(delta) / velocity, axis=-1)  # (h + 1,)
    parts = np.ones(len(delta), int)
    for _ in range(slots - (len(configs) - 2)):
        parts[np.argmax(time / parts)] += 1
    out = []
    for i, (start, step, p) in enumerate(zip(configs[:-1], delta, parts, strict=True)):
        if i:
            out.append(start)
        out += [start + (j / p) * step for j in range(1, p)]
    return np.asarray(out, np.float64).reshape(slots, configs.shape[1])
