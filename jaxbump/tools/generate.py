"""Random scenes, reproducible from a seed: obstacle-free two-link scenes (whose exact optimum
jaxbump.tools.oracle enumerates) and cluttered n-link scenes (for benchmarks/quality.py).

Each generator returns the scene as TOML text in the scene-file format (save it and it is a
scene like any other); the `*_scene`-less names parse it.
"""

from __future__ import annotations

import math

import numpy as np

from jaxbump.model import checker
from jaxbump.world.scene import Scene, parse_scene

TWO_PI = 2.0 * math.pi


def free_space_scene(
    seed: int,
    num_tasks: int,
    *,
    continuous: bool = False,
    intermediate: int = 1,
    population: int = 300,
    name: str | None = None,
) -> str:
    """A random two-link obstacle-free scene as TOML text (load it with `parse_scene`).

    The arm (unequal links and unequal joint velocities, both drawn at random) sits at the
    centre of a workspace large enough that it never leaves it, so no configuration touches the
    walls; the task points are drawn uniformly from the reachable annulus, at least a tenth of
    the reach apart. The objective keeps the schema's defaults (weights, r = `intermediate`).
    """
    rng = np.random.default_rng(seed)
    l1 = float(rng.uniform(0.8, 1.6))
    l2 = float(rng.uniform(0.5, 1.2))
    reach_in, reach_out = abs(l1 - l2), l1 + l2
    velocity = [float(v) for v in rng.uniform(0.3, 1.5, 2).round(3)]
    points: list[tuple[float, float]] = []
    while len(points) < num_tasks:
        r = math.sqrt(rng.uniform((reach_in * 1.05) ** 2, (reach_out * 0.95) ** 2))
        a = rng.uniform(0.0, TWO_PI)
        p = (r * math.cos(a), r * math.sin(a))
        if all(math.dist(p, q) > 0.1 * reach_out for q in points):
            points.append(p)
    size = 2.0 * reach_out * 1.2
    default_name = f"free2-m{num_tasks}-s{seed}" + ("-cont" if continuous else "")
    lines = [
        f'name = "{name or default_name}"',
        "[workspace]",
        f"origin = [{-size / 2!r}, {-size / 2!r}]",
        f"size = {size!r}",
        "[robot]",
        "base = [0.0, 0.0]",
        f"link_lengths = [{l1!r}, {l2!r}]",
        f"joint_velocity = [{velocity[0]!r}, {velocity[1]!r}]",
        f"continuous = {'true' if continuous else 'false'}",
    ]
    for p in points:
        lines += ["[[task]]", f"point = [{p[0]!r}, {p[1]!r}]"]
    lines += [
        "[objective]",
        f"intermediate = {intermediate}",
        "[ga]",
        f"population = {population}",
    ]
    return "\n".join(lines) + "\n"


def free_space(seed: int, num_tasks: int, **kw) -> Scene:
    """`free_space_scene` parsed."""
    return parse_scene(free_space_scene(seed, num_tasks, **kw), source=f"free-space seed {seed}")


def _polygon(rng, center, radius, vertices=6) -> np.ndarray:
    """A random convex polygon: the hull of points on a circle, counter-clockwise."""
    spread = np.arange(vertices) * TWO_PI / vertices + rng.uniform(-0.3, 0.3, vertices)
    angles = np.sort(rng.uniform(0.0, TWO_PI) + spread)
    radii = radius * rng.uniform(0.75, 1.0, vertices)
    pts = center + np.stack([radii * np.cos(angles), radii * np.sin(angles)], axis=1)
    return pts[_hull(pts)]


def _hull(pts) -> list[int]:
    """Indices of the convex hull, counter-clockwise (monotone chain)."""
    order = sorted(range(len(pts)), key=lambda i: (pts[i][0], pts[i][1]))

    def cross(o, a, b):
        return (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])

    lower, upper = [], []
    for i in order:
        while len(lower) >= 2 and cross(pts[lower[-2]], pts[lower[-1]], pts[i]) <= 0:
            lower.pop()
        lower.append(i)
    for i in reversed(order):
        while len(upper) >= 2 and cross(pts[upper[-2]], pts[upper[-1]], pts[i]) <= 0:
            upper.pop()
        upper.append(i)
    return lower[:-1] + upper[:-1]


def _toml_list(values) -> str:
    return "[" + ", ".join(repr(float(v)) for v in values) + "]"


def cluttered_scene(
    seed: int,
    num_joints: int,
    num_tasks: int,
    *,
    num_obstacles: int = 4,
    intermediate: int = 2,
    link_width: float = 0.0,
    name: str | None = None,
) -> str:
    """A random n-link scene among convex obstacles, as TOML text.

    A 20 x 20 workspace centred on the base, links summing to 8; obstacles are convex polygons
    (radius 1 - 1.7) between 2.5 and 7.5 from the base, apart from each other; task points lie
    between 2.5 and 7.5 from the base, at least 0.6 from every obstacle and 1.5 from each other,
    and each has a collision-free configuration (found by sampling the proximal joints and
    solving the last two; the exact checker judges it), so every scene is feasible at its task
    points. Objective as the shipped scenes: weights [0.002, 0.698, 0.3], 16 link samples.
    `link_width` > 0 gives capsule links of that width (the free configuration of each task
    point is then checked with the capsules).
    """
    if num_joints < 2:
        raise ValueError("an arm needs at least 2 joints")
    if not link_width >= 0.0:
        raise ValueError(f"link_width must be >= 0, got {link_width}")
    rng = np.random.default_rng(seed)
    total = 8.0
    share = rng.uniform(0.7, 1.3, num_joints)
    links = [round(float(x), 3) for x in total * share / share.sum()]
    velocity = [round(float(v), 3) for v in rng.uniform(0.4, 1.0, num_joints)]
    obstacles: list[tuple[np.ndarray, np.ndarray, float]] = []
    while len(obstacles) < num_obstacles:
        r, a = rng.uniform(2.5, 7.5), rng.uniform(0.0, TWO_PI)
        center = np.array([r * math.cos(a), r * math.sin(a)])
        radius = rng.uniform(1.0, 1.7)
        if all(np.linalg.norm(center - c) > radius + q + 0.8 for _, c, q in obstacles):
            obstacles.append((_polygon(rng, center, radius), center, radius))
    polys = [p for p, _, _ in obstacles]
    # The scene with two placeholder points near the base (no obstacle comes that close), for
    # the exact checker while the real points are drawn.
    name = name or f"clutter{num_joints}-m{num_tasks}-s{seed}"
    placeholders = [np.array([0.5, 0.0]), np.array([0.0, 0.5])]
    probe = parse_scene(
        _scene_text(name, links, velocity, polys, placeholders, intermediate, link_width),
        source="generator",
    )
    points: list[np.ndarray] = []
    attempts = 0
    while len(points) < num_tasks:
        attempts += 1
        if attempts > 20_000:
            raise RuntimeError("could not place the task points; use fewer or fewer obstacles")
        r, a = rng.uniform(2.5, 7.5), rng.uniform(0.0, TWO_PI)
        p = np.array([r * math.cos(a), r * math.sin(a)])
        if any(np.linalg.norm(p - q) < 1.5 for q in points):
            continue
        if any(_point_polygon_distance(p, poly) < 0.6 for poly in polys):
            continue
        if _has_free_configuration(probe, p, rng):
            points.append(p)
    return _scene_text(name, links, velocity, polys, points, intermediate, link_width)


def cluttered(seed: int, num_joints: int, num_tasks: int, **kw) -> Scene:
    """`cluttered_scene` parsed."""
    text = cluttered_scene(seed, num_joints, num_tasks, **kw)
    return parse_scene(text, source=f"cluttered seed {seed}")


def _scene_text(name, links, velocity, polys, points, intermediate, link_width=0.0) -> str:
    lines = [
        f'name = "{name}"',
        "[workspace]",
        "origin = [-10.0, -10.0]",
        "size = 20.0",
        "[robot]",
        "base = [0.0, 0.0]",
        f"link_lengths = {_toml_list(links)}",
        f"joint_velocity = {_toml_list(velocity)}",
    ]
    if link_width:
        lines.append(f"link_width = {float(link_width)!r}")
    for poly in polys:
        verts = ", ".join(_toml_list(np.round(v, 3)) for v in poly)
        lines += ["[[obstacle]]", f"polygon = [{verts}]"]
    for p in points:
        lines += ["[[task]]", f"point = {_toml_list(np.round(p, 3))}"]
    lines += [
        "[objective]",
        "weights = [0.002, 0.698, 0.3]",
        f"intermediate = {intermediate}",
        "link_samples = 16",
    ]
    return "\n".join(lines) + "\n"


def _point_polygon_distance(p, poly) -> float:
    a, b = poly, np.roll(poly, -1, axis=0)
    ab = b - a
    t = np.clip(np.sum((p - a) * ab, axis=1) / np.sum(ab * ab, axis=1), 0.0, 1.0)
    return float(np.min(np.linalg.norm(a + t[:, None] * ab - p, axis=1)))


def _has_free_configuration(scene: Scene, point, rng, samples: int = 256) -> bool:
    """Some configuration with its tip on `point` (last two joints solved analytically from
    random proximal joints, within [0, 2 pi)) is collision-free by the exact checker."""
    n = scene.num_joints
    links = scene.link_lengths
    theta = rng.uniform(0.0, TWO_PI, (samples, n))
    phi = np.cumsum(theta[:, : n - 2], axis=1)
    start = (
        scene.base
        + np.sum(
            links[: n - 2] * np.stack([np.cos(phi), np.sin(phi)], axis=-1).transpose(0, 2, 1),
            axis=-1,
        )
        if n > 2
        else np.broadcast_to(scene.base, (samples, 2))
    )
    before = phi[:, -1] if n > 2 else np.zeros(samples)
    delta = point - start
    dist2 = np.sum(delta * delta, axis=1)
    l1, l2 = links[n - 2], links[n - 1]
    c = (dist2 - l1 * l1 - l2 * l2) / (2 * l1 * l2)
    ok = np.abs(c) <= 1.0
    if not np.any(ok):
        return False
    elbow = np.where(rng.random(samples) < 0.5, 1.0, -1.0) * np.arccos(np.clip(c, -1, 1))
    shoulder = np.arctan2(delta[:, 1], delta[:, 0]) - np.arctan2(
        l2 * np.sin(elbow), l1 + l2 * np.cos(elbow)
    )
    theta[:, n - 2] = shoulder - before
    theta[:, n - 1] = elbow
    theta = np.mod(theta, TWO_PI)
    clearance = checker.configuration_clearance(scene, theta[ok])
    return bool(np.any(clearance > 0.05))
