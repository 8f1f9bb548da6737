"""The exact checker (`jaxbump.verify`): a whole motion against the polygons, in float64.

The bump surface is the optimizer's view of the obstacles; this module is the truth that every
result reports. It never looks at the surface. Every move between successive configurations is
the straight line in joint space (the shorter way round for continuous joints). At a pose every
link is tested, as a segment (or a capsule of the scene's link_width), against every obstacle
polygon and the workspace walls, exactly.

Between poses the check is certified, not sampled. Along a move with joint displacement dtheta
no point of the arm moves more than S = sum_j |dtheta_j| R_j per unit of the move's fraction
(R_j: the length of the links from joint j outward), and the clearance is 1-Lipschitz in the
arm's points, so over an interval of the move whose ends have clearances c_a and c_b the
clearance is at least (c_a + c_b - S h) / 2, h the interval's length (conservative advancement,
as FCL's continuous collision check does it). The move is first sampled so that no arm point
moves more than `resolution` between samples; every interval whose bound does not clear the
required clearance, and neither of whose ends penetrates (that interval is proven to collide),
is halved, in one vectorized batch per round, until it does or until the arm moves less than
`tolerance` across it. The certified clearance is the least bound over all
intervals: a proven lower bound on the clearance over the whole continuum of the motion.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from typing import NamedTuple

import numpy as np

from jaxbump.world import geometry
from jaxbump.world.scene import Scene

_CHUNK = 4096  # sample configurations per batch of segment tests
# From `resolution` down to `tolerance` of arm motion is log2(resolution / tolerance) rounds of
# halving (about 8 at the defaults). The interval count is capped so that a tolerance far below
# the resolution cannot make the work explode: refinement stops there, and the bound over the
# intervals is still a proven one, only a looser one.
_MAX_INTERVALS = 1 << 17
_DEPTH_POINTS = 65  # points per link used to measure penetration depth (collision is exact)
LIMIT_TOLERANCE = 1e-6  # rad: float32 storage of a clipped angle may pass a limit by an ulp
# A plan puts its tip on a task point when it misses it by at most this fraction of the
# workspace size (the quality benchmarks' "ok"; IK repair lands within about 1e-6 of it).
POSITION_TOLERANCE = 1e-3


class SolutionError(ValueError):
    """A solution (or result file) that cannot be checked: wrong shapes, not a permutation."""


@dataclasses.dataclass(frozen=True)
class Verification:
    """What the exact check found.

    collision_free:          the certified clearance is above the required clearance: no link
                             comes closer than that to an obstacle or a wall anywhere along the
                             motion (status "free").
    status:                  "free"; "touching" when no pose tested penetrates deeper than
                             `tolerance` but the clearance cannot be proven above the required
                             one (the motion comes within `tolerance` of an obstacle, or closer
                             than the required clearance); "collides" when a pose tested
                             penetrates an obstacle, or leaves the workspace, by more than
                             `tolerance`. Only "free" is collision-free.
    min_clearance:           world units; the smallest clearance of the poses tested (link, or
                             capsule surface when link_width > 0, to an obstacle or wall),
                             negative when a link penetrates (minus the penetration depth). The
                             true minimum over the motion lies between certified_clearance and
                             this.
    certified_clearance:     world units; a proven lower bound on the clearance over the whole
                             continuous motion.
    required_clearance:      world units; the scene's [robot] clearance, 0 unless asked for.
    tolerance:               world units; the least arm motion across an interval of a move
                             that the check still halves.
    max_position_error:      world units, the largest tip miss over the task points.
    position_errors:         (M,) world units, the miss at each tour position.
    joint_limit_violations:  [(configuration index, joint, angle)] outside [lo, hi] (limited
                             joints only); configuration index k of the sequence of M (1 + r).
    worst_move:              index of the move (from configuration k to k + 1) with the
                             smallest clearance, and worst_fraction the fraction along it.
    num_samples:             poses tested.
    """

    collision_free: bool
    status: str
    min_clearance: float
    certified_clearance: float
    required_clearance: float
    tolerance: float
    max_position_error: float
    position_errors: tuple[float, ...]
    joint_limit_violations: tuple[tuple[int, int, float], ...]
    worst_move: int
    worst_fraction: float
    num_samples: int

    def as_dict(self) -> dict:
        return dataclasses.asdict(self)


def solution_arrays(scene: Scene, solution):
    """(tour 0-based (M,), task_configs (M, n), intermediate_configs (M, r, n)) as float64.

    `solution` is a Plan (0-based tour), a Result, or a mapping with the result file's keys
    (1-based tour). Raises SolutionError if it does not fit the scene.
    """
    if isinstance(solution, Mapping):
        try:
            tour = np.asarray(solution["tour"]) - 1
            task = solution["task_configs"]
            inter = solution["intermediate_configs"]
        except KeyError as err:
            raise SolutionError(f"missing key {err.args[0]!r}") from None
    elif hasattr(solution, "intermediate_configs") and hasattr(solution, "tour"):
        tour = np.asarray(solution.tour)
        if getattr(solution, "one_based", False):
            tour = tour - 1
        task, inter = solution.task_configs, solution.intermediate_configs
    else:
        raise SolutionError(f"cannot read a solution from {type(solution).__name__}")
    m, n, r = scene.num_tasks, scene.num_joints, scene.intermediate
    try:
        tour_f = np.asarray(tour, float)
        task = np.asarray(task, float)
        inter = np.asarray(inter, float)
    except (TypeError, ValueError):
        raise SolutionError("tour and configurations must be numeric arrays") from None
    if tour_f.shape != (m,) or not np.all(tour_f == np.round(tour_f)):
        raise SolutionError(f"tour must be {m} integer task ids, got shape {tour_f.shape}")
    tour = tour_f.astype(int)
    if sorted(tour.tolist()) != list(range(m)):
        raise SolutionError(f"tour must visit every task id 1..{m} exactly once")
    if task.shape != (m, n):
        raise SolutionError(f"task_configs must be {m} x {n}, got shape {task.shape}")
    if inter.size == 0 and r == 0:
        inter = np.zeros((m, 0, n))
    if inter.shape != (m, r, n):
        raise SolutionError(f"intermediate_configs must be {m} x {r} x {n}, got {inter.shape}")
    if not (np.all(np.isfinite(task)) and np.all(np.isfinite(inter))):
        raise SolutionError("configurations must be finite numbers")
    return tour, task, inter


def forward_kinematics(scene: Scene, theta) -> np.ndarray:
    """Joint positions (..., n + 1, 2), world units, float64 (eqs. 1-2)."""
    phi = np.cumsum(theta, axis=-1)
    steps = scene.link_lengths[:, None] * np.stack([np.cos(phi), np.sin(phi)], axis=-1)
    joints = scene.base + np.cumsum(steps, axis=-2)
    base = np.broadcast_to(scene.base, steps.shape[:-2] + (1, 2))
    return np.concatenate([base, joints], axis=-2)


def sequence(task, inter) -> np.ndarray:
    """Configurations in tour order, (M (1 + r), n)."""
    blocks = np.concatenate([task[:, None, :], inter], axis=1)
    return blocks.reshape(-1, task.shape[-1])


def move_deltas(scene: Scene, configs) -> np.ndarray:
    """(K, n) joint displacement of each move; the shorter way for continuous joints."""
    delta = np.roll(configs, -1, axis=0) - configs
    if scene.continuous:
        delta = np.mod(delta + math.pi, 2 * math.pi) - math.pi
    return delta


def sample_motion(scene: Scene, configs, resolution: float):
    """Dense samples of the closed motion: (T, n) configurations, (T,) move index, (T,) fraction.

    A joint-space step dtheta moves any arm point by at most sum_j |dtheta_j| R_j, R_j the total
    length of the links from joint j outward; steps are sized so that this is <= resolution.
    """
    delta = move_deltas(scene, configs)
    reach = np.cumsum(scene.link_lengths[::-1])[::-1]  # R_j
    sweep = np.abs(delta) @ reach
    steps = np.maximum(1, np.ceil(sweep / resolution)).astype(int)
    move = np.repeat(np.arange(len(configs)), steps)
    first = np.concatenate([[0], np.cumsum(steps)[:-1]])
    frac = (np.arange(len(move)) - first[move]) / steps[move]
    return configs[move] + frac[:, None] * delta[move], move, frac


def _link_clearance(scene: Scene, joints, measure_depth: bool = True) -> np.ndarray:
    """Signed clearance of every link at every sample, (T, n), world units (capsule surface).
    Without `measure_depth`, a link that enters an obstacle gets -half its width, not minus how
    deep: the sign alone, at a fraction of the cost."""
    a, b = joints[:, :-1], joints[:, 1:]
    half = 0.5 * scene.link_width
    lo, hi = scene.origin, scene.origin + scene.size
    # Walls: the square is convex, so a segment's nearest approach to its boundary (from inside)
    # is at an endpoint; outside, the endpoint's depth is how far the link leaves the cell.
    wall = np.minimum(np.minimum(a - lo, hi - a).min(-1), np.minimum(b - lo, hi - b).min(-1))
    clearance = wall - half
    for poly in scene.obstacles:
        start, end = geometry.polygon_edges(poly)
        dist = geometry.segment_segment_distance(a[..., None, :], b[..., None, :], start, end).min(
            -1
        )
        inside = geometry.point_in_polygon(a, poly)  # an endpoint inside, no edge crossed
        dist = np.where(inside, 0.0, dist)
        hit = dist == 0.0
        if measure_depth and np.any(hit):
            t = np.linspace(0.0, 1.0, _DEPTH_POINTS)[:, None]
            pa, pb = a[hit][:, None, :], b[hit][:, None, :]
            pts = pa + t * (pb - pa)  # (H, P, 2)
            depth = np.where(
                geometry.point_in_polygon(pts, poly),
                geometry.polygon_boundary_distance(pts, poly),
                0.0,
            ).max(-1)
            dist = dist.copy()
            dist[hit] = -depth
        clearance = np.minimum(clearance, dist - half)
    return clearance


def configuration_clearance(scene: Scene, configs) -> np.ndarray:
    """Signed clearance (world units) of static configurations (..., n): min over links."""
    configs = np.asarray(configs, float)
    flat = configs.reshape(-1, configs.shape[-1])
    clearance = _link_clearance(scene, forward_kinematics(scene, flat)).min(-1)
    return clearance.reshape(configs.shape[:-1])


def arm_sweep(scene: Scene, delta) -> np.ndarray:
    """(K,) world units: the most any arm point moves over each move of `delta` (K, n), the
    bound sum_j |dtheta_j| R_j (R_j the length of the links from joint j outward)."""
    reach = np.cumsum(scene.link_lengths[::-1])[::-1]
    return np.abs(delta) @ reach


def _clearances(scene: Scene, poses, depth: bool = True) -> np.ndarray:
    """(T,) signed clearance of each pose (T, n), in batches of _CHUNK."""
    out = np.empty(len(poses))
    for start in range(0, len(poses), _CHUNK):
        joints = forward_kinematics(scene, poses[start : start + _CHUNK])
        out[start : start + _CHUNK] = _link_clearance(scene, joints, depth).min(-1)
    return out


def may_be_free(scene: Scene, solution, resolution: float | None = None) -> bool:
    """False when a pose of `verify`'s first sampling (same resolution) does not clear the
    required clearance, so that `verify` cannot find the motion free: a cheap first test for a
    caller that only needs to skip colliding plans (`jaxbump.search.pool.choose`). True says
    nothing: `verify` decides."""
    _, task, inter = solution_arrays(scene, solution)
    configs = sequence(task, inter)
    resolution = 0.002 * scene.size if resolution is None else float(resolution)
    poses, _, _ = sample_motion(scene, configs, resolution)
    return bool(_clearances(scene, poses, depth=False).min() > scene.clearance)


class _Intervals(NamedTuple):
    """Intervals of the moves, one row each: move index, end fractions, end clearances."""

    move: np.ndarray  # (I,) int
    lo: np.ndarray  # (I,) fraction of the move at the interval's start
    hi: np.ndarray  # (I,) and at its end
    c_lo: np.ndarray  # (I,) world units, clearance there
    c_hi: np.ndarray


def _bound(iv: _Intervals, sweep) -> np.ndarray:
    """(I,) world units: the proven least clearance over each interval (the two ends' cones)."""
    return 0.5 * (iv.c_lo + iv.c_hi - sweep[iv.move] * (iv.hi - iv.lo))


def certify(scene: Scene, configs, *, resolution: float, tolerance: float, required: float = 0.0):
    """Conservative advancement over the closed motion through `configs` (K, n).

    Returns (intervals, the pose samples: (T,) move, (T,) fraction, (T,) clearance): every
    interval's bound (`_bound`) clears `required` unless the arm moves at most `tolerance`
    across it; the samples are every pose tested, the configurations themselves first.
    """
    delta = move_deltas(scene, configs)
    sweep = arm_sweep(scene, delta)
    _, move, frac = sample_motion(scene, configs, resolution)
    c = _clearances(scene, configs[move] + frac[:, None] * delta[move])
    # the end of move k is configuration k + 1: its clearance is that of move k + 1's first pose
    firsts = np.flatnonzero(frac == 0.0)
    c_next = np.roll(c[firsts], -1)
    last = np.append(move[1:] != move[:-1], True)
    iv = _Intervals(
        move=move,
        lo=frac,
        hi=np.where(last, 1.0, np.append(frac[1:], 1.0)),
        c_lo=c,
        c_hi=np.where(last, c_next[move], np.append(c[1:], 0.0)),
    )
    samples = [(move, frac, c)]
    while True:
        # An interval with a penetrating end is proven to collide already: halving it would
        # only measure how deep, at a cost that grows with the overlap.
        split = (
            (_bound(iv, sweep) <= required)
            & (sweep[iv.move] * (iv.hi - iv.lo) > tolerance)
            & (np.minimum(iv.c_lo, iv.c_hi) >= -tolerance)
        )
        if not split.any() or len(iv.move) + int(split.sum()) > _MAX_INTERVALS:
            break
        s = _Intervals(*(x[split] for x in iv))
        mid = 0.5 * (s.lo + s.hi)
        c_mid = _clearances(scene, configs[s.move] + mid[:, None] * delta[s.move])
        samples.append((s.move, mid, c_mid))
        keep = _Intervals(*(x[~split] for x in iv))
        left = _Intervals(s.move, s.lo, mid, s.c_lo, c_mid)
        right = _Intervals(s.move, mid, s.hi, c_mid, s.c_hi)
        iv = _Intervals(*(np.concatenate(x) for x in zip(keep, left, right, strict=True)))
    move, frac, c = (np.concatenate(x) for x in zip(*samples, strict=True))
    return iv, sweep, (move, frac, c)


def verify(
    scene: Scene,
    solution,
    *,
    resolution: float | None = None,
    tolerance: float | None = None,
) -> Verification:
    """Check a solution's whole closed motion against the scene's polygons and walls, certified
    over the continuum of every move (see the module's docstring).

    Args:
      scene: the scene; its `clearance` is the clearance the motion must keep.
      solution: a Plan (0-based tour), a Result, or a mapping in the result file's layout.
      resolution: world units, the most any arm point moves between the first samples of a
        move; default 0.2% of the workspace size. It sets the work, not what is proven.
      tolerance: world units, the least arm motion across an interval that is still halved;
        default 1e-5 of the workspace size. A motion that cannot be certified with intervals
        this short is "touching", not "free".
    """
    tour, task, inter = solution_arrays(scene, solution)
    resolution = 0.002 * scene.size if resolution is None else float(resolution)
    tolerance = 1e-5 * scene.size if tolerance is None else float(tolerance)
    if not (resolution > 0 and tolerance > 0):
        raise ValueError(f"resolution and tolerance must be > 0, got {resolution}, {tolerance}")
    required = float(scene.clearance)
    configs = sequence(task, inter)
    iv, sweep, (move, frac, c) = certify(
        scene, configs, resolution=resolution, tolerance=tolerance, required=required
    )
    worst_at = int(np.argmin(c))
    worst = float(c[worst_at])
    certified = float(_bound(iv, sweep).min())
    if worst < -tolerance:
        status = "collides"
    elif certified > required:
        status = "free"
    else:
        status = "touching"
    tips = forward_kinematics(scene, task)[:, -1, :]
    errors = np.linalg.norm(tips - scene.tasks[tour], axis=-1)
    violations = []
    if not scene.continuous:
        lo, hi = scene.joint_limits[:, 0], scene.joint_limits[:, 1]
        bad = (configs < lo - LIMIT_TOLERANCE) | (configs > hi + LIMIT_TOLERANCE)
        violations = [(int(k), int(j), float(configs[k, j])) for k, j in np.argwhere(bad)]
    return Verification(
        collision_free=status == "free",
        status=status,
        min_clearance=worst,
        certified_clearance=certified,
        required_clearance=required,
        tolerance=tolerance,
        max_position_error=float(errors.max()),
        position_errors=tuple(float(e) for e in errors),
        joint_limit_violations=tuple(violations),
        worst_move=int(move[worst_at]),
        worst_fraction=float(frac[worst_at]),
        num_samples=len(c),
    )


def verdict(check: Verification) -> str:
    """What a check that is not free found, as a phrase for a one-line message."""
    where = f"move {check.worst_move + 1}, {check.worst_fraction:.3f} along it"
    if check.status == "collides":
        return f"collides (exact check: min clearance {check.min_clearance:.4g} at {where})"
    return (
        f"cannot be certified clear (exact check: certified clearance "
        f"{check.certified_clearance:.4g}, required {check.required_clearance:.4g}; min "
        f"clearance {check.min_clearance:.4g} at {where})"
    )


def missed_tasks(scene: Scene, solution, check: Verification) -> list[tuple[int, float]]:
    """(task id, 1-based, and its position error in world units) of every task point the
    solution misses by more than POSITION_TOLERANCE of the workspace size, in tour order."""
    tour, _, _ = solution_arrays(scene, solution)
    limit = POSITION_TOLERANCE * scene.size
    return [(int(t) + 1, e) for t, e in zip(tour, check.position_errors, strict=True) if e > limit]
