"""The search objective written the way a NumPy user would write it: vectorized over the
population, no JAX. It is the peer `jaxbump bench` times against, and an oracle for the tests
(tests/test_numpy_peer.py checks that the JAX objective equals it on random chromosomes).

Same chromosome (tour, task, inter; "paper" or "keyed" encoding, chromosome.py), same terms (eqs.
5-9, plus the Flat of `motion_samples` configurations inside every move, weighted by w2, as
chromosome.search_energy adds). Written from the paper and docs/formats.md's conventions, not from
the JAX code: the B-spline basis is the Cox-de Boor triangle (The NURBS Book, A2.2) vectorized over
points, on the clamped uniform knot vector; lengths in world units, converted to the unit square
only where the surface is read and D is measured.

    python -m jaxbump.tools.numpy_peer configs/scene3.toml --population 10000
"""

from __future__ import annotations

import argparse
import time
from typing import NamedTuple

import numpy as np

from jaxbump.world.surface import z_values  # the rasterization of the obstacles, not the objective

TWO_PI = 2.0 * np.pi


class PeerTerms(NamedTuple):
    """(P,) arrays: the search energy and the eq. 9 terms of every individual."""

    search_energy: np.ndarray
    energy: np.ndarray
    cycle_time: np.ndarray
    flatness: np.ndarray
    position_error: np.ndarray


class Peer:
    """The scene's arrays in NumPy (float32 by default, like the JAX objective)."""

    def __init__(self, scene, dtype=np.float32):
        self.scene = scene
        self.dtype = np.dtype(dtype)
        f = lambda x: np.asarray(x, np.float64).astype(self.dtype)  # noqa: E731
        self.control = f(z_values(scene))
        self.degree = tuple(int(d) for d in scene.degree)
        self.origin, self.size = f(scene.origin), self.dtype.type(scene.size)
        self.base, self.lengths = f(scene.base), f(scene.link_lengths)
        self.tasks = f(scene.tasks)
        self.velocity = f(np.broadcast_to(scene.joint_velocity, self.lengths.shape))
        self.continuous = bool(scene.continuous)
        lo = np.broadcast_to(np.asarray(scene.joint_limits)[:, 0], self.lengths.shape)
        hi = np.broadcast_to(np.asarray(scene.joint_limits)[:, 1], self.lengths.shape)
        self.lo = f(lo)
        self.hi = f(lo + TWO_PI if self.continuous else hi)
        self.weights = f(scene.weights)
        self.wall = self.dtype.type(scene.obstacle_height)
        self.link_t = f((np.arange(scene.link_samples) + 0.5) / scene.link_samples)

    # ---- the bump surface (eq. 3) ----
    def _basis(self, x, degree, num_ctrl):
        """Span index s (K,) and the degree + 1 non-zero basis values (a list of (K,) arrays;
        entry k is N_{s + k}) at x, by the Cox-de Boor triangle on the clamped uniform knots
        t_i = clip((i - degree) / S, 0, 1), S = num_ctrl - degree spans."""
        spans = num_ctrl - degree
        x = np.clip(x, 0.0, 1.0)
        s = np.clip(np.floor(x * spans), 0, spans - 1).astype(self.dtype)
        knot = lambda k: np.clip((s + k) / spans, 0.0, 1.0)  # noqa: E731  t_{s + degree + k}
        values = [np.ones_like(x)]
        left, right = [None], [None]
        for j in range(1, degree + 1):
            left.append(x - knot(1 - j))
            right.append(knot(j) - x)
            saved = np.zeros_like(x)
            for r in range(j):
                temp = values[r] / (right[r + 1] + left[j - r])
                values[r] = saved + right[r + 1] * temp
                saved = left[j - r] * temp
            values.append(saved)
        return s.astype(np.int64), values

    def surface(self, u, v):
        """S_z at unit-square points u, v (any equal shapes), walls outside the square."""
        p, q = self.degree
        n_u, n_v = self.control.shape
        su, bu = self._basis(u.ravel(), p, n_u)
        sv, bv = self._basis(v.ravel(), q, n_v)
        flat = self.control.ravel()
        corner = su * n_v + sv
        height = np.zeros(su.shape, self.dtype)
        for a in range(p + 1):
            row = np.zeros(su.shape, self.dtype)
            for b in range(q + 1):
                row += bv[b] * flat[corner + (a * n_v + b)]
            height += bu[a] * row
        inside = (u >= 0) & (u <= 1) & (v >= 0) & (v <= 1)
        return np.where(inside, height.reshape(u.shape), self.wall)

    # ---- kinematics and the terms ----
    def joints(self, theta):
        """Joint positions (..., n + 1, 2), world units (eqs. 1-2)."""
        phi = np.cumsum(theta, axis=-1)
        steps = self.lengths[:, None] * np.stack([np.cos(phi), np.sin(phi)], axis=-1)
        out = np.concatenate([np.zeros(steps.shape[:-2] + (1, 2), self.dtype), steps], axis=-2)
        return self.base + np.cumsum(out, axis=-2)

    def config_flatness(self, theta):
        """Flat of each configuration (...,): the mean of S_z over the link sample points."""
        pts = self.joints(theta)
        a, b = pts[..., :-1, None, :], pts[..., 1:, None, :]
        samples = a + self.link_t[:, None] * (b - a)  # (..., n, L, 2)
        uv = (samples - self.origin) / self.size
        heights = self.surface(uv[..., 0], uv[..., 1])
        return heights.reshape(heights.shape[:-2] + (-1,)).mean(axis=-1)

    def _wrap_delta(self, d):
        return (d + np.pi) % TWO_PI - np.pi if self.continuous else d

    def decode(self, tour, task, inter, encoding):
        """(task configs (P, M, n), intermediates (P, M, r, n)) in tour order, radians."""
        if encoding == "paper":
            return task, inter
        if encoding != "keyed":
            raise ValueError(f"unknown encoding {encoding!r}")
        ordered = np.take_along_axis(task, tour[..., None], axis=1)
        delta = self._wrap_delta(np.roll(ordered, -1, axis=1) - ordered)
        r = inter.shape[-2]
        frac = (np.arange(1, r + 1, dtype=self.dtype) / (r + 1))[:, None]
        line = ordered[:, :, None, :] + frac * delta[:, :, None, :]
        angles = line + np.take_along_axis(inter, tour[..., None, None], axis=1)
        if self.continuous:
            angles = self.lo + np.mod(angles - self.lo, TWO_PI)
        else:
            angles = np.clip(angles, self.lo, self.hi)
        return ordered, angles

    def terms(
        self, tour, task, inter, encoding="keyed", motion_samples=0, violation_price=0.0
    ) -> PeerTerms:
        """Every individual's terms; arrays with a leading population axis P. With
        violation_price > 0 the search energy weighs Flat (and the motion samples) by
        max(w2, w1 violation_price) instead of w2 (eq. 9 itself is unchanged)."""
        tour = np.asarray(tour, np.int64)
        task = np.asarray(task, self.dtype)
        inter = np.asarray(inter, self.dtype)
        configs_at_tasks, inters = self.decode(tour, task, inter, encoding)
        pop, m, n = configs_at_tasks.shape
        seq = np.concatenate([configs_at_tasks[:, :, None, :], inters], axis=2).reshape(pop, -1, n)
        delta = self._wrap_delta(np.roll(seq, -1, axis=1) - seq)  # move k: config k -> k + 1
        tc = np.sum(np.max(np.abs(delta) / self.velocity, axis=-1), axis=-1)
        flat = self.config_flatness(seq).sum(axis=-1)
        tips = self.joints(configs_at_tasks)[..., -1, :]
        miss = (tips - self.tasks[tour]) / self.size
        d = np.sum(miss * miss, axis=(-2, -1))
        w = self.weights
        energy = w[0] * tc + w[1] * flat + w[2] * d
        w_flat = max(w[1], w[0] * self.dtype.type(violation_price)) if violation_price else w[1]
        search = energy + (w_flat - w[1]) * flat
        if motion_samples:
            frac = np.arange(1, motion_samples + 1, dtype=self.dtype) / (motion_samples + 1)
            inner = seq[:, None] + frac[None, :, None, None] * delta[:, None]
            search = search + w_flat * self.config_flatness(inner).sum(axis=(-2, -1))
        search = np.where(np.isnan(search), np.inf, search)
        return PeerTerms(search, energy, tc, flat, d)

    def search_energy(
        self, tour, task, inter, encoding="keyed", motion_samples=0, batch=1000, violation_price=0.0
    ):
        """(P,) search energies, computed `batch` individuals at a time (bounded memory)."""
        out = [
            self.terms(
                tour[i : i + batch],
                task[i : i + batch],
                inter[i : i + batch],
                encoding,
                motion_samples,
                violation_price,
            ).search_energy
            for i in range(0, len(tour), batch)
        ]
        return np.concatenate(out)


def random_population(peer: Peer, population: int, intermediate: int, encoding: str, seed=0):
    """Uniformly random chromosomes (tour, task, inter) as NumPy arrays."""
    rng = np.random.default_rng(seed)
    m, n = len(peer.tasks), len(peer.lengths)
    tour = np.argsort(rng.random((population, m)), axis=1).astype(np.int32)
    task = rng.uniform(peer.lo, peer.hi, (population, m, n)).astype(peer.dtype)
    if encoding == "keyed":
        half = 0.25 * (peer.hi - peer.lo)
        inter = rng.uniform(-half, half, (population, m, intermediate, n))
    else:
        inter = rng.uniform(peer.lo, peer.hi, (population, m, intermediate, n))
    return tour, task, inter.astype(peer.dtype)


def main():
    from jaxbump import load_scene

    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("scene")
    parser.add_argument("--population", type=int, default=10_000)
    parser.add_argument("--motion-samples", type=int, default=0)
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    scene = load_scene(args.scene)
    peer = Peer(scene)
    chroms = random_population(peer, args.population, scene.intermediate, "keyed")
    times = []
    for _ in range(args.repeats):
        t = time.perf_counter()
        peer.search_energy(*chroms, motion_samples=args.motion_samples)
        times.append(time.perf_counter() - t)
    print(
        f"numpy peer: {args.population / np.median(times):,.0f} evaluations/s (median of "
        f"{args.repeats})"
    )


if __name__ == "__main__":
    main()
