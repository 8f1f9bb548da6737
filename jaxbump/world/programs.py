"""Stored programs: a jitted function that a warm process neither traces nor lowers again.

JAX's persistent compilation cache (jaxbump/tools/cache.py) keeps XLA's executables, keyed by
the lowered program, so a process must still trace and lower every program to find its
entry: 12.7 s (6.9 s tracing, 5.9 s lowering, by JAX's own log) of a warm default Scene II
solve on 2 cores. `jit` is `jax.jit` with one more level of cache. On its first call with
given static arguments and argument shapes it exports the program (`jax.export`: the traced
and lowered StableHLO) into the same store as the executables; a later process deserializes
it, and compiling it is a lookup in the persistent cache (the same solve: 0.2 s tracing and
1.9 s lowering left, most of it the small eager operations between programs). The
executable is the one XLA compiles from the same module, so the results are the same bits
(tests/test_programs.py).

The key of a stored program is everything that can change it: the source of the whole
package (any edit starts afresh), the JAX, jaxlib and store versions, the backend, its
device kind, XLA_FLAGS and the JAX settings that change tracing (`TRACE_FLAGS`), where the
function is defined, the static arguments' repr, and the pytree structure, shapes, dtypes
and weak types of the others. Only functions defined at a module's top level are stored
(unless given a `name`): one defined in a function may close over values the key cannot
see. Where a program cannot be stored (static arguments whose repr names a memory address,
arguments that are tracers because the call is inside another transformation, several
devices, a function `jax.export` refuses, an output that does not pickle) `jit` calls the
plain `jax.jit`, and `refusals` says why. An entry that does not load is a miss. The store
is on exactly when jaxbump's persistent cache is (`use`, from `jaxbump.tools.cache.enable`).

A program that a solve runs once, or a few times, where XLA's compilation costs more than the
run, is declared `jit(..., once=True)`: LLVM optimizes it at level 1 instead of 3
(`ONCE_OPTIONS`, which the key includes). Its results are the same bits; its compilation is
about a third (the GA's init at Scene III's size, population 10,000: 4.3 s -> 1.5 s on 2
cores) and its run slower (0.14 s -> 0.21 s).

A program is traced once per key, so a patch of a function it calls (as tests patch a term of
the objective) is stored with it and seen by every later process: patch with the store off
(`use(None)`), as `jax.jit`'s own cache needs `clear_cache()`.
"""

from __future__ import annotations

import functools
import hashlib
import inspect
import os
import pickle
import sys
from pathlib import Path

import jax
import jaxlib

# Bumped when the layout of an entry changes.
FORMAT = 1
# XLA's options for a program declared `once` (module docstring).
ONCE_OPTIONS = {"xla_backend_optimization_level": 1}
# The JAX settings that change what a function traces to (and so belong in the key).
TRACE_FLAGS = (
    "jax_enable_x64",
    "jax_default_matmul_precision",
    "jax_numpy_rank_promotion",
    "jax_numpy_dtype_promotion",
    "jax_default_prng_impl",
    "jax_threefry_partitionable",
)

_backend = None  # get(key) -> bytes | None and put(key, bytes): cache.SharedDirectoryCache
_source = None
# (function, why) of every program this process could not store: it ran as a plain jit
refusals: list[tuple[str, str]] = []


def use(backend) -> None:
    """Store programs in `backend` (an object with `get(key)` and `put(key, bytes)`), or
    nowhere (None: every `jit` is a plain `jax.jit`)."""
    global _backend
    _backend = backend


def source_hash() -> str:
    """sha256 of every module of the package, read once a process."""
    global _source
    if _source is None:
        digest = hashlib.sha256()
        root = Path(__file__).resolve().parents[1]
        for path in sorted(root.rglob("*.py")):
            digest.update(str(path.relative_to(root)).encode() + b"\0" + path.read_bytes())
        _source = digest.hexdigest()
    return _source


class Program:
    """A compiled stored program, called like a jax `Compiled`: with the dynamic arguments
    only (the static ones left out). `out_info`: its outputs' ShapeDtypeStructs."""

    def __init__(self, compiled, in_tree, out_tree, out_avals):
        self.compiled, self.in_tree, self.out_tree = compiled, in_tree, out_tree
        self.out_info = jax.tree_util.tree_unflatten(out_tree, list(out_avals))

    def __call__(self, *args, **kwargs):
        return self.call_tree((list(args), kwargs))

    def call_tree(self, dynamic):
        leaves, tree = jax.tree_util.tree_flatten(dynamic)
        if tree != self.in_tree:
            raise TypeError(f"arguments of structure {tree}, expected {self.in_tree}")
        return jax.tree_util.tree_unflatten(self.out_tree, self.compiled(*leaves))

    def memory_analysis(self):
        return self.compiled.memory_analysis()


def _aval(x) -> jax.ShapeDtypeStruct:
    """The abstract value jit sees for a leaf (an array, a ShapeDtypeStruct or a Python
    scalar): its shape, its canonical dtype (float32 for NumPy's float64 without x64) and
    whether it is weakly typed."""
    if not (hasattr(x, "shape") and hasattr(x, "dtype")):
        x = jax.numpy.asarray(x)
    dtype = x.dtype
    if not jax.dtypes.issubdtype(dtype, jax.dtypes.extended):
        dtype = jax.dtypes.canonicalize_dtype(dtype)
    return jax.ShapeDtypeStruct(x.shape, dtype, weak_type=bool(getattr(x, "weak_type", False)))


class StoredJit:
    """`jax.jit(fn, static_argnums=..., static_argnames=...)`, its programs stored (module
    docstring). `lower`, `trace` and `eval_shape` are the plain jit's."""

    def __init__(self, fn, static_argnums=(), static_argnames=(), name=None, depth=1, once=False):
        nums = (static_argnums,) if isinstance(static_argnums, int) else tuple(static_argnums)
        names = (static_argnames,) if isinstance(static_argnames, str) else tuple(static_argnames)
        # as jax.jit does: a static name is also its position, and a position its name
        params = list(inspect.signature(fn).parameters.values())
        positional = [
            p.name for p in params if p.kind in (p.POSITIONAL_ONLY, p.POSITIONAL_OR_KEYWORD)
        ]
        nums += tuple(positional.index(n) for n in names if n in positional)
        names += tuple(positional[i] for i in nums if i < len(positional))
        self._static_nums, self._static_names = tuple(sorted(set(nums))), tuple(sorted(set(names)))
        self._fn = fn
        self.compiler_options = dict(ONCE_OPTIONS) if once else None
        self._jit = jax.jit(
            fn,
            static_argnums=self._static_nums,
            static_argnames=self._static_names,
            compiler_options=self.compiler_options,
        )
        self._programs = {}
        self._name = name if name is not None else _definition_site(fn, depth + 1)
        functools.update_wrapper(self, fn)

    def lower(self, *args, **kwargs):
        return self._jit.lower(*args, **kwargs)

    def trace(self, *args, **kwargs):
        return self._jit.trace(*args, **kwargs)

    def eval_shape(self, *args, **kwargs):
        return self._jit.eval_shape(*args, **kwargs)

    def clear_cache(self) -> None:
        """Forget this process's compiled programs (the store keeps its entries)."""
        self._programs.clear()
        self._jit.clear_cache()

    def _cache_size(self) -> int:
        """How many programs this function compiled in this process, stored or plain."""
        return sum(p is not None for p in self._programs.values()) + self._jit._cache_size()

    def __call__(self, *args, **kwargs):
        program, dynamic = self._lookup(args, kwargs)
        if program is None:
            return self._jit(*args, **kwargs)
        return program.call_tree(dynamic)

    def compiled(self, *args, **kwargs) -> Program | None:
        """The stored program for these arguments (arrays or ShapeDtypeStructs), compiled: the
        one a call with arguments of these shapes runs. None where it cannot be stored (then
        `lower(...).compile()` is)."""
        return self._lookup(args, kwargs)[0]

    def _split(self, args, kwargs):
        static = tuple((i, args[i]) for i in self._static_nums if i < len(args))
        static += tuple(sorted((k, v) for k, v in kwargs.items() if k in self._static_names))
        positional = [a for i, a in enumerate(args) if i not in self._static_nums]
        named = {k: v for k, v in kwargs.items() if k not in self._static_names}
        return static, (positional, named)

    def _lookup(self, args, kwargs):
        if _backend is None:
            return None, None
        static, dynamic = self._split(args, kwargs)
        leaves, tree = jax.tree_util.tree_flatten(dynamic)
        if any(isinstance(x, jax.core.Tracer) for x in leaves):
            return None, None
        avals = tuple(_aval(x) for x in leaves)
        memo = (repr(static), tree, avals)
        if memo in self._programs:
            return self._programs[memo], dynamic
        program = None
        if self._name and " at 0x" not in memo[0] and jax.device_count() == 1:
            try:
                program = self._program(static, tree, avals)
            except Exception as err:  # noqa: BLE001 - any refusal: the plain jit serves
                refusals.append((self._name, f"{type(err).__name__}: {err}"))
        self._programs[memo] = program
        return program, dynamic

    def _key(self, static, tree, avals) -> str:
        device = jax.devices()[0]
        parts = (
            FORMAT,
            source_hash(),
            jax.__version__,
            jaxlib.__version__,
            device.platform,
            getattr(device, "device_kind", ""),
            os.environ.get("XLA_FLAGS", ""),
            tuple(str(getattr(jax.config, flag, None)) for flag in TRACE_FLAGS),
            self._name,
            repr(self.compiler_options),
            repr(static),
            str(tree),
            tuple((a.shape, str(a.dtype), a.weak_type) for a in avals),
        )
        return "program-" + hashlib.sha256(repr(parts).encode()).hexdigest()

    def _program(self, static, tree, avals) -> Program:
        key = self._key(static, tree, avals)
        blob = _backend.get(key)
        exported = out_tree = None
        if blob is not None:
            try:
                data, skeleton = pickle.loads(blob)
                exported = jax.export.deserialize(bytearray(data))
                out_tree = jax.tree_util.tree_structure(skeleton)
            except Exception:  # noqa: BLE001 - a corrupt or foreign entry is a miss
                exported = None
        if exported is None:
            exported, out_tree = self._export(static, tree, avals)
            skeleton = jax.tree_util.tree_unflatten(out_tree, list(range(out_tree.num_leaves)))
            _backend.put(key, pickle.dumps((bytes(exported.serialize()), skeleton)))
        compiled = jax.jit(exported.call).lower(*avals).compile(self.compiler_options)
        return Program(compiled, tree, out_tree, exported.out_avals)

    def _export(self, static, tree, avals):
        statics = dict(static)
        box = []

        def flat(*leaves):
            positional, named = jax.tree_util.tree_unflatten(tree, leaves)
            it = iter(positional)
            total = len(positional) + sum(isinstance(k, int) for k in statics)
            args = [statics[i] if i in statics else next(it) for i in range(total)]
            named = {**named, **{k: v for k, v in statics.items() if isinstance(k, str)}}
            out, out_tree = jax.tree_util.tree_flatten(self._fn(*args, **named))
            box.append(out_tree)
            return out

        exported = jax.export.export(jax.jit(flat))(*avals)
        return exported, box[0]


def _definition_site(fn, depth: int) -> str | None:
    """The name of a program defined at a module's top level: its file, line and function
    (unique in a process, and the same in every process of the same source). None where it
    is defined inside a function: each call could close over other values, which the key
    cannot see."""
    frame = sys._getframe(depth)
    if frame.f_code.co_name != "<module>":
        return None
    where = Path(frame.f_code.co_filename)
    root = Path(__file__).resolve().parents[1]
    if where.is_absolute() and where.resolve().is_relative_to(root):
        where = where.resolve().relative_to(root)
    return f"{where}:{frame.f_lineno}:{getattr(fn, '__qualname__', type(fn).__name__)}"


def jit(fn=None, *, static_argnums=(), static_argnames=(), name: str | None = None, once=False):
    """`jax.jit` with stored programs (module docstring); usable as a decorator. Only the
    programs of functions defined at a module's top level are stored, unless `name` names one
    elsewhere (the caller vouches that no other program of the same arguments has it).
    `once`: compiled with `ONCE_OPTIONS`, for a program whose compilation outweighs its runs."""
    if fn is None:
        return functools.partial(
            jit,
            static_argnums=static_argnums,
            static_argnames=static_argnames,
            name=name,
            once=once,
        )
    return StoredJit(fn, static_argnums, static_argnames, name=name, depth=2, once=once)
