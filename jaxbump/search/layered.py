"""Layered descent: the exact min-plus DP over configurations for a fixed tour, iterated around
incumbent plans, with every edge certified free.

For a fixed tour a plan is a path through a layered graph: a task layer for every tour
position, and between two of them the r intermediate layers of their leg (the scene's
`intermediate`). Every layer holds K nodes:

- slot 0, the incumbent's own configuration;
- `local` Gaussian neighbours of it (sigma rad on every joint; at a task layer the last two
  joints re-solved onto the point, half of them on the other elbow branch);
- the rest fresh over the whole joint range: at the task layers coherent IK samples (fresh
  candidate j of every task point is the projection of one random configuration, so that a
  whole cycle in another posture basin is in the graph), at the intermediate layers uniform
  configurations (a leg can swing far from the straight joint-space line).

Nodes that are not free, or whose tip misses its point, are unusable. An edge joins two nodes
of one leg whose layers are in order, skipping intermediate layers if it likes (a path with
fewer intermediates is filled to r by subdividing its moves, `legs.fill`, which changes neither
the motion nor its time), and costs its eq. 6 time when the straight move is certified free
(`roadmap.certified_times`), inf otherwise. The DP is exact on that graph: per leg the fastest
path through its layers (min-plus products over the leg's layer DAG), then the fastest cycle
through the legs from every start. The incumbent's own path is in the graph, so once a plan is
certified a round never makes it slower; sigma shrinks after a round without gain.

Most of a graph's edges can be shown useless without a check: an edge's eq. 6 time bounds its
certified time from below, so the fastest cycle through it with every edge at that bound
(`through_bounds`, min-plus products) bounds every cycle that uses it. `certify_graph` checks
only the edges whose bound is below the fastest certified cycle known, which keeps the DP exact
over the whole graph.

Every move of a plan this returns is an edge certified free in float32 with a margin
(`roadmap.FLOAT32_MARGIN`); the exact checker (float64) still judges it, as every candidate of
a solve (`jaxbump.search.pool.choose`).
"""

from __future__ import annotations

import itertools
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from jaxbump.model import kinematics
from jaxbump.model.chromosome import REACH_TOLERANCE, in_limits
from jaxbump.search import legs as legs_lib
from jaxbump.search import roadmap as roadmap_lib
from jaxbump.search.cluster import Projection, coherent_starts, projection_of, solve_onto
from jaxbump.world import programs
from jaxbump.world.problem import Problem


class DescentSettings(NamedTuple):
    """The [ga] keys descent* (docs/formats.md), read by `settings_of`."""

    plans: int  # incumbents descended, the fastest distinct tours of the pool
    nodes: int  # K per layer
    local: int  # of them, neighbours of the incumbent's configuration
    rounds: int
    sigma: float  # rad, the neighbourhood of the first round
    shrink: float  # sigma's factor after a round without gain
    edge_samples: tuple[int, ...]  # poses an edge is tried with, increasing
    projection: Projection  # how the fresh task candidates are moved toward their points


def settings_of(s) -> DescentSettings:
    """The DescentSettings of a solve's Settings; edges are certified as the roadmap's."""
    return DescentSettings(
        plans=s.descent,
        nodes=s.descent_nodes,
        local=min(s.descent_local, s.descent_nodes - 1),
        rounds=s.descent_rounds,
        sigma=s.descent_sigma,
        shrink=s.descent_shrink,
        edge_samples=roadmap_lib.edge_stages(s.roadmap_edge_samples),
        projection=projection_of(s),
    )


class Layers(NamedTuple):
    """The nodes of one round, for P incumbents with M tour positions.

    task: (P, M, K, n) the candidates of every tour position (slot 0 the incumbent's).
    inter: (P, M, r, K, n) the candidates of the r intermediate layers of the leg that leaves
           every tour position.
    task_ok: (P, M, K) and inter_ok: (P, M, r, K): usable (free, and on the point).
    """

    task: jax.Array
    inter: jax.Array
    task_ok: jax.Array
    inter_ok: jax.Array


def _task_layer(key, problem: Problem, own, target, fresh, sigma, local: int):
    """(K, n) candidates at one task point (2,): `own` (n,), `local` neighbours of it, then
    `fresh` (F, n) starts (`cluster.coherent_starts`), all landed on the point in one IK batch
    (`solve_onto`); and (K,) their misses."""
    key_local, key_flip = jax.random.split(key)
    n = own.shape[0]
    moved = own + sigma * jax.random.normal(key_local, (local, n), own.dtype)
    flip = jax.random.bernoulli(key_flip, 0.5, (local,))
    moved = moved.at[:, -1].set(jnp.where(flip, -moved[:, -1], moved[:, -1]))
    starts = jnp.concatenate([own[None], in_limits(problem, moved), fresh])
    configs, miss = solve_onto(problem, starts, target[None, :])
    # the incumbent as it is when its tip is on the point (so that its certified path stays
    # certified, and bounds the round), else with its last two joints re-solved onto it
    own_miss = jnp.linalg.norm(kinematics.tip(own, problem.link_lengths, problem.base) - target)
    on = own_miss <= 10 * REACH_TOLERANCE
    configs = configs.at[0].set(jnp.where(on, own, configs[0]))
    return configs, miss.at[0].set(jnp.where(on, own_miss, miss[0]))


def _inter_layer(key, problem: Problem, own, sigma, k: int, local: int):
    """(K, n) intermediate candidates: `own` (n,), `local` neighbours of it, the rest uniform."""
    key_local, key_fresh = jax.random.split(key)
    n = own.shape[0]
    lo, hi = problem.joint_lo, problem.joint_hi
    near = in_limits(problem, own + sigma * jax.random.normal(key_local, (local, n), own.dtype))
    fresh = jax.random.uniform(key_fresh, (k - 1 - local, n), own.dtype, lo, hi)
    return jnp.concatenate([own[None], near, fresh])


def layers(
    key,
    problem: Problem,
    obs,
    tour,
    task,
    inter,
    sigma,
    k: int,
    local: int,
    projection: Projection,
) -> Layers:
    """The Layers around P incumbents: tour (P, M), task (P, M, n) and inter (P, M, r, n) in
    tour order, sigma (P,) rad, k nodes a layer of which `local` neighbours, the fresh task
    nodes moved toward their points by `projection`. One IK batch and one clearance batch: a
    program that compiles each once."""
    p, m, r = inter.shape[0], inter.shape[1], inter.shape[2]
    key_t, key_i = jax.random.split(key)
    targets = problem.tasks[tour]  # (P, M, 2)
    keys_t = jax.random.split(key_t, (p, m))
    keys_i = jax.random.split(key_i, (p, m, r))
    sig_t = jnp.broadcast_to(sigma[:, None], (p, m))
    sig_i = jnp.broadcast_to(sigma[:, None, None], (p, m, r))

    # fresh task candidates that belong together: candidate j of every task point is the
    # projection of one random configuration (`cluster.coherent_starts`), so that a whole
    # cycle in another posture basin is in the graph, not only single nodes of it
    keys_c = jax.random.split(jax.random.fold_in(key, 1), p)
    fresh = jax.vmap(lambda kk, tg: coherent_starts(kk, problem, tg, k - 1 - local, projection))(
        keys_c, targets
    )

    def task_one(kk, own, target, fr, sg):
        return _task_layer(kk, problem, own, target, fr, sg, local)

    def inter_one(kk, own, sg):
        return _inter_layer(kk, problem, own, sg, k, local)

    task_c, miss = jax.vmap(jax.vmap(task_one))(keys_t, task, targets, fresh, sig_t)
    inter_c = jax.vmap(jax.vmap(jax.vmap(inter_one)))(keys_i, inter, sig_i)
    n = task_c.shape[-1]
    free = roadmap_lib.free_mask(
        problem, obs, jnp.concatenate([task_c.reshape(-1, n), inter_c.reshape(-1, n)])
    )
    task_ok = (miss <= 10 * REACH_TOLERANCE) & free[: miss.size].reshape(miss.shape)
    return Layers(task_c, inter_c, task_ok, free[miss.size :].reshape(inter_c.shape[:-1]))


# once a round, compiled at LLVM's level 1: at Scene III's size it compiles in 10.5 s (the
# IK, its projections and the clearance of every node), at level 3 in 44 s; it runs in 0.04 s
_layers_jit = programs.jit(layers, static_argnums=(7, 8, 9), once=True)


def layer_pairs(r: int) -> list[tuple[int, int]]:
    """The (from, to) layer pairs of a leg's edges: its layers are 0 (the task it leaves),
    1..r (its intermediates) and r + 1 (the next task), and an edge goes forward, skipping any
    intermediate layers."""
    return list(itertools.combinations(range(r + 2), 2))


def leg_nodes(lay: Layers):
    """(P, M, r + 2, K, n) every leg's layers in order, and (P, M, r + 2, K) usable."""
    nxt = lambda x: np.roll(x, -1, axis=1)  # noqa: E731  the task after every tour position
    task, ok_t = np.asarray(lay.task), np.asarray(lay.task_ok)
    nodes = np.concatenate([task[:, :, None], np.asarray(lay.inter), nxt(task)[:, :, None]], 2)
    ok = np.concatenate([ok_t[:, :, None], np.asarray(lay.inter_ok), nxt(ok_t)[:, :, None]], 2)
    return nodes, ok


def edge_ends(lay: Layers):
    """The moves of every leg's edges: (P, M, B, K, K, n) from and to, B =
    len(layer_pairs(r)), and (P, M, B, K, K) whether both ends are usable."""
    nodes, ok = leg_nodes(lay)
    pairs = layer_pairs(nodes.shape[2] - 2)
    src = np.stack([nodes[:, :, a] for a, _ in pairs], 2)  # (P, M, B, K, n)
    dst = np.stack([nodes[:, :, b] for _, b in pairs], 2)
    usable = np.stack([ok[:, :, a, :, None] & ok[:, :, b, None, :] for a, b in pairs], 2)
    n = src.shape[-1]
    a = np.broadcast_to(src[..., :, None, :], usable.shape + (n,))
    b = np.broadcast_to(dst[..., None, :, :], usable.shape + (n,))
    return a, b, usable


class LegDP(NamedTuple):
    """The fastest paths through one leg's layers. table: (K, K) from every node of layer 0 to
    every node of layer r + 1; back: (r + 2, K, K, 2) int32, for (start, node of layer q), the
    (layer, node) before it; dist: (r + 2, K, K), from every start to every node of layer q
    (dist[0] the min-plus identity, dist[r + 1] the table)."""

    table: jax.Array
    back: jax.Array
    dist: jax.Array


def _identity(k: int) -> jax.Array:
    return jnp.where(jnp.eye(k, dtype=bool), 0.0, jnp.inf)


def min_plus(a, b) -> jax.Array:
    """(X, Z) = min_y a[x, y] + b[y, z]: `roadmap.min_plus` in one block (K rows are few)."""
    return roadmap_lib.min_plus(a, b, a.shape[0])


def leg_dp(w, r: int) -> LegDP:
    """The LegDP of one leg: w (B, K, K) the edge times of `layer_pairs(r)`."""
    k = w.shape[-1]
    index = {pair: i for i, pair in enumerate(layer_pairs(r))}
    zeros = jnp.zeros((k, k), jnp.int32)
    dist, from_layer, from_node = [_identity(k)], [zeros], [zeros]
    for q in range(1, r + 2):
        best, layer, node = jnp.full((k, k), jnp.inf), zeros, zeros
        for p in range(q):
            total = dist[p][:, :, None] + w[index[(p, q)]][None]
            t, arg = jnp.min(total, axis=1), jnp.argmin(total, axis=1).astype(jnp.int32)
            better = t < best
            best = jnp.where(better, t, best)
            layer, node = jnp.where(better, p, layer), jnp.where(better, arg, node)
        dist.append(best)
        from_layer.append(layer)
        from_node.append(node)
    back = jnp.stack([jnp.stack(from_layer), jnp.stack(from_node)], axis=-1)
    return LegDP(dist[-1], back, jnp.stack(dist))


def leg_path(back, start: int, end: int) -> list[tuple[int, int]]:
    """The (layer, node) sequence of the fastest path start -> end (`leg_dp`'s back; host)."""
    back = np.asarray(back)
    r1 = back.shape[0] - 1
    path = [(r1, end)]
    while path[-1][0]:
        layer, node = path[-1]
        p, prev = back[layer, start, node]
        path.append((int(p), int(prev)))
    return path[::-1]


def cycle_dp(legs):
    """The fastest cycle through M legs (M, K, K) (leg i from tour position i to i + 1) from
    every start. Returns ((K,) times, (K, M) int32 the node of every tour position), start s
    in row s. The legs are a scan, not a Python loop, so the program is one size for every M."""
    k = legs.shape[1]

    def forward(f, leg):
        total = f[:, :, None] + leg[None]
        return jnp.min(total, axis=1), jnp.argmin(total, axis=1).astype(jnp.int32)

    f, back = jax.lax.scan(forward, legs[0], legs[1:])  # back[i - 1]: position i's best node
    starts = jnp.arange(k, dtype=jnp.int32)

    def backward(node, b):
        node = b[starts, node]
        return node, node

    _, cols = jax.lax.scan(backward, starts, back, reverse=True)
    return jnp.diagonal(f), jnp.concatenate([starts[None], cols]).T


def cycles(w, r: int):
    """cycle_dp of the legs w (M, B, K, K) (`leg_dp` of each)."""
    return cycle_dp(jax.vmap(lambda x: leg_dp(x, r).table)(w))


def _around(tables) -> jax.Array:
    """(M, K, K): around[i] (node at position i + 1, node at position i) the fastest rest of
    the cycle after leg i, the legs tables (M, K, K) i + 1, ..., i + M - 1 (mod M) in turn."""
    m, k, _ = tables.shape

    def one(i):
        def step(acc, j):
            return min_plus(acc, tables[(i + j) % m]), None

        return jax.lax.scan(step, _identity(k), jnp.arange(1, m))[0]

    return jax.vmap(one)(jnp.arange(m))


def _leg_bounds(w, dist, around, r: int) -> jax.Array:
    """(B, K, K) the through_bounds of one leg: w (B, K, K) its edges, dist (r + 2, K, K) its
    `LegDP.dist`, around (K, K) the rest of the cycle (`_around`)."""
    index = {pair: i for i, pair in enumerate(layer_pairs(r))}
    after = [None] * (r + 2)  # after[q]: (node of layer q, y) fastest to the leg's end
    after[r + 1] = _identity(w.shape[-1])
    for q in range(r, -1, -1):
        after[q] = jnp.min(
            jnp.stack([min_plus(w[index[(q, t)]], after[t]) for t in range(q + 1, r + 2)]),
            axis=0,
        )
    leg = [None] * len(index)
    for (p, q), e in index.items():
        closing = min_plus(after[q], around)  # (node of q, x)
        leg[e] = w[e] + min_plus(dist[p].T, closing.T)
    return jnp.stack(leg)


def through_bounds(w, r: int) -> jax.Array:
    """(M, B, K, K) s: for every edge of the legs w (M, B, K, K), the fastest cycle through it
    (one node per layer, legs in order, the cycle closed), where the other edges cost w: with
    lower bounds in w, a lower bound of every cycle that uses the edge. Vmapped over the legs
    and scanned around the cycle, so that its program's size does not grow with M."""
    legs = jax.vmap(lambda x: leg_dp(x, r))(w)
    around = _around(legs.table)
    return jax.vmap(lambda x, d, a: _leg_bounds(x, d, a, r))(w, legs.dist, around)


# batched over P incumbents, r static
_leg_jit = programs.jit(leg_dp, static_argnums=1)
_cycles_batch = programs.jit(jax.vmap(cycles, in_axes=(0, None)), static_argnums=1)
_bounds_batch = programs.jit(jax.vmap(through_bounds, in_axes=(0, None)), static_argnums=1)


def fastest(w, r: int) -> np.ndarray:
    """(P,) the fastest cycle of every incumbent's legs w (P, M, B, K, K)."""
    return np.asarray(_cycles_batch(jnp.asarray(w, jnp.float32), r)[0]).min(axis=1)


def certify_graph(problem: Problem, obs, lay: Layers, samples):
    """(P, M, B, K, K) s: every incumbent's edges, certified times where they may matter.

    1. Every usable edge starts at its eq. 6 time, a lower bound of its certified time (that
       or inf); the incumbent's own path (slot 0 of every layer) is certified in full, and its
       time is an upper bound U of the graph's fastest certified cycle.
    2. An edge whose fastest cycle (`through_bounds`) is not below U cannot be in a cycle
       faster than U: it is dropped (inf) unchecked. The others are tried with samples[0]
       poses: those certified keep their time, those blocked are dropped.
    3. U becomes the fastest cycle of the edges certified so far, the bounds are taken again,
       and step 2 is repeated with each further pose count of `samples` on the edges still
       undecided; those left undecided after the last are dropped. Taking the bounds before
       every count matters where the incumbent is not certified (U infinite at first): the
       first cycles certified with few poses rule out most of the graph before the many-pose
       counts.
    Every dropped edge is then provably in no cycle faster than the graph's fastest certified
    one, so the DP on the result is exact over the whole graph."""
    a, b, usable = edge_ends(lay)
    r = lay.inter.shape[2]
    bound = np.where(usable, np.asarray(roadmap_lib.move_time(problem, a, b)), np.inf)
    own = np.zeros(usable.shape, bool)
    own[..., 0, 0] = True  # slot 0 to slot 0, every layer pair: the incumbent's path among them
    own &= usable
    w = bound.copy()
    state = np.where(usable, 0, 2)  # 0 undecided, 1 certified (w its time), 2 dropped
    idx = np.nonzero(own)
    w[idx] = roadmap_lib.certified_times(problem, obs, a[idx], b[idx], samples)
    state[idx] = np.where(np.isfinite(w[idx]), 1, 2)
    for count in samples:
        upper = fastest(np.where(state == 1, w, np.inf), r)
        lower = np.asarray(
            _bounds_batch(jnp.asarray(np.where(state == 2, np.inf, w), jnp.float32), r)
        )
        # below U beyond float32 rounding: an edge that can only tie the best is not needed
        useful = (state == 0) & (lower < upper[:, None, None, None, None] * (1 - 1e-6))
        state[(state == 0) & ~useful] = 2
        idx = np.nonzero(useful)
        if not len(idx[0]):
            break
        got, blocked = roadmap_lib.certify_once(problem, obs, a[idx], b[idx], count)
        state[idx] = np.where(np.isfinite(got), 1, np.where(blocked, 2, 0))
    return np.where(state == 1, w, np.inf).astype(np.float32)


def plan_of_cycle(nodes, w, picks, continuous: bool, velocity):
    """(task (M, n), inter (M, r, n)) in tour order of the cycle `picks` (M,) through one
    incumbent's graph: nodes (M, r + 2, K, n), w (M, B, K, K); every leg's path filled to r
    intermediates (`legs.fill`)."""
    m, r = nodes.shape[0], nodes.shape[1] - 2
    task = np.stack([nodes[i, 0, picks[i]] for i in range(m)]).astype(np.float64)
    inter = []
    for i in range(m):
        path = leg_path(_leg_jit(jnp.asarray(w[i]), r).back, int(picks[i]), int(picks[(i + 1) % m]))
        configs = np.stack([nodes[i, layer, node] for layer, node in path]).astype(np.float64)
        inter.append(legs_lib.fill(continuous, configs, r, velocity))
    return task, np.stack(inter)


class Descent(NamedTuple):
    """task (P, M, n), inter (P, M, r, n) in tour order and times (P,) s of the best certified
    cycle found for each incumbent (inf, and the incumbent's own configurations, where no
    round found one); rounds_improved (P,) how many rounds found a faster one."""

    task: np.ndarray
    inter: np.ndarray
    times: np.ndarray
    rounds_improved: np.ndarray


def descend(key, problem: Problem, obs, tour, task, inter, ds: DescentSettings) -> Descent:
    """`ds.rounds` rounds of the layered DP around P incumbents: tour (P, M), task (P, M, n)
    and inter (P, M, r, n) in tour order. After a round an incumbent becomes its graph's
    fastest certified cycle when that is faster than its best so far; otherwise its sigma
    shrinks by ds.shrink."""
    tour = jnp.asarray(tour, jnp.int32)
    task, inter = np.array(task, np.float32), np.array(inter, np.float32)
    p, r = task.shape[0], inter.shape[2]
    times = np.full(p, np.inf)
    sigma = np.full(p, ds.sigma, np.float32)
    improved = np.zeros(p, int)
    velocity = np.asarray(problem.joint_velocity, np.float64)
    continuous = bool(problem.continuous)
    for round_ in range(ds.rounds):
        lay = _layers_jit(
            jax.random.fold_in(key, round_),
            problem,
            obs,
            tour,
            jnp.asarray(task),
            jnp.asarray(inter),
            jnp.asarray(sigma),
            ds.nodes,
            ds.local,
            ds.projection,
        )
        w = certify_graph(problem, obs, lay, ds.edge_samples)
        nodes, _ = leg_nodes(lay)
        cycle, picks = (np.asarray(x) for x in _cycles_batch(jnp.asarray(w), r))
        for i in range(p):
            t = float(cycle[i].min())
            if t < times[i] - 1e-6:
                times[i] = t
                best = picks[i, np.argmin(cycle[i])]
                task[i], inter[i] = plan_of_cycle(nodes[i], w[i], best, continuous, velocity)
                improved[i] += 1
            else:
                sigma[i] *= ds.shrink
    return Descent(task, inter, times, improved)
