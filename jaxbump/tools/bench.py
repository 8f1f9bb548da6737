"""`jaxbump bench`: throughput of the compiled objective and of whole generations.

Compiles once (timed), then times the search objective alone on a population and whole GA
generations (selection, variation, repair, evaluation, elitism: `ga.run_chunk`), medians over
repeats, and the two peers on the same chromosomes in the same process: the NumPy peer
(jaxbump/tools/numpy_peer.py) and, when numba is installed (extra `bench`), the native peer
(jaxbump/tools/native_peer.py, a hand-written prange loop); the JSON says why a peer was not run
(`numpy_peer`, `native_peer`). It then times the second hot path, the cycle DP that decodes a
population of tours on the leg table (jaxbump.search.tours.cycle_times, `dp_*`), against its
numba peer (native_peer.cycle_times) on the same tours and table. A benchmark, not a test: the
figures depend on the machine and its load.
"""

from __future__ import annotations

import importlib
import resource
import statistics
import time

import jax
import jax.numpy as jnp
import numpy as np

from jaxbump.evolution import evaluation, ga, memory
from jaxbump.evolution import settings as settings_lib
from jaxbump.search import tours as tours_lib
from jaxbump.tools import cache
from jaxbump.world import programs
from jaxbump.world.problem import make_problem
from jaxbump.world.scene import Scene

NATIVE_MISSING = "not run: numba is not installed (pip install 'jaxbump[bench]')"


def load_peer(name: str = "numpy_peer"):
    """A peer module of the package (`numpy_peer` or `native_peer`), or None when its
    dependency (numba, for the native peer) is not installed."""
    try:
        return importlib.import_module(f"jaxbump.tools.{name}")
    except ImportError as err:
        if getattr(err, "name", None) == "numba":
            return None
        raise


def median_time(fn, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return statistics.median(times)


def peak_rss_mb() -> float:
    """Peak resident memory of this process so far, MiB (Linux reports KiB)."""
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def _compiled(key, problem, params, config, generations: int):
    """(init, a chunk of `generations`, the population's energy), compiled ahead of time: the
    stored programs a solve runs (jaxbump.world.programs) where the store is on."""
    never = jnp.int32(2**30)
    inputs = ga.init_inputs(problem, config)
    init, shape = memory.compiled(ga.init_program, key, problem, config, *inputs)
    chunk, _ = memory.compiled(
        ga.run_chunk, shape, problem, params, never, never, config=config, length=generations
    )
    evaluate, _ = memory.compiled(_energy, problem, shape.population, config)
    return init, chunk, evaluate


_energy = programs.jit(evaluation.population_energy, static_argnames="config")


def bench(
    scene: Scene,
    *,
    population: int = 10_000,
    generations: int = 10,
    repeats: int = 5,
    preset: str | None = None,
    motion_samples: int | None = None,
    numpy_peer: bool = True,
    native_peer: bool = True,
    seed: int = 0,
    devices: int = 1,
    islands: int | None = None,
    dp_k: int = 64,
) -> dict:
    """Measure; returns the figures as a dict (the keys `jaxbump bench --json` prints).
    `devices`: the population sharded over this many devices (ga.GAConfig.devices).
    `compile_s` is warm when the persistent compilation cache (jaxbump/tools/cache.py) already holds
    the programs; `compilation_cache` says which cache was in use (None: off)."""
    s, config, _ = settings_lib.resolve(
        scene,
        devices=devices,
        population=population,
        preset=preset,
        motion_samples=motion_samples,
        islands=islands,
    )
    problem = make_problem(scene)
    params = settings_lib.params_of(s, horizon=10**9)
    never = jnp.int32(2**30)
    key = jax.random.key(seed)

    start = time.perf_counter()
    init, chunk, evaluate = _compiled(key, problem, params, config, generations)
    compile_s = time.perf_counter() - start

    state = jax.block_until_ready(init(key, problem, *ga.init_inputs(problem, config)))
    population_now = state.population
    jax.block_until_ready(evaluate(problem, population_now))  # warm
    eval_s = median_time(lambda: jax.block_until_ready(evaluate(problem, population_now)), repeats)

    holder = {"state": state}

    def generation_block():
        holder["state"], _ = chunk(holder["state"], problem, params, never, never)
        jax.block_until_ready(holder["state"])

    generation_block()  # warm
    chunk_s = median_time(generation_block, repeats)

    out = {
        "scene": scene.name,
        "population": population,
        "generations": generations,
        "repeats": repeats,
        "preset": s.preset,
        "motion_samples": s.motion_samples,
        "points_per_evaluation": _points_per_evaluation(scene, s.motion_samples),
        "evaluations_per_s": population / eval_s,
        "generations_per_s": generations / chunk_s,
        "individuals_per_s": population * generations / chunk_s,
        "compile_s": compile_s,
        "peak_rss_mb": None,
        "numpy_evaluations_per_s": None,
        "speedup_vs_numpy": None,
        "native_evaluations_per_s": None,
        "speedup_vs_native": None,
        "native_threads": None,
        "native_compile_s": None,
        "compilation_cache": None if cache.directory() is None else str(cache.directory()),
        "devices": devices,
        "islands": s.islands,
        "devices_visible": jax.device_count(),
        "platform": jax.devices()[0].platform,
    }
    chroms = [np.asarray(x) for x in population_now]  # the peers' input, both of them
    out.update(_peers(scene, s, chroms, repeats, numpy_peer, native_peer, out))
    if dp_k > 0:
        out.update(dp_figures(scene.num_tasks, dp_k, population, repeats, native_peer, seed))
    return out | {"peak_rss_mb": peak_rss_mb()}


def _peers(scene, s, chroms, repeats, numpy_peer, native_peer, out) -> dict:
    """The NumPy and numba peers' figures on the same chromosomes (the keys of `bench` that
    name them), each against `out`'s evaluations per second."""
    population = chroms[0].shape[0]
    got = {
        "numpy_peer": "run" if numpy_peer else "off (--no-numpy)",
        "native_peer": "run" if native_peer else "off (--no-native)",
    }
    peer_module = load_peer() if numpy_peer else None
    if peer_module is not None:
        peer = peer_module.Peer(scene)
        peer_s = median_time(
            lambda: peer.search_energy(
                *chroms, s.encoding, s.motion_samples, violation_price=s.violation_price
            ),
            max(1, min(repeats, 3)),
        )
        got["numpy_evaluations_per_s"] = population / peer_s
        got["speedup_vs_numpy"] = out["evaluations_per_s"] / got["numpy_evaluations_per_s"]
    native_module = load_peer("native_peer") if native_peer else None
    if native_peer and native_module is None:
        got["native_peer"] = NATIVE_MISSING
    if native_module is not None:
        native = native_module.NativePeer(scene)
        kwargs = dict(violation_price=s.violation_price)
        start = time.perf_counter()
        native.search_energy(*(x[:2] for x in chroms), s.encoding, s.motion_samples, **kwargs)
        got["native_compile_s"] = time.perf_counter() - start
        native_s = median_time(
            lambda: native.search_energy(*chroms, s.encoding, s.motion_samples, **kwargs),
            repeats,
        )
        got["native_evaluations_per_s"] = population / native_s
        got["speedup_vs_native"] = out["evaluations_per_s"] / got["native_evaluations_per_s"]
        got["native_threads"] = native_module.numba.get_num_threads()
    return got


def dp_figures(
    m: int, k: int, tours: int, repeats: int, native: bool = True, seed: int = 0
) -> dict:
    """The cycle DP decoder's figures (the `dp_*` keys of `bench`): `tours` random tours of M
    task points (task 0 first) on a random (M K, M K) leg table with a quarter of its legs
    blocked (inf). The DP's work does not depend on the values: M - 2 min-plus products of
    K x K blocks and the last one's diagonal, `dp_minplus_per_s` of them (add-and-min pairs)
    a second."""
    rng = np.random.default_rng(seed)
    leg_time = rng.uniform(0.1, 2.0, (m * k, m * k)).astype(np.float32)
    leg_time[rng.uniform(size=leg_time.shape) < 0.25] = np.inf
    order = np.argsort(rng.uniform(size=(tours, m - 1)), axis=1) + 1
    tour = np.concatenate([np.zeros((tours, 1), np.int64), order], axis=1).astype(np.int32)
    table, tour_j = jnp.asarray(leg_time), jnp.asarray(tour)
    start = time.perf_counter()
    decode = jax.jit(tours_lib.cycle_times, static_argnums=2).lower(table, tour_j, k).compile()
    got = {"dp_k": k, "dp_tasks": m, "dp_compile_s": time.perf_counter() - start}
    jax.block_until_ready(decode(table, tour_j))  # warm
    dp_s = median_time(lambda: jax.block_until_ready(decode(table, tour_j)), repeats)
    pairs = ((m - 2) * k**3 + k**2) * tours
    got.update(
        dp_tours_per_s=tours / dp_s,
        dp_minplus_per_s=pairs / dp_s,
        native_dp_tours_per_s=None,
        dp_speedup_vs_native=None,
    )
    native_module = load_peer("native_peer") if native else None
    if native_module is not None:
        native_module.cycle_times(leg_time, tour[:2], k)  # compile
        native_s = median_time(lambda: native_module.cycle_times(leg_time, tour, k), repeats)
        got["native_dp_tours_per_s"] = tours / native_s
        got["dp_speedup_vs_native"] = got["dp_tours_per_s"] / got["native_dp_tours_per_s"]
    return got


def _points_per_evaluation(scene: Scene, motion_samples: int) -> int:
    """Surface points one search-energy evaluation reads."""
    configs = scene.num_tasks * (1 + scene.intermediate)
    return configs * (1 + motion_samples) * scene.num_joints * scene.link_samples
