"""Checkpoints of a solve: everything the run loop holds between two compiled chunks, saved so a
killed solve resumes and ends with the same result, bit for bit, as one that was never stopped.

A checkpoint is two files in its folder, numbered by a sequence counter:
    ckpt-000007.npz   the arrays (NumPy .npz, loaded with allow_pickle=False: no pickle)
    ckpt-000007.json  metadata: format, version, the settings, a fingerprint of the scene, the
                      run and generation reached, and the SHA-256 of the .npz.
Each is written to a temporary name and renamed (atomic on POSIX), the .npz first; the .json
is the commit mark. A kill at any moment leaves the previous complete checkpoint in place
(older ones are removed only after a new .json is in place). `load` takes the newest .json
and refuses, with one line naming the file and the defect, anything that does not match:
another format or version, another scene or settings, a missing, truncated or altered .npz,
or arrays of the wrong names, shapes, dtypes or non-finite values where none can be.
"""

from __future__ import annotations

import hashlib
import io
import json
import re
import zipfile
from pathlib import Path
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from jaxbump.evolution.ga import GAState
from jaxbump.model.chromosome import Chromosome
from jaxbump.search import history as history_lib
from jaxbump.search.result import write_atomic

FORMAT = "jaxbump-checkpoint"
VERSION = 2
_NAME = re.compile(r"^ckpt-(\d{6})\.json$")


class CheckpointError(ValueError):
    """A checkpoint cannot be used; the message is one line: `path: what is wrong`."""


class Checkpoint(NamedTuple):
    """The solve loop between two chunks.

    run:         index of the run in progress (its GA state is `state`).
    key:         the solve's key after the split that made this run's key.
    state:       the GAState after the last chunk done.
    candidates:  Chromosome (k,): best individuals of the finished runs (k may be 0).
    history:     dict of (G,) arrays over the generations done: run, wall_s, best_energy,
                 mean_energy, cycle_time.
    generations: generations of the finished runs.
    elapsed_s:   seconds of solve time spent so far (the wall clock goes on from there).
    """

    run: int
    key: jax.Array
    state: GAState
    candidates: Chromosome
    history: dict
    generations: int
    elapsed_s: float


def fingerprint(problem, settings, tour=None) -> str:
    """SHA-256 over the scene's arrays (as the objective sees them), the settings and the
    fixed tour (0-based, or None)."""
    h = hashlib.sha256()
    for leaf in jax.tree_util.tree_leaves(problem):
        a = np.asarray(leaf)
        h.update(str((a.dtype.str, a.shape)).encode())
        h.update(a.tobytes())
    h.update(json.dumps([dict(settings._asdict()), tour], sort_keys=True).encode())
    return h.hexdigest()


_STATE_ARRAYS = (
    "fitness",
    "energy",
    "violation",
    "best_energy",
    "best_violation",
    "generation",
    "stall",
)


def _arrays(ck: Checkpoint) -> dict[str, np.ndarray]:
    out = {}
    state = ck.state
    for field in _STATE_ARRAYS:
        out[f"state.{field}"] = np.asarray(getattr(state, field))
    for part in ("population", "best"):
        for field in Chromosome._fields:
            out[f"state.{part}.{field}"] = np.asarray(getattr(getattr(state, part), field))
    out["state.key"] = np.asarray(jax.random.key_data(state.key))
    out["key"] = np.asarray(jax.random.key_data(ck.key))
    for field in Chromosome._fields:
        out[f"candidates.{field}"] = np.asarray(getattr(ck.candidates, field))
    for field in history_lib.FIELDS:
        out[f"history.{field}"] = np.asarray(ck.history[field])
    return out


def save(folder, ck: Checkpoint, *, problem, settings, tour=None) -> Path:
    """Write `ck` as the next checkpoint in `folder`; returns the .json path."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    existing = sorted(_checkpoints(folder))
    seq = existing[-1][0] + 1 if existing else 0
    stem = f"ckpt-{seq:06d}"
    buf = io.BytesIO()
    np.savez(buf, **_arrays(ck))
    data = buf.getvalue()
    write_atomic(folder / f"{stem}.npz", data)
    meta = {
        "format": FORMAT,
        "version": VERSION,
        "fingerprint": fingerprint(problem, settings, tour),
        "settings": dict(settings._asdict()),
        "run": int(ck.run),
        "generation": int(ck.state.generation),
        "generations": int(ck.generations),
        "elapsed_s": float(ck.elapsed_s),
        "key_impl": str(jax.random.key_impl(ck.key)),
        "npz": f"{stem}.npz",
        "npz_sha256": hashlib.sha256(data).hexdigest(),
    }
    path = folder / f"{stem}.json"
    write_atomic(path, (json.dumps(meta, indent=1) + "\n").encode())
    for old_seq, old_json in existing:  # only now: the new checkpoint is complete
        old_json.unlink(missing_ok=True)
        (folder / f"ckpt-{old_seq:06d}.npz").unlink(missing_ok=True)
    for tmp in folder.glob("*ckpt-*.tmp"):  # a killed writer's (write_atomic's ".NAME....tmp")
        tmp.unlink(missing_ok=True)
    return path


def _checkpoints(folder: Path):
    for p in folder.iterdir() if folder.is_dir() else ():
        m = _NAME.match(p.name)
        if m:
            yield int(m.group(1)), p


def latest(folder) -> Path:
    """The newest checkpoint's .json in `folder`; CheckpointError when there is none."""
    folder = Path(folder)
    if not folder.is_dir():
        raise CheckpointError(f"{folder}: no such checkpoint folder")
    found = sorted(_checkpoints(folder))
    if not found:
        raise CheckpointError(f"{folder}: no checkpoint (ckpt-NNNNNN.json) in this folder")
    return found[-1][1]


def read_settings(folder) -> dict:
    """The settings the newest checkpoint in `folder` was made with (validated as a mapping)."""
    path = latest(folder)
    meta = _read_meta(path)
    return meta["settings"]


def _read_meta(path: Path) -> dict:
    def fail(msg):
        raise CheckpointError(f"{path}: {msg}")

    try:
        meta = json.loads(path.read_bytes().decode("utf-8"))
    except (OSError, UnicodeDecodeError, ValueError) as err:
        fail(f"not a readable JSON checkpoint ({' '.join(str(err).split())[:120]})")
    if not isinstance(meta, dict):
        fail("not a checkpoint (expected a JSON object)")
    if meta.get("format") != FORMAT:
        fail(f"not a jaxbump checkpoint (format {meta.get('format')!r})")
    if meta.get("version") != VERSION:
        fail(f"checkpoint version {meta.get('version')!r}, this jaxbump reads {VERSION}")
    kinds = {
        "fingerprint": str,
        "settings": dict,
        "run": int,
        "generation": int,
        "generations": int,
        "elapsed_s": (int, float),
        "key_impl": str,
        "npz": str,
        "npz_sha256": str,
    }
    for key, kind in kinds.items():
        if key not in meta:
            fail(f"missing key {key!r}")
        if not isinstance(meta[key], kind) or isinstance(meta[key], bool):
            fail(f"{key}: wrong type {type(meta[key]).__name__}")
    if meta["run"] < 0 or meta["generation"] < 0 or meta["generations"] < 0:
        fail("run and generation counts must be >= 0")
    if not np.isfinite(meta["elapsed_s"]) or meta["elapsed_s"] < 0:
        fail("elapsed_s must be a finite number >= 0")
    if Path(meta["npz"]).name != meta["npz"] or not meta["npz"].endswith(".npz"):
        fail(f"npz: expected a file name in the same folder, got {meta['npz']!r}")
    return meta


class _Arrays:
    """A checkpoint's arrays, read back with their shapes, dtypes and values checked; every
    defect a CheckpointError naming the .npz file."""

    def __init__(self, npz: Path, meta: dict):
        self.npz = npz
        try:
            data = npz.read_bytes()
        except OSError as err:
            self.fail(f"cannot read its arrays: {err.strerror or err}")
        if hashlib.sha256(data).hexdigest() != meta["npz_sha256"]:
            self.fail("truncated or altered (its SHA-256 does not match the checkpoint's record)")
        try:
            with np.load(io.BytesIO(data), allow_pickle=False) as f:
                self.arrays = {k: f[k] for k in f.files}
        except (ValueError, OSError, zipfile.BadZipFile, EOFError) as err:
            self.fail(f"not a readable .npz ({' '.join(str(err).split())[:120]})")

    def fail(self, msg):
        raise CheckpointError(f"{self.npz}: {msg}")

    def get(self, name, shape, dtype):
        if name not in self.arrays:
            self.fail(f"missing array {name!r}")
        a = self.arrays[name]
        if a.dtype != np.dtype(dtype) or (shape is not None and a.shape != tuple(shape)):
            self.fail(f"{name}: expected {np.dtype(dtype)} {tuple(shape)}, got {a.dtype} {a.shape}")
        return a

    def leaf(self, name, like):
        return jnp.asarray(self.get(name, like.shape, like.dtype))

    def chromosome(self, prefix, like, leading=None) -> Chromosome:
        parts = {}
        for field in Chromosome._fields:
            t = getattr(like, field)
            shape = t.shape if leading is None else (leading,) + t.shape[1:]
            a = self.get(f"{prefix}.{field}", shape, t.dtype)
            if field == "tour" and a.size:
                m = a.shape[-1]
                if not np.all(np.sort(a.reshape(-1, m), axis=1) == np.arange(m)):
                    self.fail(f"{prefix}.tour: not permutations of the task ids")
            elif field != "tour" and not np.all(np.isfinite(a)):
                self.fail(f"{prefix}.{field}: non-finite angles")
            parts[field] = jnp.asarray(a)
        return Chromosome(**parts)

    def history(self) -> dict:
        history = {}
        for field in history_lib.FIELDS:
            if f"history.{field}" not in self.arrays:
                self.fail(f"missing array 'history.{field}'")
            history[field] = self.arrays[f"history.{field}"]
        sizes = {h.shape for h in history.values()}
        if len(sizes) != 1 or len(next(iter(sizes))) != 1:
            self.fail("history arrays must be 1-D and of one length")
        return history


def _state(arrays: _Arrays, template: GAState, state_key) -> GAState:
    t = template
    return GAState(
        population=arrays.chromosome("state.population", t.population),
        fitness=arrays.leaf("state.fitness", t.fitness),
        energy=arrays.leaf("state.energy", t.energy),
        violation=arrays.leaf("state.violation", t.violation),
        best=arrays.chromosome("state.best", t.best),
        best_energy=jnp.asarray(arrays.get("state.best_energy", (), t.best_energy.dtype)),
        best_violation=jnp.asarray(arrays.get("state.best_violation", (), t.best_violation.dtype)),
        generation=jnp.asarray(arrays.get("state.generation", (), np.int32)),
        stall=jnp.asarray(arrays.get("state.stall", (), np.int32)),
        key=state_key,
    )


def load(folder, *, problem, settings, template: GAState, tour=None) -> Checkpoint:
    """The newest checkpoint in `folder`, checked against this scene and settings and against
    `template` (a GAState of the right shapes, e.g. from jax.eval_shape of ga.init)."""
    path = latest(folder)
    meta = _read_meta(path)

    def fail(msg):
        raise CheckpointError(f"{path}: {msg}")

    if meta["settings"] != dict(settings._asdict()):
        diff = [k for k in settings._fields if meta["settings"].get(k) != getattr(settings, k)]
        fail(f"made with other settings ({', '.join(diff) or 'keys'} differ)")
    if meta["fingerprint"] != fingerprint(problem, settings, tour):
        fail("made for another scene (the scene's fingerprint differs)")
    if meta["run"] >= settings.runs:
        fail(f"run {meta['run']} is beyond the {settings.runs} runs of the settings")
    arrays = _Arrays(path.with_name(meta["npz"]), meta)
    key_shape = jax.random.key_data(jax.random.key(0)).shape
    impl = meta["key_impl"]
    try:
        wrap = lambda a: jax.random.wrap_key_data(jnp.asarray(a), impl=impl)  # noqa: E731
        state_key = wrap(arrays.get("state.key", key_shape, np.uint32))
        key = wrap(arrays.get("key", key_shape, np.uint32))
    except (ValueError, TypeError, KeyError) as err:
        fail(f"key_impl {impl!r} is not usable ({' '.join(str(err).split())[:80]})")
    state = _state(arrays, template, state_key)
    if int(state.generation) != meta["generation"] or int(state.stall) < 0:
        arrays.fail("state.generation does not match the record")
    cand = arrays.arrays.get("candidates.tour")
    k = 0 if cand is None or cand.ndim != 2 else cand.shape[0]
    return Checkpoint(
        run=meta["run"],
        key=key,
        state=state,
        candidates=arrays.chromosome("candidates", template.population, leading=k),
        history=arrays.history(),
        generations=meta["generations"],
        elapsed_s=float(meta["elapsed_s"]),
    )
