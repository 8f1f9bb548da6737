"""An independent collision check for tests: shapely polygons, none of jaxbump's geometry.

Every move of the closed motion (joint space straight line, the shorter way for continuous
joints) is sampled so that no joint angle changes by more than `max_step` radians between
samples; at every sample the arm is a shapely LineString (buffered by half the link width for
capsule links) and must not intersect any obstacle polygon and must stay inside the workspace.
"""

from __future__ import annotations

import numpy as np
import shapely


def arm_points(scene, theta) -> np.ndarray:
    """(T, n + 1, 2) joint positions, world units, for configurations (T, n)."""
    phi = np.cumsum(theta, axis=-1)
    steps = scene.link_lengths * np.stack([np.cos(phi), np.sin(phi)], axis=-1).transpose(0, 2, 1)
    joints = scene.base + np.cumsum(steps.transpose(0, 2, 1), axis=1)
    base = np.broadcast_to(scene.base, (len(theta), 1, 2))
    return np.concatenate([base, joints], axis=1)


def motion(scene, result: dict, max_step: float) -> np.ndarray:
    """(T, n) configurations along the closed motion of a result file's dict."""
    task = np.asarray(result["task_configs"], float)
    inter = np.asarray(result["intermediate_configs"], float)
    blocks = np.concatenate([task[:, None, :], inter], axis=1)
    seq = blocks.reshape(-1, task.shape[-1])
    nxt = np.roll(seq, -1, axis=0)
    delta = nxt - seq
    if scene.continuous:
        delta = (delta + np.pi) % (2 * np.pi) - np.pi
    out = []
    for a, d in zip(seq, delta, strict=True):
        k = max(1, int(np.ceil(np.max(np.abs(d)) / max_step)))
        out.append(a + np.linspace(0.0, 1.0, k, endpoint=False)[:, None] * d)
    return np.concatenate(out)


def collides(scene, result: dict, max_step: float = 2e-3) -> bool:
    """Whether any sample of the motion touches an obstacle or leaves the workspace."""
    pts = arm_points(scene, motion(scene, result, max_step))
    arms = shapely.linestrings(pts)
    if scene.link_width > 0:
        arms = shapely.buffer(arms, scene.link_width / 2)
    lo = scene.origin
    box = shapely.box(lo[0], lo[1], lo[0] + scene.size, lo[1] + scene.size)
    if not np.all(shapely.within(arms, box)):
        return True
    return any(np.any(shapely.intersects(arms, shapely.Polygon(p))) for p in scene.obstacles)


def swept_sector(base, radius: float, a0: float, a1: float, half_width: float, *, outer: bool):
    """The region a straight arm of length `radius` (all joints at 0 but the first) sweeps
    turning from angle a0 to a1 about `base`, grown by half_width (a capsule arm), as a shapely
    polygon. The arc is a polyline: through points on the circle (`outer=False`, inside the
    true region) or scaled to touch it from outside (`outer=True`, containing it)."""
    k = 2048
    angles = np.linspace(a0, a1, k)
    scale = 1.0 / np.cos(0.5 * abs(a1 - a0) / (k - 1)) if outer else 1.0
    arc = np.asarray(base) + radius * scale * np.stack([np.cos(angles), np.sin(angles)], -1)
    sector = shapely.Polygon(np.vstack([np.asarray(base)[None], arc]))
    return sector.buffer(half_width, quad_segs=64) if half_width > 0 else sector


def min_distance(scene, configs, max_motion: float) -> float:
    """The least distance (world units; 0 where they meet) between the arm, a segment or a
    capsule, and any obstacle over a move through the configurations `configs` (T, n) sampled
    so that no arm point moves more than `max_motion` between two samples. A sampled oracle:
    its value is at least the true minimum."""
    reach = np.cumsum(scene.link_lengths[::-1])[::-1]
    seq = []
    for a, b in zip(configs[:-1], configs[1:], strict=True):
        k = max(1, int(np.ceil(np.abs(b - a) @ reach / max_motion)))
        seq.append(a + np.linspace(0.0, 1.0, k, endpoint=False)[:, None] * (b - a))
    seq.append(configs[-1:])
    arms = shapely.linestrings(arm_points(scene, np.concatenate(seq)))
    best = np.inf
    for p in scene.obstacles:
        best = min(best, float(np.min(shapely.distance(arms, shapely.Polygon(p)))))
    return best - scene.link_width / 2
