"""Exact planar geometry in NumPy (float64): points, segments and simple polygons.

This is the ground truth that the scene validation, the z-value rasterization and the exact
checker stand on. It knows nothing of the bump surface. All functions broadcast over leading axes.
"""

from __future__ import annotations

import numpy as np


def point_segment_distance(p, a, b):
    """Distance from points p (..., 2) to segments a-b (..., 2), world units."""
    p, a, b = np.asarray(p, float), np.asarray(a, float), np.asarray(b, float)
    ab = b - a
    denom = np.sum(ab * ab, axis=-1)
    t = np.where(denom > 0, np.sum((p - a) * ab, axis=-1) / np.where(denom > 0, denom, 1.0), 0.0)
    t = np.clip(t, 0.0, 1.0)
    closest = a + t[..., None] * ab
    return np.linalg.norm(p - closest, axis=-1)


def _orient(a, b, c):
    """Twice the signed area of triangle abc (positive: counter-clockwise)."""
    return (b[..., 0] - a[..., 0]) * (c[..., 1] - a[..., 1]) - (b[..., 1] - a[..., 1]) * (
        c[..., 0] - a[..., 0]
    )


def _on_segment(a, b, p):
    """p collinear with a-b assumed: is p within the bounding box of a-b."""
    return (
        (np.minimum(a[..., 0], b[..., 0]) <= p[..., 0])
        & (p[..., 0] <= np.maximum(a[..., 0], b[..., 0]))
        & (np.minimum(a[..., 1], b[..., 1]) <= p[..., 1])
        & (p[..., 1] <= np.maximum(a[..., 1], b[..., 1]))
    )


def segments_intersect(a, b, c, d):
    """Do closed segments a-b and c-d (..., 2) share a point (touching counts)."""
    a, b, c, d = (np.asarray(x, float) for x in (a, b, c, d))
    d1, d2 = _orient(c, d, a), _orient(c, d, b)
    d3, d4 = _orient(a, b, c), _orient(a, b, d)
    proper = (((d1 > 0) & (d2 < 0)) | ((d1 < 0) & (d2 > 0))) & (
        ((d3 > 0) & (d4 < 0)) | ((d3 < 0) & (d4 > 0))
    )
    touch = (
        ((d1 == 0) & _on_segment(c, d, a))
        | ((d2 == 0) & _on_segment(c, d, b))
        | ((d3 == 0) & _on_segment(a, b, c))
        | ((d4 == 0) & _on_segment(a, b, d))
    )
    return proper | touch


def segment_segment_distance(a, b, c, d):
    """Distance between closed segments a-b and c-d (..., 2); 0 where they intersect."""
    dist = np.minimum(
        np.minimum(point_segment_distance(a, c, d), point_segment_distance(b, c, d)),
        np.minimum(point_segment_distance(c, a, b), point_segment_distance(d, a, b)),
    )
    return np.where(segments_intersect(a, b, c, d), 0.0, dist)


def point_in_polygon(points, polygon):
    """Even-odd test of points (..., 2) against a simple polygon (k, 2); boundary is unspecified.

    Combine with `polygon_boundary_distance` where the boundary matters.
    """
    points = np.asarray(points, float)
    poly = np.asarray(polygon, float)
    x, y = points[..., 0, None], points[..., 1, None]
    x1, y1 = poly[:, 0], poly[:, 1]
    x2, y2 = np.roll(x1, -1), np.roll(y1, -1)
    crosses = (y1 > y) != (y2 > y)
    with np.errstate(divide="ignore", invalid="ignore"):
        x_at = x1 + (y - y1) * (x2 - x1) / (y2 - y1)
    hits = crosses & (x < x_at)
    return (np.count_nonzero(hits, axis=-1) % 2) == 1


def polygon_edges(polygon):
    """Edges of a closed polygon (k, 2) as (start (k, 2), end (k, 2))."""
    poly = np.asarray(polygon, float)
    return poly, np.roll(poly, -1, axis=0)


def polygon_boundary_distance(points, polygon):
    """Distance from points (..., 2) to the boundary of a polygon (k, 2), world units."""
    start, end = polygon_edges(polygon)
    points = np.asarray(points, float)[..., None, :]
    return np.min(point_segment_distance(points, start, end), axis=-1)


def signed_polygon_distance(points, polygon):
    """Signed distance of points to a polygon: positive outside, negative inside, 0 on it."""
    dist = polygon_boundary_distance(points, polygon)
    return np.where(point_in_polygon(points, polygon), -dist, dist)


def polygon_self_intersection(polygon):
    """First defect of a polygon (k, 2) as text, or None when it is simple.

    Defects: repeated consecutive vertices, zero area, and any two edges that share a point other
    than the vertex joining neighbours (including collinear overlap of neighbours).
    """
    poly = np.asarray(polygon, float)
    k = len(poly)
    start, end = polygon_edges(poly)
    lengths = np.linalg.norm(end - start, axis=1)
    if np.any(lengths == 0):
        i = int(np.argmax(lengths == 0))
        return f"vertices {i} and {(i + 1) % k} coincide"
    area = 0.5 * np.sum(start[:, 0] * end[:, 1] - end[:, 0] * start[:, 1])
    if area == 0:
        return "has zero area"
    for i in range(k):
        for j in range(i + 1, k):
            a, b, c, d = start[i], end[i], start[j], end[j]
            adjacent = j == i + 1 or (i == 0 and j == k - 1)
            if adjacent:
                # Neighbours share one vertex; they are defective only if they fold back onto
                # each other (collinear and overlapping beyond the shared vertex).
                shared = b if j == i + 1 else a
                other_i = a if j == i + 1 else b
                other_j = d if j == i + 1 else c
                if _orient(shared, other_i, other_j) == 0:
                    u, w = other_i - shared, other_j - shared
                    if np.dot(u, w) > 0:
                        return f"edges {i} and {j} overlap"
                continue
            if segments_intersect(a, b, c, d):
                return f"edges {i} and {j} intersect"
    return None


def polygon_area(polygon):
    """Absolute area of a simple polygon (k, 2)."""
    start, end = polygon_edges(polygon)
    return 0.5 * abs(float(np.sum(start[:, 0] * end[:, 1] - end[:, 0] * start[:, 1])))
