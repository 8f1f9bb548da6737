"""The numba peer (jaxbump/tools/native_peer.py) equals the JAX search energy, as the NumPy peer
does: it is what `jaxbump bench` measures the compiled batch against, so it must compute the
same thing."""

import itertools

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from test_numpy_peer import numpy_peer, peer_scene

from jaxbump.evolution import evaluation, ga
from jaxbump.model.chromosome import Chromosome
from jaxbump.search import tours
from jaxbump.world.problem import make_problem
from jaxbump.world.scene import load_scene

pytest.importorskip("numba")
from jaxbump.tools import native_peer  # noqa: E402  (after the importorskip

# fixed seeds of the random populations, one a scene
SEEDS = {"scene1": 11, "scene3": 13, "continuous": 17}


@pytest.mark.parametrize("name", ["scene1", "scene3", "continuous"])
@pytest.mark.parametrize("encoding", ["paper", "keyed"])
@pytest.mark.parametrize("motion_samples", [0, 3])
def test_native_peer_equals_jax_search_energy(configs, name, encoding, motion_samples):
    scene = peer_scene(configs, name)
    tour, task, inter = numpy_peer.random_population(
        numpy_peer.Peer(scene), 64, scene.intermediate, encoding, seed=SEEDS[name]
    )
    config = ga.GAConfig(
        population=64,
        num_intermediate=scene.intermediate,
        encoding=encoding,
        motion_samples=motion_samples,
    )
    population = Chromosome(jnp.asarray(tour), jnp.asarray(task), jnp.asarray(inter))
    ours = jax.jit(evaluation.evaluate_population, static_argnames="config")(
        make_problem(scene), population, config
    )
    native = native_peer.NativePeer(scene).search_energy(
        tour, task, inter, encoding, motion_samples, violation_price=config.violation_price
    )
    assert native.shape == (64,) and native.dtype == np.float32
    np.testing.assert_allclose(native, np.asarray(ours), rtol=5e-5)


def test_native_peer_rejects_an_unknown_encoding(configs):
    peer = native_peer.NativePeer(load_scene(configs / "scene1.toml"))
    with pytest.raises(ValueError, match="encoding"):
        peer.search_energy(
            np.zeros((1, 3), np.int32), np.zeros((1, 3, 3)), np.zeros((1, 3, 1, 3)), "x"
        )


def brute_force_cycle_time(lt, tour, k) -> float:
    """The least cycle over every combination of candidates, one per task point."""
    m, best = len(tour), np.inf
    for picks in itertools.product(range(k), repeat=m):
        nodes = [t * k + p for t, p in zip(tour, picks, strict=True)]
        best = min(best, sum(float(lt[nodes[i], nodes[(i + 1) % m]]) for i in range(m)))
    return best


@pytest.mark.parametrize(("m", "k"), [(2, 3), (3, 1), (4, 3), (5, 2)])
def test_native_cycle_dp_and_the_jax_decoder_equal_enumeration(m, k):
    rng = np.random.default_rng(10 * m + k)
    lt = rng.uniform(0.1, 2.0, (m * k, m * k)).astype(np.float32)
    lt[rng.uniform(size=lt.shape) < 0.25] = np.inf  # blocked legs
    tours_ = np.stack([rng.permutation(m) for _ in range(37)]).astype(np.int32)  # not x16
    want = np.array([brute_force_cycle_time(lt, t, k) for t in tours_])
    native = native_peer.cycle_times(lt, tours_, k)
    ours = np.asarray(tours.cycle_times(jnp.asarray(lt), jnp.asarray(tours_), k))
    assert native.dtype == np.float32 and native.shape == (37,)
    np.testing.assert_allclose(native, want, rtol=1e-6)
    np.testing.assert_allclose(ours, want, rtol=1e-6)


def test_native_cycle_dp_rejects_a_tour_of_one_task():
    with pytest.raises(ValueError, match="M >= 2"):
        native_peer.cycle_times(np.zeros((2, 2), np.float32), np.zeros((3, 1), np.int32), 2)
