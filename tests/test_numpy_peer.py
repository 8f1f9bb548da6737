"""The JAX search objective against the NumPy peer (jaxbump/tools/numpy_peer.py), and the peer's
surface against scipy: the peer is the benchmark's baseline and an independent oracle."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.interpolate import NdBSpline

from jaxbump.evolution import evaluation, ga
from jaxbump.model import chromosome as chrom_lib
from jaxbump.model.chromosome import Chromosome
from jaxbump.tools import numpy_peer
from jaxbump.world.problem import make_problem
from jaxbump.world.scene import load_scene, parse_scene
from jaxbump.world.surface import knot_vector, z_values

CONTINUOUS = """
name = "continuous"
[workspace]
origin = [-4.0, -3.0]
size = 8.0
[robot]
base = [0.5, 0.0]
link_lengths = [1.5, 1.0, 0.8]
joint_velocity = [0.4, 0.9, 1.3]
continuous = true
[[obstacle]]
polygon = [[2.0, 1.0], [3.0, 1.0], [2.5, 2.5]]
[[task]]
point = [2.0, -1.0]
[[task]]
point = [-1.0, 2.0]
[[task]]
point = [-2.0, -1.5]
[[task]]
point = [0.5, 2.5]
[surface]
grid = 23
degree = [3, 2]
[objective]
intermediate = 2
link_samples = 5
"""


def test_peer_surface_matches_scipy(configs):
    scene = load_scene(configs / "scene3.toml")
    peer = numpy_peer.Peer(scene, np.float64)
    spl = NdBSpline(
        (knot_vector(scene.grid, scene.degree[0]), knot_vector(scene.grid, scene.degree[1])),
        z_values(scene),
        scene.degree,
    )
    uv = np.random.default_rng(0).random((2000, 2))
    uv[:4] = [[0, 0], [1, 1], [0, 1], [1, 0.5]]
    np.testing.assert_allclose(peer.surface(uv[:, 0], uv[:, 1]), spl(uv), atol=1e-12)


def peer_scene(configs, name):
    """A shipped config by name, or "continuous": the continuous-joint scene above."""
    if name == "continuous":
        return parse_scene(CONTINUOUS, "continuous.toml")
    return load_scene(configs / f"{name}.toml")


# fixed seeds of the random populations, one a scene (the keyed encoding's one more)
SEEDS = {"scene1": 101, "scene2": 103, "scene3": 107, "continuous": 109}


@pytest.mark.parametrize("name", ["scene1", "scene3", "continuous"])
@pytest.mark.parametrize("encoding", ["paper", "keyed"])
@pytest.mark.parametrize("motion_samples", [0, 3])
def test_jax_search_energy_equals_numpy_peer(configs, name, encoding, motion_samples):
    scene = peer_scene(configs, name)
    peer = numpy_peer.Peer(scene)
    tour, task, inter = numpy_peer.random_population(
        peer, 64, scene.intermediate, encoding, seed=SEEDS[name] + (encoding == "keyed")
    )
    config = ga.GAConfig(
        population=64,
        num_intermediate=scene.intermediate,
        encoding=encoding,
        motion_samples=motion_samples,
    )
    problem = make_problem(scene)
    population = Chromosome(jnp.asarray(tour), jnp.asarray(task), jnp.asarray(inter))
    ours = jax.jit(evaluation.evaluate_population, static_argnames="config")(
        problem, population, config
    )
    theirs = peer.terms(
        tour, task, inter, encoding, motion_samples, config.violation_price
    ).search_energy
    np.testing.assert_allclose(np.asarray(ours), theirs, rtol=2e-5)


def test_batched_evaluation_equals_vmap(configs):
    """Populations above EVAL_BATCH go through lax.map over batches: same numbers as a vmap."""
    scene = load_scene(configs / "scene1.toml")
    peer = numpy_peer.Peer(scene)
    size = evaluation.EVAL_BATCH + 77  # not a multiple of the batch
    tour, task, inter = numpy_peer.random_population(peer, size, scene.intermediate, "keyed")
    config = ga.GAConfig(population=size, num_intermediate=scene.intermediate)
    problem = make_problem(scene)
    population = Chromosome(jnp.asarray(tour), jnp.asarray(task), jnp.asarray(inter))
    batched = jax.jit(evaluation.evaluate_population, static_argnames="config")(
        problem, population, config
    )
    plain = jax.jit(jax.vmap(lambda c: chrom_lib.search_energy(problem, c, config)))(population)
    np.testing.assert_allclose(batched, plain, rtol=1e-6)
    np.testing.assert_allclose(
        batched,
        peer.terms(tour, task, inter, "keyed", 16, config.violation_price).search_energy,
        rtol=2e-5,
    )
