"""The bump surface (paper eq. 3): z-value rasterization and tensor-product B-spline evaluation.

The surface is S_z(u, v) = sum_i sum_j N_{i,p}(u) N_{j,q}(v) z_ij over an N x N net of control
heights z_ij, with clamped (open) uniform knot vectors: p + 1 zeros, the interior knots
1/S, ..., (S-1)/S with S = N - p spans, p + 1 ones. The corner control points are interpolated.

Evaluation avoids Cox-de Boor at run time: on a uniform knot vector every span's p + 1 non-zero
basis functions are fixed polynomials of the local coordinate t = u S - span in [0, 1]. They are
tabulated once, in float64, as a (S, p + 1, p + 1) coefficient table, and with the control
heights they make S_z one bivariate polynomial per knot cell (`patch_table`, built once a
scene). Evaluating is a cell index, (p + 1)(q + 1) gathers and a Horner scheme in each
coordinate. The span index is clamped rather than nudged by an epsilon: in float32, u = 1
scaled by S is exactly S, which belongs to the last span.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np

from jaxbump.world import geometry


def knot_vector(num_ctrl: int, degree: int) -> np.ndarray:
    """Clamped uniform knot vector (num_ctrl + degree + 1,) on [0, 1], float64."""
    spans = num_ctrl - degree
    interior = np.arange(1, spans) / spans
    return np.concatenate([np.zeros(degree + 1), interior, np.ones(degree + 1)])


def _cox_de_boor(knots: np.ndarray, degree: int, u: float, span: int) -> np.ndarray:
    """The degree + 1 non-zero basis values at u in knot span `span` (The NURBS Book A2.2)."""
    left, right = np.zeros(degree + 1), np.zeros(degree + 1)
    values = np.zeros(degree + 1)
    values[0] = 1.0
    for j in range(1, degree + 1):
        left[j] = u - knots[span + 1 - j]
        right[j] = knots[span + j] - u
        saved = 0.0
        for r in range(j):
            temp = values[r] / (right[r + 1] + left[j - r])
            values[r] = saved + right[r + 1] * temp
            saved = left[j - r] * temp
        values[j] = saved
    return values


@functools.lru_cache(maxsize=64)
def basis_table(num_ctrl: int, degree: int) -> np.ndarray:
    """Polynomial coefficients of the basis on every span, (S, degree + 1, degree + 1) float64.

    table[s, k, m] is the coefficient of t**m in N_{s + k, degree}(u), t = u S - s in [0, 1],
    S = num_ctrl - degree. Built by sampling Cox-de Boor at degree + 1 points per span and
    solving the (well-conditioned, at most 10 x 10) Vandermonde system exactly in float64.
    """
    if degree < 1 or num_ctrl < degree + 1:
        raise ValueError(f"need degree >= 1 and num_ctrl >= degree + 1, got {num_ctrl}, {degree}")
    knots = knot_vector(num_ctrl, degree)
    spans = num_ctrl - degree
    nodes = (np.arange(degree + 1) + 0.5) / (degree + 1)
    vander = np.vander(nodes, degree + 1, increasing=True)
    table = np.empty((spans, degree + 1, degree + 1))
    for s in range(spans):
        values = np.stack([_cox_de_boor(knots, degree, (s + t) / spans, s + degree) for t in nodes])
        table[s] = np.linalg.solve(vander, values).T
    table.setflags(write=False)
    return table


def patch_table(control, table_u, table_v):
    """The surface as one polynomial per knot cell: (S_u, S_v, p + 1, q + 1).

    patches[i, j, m, k] is the coefficient of t**m s**k of S_z on cell (i, j), where
    t = u S_u - i and s = v S_v - j lie in [0, 1]: the sum over the cell's (p + 1)(q + 1) control
    heights of their basis polynomials' products (eq. 3 regrouped). Works on NumPy arrays (float64,
    as `make_problem` builds it once a scene) and on traced ones (`surface_height`).
    """
    xp = jnp if isinstance(control, jax.Array) else np
    p, q = table_u.shape[-1] - 1, table_v.shape[-1] - 1
    rows = np.arange(table_u.shape[0])[:, None] + np.arange(p + 1)
    cols = np.arange(table_v.shape[0])[:, None] + np.arange(q + 1)
    blocks = control[rows[:, None, :, None], cols[None, :, None, :]]  # (S_u, S_v, p+1, q+1)
    return xp.einsum("iam,jbk,ijab->ijmk", table_u, table_v, blocks)


def _cell(spans: int, x: jax.Array) -> tuple[jax.Array, jax.Array]:
    """Knot span index (...,) int32 and local coordinate t in [0, 1] of x (clamped to [0, 1])."""
    scaled = jnp.clip(x, 0.0, 1.0) * spans
    span = jnp.clip(jnp.floor(scaled).astype(jnp.int32), 0, spans - 1)
    return span, scaled - span.astype(scaled.dtype)


def evaluate(patches: jax.Array, u, v) -> jax.Array:
    """S_z at (u, v) (any equal shapes, clamped to [0, 1]) from the cells' polynomials
    (`patch_table`): a cell index, (p + 1)(q + 1) scalar gathers and a two-level Horner scheme.

    The coefficients are gathered one scalar each: on the CPU that runs faster than gathering the
    cell's row of coefficients, and faster than summing basis values times control heights (no
    basis to build, and the same number of gathers). Reduce the result with a dot product (as
    objective.py does), not jnp.sum: on the CPU, XLA fuses the gathers into a sum reduction and
    the whole becomes several times slower.
    """
    spans_u, spans_v, wu, wv = patches.shape
    i, t = _cell(spans_u, u)
    j, s = _cell(spans_v, v)
    flat = patches.reshape(-1)
    base = (i * spans_v + j) * (wu * wv)
    height = 0.0
    for m in range(wu - 1, -1, -1):
        row = 0.0
        for k in range(wv - 1, -1, -1):
            row = row * s + jnp.take(flat, base + (m * wv + k), mode="clip")
        height = height * t + row
    return height


def surface_height(control, u, v, degree=(2, 2)) -> jax.Array:
    """Height S_z(u, v) of the tensor-product B-spline surface (paper eq. 3).

    Args:
      control: (N, N) control heights z_ij; the first axis runs along u (x), the second along v.
      u: parameters in [0, 1] along x (the unit square of the workspace), any shape.
      v: parameters in [0, 1] along y, the shape of u.
      degree: (p, q), the degrees along u and v; static.
    Returns:
      S_z with the shape of u, in the dtype of `control`. Jit-, vmap- and grad-able.
    """
    control = jnp.asarray(control)
    p, q = int(degree[0]), int(degree[1])
    dtype = control.dtype if jnp.issubdtype(control.dtype, jnp.floating) else jnp.float32
    control = control.astype(dtype)
    table_u = jnp.asarray(basis_table(control.shape[0], p), dtype)
    table_v = jnp.asarray(basis_table(control.shape[1], q), dtype)
    u = jnp.asarray(u, dtype)
    v = jnp.asarray(v, dtype)
    return evaluate(patch_table(control, table_u, table_v), u, v)


def grid_points(origin, size, num: int) -> np.ndarray:
    """World coordinates (num, num, 2) of the control-point grid; [i, j] at u_i, v_j."""
    t = np.linspace(0.0, 1.0, num)
    uu, vv = np.meshgrid(t, t, indexing="ij")
    return np.asarray(origin, float) + size * np.stack([uu, vv], axis=-1)


def z_values(scene) -> np.ndarray:
    """The z-value algorithm: (N, N) control heights, float64.

    A grid point gets `obstacle_height` when it lies inside an obstacle, else 0 (the paper's
    rule, rasterization "inside"). An obstacle, or a part of one (a thin wall, a spike, a sharp
    corner), that holds no grid point near enough can then leave the surface flat where it is.
    rasterization "cover" (the default) adds the grid points that close such holes
    (`cover_holes`): wherever a point of an obstacle would see no raised control point, its
    nearest grid point is raised, so S_z > 0 at every point of every obstacle and the rest of
    the surface is as the paper's rule makes it.
    With a margin m = link_width / 2 + clearance > 0 (`Scene.margin`) the obstacles are grown by
    m and the walls moved in by m, so that the optimizer, which sees the arm as a polyline, sees
    the capsule's extent and the clearance the motion must keep.
    """
    pts = grid_points(scene.origin, scene.size, scene.grid)
    half = scene.margin
    inside = np.zeros(pts.shape[:2], bool)
    for poly in scene.obstacles:
        inside |= geometry.point_in_polygon(pts, poly)
        if half > 0:
            inside |= geometry.polygon_boundary_distance(pts, poly) <= half
    if half > 0:
        lo, hi = scene.origin, scene.origin + scene.size
        wall = np.minimum(pts - lo, hi - pts).min(axis=-1)
        inside |= wall < half
    if scene.rasterization == "cover":
        inside = cover_holes(scene, inside)
    return np.where(inside, scene.obstacle_height, 0.0)


def obstacle_samples(scene, spacing: float) -> np.ndarray:
    """(K, 2) world points of every obstacle: its boundary every `spacing` or closer, its
    vertices, and the points of a `spacing` lattice inside it."""
    out = []
    for poly in scene.obstacles:
        a, b = poly, np.roll(poly, -1, axis=0)
        for p, q in zip(a, b, strict=True):
            k = max(1, int(np.ceil(np.linalg.norm(q - p) / spacing)))
            out.append(p + np.linspace(0.0, 1.0, k, endpoint=False)[:, None] * (q - p))
        lo, hi = poly.min(axis=0), poly.max(axis=0)
        xs = np.arange(lo[0], hi[0] + spacing, spacing)
        ys = np.arange(lo[1], hi[1] + spacing, spacing)
        lattice = np.stack(np.meshgrid(xs, ys, indexing="ij"), axis=-1).reshape(-1, 2)
        out.append(lattice[geometry.point_in_polygon(lattice, poly)])
    return np.concatenate(out) if out else np.zeros((0, 2))


def cover_holes(scene, raised: np.ndarray) -> np.ndarray:
    """`raised` (N, N) bool with the grid points added that make S_z > 0 on every obstacle.

    S_z(u, v) > 0 exactly where some raised control point (i, j) has N_i(u) N_j(v) > 0: in knot
    span k (clamped uniform knots, S = N - p spans, k = floor(u S)) those are i = k .. k + p.
    Every obstacle point (`obstacle_samples`, a quarter span apart) whose (p + 1) x (q + 1) block
    holds no raised point gets its nearest grid point raised, which lies in that block (its index
    round(u (N - 1)) is within k .. k + p for p >= 1), so the point is then seen.
    """
    n = scene.grid
    p, q = scene.degree
    spacing = scene.size / (n - max(p, q)) / 4.0
    pts = obstacle_samples(scene, spacing)
    if len(pts) == 0:
        return raised
    uv = scene.to_unit(pts)
    # outside the square the walls are high already (and an obstacle there must not raise the
    # edge of the grid)
    uv = uv[np.all((uv >= 0.0) & (uv <= 1.0), axis=1)]
    out = raised.copy()
    ku = np.minimum(np.floor(uv[:, 0] * (n - p)).astype(int), n - p - 1)
    kv = np.minimum(np.floor(uv[:, 1] * (n - q)).astype(int), n - q - 1)
    seen = np.zeros(len(uv), bool)
    for a in range(p + 1):
        for b in range(q + 1):
            seen |= raised[ku + a, kv + b]
    near_u = np.rint(uv[~seen, 0] * (n - 1)).astype(int)
    near_v = np.rint(uv[~seen, 1] * (n - 1)).astype(int)
    out[near_u, near_v] = True
    return out
