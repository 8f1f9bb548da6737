import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.interpolate import NdBSpline

from jaxbump import surface_height
from jaxbump.model.objective import bump_height
from jaxbump.world.problem import make_problem
from jaxbump.world.scene import load_scene
from jaxbump.world.surface import evaluate, knot_vector, z_values

DEGREES = [(1, 1), (2, 2), (3, 3), (1, 2), (3, 1), (2, 3)]


def _oracle(control, degree):
    p, q = degree
    n0, n1 = control.shape
    return NdBSpline((knot_vector(n0, p), knot_vector(n1, q)), control, (p, q))


def _params(rng, k):
    """Random u, v (float32-representable) plus the edges and corners exactly."""
    edges = np.array([0.0, 1.0, 0.0, 1.0, 0.5, 0.0, 1.0])
    u = np.concatenate([rng.random(k), edges, [0.0, 1.0]]).astype(np.float32)
    v = np.concatenate([rng.random(k), [0.0, 0.0, 1.0, 1.0, 0.0, 0.5, 0.5], [1.0, 0.0]])
    return u, v.astype(np.float32)


@pytest.mark.parametrize("degree", DEGREES)
@pytest.mark.parametrize("num", [5, 12, 64])
def test_matches_scipy(degree, num):
    rng = np.random.default_rng(num * 10 + degree[0] * 3 + degree[1])
    control = rng.random((num, num))
    u, v = _params(rng, 500)
    ref = _oracle(control, degree)(np.stack([u, v], -1).astype(np.float64))
    got = np.asarray(surface_height(control.astype(np.float32), u, v, degree))
    # float32 rounding: t = u * S - span carries an error of ~eps32 * S; basis slopes are O(1).
    spans = num - min(degree)
    tol = 8 * np.finfo(np.float32).eps * spans * np.abs(control).max()
    np.testing.assert_allclose(got, ref, rtol=0, atol=tol)


def test_corners_interpolated():
    rng = np.random.default_rng(1)
    c = rng.random((9, 9)).astype(np.float32)
    s = surface_height(c, jnp.array([0.0, 1.0, 0.0, 1.0]), jnp.array([0.0, 0.0, 1.0, 1.0]), (3, 2))
    np.testing.assert_allclose(s, [c[0, 0], c[-1, 0], c[0, -1], c[-1, -1]], atol=1e-6)


def test_jit_vmap_grad():
    rng = np.random.default_rng(2)
    c = jnp.asarray(rng.random((16, 16)), jnp.float32)
    u = jnp.asarray(rng.random((4, 7)), jnp.float32)
    v = jnp.asarray(rng.random((4, 7)), jnp.float32)
    eager = surface_height(c, u, v)
    jitted = jax.jit(surface_height, static_argnames="degree")(c, u, v)
    np.testing.assert_allclose(eager, jitted, rtol=0, atol=1e-6)  # fusion may reorder flops
    mapped = jax.vmap(lambda a, b: surface_height(c, a, b))(u, v)
    loop = jnp.stack([surface_height(c, u[i], v[i]) for i in range(4)])
    np.testing.assert_allclose(mapped, loop, atol=1e-7)
    # gradient in u against a central finite difference of the float64 oracle
    spl = _oracle(np.asarray(c, np.float64), (2, 2))
    g = jax.grad(lambda a: surface_height(c, a, jnp.float32(0.37)))(jnp.float32(0.43))
    h = 1e-6
    fd = (spl([[0.43 + h, 0.37]]) - spl([[0.43 - h, 0.37]]))[0] / (2 * h)
    np.testing.assert_allclose(float(g), fd, rtol=2e-3, atol=2e-3)


@pytest.mark.parametrize("name", ["scene1", "scene2", "scene3"])
def test_surface_properties(configs, name):
    scene = load_scene(configs / f"{name}.toml")
    problem = make_problem(scene)
    rng = np.random.default_rng(3)
    pts = rng.random((20000, 2)).astype(np.float32)
    h = np.asarray(bump_height(problem, jnp.asarray(pts)))
    assert h.min() >= -1e-6 and h.max() <= scene.obstacle_height + 1e-6
    # far (> 3 grid cells) from every obstacle the surface is exactly flat
    from jaxbump.world.geometry import point_in_polygon, polygon_boundary_distance

    world = scene.origin + scene.size * pts.astype(float)
    cell = scene.size / (scene.grid - 1)
    far = np.ones(len(pts), bool)
    for poly in scene.obstacles:
        # ("cover" raises grid points within a cell of an obstacle only where it has a hole)
        near = point_in_polygon(world, poly) | (polygon_boundary_distance(world, poly) < 3 * cell)
        far &= ~near
    assert far.sum() > 1000
    assert np.all(h[far] == 0.0)
    # deep inside an obstacle (> 2 cells from the boundary) it is at full height
    z = z_values(scene)
    assert z.max() == scene.obstacle_height
    for poly in scene.obstacles:
        deep = point_in_polygon(world, poly) & (polygon_boundary_distance(world, poly) > 2 * cell)
        if deep.any():
            np.testing.assert_allclose(h[deep], scene.obstacle_height, atol=1e-5)


def test_walls_are_high():
    scene = load_scene("configs/scene1.toml")
    problem = make_problem(scene)
    h = bump_height(problem, jnp.array([[-0.01, 0.5], [0.5, 1.02], [0.5, 0.5]]))
    np.testing.assert_allclose(h, [1.0, 1.0, 0.0])


@pytest.mark.parametrize("name", ["scene1", "scene3"])
def test_the_problems_cell_polynomials_match_scipy(configs, name):
    """The objective evaluates Problem.patches (the cells' polynomials, built in float64 and
    stored in float32), not the control net: it must be eq. 3 of the scene's own z-values."""
    scene = load_scene(configs / f"{name}.toml")
    problem = make_problem(scene)
    assert problem.patches.shape == (
        scene.grid - scene.degree[0],
        scene.grid - scene.degree[1],
        scene.degree[0] + 1,
        scene.degree[1] + 1,
    )
    rng = np.random.default_rng(7)
    u, v = _params(rng, 2000)
    ref = _oracle(z_values(scene), scene.degree)(np.stack([u, v], -1).astype(np.float64))
    got = np.asarray(evaluate(problem.patches, u, v))
    tol = 8 * np.finfo(np.float32).eps * scene.grid * scene.obstacle_height
    np.testing.assert_allclose(got, ref, rtol=0, atol=tol)


def _thin_wall_scene(thickness, angle, rasterization):
    """A 20-unit workspace on a 64 grid (cell 0.317) with one straight wall `thickness` thick,
    4 long, through (3.1, 2.3) at `angle` (rad)."""
    c, s = np.cos(angle), np.sin(angle)
    along, across = np.array([c, s]) * 2.0, np.array([-s, c]) * thickness / 2
    mid = np.array([3.1, 2.3])
    corners = [
        mid - along - across,
        mid + along - across,
        mid + along + across,
        mid - along + across,
    ]
    poly = ", ".join(f"[{float(x)!r}, {float(y)!r}]" for x, y in corners)
    text = f"""
name = "thin"
[workspace]
origin = [-10.0, -10.0]
size = 20.0
[robot]
base = [0.0, 0.0]
link_lengths = [4.0, 4.0]
joint_velocity = 0.6
[[obstacle]]
polygon = [{poly}]
[[task]]
point = [-3.0, 3.0]
[[task]]
point = [-3.0, -3.0]
[surface]
rasterization = "{rasterization}"
"""
    from jaxbump.world.scene import parse_scene

    return parse_scene(text, source="thin"), mid, np.array([c, s])


@pytest.mark.parametrize("fraction", [0.05, 0.1, 0.2, 0.3])
def test_cover_rasterization_never_misses_a_thin_wall(fraction):
    """Walls 0.05-0.3 of a grid cell thick at several angles: under "cover" the surface is
    above 0 at every point of the wall's centre line; under the paper's "inside" rule some such
    walls leave it flat (a hole in the bump)."""
    cell = 20.0 / 63
    missed_inside = 0
    for angle in np.linspace(0.0, np.pi, 7, endpoint=False):
        heights = {}
        for rule in ("cover", "inside"):
            scene, mid, direction = _thin_wall_scene(fraction * cell, angle, rule)
            line = mid + np.linspace(-2.0, 2.0, 201)[:, None] * direction
            uv = jnp.asarray(scene.to_unit(line), jnp.float32)
            heights[rule] = np.asarray(bump_height(make_problem(scene), uv))
        assert heights["cover"].min() > 0.0, (fraction, angle)
        missed_inside += int(heights["inside"].min() == 0.0)
    assert missed_inside > 0
