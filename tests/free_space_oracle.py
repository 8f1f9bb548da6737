"""The best plan of an obstacle-free scene, found in NumPy and SciPy with none of jaxbump's code.

In free space the straight joint-space move is the fastest between two configurations (eq. 6 is
a weighted max-norm, so any detour through intermediates takes at least as long), and a plan's
cycle time is the sum over the tour of max_j |dtheta_j| / v_j between task configurations. The
search: for every task, configurations with the tip on the point (the proximal joints on a grid
or drawn at random, the last two solved by the law of cosines, both elbow branches), the
cheapest cycle through one configuration a task for every tour by min-plus matrix products, and
then the proximal joints of the best few cycles polished by Powell's method (SciPy). Its value
is an upper bound on the optimum (a plan it has), close to it at these sizes.
"""

from __future__ import annotations

import itertools

import numpy as np
from scipy.optimize import minimize

TWO_PI = 2.0 * np.pi


def _last_two(base, links, proximal, target):
    """(B, 2, n) configurations: `proximal` (B, n - 2) with both IK branches of the last two
    links towards `target`, or NaN where it is out of their reach. Angles in [0, 2 pi)."""
    n = len(links)
    phi = np.cumsum(proximal, axis=-1)
    wrist = base + np.sum(
        links[: n - 2] * np.stack([np.cos(phi), np.sin(phi)], axis=-1).transpose(0, 2, 1), axis=-1
    )
    heading = phi[:, -1] if n > 2 else np.zeros(len(proximal))
    d = target - wrist
    r2 = np.sum(d * d, axis=-1)
    l1, l2 = links[-2], links[-1]
    cos_e = (r2 - l1 * l1 - l2 * l2) / (2 * l1 * l2)
    out = np.full((len(proximal), 2, n), np.nan)
    ok = np.abs(cos_e) <= 1.0
    for b, sign in enumerate((1.0, -1.0)):
        elbow = sign * np.arccos(np.clip(cos_e, -1.0, 1.0))
        shoulder = np.arctan2(d[:, 1], d[:, 0]) - np.arctan2(
            l2 * np.sin(elbow), l1 + l2 * np.cos(elbow)
        )
        q = np.concatenate([proximal, (shoulder - heading)[:, None], elbow[:, None]], axis=-1)
        out[:, b] = np.where(ok[:, None], np.mod(q, TWO_PI), np.nan)
    return out


def _stretched(base, links, target, first):
    """(B, n - 2) proximal angles that put the last two links straight (elbow 0) or folded
    (elbow pi) towards `target`: the last proximal angle solved, the others (B, n - 3) given.
    Optimal plans often sit there, where the elbow angle is steepest in the other joints."""
    n = len(links)
    phi = np.cumsum(first, axis=-1) if first.shape[1] else np.zeros((len(first), 0))
    head = base + (
        np.sum(links[: n - 3] * np.stack([np.cos(phi), np.sin(phi)], -1).transpose(0, 2, 1), -1)
        if first.shape[1]
        else np.zeros((len(first), 2))
    )
    prev = phi[:, -1] if first.shape[1] else np.zeros(len(first))
    out = []
    a = links[n - 3]  # the last proximal link, from `head`
    for reach in (links[-2] + links[-1], abs(links[-2] - links[-1])):
        d = target - head
        dist = np.linalg.norm(d, axis=-1)
        cos_t = (a * a + dist * dist - reach * reach) / (2 * a * dist)
        ok = np.abs(cos_t) <= 1.0
        for sign in (1.0, -1.0):
            ang = np.arctan2(d[:, 1], d[:, 0]) + sign * np.arccos(np.clip(cos_t, -1, 1))
            rows = np.concatenate([first, (ang - prev)[:, None]], axis=-1)
            out.append(np.mod(rows[ok], TWO_PI))
    return np.concatenate(out)


def _both_ends(q, eps=1e-9):
    """The configurations again with every angle at 0 also at 2 pi (both ends of the limits
    [0, 2 pi] are the same pose but not the same joint position)."""
    rows = [q]
    for j in range(q.shape[1]):
        at0 = q[:, j] < eps
        if at0.any():
            r = q[at0].copy()
            r[:, j] = TWO_PI
            rows.append(r)
    return np.concatenate(rows)


def _candidates(base, links, target, rng, count):
    n = len(links)
    if n == 3:
        proximal = np.linspace(0.0, TWO_PI, count, endpoint=False)[:, None]
        first = np.zeros((1, 0))
    else:
        proximal = rng.uniform(0.0, TWO_PI, (count, n - 2))
        first = rng.uniform(0.0, TWO_PI, (count, n - 3))
    proximal = np.concatenate([proximal, _stretched(base, links, target, first)])
    q = _last_two(base, links, proximal, target).reshape(-1, n)
    q = q[~np.isnan(q).any(axis=1)]
    q[:, -1] = np.where(np.abs(q[:, -1]) < 1e-9, 0.0, q[:, -1])
    q[:, -1] = np.where(np.abs(q[:, -1] - TWO_PI) < 1e-9, 0.0, q[:, -1])
    return _both_ends(q)


def _leg(a, b, velocity):
    """(A, B) seconds of the straight moves between every pair (limited joints: no wrap)."""
    return np.max(np.abs(a[:, None, :] - b[None, :, :]) / velocity, axis=-1)


def _min_plus(x, y, block=64):
    out = np.empty((x.shape[0], y.shape[1]))
    for i in range(0, x.shape[0], block):
        out[i : i + block] = np.min(x[i : i + block, :, None] + y[None, :, :], axis=1)
    return out


def cycle_time(configs, velocity) -> float:
    """Seconds of the closed straight-line motion through `configs` (M, n) in order."""
    delta = np.roll(configs, -1, axis=0) - configs
    return float(np.sum(np.max(np.abs(delta) / velocity, axis=1)))


def best_plan(base, links, velocity, tasks, *, count=360, seed=0):
    """(cycle time s, tour 0-based, (M, n) task configurations) of the best plan found."""
    base, links, velocity = (np.asarray(x, float) for x in (base, links, velocity))
    rng = np.random.default_rng(seed)
    cands = [_candidates(base, links, np.asarray(t, float), rng, count) for t in tasks]
    m = len(tasks)
    best = (np.inf, None, None)
    for rest in itertools.permutations(range(1, m)):
        if m > 2 and rest[0] > rest[-1]:
            continue  # each cycle once: a tour and its reverse cost the same
        tour = (0, *rest)
        legs = [_leg(cands[tour[i]], cands[tour[(i + 1) % m]], velocity) for i in range(m)]
        acc = legs[0]
        for leg in legs[1:]:
            acc = _min_plus(acc, leg)
        start = int(np.argmin(np.diag(acc)))
        if acc[start, start] < best[0]:
            picks = [start]
            for i in range(m - 1):  # back out the choice, leg by leg
                tail = legs[i + 1 :]
                to_start = legs[-1][:, start] if i == m - 2 else None
                if to_start is not None:
                    picks.append(int(np.argmin(legs[i][picks[-1]] + to_start)))
                else:
                    rem = tail[0]
                    for leg in tail[1:]:
                        rem = _min_plus(rem, leg)
                    picks.append(int(np.argmin(legs[i][picks[-1]] + rem[:, start])))
            configs = np.stack([cands[t][p] for t, p in zip(tour, picks, strict=True)])
            best = (cycle_time(configs, velocity), tour, configs)
    return _polish(base, links, velocity, tasks, *best)


def _polish(base, links, velocity, tasks, value, tour, configs):
    """Powell's method on the proximal joints of every task configuration (the elbow branch of
    each kept), the last two re-solved: a plan at least as fast."""
    n = len(links)
    branch = [0 if np.sin(c[-1]) >= 0 else 1 for c in configs]  # elbow in (0, pi) is branch 0

    def plan(x):
        prox = x.reshape(len(tour), n - 2)
        rows = []
        for k, t in enumerate(tour):
            q = _last_two(base, links, prox[k : k + 1], np.asarray(tasks[t], float))[0, branch[k]]
            rows.append(q)
        return np.stack(rows)

    def cost(x):
        c = plan(x)
        return 1e9 if np.isnan(c).any() else cycle_time(c, velocity)  # out of reach: a wall

    x0 = configs[:, : n - 2].reshape(-1)
    done = minimize(cost, x0, method="Powell", options={"xtol": 1e-7, "ftol": 1e-10})
    if done.fun < value:
        return float(done.fun), tour, plan(done.x)
    return value, tour, configs
