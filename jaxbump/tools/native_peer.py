"""The search objective as a hand-written native loop: numba, one chromosome per iteration,
`prange` over the population, `fastmath`, float32. It is the peer `jaxbump bench` measures the
compiled JAX batch against (`native_evaluations_per_s`, `speedup_vs_native`), and the tests
check that it equals the JAX search energy (tests/test_native_peer.py). `cycle_times` is the
same kind of peer for the second hot path, the cycle DP over the leg table
(jaxbump.search.tours.cycle_times).

Same chromosome (tour, task, inter; "paper" or "keyed" encoding, chromosome.py) and the same
terms as jaxbump/tools/numpy_peer.py: eqs. 5-9, plus the Flat of `motion_samples`
configurations inside every move, Flat and the motion samples weighted by
max(w2, w1 violation_price). The surface is evaluated per point the way a native programmer
would: the span's basis polynomials from a table (jaxbump.world.surface.basis_table, a table of
numbers like the control net, not the JAX evaluation), Horner's rule, and the (p + 1)(q + 1)
control heights. Needs the optional extra `bench` (numba).

    python -m jaxbump.tools.native_peer configs/scene3.toml --population 10000
"""

from __future__ import annotations

import argparse
import time

import numba
import numpy as np

from jaxbump.world.surface import basis_table, z_values  # the scene's numbers, not the objective

TWO_PI = 2.0 * np.pi
_F = np.float32


@numba.njit(fastmath=True, inline="always")
def _basis(table, x, out):
    """Span index and the degree + 1 basis values at x (clamped to [0, 1]) into `out`."""
    spans = table.shape[0]
    width = table.shape[1]
    if x < 0.0:
        x = 0.0
    if x > 1.0:
        x = 1.0
    scaled = x * spans
    span = int(np.floor(scaled))
    if span > spans - 1:
        span = spans - 1
    t = scaled - span
    for k in range(width):
        value = table[span, k, width - 1]
        for m in range(width - 2, -1, -1):
            value = value * t + table[span, k, m]
        out[k] = value
    return span


@numba.njit(fastmath=True)
def _config_flat(theta, base, lengths, link_t, control, table_u, table_v, wall, bu, bv):
    """Flat of one configuration (eq. 5): the mean of S_z over the link sample points."""
    n = lengths.shape[0]
    samples = link_t.shape[0]
    x0 = base[0]
    y0 = base[1]
    phi = _F(0.0)
    total = _F(0.0)
    for j in range(n):
        phi += theta[j]
        dx = lengths[j] * np.cos(phi)
        dy = lengths[j] * np.sin(phi)
        for s in range(samples):
            u = x0 + link_t[s] * dx
            v = y0 + link_t[s] * dy
            if u < 0.0 or u > 1.0 or v < 0.0 or v > 1.0:
                total += wall
                continue
            su = _basis(table_u, u, bu)
            sv = _basis(table_v, v, bv)
            height = _F(0.0)
            for a in range(bu.shape[0]):
                row = _F(0.0)
                for b in range(bv.shape[0]):
                    row += bv[b] * control[su + a, sv + b]
                height += bu[a] * row
            total += height
        x0 += dx
        y0 += dy
    return total / _F(n * samples)


@numba.njit(fastmath=True)
def _wrap(d, continuous):
    if continuous:
        return (d + np.pi) % TWO_PI - np.pi
    return d


@numba.njit(fastmath=True, inline="always")
def _decode_tasks(seq, tour, task, keyed, r, base, lengths, tasks):
    """Fill the task rows of `seq` (the configurations in tour order); returns D (eq. 8), the
    squared tip errors against the task points."""
    m, n = tour.shape[0], lengths.shape[0]
    d = _F(0.0)
    for pos in range(m):
        tid = tour[pos]
        src = tid if keyed else pos
        row = pos * (1 + r)
        for j in range(n):
            seq[row, j] = task[src, j]
        x = base[0]
        y = base[1]
        phi = _F(0.0)
        for j in range(n):
            phi += seq[row, j]
            x += lengths[j] * np.cos(phi)
            y += lengths[j] * np.sin(phi)
        d += (x - tasks[tid, 0]) ** 2 + (y - tasks[tid, 1]) ** 2
    return d


@numba.njit(fastmath=True, inline="always")
def _decode_intermediates(seq, tour, inter, keyed, r, continuous, lo, hi):
    """Fill the r intermediate rows after each task row of `seq`."""
    m, n = tour.shape[0], seq.shape[1]
    for pos in range(m):
        row = pos * (1 + r)
        nxt = ((pos + 1) % m) * (1 + r)
        src = tour[pos] if keyed else pos
        for q in range(r):
            for j in range(n):
                if keyed:  # offsets from the straight line between the two tasks
                    line = seq[row, j] + _F((q + 1) / (r + 1)) * _wrap(
                        seq[nxt, j] - seq[row, j], continuous
                    )
                    angle = line + inter[src, q, j]
                    if continuous:
                        angle = lo[j] + (angle - lo[j]) % TWO_PI
                    else:
                        angle = min(max(angle, lo[j]), hi[j])
                else:
                    angle = inter[src, q, j]
                seq[row + 1 + q, j] = angle


@numba.njit(parallel=True, fastmath=True)
def search_energies(
    tour,
    task,
    inter,
    keyed,
    motion_samples,
    w_flat,
    weights,
    continuous,
    lo,
    hi,
    base,
    lengths,
    velocity,
    tasks,
    link_t,
    control,
    table_u,
    table_v,
    wall,
):
    """(P,) search energies; lengths and points in the unit square, angles in radians."""
    pop, m = tour.shape
    n = lengths.shape[0]
    r = inter.shape[2]
    k_all = m * (1 + r)
    out = np.empty(pop, np.float32)
    for i in numba.prange(pop):
        seq = np.empty((k_all, n), np.float32)
        bu = np.empty(table_u.shape[1], np.float32)
        bv = np.empty(table_v.shape[1], np.float32)
        moved = np.empty(n, np.float32)
        d = _decode_tasks(seq, tour[i], task[i], keyed, r, base, lengths, tasks)
        _decode_intermediates(seq, tour[i], inter[i], keyed, r, continuous, lo, hi)
        tc = _F(0.0)
        flat = _F(0.0)
        motion = _F(0.0)
        for k in range(k_all):
            k1 = (k + 1) % k_all
            slowest = _F(0.0)
            for j in range(n):
                step = _wrap(seq[k1, j] - seq[k, j], continuous)
                slowest = max(slowest, abs(step) / velocity[j])
            tc += slowest
            flat += _config_flat(
                seq[k], base, lengths, link_t, control, table_u, table_v, wall, bu, bv
            )
            for s in range(motion_samples):
                frac = _F((s + 1) / (motion_samples + 1))
                for j in range(n):
                    moved[j] = seq[k, j] + frac * _wrap(seq[k1, j] - seq[k, j], continuous)
                motion += _config_flat(
                    moved, base, lengths, link_t, control, table_u, table_v, wall, bu, bv
                )
        energy = weights[0] * tc + weights[1] * flat + weights[2] * d
        value = energy + (w_flat - weights[1]) * flat + w_flat * motion
        out[i] = np.inf if np.isnan(value) else value
    return out


@numba.njit(parallel=True, fastmath=True)
def _cycle_times(leg_time, tours, k, out):
    n_tours, m = tours.shape
    for p in numba.prange(n_tours):
        acc = np.empty((k, k), _F)
        new = np.empty((k, k), _F)
        first = tours[p, 0]
        second = tours[p, 1]
        for i in range(k):
            for j in range(k):
                acc[i, j] = leg_time[first * k + i, second * k + j]
        for s in range(1, m - 1):
            u = tours[p, s]
            v = tours[p, s + 1]
            for i in range(k):
                for j in range(k):
                    new[i, j] = np.inf
                for l in range(k):
                    a = acc[i, l]
                    row = leg_time[u * k + l, v * k : v * k + k]  # contiguous: vectorised
                    for j in range(k):
                        new[i, j] = min(new[i, j], a + row[j])
            acc, new = new, acc
        last = tours[p, m - 1]
        best = _F(np.inf)
        for i in range(k):  # back to the start: only the diagonal of the last product
            for l in range(k):
                best = min(best, acc[i, l] + leg_time[last * k + l, first * k + i])
        out[p] = best


def cycle_times(leg_time, tours, k: int) -> np.ndarray:
    """(P,) float32: the cycle DP of jaxbump.search.tours.cycle_times (every start at once, the
    min-plus products of the tour's leg blocks, the last one's diagonal only), one tour per
    `prange` iteration, the i-l-j loop order that keeps the innermost loop on contiguous rows.
    `jaxbump bench` times the JAX decoder against it (`native_dp_tours_per_s`)."""
    tours = np.ascontiguousarray(tours, np.int32)
    if tours.ndim != 2 or tours.shape[1] < 2:
        raise ValueError(f"tours must be (P, M) with M >= 2, got shape {tours.shape}")
    out = np.empty(tours.shape[0], _F)
    _cycle_times(np.ascontiguousarray(leg_time, _F), tours, int(k), out)
    return out


class NativePeer:
    """The scene's arrays for `search_energies` (float32, unit square)."""

    def __init__(self, scene):
        f = lambda x: np.ascontiguousarray(np.asarray(x, np.float64).astype(_F))  # noqa: E731
        self.continuous = bool(scene.continuous)
        shape = np.shape(scene.link_lengths)
        lo = np.broadcast_to(np.asarray(scene.joint_limits)[:, 0], shape)
        hi = np.broadcast_to(np.asarray(scene.joint_limits)[:, 1], shape)
        self.lo, self.hi = f(lo), f(lo + TWO_PI if self.continuous else hi)
        self.base = f(scene.to_unit(scene.base))
        self.lengths = f(np.asarray(scene.link_lengths) / scene.size)
        self.velocity = f(np.broadcast_to(scene.joint_velocity, shape))
        self.tasks = f(scene.to_unit(scene.tasks))
        self.link_t = f((np.arange(scene.link_samples) + 0.5) / scene.link_samples)
        self.control = f(z_values(scene))
        self.table_u = f(basis_table(scene.grid, scene.degree[0]))
        self.table_v = f(basis_table(scene.grid, scene.degree[1]))
        self.weights = f(scene.weights)
        self.wall = _F(scene.obstacle_height)

    def search_energy(self, tour, task, inter, encoding="keyed", motion_samples=0, **kw):
        """(P,) float32 search energies of a population (leading axis P); `violation_price`
        as in chromosome.search_terms (0: the paper's w2)."""
        if encoding not in ("paper", "keyed"):
            raise ValueError(f"unknown encoding {encoding!r}")
        price = float(kw.pop("violation_price", 0.0))
        if kw:
            raise TypeError(f"unexpected arguments {sorted(kw)}")
        w = self.weights
        w_flat = _F(max(w[1], w[0] * _F(price)) if price else w[1])
        return search_energies(
            np.ascontiguousarray(tour, np.int32),
            np.ascontiguousarray(task, _F),
            np.ascontiguousarray(inter, _F),
            encoding == "keyed",
            int(motion_samples),
            w_flat,
            w,
            self.continuous,
            self.lo,
            self.hi,
            self.base,
            self.lengths,
            self.velocity,
            self.tasks,
            self.link_t,
            self.control,
            self.table_u,
            self.table_v,
            self.wall,
        )


def main():
    from jaxbump import load_scene
    from jaxbump.tools.numpy_peer import Peer, random_population

    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("scene")
    parser.add_argument("--population", type=int, default=10_000)
    parser.add_argument("--motion-samples", type=int, default=0)
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()
    scene = load_scene(args.scene)
    peer = NativePeer(scene)
    tour, task, inter = random_population(
        Peer(scene), args.population, scene.intermediate, "keyed"
    )  # the NumPy peer's chromosomes, so the two scripts time the same work
    start = time.perf_counter()
    peer.search_energy(tour[:2], task[:2], inter[:2], "keyed", args.motion_samples)
    compile_s = time.perf_counter() - start
    times = []
    for _ in range(args.repeats):
        start = time.perf_counter()
        peer.search_energy(tour, task, inter, "keyed", args.motion_samples)
        times.append(time.perf_counter() - start)
    print(
        f"native peer: {args.population / np.median(times):,.0f} evaluations/s (median of "
        f"{args.repeats}, {numba.get_num_threads()} threads), compile {compile_s:.1f} s"
    )


if __name__ == "__main__":
    main()
