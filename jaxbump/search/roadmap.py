"""The configuration roadmap: IK candidates at every task point, collision-free via
configurations, and every straight joint-space edge between them certified free in JAX.

A plan is a closed sequence of configurations joined by straight joint-space moves (eq. 6
times them). So the plans a roadmap can express are its node sequences: one candidate per task
point, at most r vias between two of them (the scene's `intermediate`). This module builds the
nodes and the edges, once per scene, in compiled batches; `jaxbump.search.legs` turns them into
a leg table and `jaxbump.search.tours` into cycles.

- **Task candidates** (`task_candidates`): `oversample` x K IK solutions a task point (proximal
  joints uniform in their limits, the last two solved analytically, both elbow branches),
  those that are free kept, thinned to K by farthest-point sampling in the eq. 6 metric, so
  that every posture family and both sides of every joint limit keep a representative.
- **Vias** (`vias`): half uniform in the joint limits, half near obstacles (the Gaussian
  sampler: a free configuration whose Gaussian neighbour is not), all free.
- **Edges** (`edge_table`): each straight move between two nodes, sampled at S + 1 poses.
  Along a move with displacement dtheta no arm point moves more than
  sweep = sum_j |dtheta_j| R_j (R_j the reach beyond joint j), and the clearance is
  1-Lipschitz in the arm's points, so between samples i and i + 1 the clearance is at least
  (c_i + c_{i+1} - sweep / S) / 2: an edge is free when every such bound clears the required
  clearance (the same certificate as the exact checker's, `jaxbump.model.checker`, at a fixed
  S). An edge that cannot be certified is absent, never assumed free.
- **Pruning** (`cycle_bounds`): given the time U of a plan known to be free, most edges can be
  shown to lie in no cycle faster than U without a check. An edge's eq. 6 time bounds its
  certified time from below, so the fastest cycle through it with every edge at its bound
  (its leg a -> edge -> b, then the fastest walk of M - 1 legs back from b to a; min-plus
  products) bounds every cycle that uses it. Only edges whose bound is below U are certified,
  and the bounds are taken again before each pose count (the edges found blocked raise them),
  so the roadmap's cycles faster than U are exactly those of the unpruned roadmap.

Geometry is exact (segments or capsules against the obstacle polygons and the walls, in the
unit square, float32 with a margin); the bump surface plays no part. The exact checker
(float64) still judges the plan the search returns.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from jaxbump.model import kinematics, objective
from jaxbump.model.chromosome import REACH_TOLERANCE, in_limits
from jaxbump.search.cluster import ik_samples
from jaxbump.world import programs
from jaxbump.world.problem import Problem
from jaxbump.world.scene import Scene

# Unit-square lengths added to the required clearance: float32 rounding of a clearance near 1
# is ~1e-7; the float64 checker then never finds a certified edge below the requirement.
FLOAT32_MARGIN = 1e-5
# Relative: a float32 sum of a few dozen edge times is within this of the float64 one, so an
# edge is pruned only when its cycle bound is above `upper` by more than rounding.
BOUND_ROUNDING = 1e-5


class Obstacles(NamedTuple):
    """The scene's exact geometry in the unit square, as arrays for traced code.

    start, end: (E, 2) the obstacle polygons' edges.
    member:     (P, E) float32, 1 where edge e belongs to polygon p (for the even-odd test).
    half_width: () half the link width.
    required:   () the clearance every link keeps (the scene's, plus FLOAT32_MARGIN).
    """

    start: jax.Array
    end: jax.Array
    member: jax.Array
    half_width: jax.Array
    required: jax.Array


class Roadmap(NamedTuple):
    """Nodes and certified edges of a scene.

    nodes: (M K + V, n) rad: the K candidates of task id 0, of task id 1, ..., then the V vias.
    time:  (M K + V, M K + V) s, the eq. 6 time of every certified edge, inf where the edge is
           not certified (and on the diagonal).
    below: s, the roadmap holds every cycle of its nodes faster than this, at most r vias a
           leg (inf: every cycle; `edge_table`'s bound).
    """

    nodes: jax.Array
    time: jax.Array
    below: float = float("inf")


def obstacles_of(scene: Scene) -> Obstacles:
    """The scene's polygons (world units) as unit-square edge arrays."""
    starts, ends, owner = [], [], []
    for p, poly in enumerate(scene.obstacles):
        unit = scene.to_unit(np.asarray(poly, float))
        starts.append(unit)
        ends.append(np.roll(unit, -1, axis=0))
        owner += [p] * len(unit)
    num = len(scene.obstacles)
    start = np.concatenate(starts) if starts else np.zeros((0, 2))
    end = np.concatenate(ends) if ends else np.zeros((0, 2))
    member = (np.arange(num)[:, None] == np.asarray(owner, int)[None, :]).astype(float)
    f32 = lambda x: jnp.asarray(x, jnp.float32)  # noqa: E731
    return Obstacles(
        start=f32(start),
        end=f32(end),
        member=f32(member.reshape(num, len(owner))),
        half_width=f32(0.5 * scene.link_width / scene.size),
        required=f32(scene.clearance / scene.size + FLOAT32_MARGIN),
    )


def _point_segment_sq(px, py, sx, sy, ex, ey):
    """Squared distance of points (px, py) to segments (sx, sy)-(ex, ey), broadcast."""
    ux, uy = ex - sx, ey - sy
    denom = ux * ux + uy * uy
    t = jnp.clip(((px - sx) * ux + (py - sy) * uy) / jnp.where(denom > 0, denom, 1.0), 0.0, 1.0)
    qx, qy = px - (sx + t * ux), py - (sy + t * uy)
    return qx * qx + qy * qy


def _cross(ox, oy, ax, ay, bx, by):
    return (ax - ox) * (by - oy) - (ay - oy) * (bx - ox)


def _segment_distance_sq(a, b, c, d):
    """Squared distance between segments a-b and c-d, each an (x, y) pair of broadcastable
    arrays; 0 where they cross. The coordinates stay apart, and the square root is left to the
    caller's minimum: XLA's CPU code for length-2 reductions (a norm over the last axis) runs
    some 16-19 times slower (benchmarks/clearance.py) than these elementwise products."""
    (ax, ay), (bx, by), (cx, cy), (dx, dy) = a, b, c, d
    dist = jnp.minimum(
        jnp.minimum(
            _point_segment_sq(ax, ay, cx, cy, dx, dy), _point_segment_sq(bx, by, cx, cy, dx, dy)
        ),
        jnp.minimum(
            _point_segment_sq(cx, cy, ax, ay, bx, by), _point_segment_sq(dx, dy, ax, ay, bx, by)
        ),
    )
    d1, d2 = _cross(cx, cy, dx, dy, ax, ay), _cross(cx, cy, dx, dy, bx, by)
    d3, d4 = _cross(ax, ay, bx, by, cx, cy), _cross(ax, ay, bx, by, dx, dy)
    crosses = (d1 * d2 < 0) & (d3 * d4 < 0)
    return jnp.where(crosses, 0.0, dist)


def pose_clearance(problem: Problem, obs: Obstacles, theta) -> jax.Array:
    """(...,) clearance of configurations theta (..., n): the least distance of a link (a
    segment, or a capsule of the scene's width) to an obstacle or a wall, unit square; at most
    -half_width where a link touches or enters an obstacle (penetration is not measured: the
    sign is what the certificate needs)."""
    joints = kinematics.forward_kinematics(theta, problem.link_lengths, problem.base)
    a, b = joints[..., :-1, :], joints[..., 1:, :]  # (..., n, 2)
    wall = jnp.minimum(jnp.minimum(a, 1.0 - a).min(-1), jnp.minimum(b, 1.0 - b).min(-1))
    if obs.start.shape[0]:
        # links (..., n, 1) against obstacle edges (E,)
        ax, ay, bx, by = a[..., 0, None], a[..., 1, None], b[..., 0, None], b[..., 1, None]
        sx, sy, ex, ey = obs.start[:, 0], obs.start[:, 1], obs.end[:, 0], obs.end[:, 1]
        dist = jnp.sqrt(_segment_distance_sq((ax, ay), (bx, by), (sx, sy), (ex, ey)).min(-1))
        # a link's start inside a polygon, no edge crossed: the whole link may be inside
        between = (sy > ay) != (ey > ay)
        x_at = sx + (ay - sy) * (ex - sx) / jnp.where(ey != sy, ey - sy, 1.0)
        hits = (between & (ax < x_at)).astype(jnp.float32)  # (..., n, E)
        inside = jnp.any(jnp.mod(hits @ obs.member.T, 2.0) > 0.5, axis=-1)
        wall = jnp.minimum(wall, jnp.where(inside, 0.0, dist))
    return wall.min(-1) - obs.half_width


def reach_beyond(problem: Problem) -> jax.Array:
    """(n,) R_j: the length of the links from joint j outward, unit square."""
    return jnp.cumsum(problem.link_lengths[::-1])[::-1]


def move_time(problem: Problem, a, b) -> jax.Array:
    """eq. 6: the time of the straight move a -> b (..., n), max_j |dtheta_j| / thetadot_j."""
    delta = objective.joint_delta(a, b, problem.continuous)
    return jnp.max(jnp.abs(delta) / problem.joint_velocity, axis=-1)


def certify_moves(problem: Problem, obs: Obstacles, a, b, samples: int):
    """((...,) free, (...,) blocked) for the straight moves a -> b (..., n), from `samples` + 1
    poses each: free where the move is proven to keep the required clearance (see the module's
    docstring), blocked where one of its poses does not (then no sampling proves it free)."""
    delta = objective.joint_delta(a, b, problem.continuous)
    frac = jnp.linspace(0.0, 1.0, samples + 1, dtype=a.dtype)
    poses = a[..., None, :] + frac[:, None] * delta[..., None, :]  # (..., S + 1, n)
    c = pose_clearance(problem, obs, poses)
    sweep = jnp.abs(delta) @ reach_beyond(problem)  # (...,)
    bound = 0.5 * (c[..., :-1] + c[..., 1:] - sweep[..., None] / samples)
    return jnp.all(bound > obs.required, axis=-1), jnp.any(c <= obs.required, axis=-1)


def free_mask(problem: Problem, obs: Obstacles, theta) -> jax.Array:
    """(...,) bool: configurations that clear the required clearance."""
    return pose_clearance(problem, obs, theta) > obs.required


def farthest_points(problem: Problem, configs, valid, k: int) -> jax.Array:
    """(k,) indices into configs (C, n): farthest-point sampling in the eq. 6 metric among the
    valid ones, starting from the first valid; repeats the first pick when fewer than k are
    valid."""
    first = jnp.argmax(valid)
    far = jnp.where(valid, jnp.inf, -jnp.inf)

    def pick(i, carry):
        chosen, far = carry
        last = configs[chosen[i - 1]]
        far = jnp.minimum(far, move_time(problem, configs, last))
        far = jnp.where(valid, far, -jnp.inf)
        nxt = jnp.argmax(far)
        nxt = jnp.where(far[nxt] > 0, nxt, first)
        return chosen.at[i].set(nxt), far

    chosen = jnp.zeros(k, jnp.int32).at[0].set(first)
    chosen, _ = jax.lax.fori_loop(1, k, pick, (chosen, far))
    return chosen


def task_candidates(key, problem: Problem, obs: Obstacles, k: int, oversample: int):
    """(M, k, n) free configurations with the tip on each task point (within
    REACH_TOLERANCE), farthest-point thinned; (M,) how many distinct free ones each task had
    (a task with none has no candidate: its rows are then unusable, see `Roadmap`)."""
    configs, miss = ik_samples(key, problem, problem.tasks, oversample * k)
    valid = (miss <= 10 * REACH_TOLERANCE) & free_mask(problem, obs, configs)
    picks = jax.vmap(lambda c, v: farthest_points(problem, c, v, k))(configs, valid)
    chosen = jnp.take_along_axis(configs, picks[..., None], axis=1)
    return chosen, jnp.sum(valid, axis=1)


def vias(key, problem: Problem, obs: Obstacles, num: int, oversample: int, sigma: float):
    """(num, n) free configurations: half uniform in the limits, half the free end of a
    uniform / Gaussian-neighbour pair whose other end is not free (near the obstacles), padded
    with uniform free ones; (num,) whether each row is a real free configuration."""
    key_u, key_g = jax.random.split(key)
    lo, hi = problem.joint_lo, problem.joint_hi
    total = oversample * num
    uniform = jax.random.uniform(key_u, (total, lo.shape[0]), lo.dtype, lo, hi)
    near = in_limits(problem, uniform + sigma * jax.random.normal(key_g, uniform.shape))
    free_u, free_n = free_mask(problem, obs, uniform), free_mask(problem, obs, near)
    boundary = jnp.where(free_u[:, None], uniform, near)
    is_boundary = free_u != free_n
    half = num // 2
    pick_b = jnp.argsort(~is_boundary, stable=True)[:half]
    pick_u = jnp.argsort(~free_u, stable=True)[: num - half]
    nodes = jnp.concatenate([boundary[pick_b], uniform[pick_u]])
    ok = jnp.concatenate([is_boundary[pick_b], free_u[pick_u]])
    return nodes, ok


def edge_pairs(num_nodes: int, num_candidates: int, k: int) -> np.ndarray:
    """(E, 2) int32 node pairs i < j whose edge the legs can use: every pair but two
    candidates of one task point (the first num_candidates nodes, K a task)."""
    i, j = np.triu_indices(num_nodes, 1)
    same_task = (j < num_candidates) & (i // k == j // k)
    return np.stack([i[~same_task], j[~same_task]], axis=1).astype(np.int32)


def edge_stages(most: int) -> tuple[int, ...]:
    """The pose counts `certified_times` tries a move with: 2, then four times more, up to
    `most`. Most moves between two free nodes that are not free pass through an obstacle and
    are blocked at their middle pose, so trying few poses first saves most of the work; a move
    certified or blocked with fewer poses is not tried again."""
    stages = [2]
    while stages[-1] < most:
        stages.append(min(4 * stages[-1], most))
    return tuple(stages)


def _move_times(problem: Problem, obs: Obstacles, a, b, samples: int, block: int):
    """((E,) eq. 6 time where certified free, else inf; (E,) blocked) of the moves a -> b
    (E, n), in blocks of `block` (padded with the first move)."""
    pad = -a.shape[0] % block
    ends = jnp.stack([a, b], axis=1)  # (E, 2, n)
    padded = jnp.concatenate([ends, jnp.broadcast_to(ends[:1], (pad,) + ends.shape[1:])])

    def one_block(e):
        free, blocked = certify_moves(problem, obs, e[:, 0], e[:, 1], samples)
        return jnp.where(free, move_time(problem, e[:, 0], e[:, 1]), jnp.inf), blocked

    times, blocked = jax.lax.map(one_block, padded.reshape((-1, block) + ends.shape[1:]))
    return times.reshape(-1)[: a.shape[0]], blocked.reshape(-1)[: a.shape[0]]


_move_times_jit = programs.jit(_move_times, static_argnums=(4, 5))


def certify_once(problem: Problem, obs: Obstacles, a, b, samples: int, block: int = 128):
    """((E,) eq. 6 time where certified free with `samples` + 1 poses, else inf; (E,) blocked:
    a pose does not clear) for the moves a -> b (E, n), padded to a power of two blocks so
    that few distinct shapes are compiled."""
    count = a.shape[0]
    if not count:
        return np.zeros(0, np.float32), np.zeros(0, bool)
    size = block * 2 ** int(np.ceil(np.log2(max(count / block, 1))))
    idx = np.minimum(np.arange(size), count - 1)
    t, blocked = _move_times_jit(
        problem, obs, jnp.asarray(a[idx]), jnp.asarray(b[idx]), samples, block
    )
    return np.asarray(t)[:count], np.asarray(blocked)[:count]


def certified_times(problem: Problem, obs: Obstacles, a, b, samples, block: int = 128):
    """(E,) float32 s: the eq. 6 time of every straight move a -> b (E, n) that is certified
    free (`certify_moves`), inf for the others. `samples` is increasing: every move is tried
    with the first count of poses, and those neither certified nor blocked with the next, so
    that the many moves through an obstacle cost a few poses each (host code between compiled
    batches)."""
    a, b = np.asarray(a, np.float32), np.asarray(b, np.float32)
    times = np.full(a.shape[0], np.inf, np.float32)
    todo = np.arange(a.shape[0])
    for count in samples:
        if not len(todo):
            break
        t, blocked = certify_once(problem, obs, a[todo], b[todo], count, block)
        times[todo] = t
        todo = todo[~np.isfinite(t) & ~blocked]
    return times


def min_plus(a, b, block: int = 64) -> jax.Array:
    """(X, Z) = min_y a[x, y] + b[y, z], in row blocks of `block` so that the (block, Y, Z)
    sums stay small."""
    x = a.shape[0]
    pad = -x % block
    rows = jnp.concatenate([a, jnp.full((pad, a.shape[1]), jnp.inf, a.dtype)])
    out = jax.lax.map(
        lambda r: jnp.min(r[:, :, None] + b[None, :, :], axis=1),
        rows.reshape(-1, block, a.shape[1]),
    )
    return out.reshape(-1, b.shape[1])[:x]


def cycle_bounds(w, num_tasks: int, k: int, r: int) -> jax.Array:
    """(N, N) s: for every edge of a roadmap whose edge times are bounded below by w (N, N; inf
    where an edge is absent, the K candidates of each of `num_tasks` task points first, then
    the vias), a lower bound of every cycle that uses the edge, with at most r vias a leg.

    A cycle through an edge holds the leg that uses it, from a candidate a to a candidate b of
    another task point, and then returns from b to a in M - 1 more legs. With D the fastest
    paths of w (candidate to via, at most r vias) and L the legs of w, the return costs at
    least the fastest walk of M - 1 legs of L from b to a (tasks may repeat: a relaxation), and
    the edge's leg at least the fastest path a -> edge -> b (the hop counts on the two sides
    relaxed to at most r each). Every term is a min-plus product. Symmetric, as w is; float32,
    so exact up to a relative ~1e-6 (`edge_table` prunes with BOUND_ROUNDING above that)."""
    w = jnp.asarray(w, jnp.float32)
    m, c = num_tasks, num_tasks * k
    task = jnp.arange(c) // k
    same = task[:, None] == task[None, :]
    inf = jnp.float32(jnp.inf)
    cc = jnp.where(same, inf, w[:c, :c])
    has_vias = bool(r) and w.shape[0] > c
    if has_vias:
        cv, vv = w[:c, c:], w[c:, c:]
        reach = dfrom = cv  # (C, V): candidate -> via, the via last
        for _ in range(r - 1):
            reach = min_plus(reach, vv)
            dfrom = jnp.minimum(dfrom, reach)
        leg = jnp.where(same, inf, jnp.minimum(cc, min_plus(dfrom, dfrom.T)))
    else:
        leg = cc
    walk = leg
    for _ in range(m - 2):
        walk = min_plus(walk, leg)
    back = jnp.where(same, inf, walk.T)  # back[a, b]: the fastest return from b to a
    bound = jnp.full(w.shape, inf).at[:c, :c].set(cc + back)
    if has_vias:
        # first move a -> u: then u -> b (dfrom reversed) and back to a
        first = min_plus(dfrom.T, back.T)  # (V, C): first[u, a]
        bound = bound.at[:c, c:].set(cv + first.T)
        # last move u -> b: a -> u before it and back to a after
        last = min_plus(dfrom.T, back)  # (V, C): last[u, b]
        bound = bound.at[c:, :c].set(cv.T + last)
        if r > 1:
            bound = bound.at[c:, c:].set(vv + min_plus(dfrom.T, first.T))
    return jnp.minimum(bound, bound.T)


_cycle_bounds_jit = programs.jit(cycle_bounds, static_argnums=(1, 2, 3))


def edge_table(
    problem: Problem,
    obs: Obstacles,
    nodes,
    ok,
    pairs,
    samples,
    block: int,
    *,
    num_tasks: int,
    k: int,
    r: int,
    upper: float = np.inf,
    budget: int = 0,
):
    """((N, N) s, below s): the eq. 6 time of every certified edge among `pairs` (E, 2) of
    usable nodes (N, n; `ok`), both ways, inf elsewhere, and the time below which the table
    holds every cycle (`upper`, or lower with a `budget`). Each pose count of `samples`
    (increasing) is tried on the edges still undecided, as `certified_times` does; with a
    finite `upper` (the time of a plan known free) only those whose `cycle_bounds` is below
    it, the bounds taken again before every pose count. An edge left undecided is absent.

    `budget` > 0: at most that many edges are tried with more than the first pose count (which
    blocks most of those that are not free, cheaply). When more survive it below `upper`,
    `upper` becomes the smallest bound of those left out, so the table still holds exactly the
    cycles faster than it: the best-first part of the roadmap, whatever the scene."""
    pairs = np.asarray(pairs)
    pairs = pairs[np.asarray(ok)[pairs].all(axis=1)]
    nodes_np = np.asarray(nodes, np.float32)
    a, b = nodes_np[pairs[:, 0]], nodes_np[pairs[:, 1]]
    n = nodes.shape[0]
    w = np.full((n, n), np.inf)
    bounded = np.isfinite(upper) or 0 < budget < len(pairs)
    if bounded:
        lower = np.asarray(move_time(problem, jnp.asarray(a), jnp.asarray(b)), np.float64)
        w[pairs[:, 0], pairs[:, 1]] = w[pairs[:, 1], pairs[:, 0]] = lower
    times = np.full(len(pairs), np.inf, np.float32)
    todo = np.arange(len(pairs))
    for stage, count in enumerate(samples):
        capped = stage > 0 and 0 < budget < len(todo)
        if (np.isfinite(upper) or capped) and len(todo):
            bound = np.asarray(_cycle_bounds_jit(w, num_tasks, k, r))[
                pairs[todo, 0], pairs[todo, 1]
            ]
            keep = bound < upper * (1 + BOUND_ROUNDING)
            if capped and budget < keep.sum():
                upper = float(np.partition(bound[keep], budget)[budget]) / (1 + BOUND_ROUNDING)
                keep = bound < upper * (1 + BOUND_ROUNDING)
            gone = todo[~keep]
            w[pairs[gone, 0], pairs[gone, 1]] = w[pairs[gone, 1], pairs[gone, 0]] = np.inf
            todo = todo[keep]
        if not len(todo):
            break
        t, blocked = certify_once(problem, obs, a[todo], b[todo], count, block)
        times[todo] = t
        gone = todo[blocked]
        w[pairs[gone, 0], pairs[gone, 1]] = w[pairs[gone, 1], pairs[gone, 0]] = np.inf
        todo = todo[~np.isfinite(t) & ~blocked]
    table = np.full((n, n), np.inf, np.float32)
    table[pairs[:, 0], pairs[:, 1]] = times
    table[pairs[:, 1], pairs[:, 0]] = times
    return jnp.asarray(table), float(upper)
