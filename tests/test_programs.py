"""Stored programs (jaxbump/world/programs.py): the same bits as jax.jit, one entry per static
arguments and shapes, the plain jit wherever a program cannot be stored, and a warm process
that never runs the Python function again."""

import json
import os
import subprocess
import sys

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import ROOT

from jaxbump.evolution import ga
from jaxbump.evolution.settings import make_params
from jaxbump.world import programs


class DictStore:
    """The get/put protocol of cache.SharedDirectoryCache, in memory."""

    def __init__(self):
        self.data = {}

    def get(self, key):
        return self.data.get(key)

    def put(self, key, value):
        self.data[key] = value


@pytest.fixture
def store():
    before = programs._backend
    s = DictStore()
    programs.use(s)
    yield s
    programs.use(before)


def _scaled(x, table, *, power: int):
    """A small program with a static argument and a pytree one."""
    return {"y": jnp.sin(x) ** power * table["w"] + table["b"], "n": jnp.sum(x > 0)}


def _bits(tree):
    return [np.asarray(x).tobytes() for x in jax.tree_util.tree_leaves(tree)]


def _key_bits(tree):
    """`_bits` of a pytree that may hold PRNG keys (their key data)."""
    return _bits(
        jax.tree_util.tree_map(
            lambda x: jax.random.key_data(x) if jnp.issubdtype(x.dtype, jax.dtypes.prng_key) else x,
            tree,
        )
    )


def test_stored_and_loaded_programs_give_jax_jits_bits(store):
    x = jnp.linspace(-3.0, 3.0, 101, dtype=jnp.float32)
    table = {"w": jnp.float32(1.7), "b": jnp.arange(101, dtype=jnp.float32) / 7}
    plain = jax.jit(_scaled, static_argnames="power")(x, table, power=3)
    first = programs.jit(_scaled, static_argnames="power", name="test-scaled")
    assert _bits(first(x, table, power=3)) == _bits(plain)
    assert len(store.data) == 1
    # a fresh function object (a new process's): the program comes from the store
    again = programs.jit(_scaled, static_argnames="power", name="test-scaled")
    again._fn = None  # tracing would call it
    assert _bits(again(x, table, power=3)) == _bits(plain)
    assert len(store.data) == 1


def test_one_entry_per_static_arguments_and_shapes(store):
    f = programs.jit(_scaled, static_argnames="power", name="test-scaled")
    table = {"w": jnp.float32(2.0), "b": jnp.float32(0.5)}
    for size, power in ((4, 1), (4, 1), (4, 2), (5, 1)):
        got = f(jnp.ones(size), table, power=power)
        np.testing.assert_allclose(got["y"], np.sin(1.0) ** power * 2.0 + 0.5, rtol=1e-6)
    assert len(store.data) == 3 and len(f._programs) == 3
    # a weakly typed scalar is another program than a float32 array: jit's own rule
    f(jnp.ones(4), {"w": 2.0, "b": jnp.float32(0.5)}, power=1)
    assert len(store.data) == 4


def test_the_plain_jit_serves_where_nothing_can_be_stored(store):
    f = programs.jit(_scaled, static_argnames="power", name="test-scaled")
    table = {"w": jnp.float32(1.0), "b": jnp.float32(0.0)}
    # inside another transformation the arguments are tracers
    batched = jax.vmap(lambda x: f(x, table, power=2)["y"])(jnp.ones((3, 4)))
    np.testing.assert_allclose(batched, np.full((3, 4), np.sin(1.0) ** 2), rtol=1e-6)
    # a static argument whose repr names an address cannot key a store shared by processes
    g = programs.jit(lambda x, fn: fn(x), static_argnums=1, name="test-address")
    assert float(g(jnp.float32(2.0), lambda v: v * 3)) == 6.0
    # jax.export refuses host callbacks: recorded, and the plain jit runs it
    seen = []

    def with_callback(x):
        jax.debug.callback(lambda v: seen.append(float(v)), x.sum())
        return x * 2

    h = programs.jit(with_callback, name="test-callback")
    np.testing.assert_array_equal(h(jnp.arange(3.0)), [0.0, 2.0, 4.0])
    assert seen == [3.0]
    assert store.data == {}
    assert any(name == "test-callback" for name, _ in programs.refusals)
    # a function defined inside another is not stored without a name: the key cannot see
    # what it closes over
    inner = programs.jit(lambda x: x + table["w"])
    assert float(inner(jnp.float32(1.0))) == 2.0 and store.data == {}


def test_a_corrupt_entry_is_a_miss(store):
    f = programs.jit(_scaled, static_argnames="power", name="test-scaled")
    table = {"w": jnp.float32(1.0), "b": jnp.float32(0.0)}
    want = _bits(f(jnp.ones(3), table, power=1))
    (key,) = store.data
    store.data[key] = b"not a program"
    g = programs.jit(_scaled, static_argnames="power", name="test-scaled")
    assert _bits(g(jnp.ones(3), table, power=1)) == want
    assert store.data[key] != b"not a program"


def test_without_a_store_it_is_jax_jit():
    before = programs._backend
    programs.use(None)
    try:
        f = programs.jit(_scaled, static_argnames="power", name="test-scaled")
        got = f(jnp.ones(2), {"w": jnp.float32(1.0), "b": jnp.float32(0.0)}, power=1)
        assert f._programs == {}
        np.testing.assert_allclose(got["y"], np.sin(np.ones(2)), rtol=1e-6)
    finally:
        programs.use(before)


def test_the_ga_chunk_from_the_store_is_the_plain_chunk(store, configs):
    from conftest import small_config

    from jaxbump.world.problem import make_problem
    from jaxbump.world.scene import load_scene

    scene1 = load_scene(configs / "scene1.toml")
    problem, config = make_problem(scene1), small_config(scene1)
    state = ga.init_jit(jax.random.key(5), problem, config)
    never = jnp.int32(2**30)
    args = (state, problem, make_params(), never, never)
    plain = ga.run_chunk._jit(*args, config=config, length=3)
    fresh = programs.jit(ga.chunk_generations, static_argnames=("config", "length"), name="t")
    stored = fresh(*args, config=config, length=3)
    assert _key_bits(stored) == _key_bits(plain)


# A warm process: the stored function's Python body must not run (it would trace it).
_SCRIPT = """
import json, sys
import jax.numpy as jnp
import jaxbump
from jaxbump.world import programs
calls = []
def body(x, *, power):
    calls.append(1)
    return jnp.cos(x) ** power
f = programs.jit(body, static_argnames="power")
y = f(jnp.linspace(0.0, 1.0, 7), power=2)
print(json.dumps({"calls": len(calls), "y": [float(v) for v in y]}))
"""


def test_a_warm_process_neither_traces_nor_lowers(tmp_path):
    env = {k: v for k, v in os.environ.items() if not k.startswith(("JAX_", "JAXBUMP_"))}
    env["JAXBUMP_CACHE_DIR"] = str(tmp_path / "xla")

    def run():
        out = subprocess.run(
            [sys.executable, "-c", _SCRIPT], env=env, capture_output=True, text=True, cwd=ROOT
        )
        assert out.returncode == 0, out.stderr[-2000:]
        return json.loads(out.stdout.strip().splitlines()[-1])

    cold, warm = run(), run()
    assert cold["calls"] == 1 and warm["calls"] == 0
    assert warm["y"] == cold["y"]
    np.testing.assert_allclose(cold["y"], np.cos(np.linspace(0.0, 1.0, 7)) ** 2, rtol=1e-6)


def test_a_once_program_gives_the_fully_optimized_bits(store, configs):
    # `once` lowers LLVM's optimization level; XLA's arithmetic must stay the same bits (no
    # contraction or reassociation that the level would change), checked on the GA's init:
    # sampling, repair (FABRIK, CCD) and the objective
    from conftest import small_config

    from jaxbump.world.problem import make_problem
    from jaxbump.world.scene import load_scene

    scene3 = load_scene(configs / "scene3.toml")
    problem, config = make_problem(scene3), small_config(scene3)
    args = (jax.random.key(11), problem, config, *ga.init_inputs(problem, config))
    plain = jax.jit(ga.init, static_argnames="config")(*args)
    once = programs.jit(ga.init, static_argnames="config", name="t-once", once=True)
    assert once.compiler_options == programs.ONCE_OPTIONS
    assert _key_bits(once(*args)) == _key_bits(plain)
    # and it is its own entry: the options are in the key
    full = programs.jit(ga.init, static_argnames="config", name="t-once")
    assert _key_bits(full(*args)) == _key_bits(plain)
    assert len(store.data) == 2
