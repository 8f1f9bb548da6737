"""The persistent XLA compilation cache: compile once per machine, not once per process.

Every `jaxbump solve` traces the same programs (a GA chunk, init, the checker's batches) for
a scene of the same shapes; XLA's compilation of them is most of a short solve's wall time.
JAX can keep compiled executables on disk, keyed by the program, the JAX/XLA versions, the
flags and the device, so a second process that builds the same program loads it instead.

`import jaxbump` turns that cache on, in the user's cache directory:

- ``$JAXBUMP_CACHE_DIR`` if set, else ``$XDG_CACHE_HOME/jaxbump/xla``, else
  ``~/.cache/jaxbump/xla``;
- ``JAXBUMP_CACHE=off`` (or ``0``, ``false``, ``no``) in the environment, or
  ``jaxbump --no-cache ...``, or `disable()` before the first compilation, turns it off;
- a JAX cache the user configured already (``JAX_COMPILATION_CACHE_DIR``, or
  ``jax.config.update("jax_compilation_cache_dir", ...)`` before the import) is left alone.

Sharing: two processes may use one directory at once. JAX's own file cache (its LRUCache)
takes a lock around every read and write and, before every write, reads the size and access
time of every entry in the directory to decide what to evict: a write costs time in proportion
to the entries held (150 ms at 3,800 entries, 2 cores), all processes wait on the one lock, and
a cache that has seen a few scenes holds thousands (one solve writes some 200-300). `enable()`
therefore gives JAX `SharedDirectoryCache` instead, in the same layout (`KEY-cache`, the
executable, and `KEY-atime`, its last use), so either reads what the other wrote: no lock, every
file written to a temporary name and renamed into place (a reader sees a whole entry or none),
and the directory scanned only when this process's count of its bytes passes the limit
(`MAX_BYTES`; then the least recently used entries go) or every `RESCAN_PUTS` writes. The limit
is therefore soft: processes writing at once can pass it by what they wrote since their last
scan. Where JAX's internals differ from those this was written against, JAX's own cache is
used. The store is given to JAX when the cache is enabled, so a later
``jax.config.update("jax_compilation_cache_dir", ...)`` does not move it (`enable(path)`
does). A lost or corrupt entry only costs a recompilation: JAX treats cache errors as misses.
"""

from __future__ import annotations

import os
import time
from pathlib import Path

import jax

from jaxbump.search.result import write_atomic
from jaxbump.world import programs

# Past this many bytes on disk, the least recently used executables are evicted, down to
# EVICT_TO of it. A solve of a shipped scene writes about 2-3 MB (some 300 entries).
MAX_BYTES = 1 << 30
EVICT_TO = 0.8
# A process rescans the directory's size after this many writes of its own (other processes'
# writes count from then on).
RESCAN_PUTS = 1000
# Temporary files older than this (a process killed mid-write) are deleted by the next scan.
STALE_TEMP_SECS = 3600.0
# Cache every program, however quick its compilation: a solve compiles some 200 small ones
# (decoding, the checker, plots' helpers), which together cost seconds but each well under
# JAX's default threshold of 1 s.
MIN_COMPILE_SECS = 0.0
_OFF = {"0", "off", "false", "no"}


def default_dir() -> Path:
    """Where the cache lives unless told otherwise (see the module docstring)."""
    if os.environ.get("JAXBUMP_CACHE_DIR"):
        return Path(os.environ["JAXBUMP_CACHE_DIR"]).expanduser()
    base = os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache"
    return Path(base).expanduser() / "jaxbump" / "xla"


def enable(directory: str | os.PathLike | None = None) -> Path:
    """Use `directory` (default `default_dir()`) as the persistent compilation cache.

    Call before the programs to be cached are compiled; returns the directory. Raises
    ImportError without the `filelock` package (a dependency of jaxbump): an unlocked cache is
    not safe to share between processes."""
    import filelock  # noqa: F401  (JAX imports it itself; here only to fail early)

    path = Path(directory).expanduser() if directory is not None else default_dir()
    path.mkdir(parents=True, exist_ok=True)
    jax.config.update("jax_compilation_cache_dir", str(path))
    jax.config.update("jax_compilation_cache_max_size", MAX_BYTES)
    jax.config.update("jax_persistent_cache_min_compile_time_secs", MIN_COMPILE_SECS)
    jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)
    jax.config.update("jax_enable_compilation_cache", True)
    store = SharedDirectoryCache(path)
    # the stored programs (jaxbump.world.programs) live beside the executables, in the same
    # store, so they are evicted and written as they are
    programs.use(store if _install(store) else None)
    return path


def disable() -> None:
    """No persistent cache for the rest of this process (compilations already loaded stay)."""
    jax.config.update("jax_enable_compilation_cache", False)
    programs.use(None)


def directory() -> Path | None:
    """The cache directory in use, or None when the cache is off."""
    if not jax.config.jax_enable_compilation_cache:
        return None
    path = jax.config.jax_compilation_cache_dir
    return Path(path) if path else None


def enable_default() -> Path | None:
    """What `import jaxbump` does: respect JAXBUMP_CACHE=off and a cache the user set up
    already, else `enable()`. A directory that cannot be created, or a missing `filelock`,
    leaves the cache off: neither must stop a solve."""
    if os.environ.get("JAXBUMP_CACHE", "").strip().lower() in _OFF:
        disable()
        return None
    if jax.config.jax_compilation_cache_dir:
        return directory()
    try:
        return enable()
    except (OSError, ImportError):
        return None


_CACHE, _ATIME = "-cache", "-atime"  # JAX's LRUCache layout
_TEMP = ".tmp"


try:  # JAX's internals the store is given to (`_install`); JAX imported them already
    from jax._src import compilation_cache as _jax_cache
    from jax._src.compilation_cache_interface import CacheInterface as _Interface
except ImportError:
    _jax_cache, _Interface = None, object
_JAX_NAMES = ("_cache", "_cache_initialized", "_cache_initialized_mutex")


class SharedDirectoryCache(_Interface):
    """JAX's persistent-cache protocol (`get(key) -> bytes | None`, `put(key, bytes)`) on a
    directory that processes share without a lock (module docstring)."""

    def __init__(self, path, max_bytes: int = MAX_BYTES):
        self._path = Path(path)
        self.max_bytes = max_bytes
        self._bytes = None  # the directory's size at the last scan plus this process's writes
        self._puts = 0

    def get(self, key: str) -> bytes | None:
        if not key:
            raise ValueError("key cannot be empty")
        try:
            value = (self._path / f"{key}{_CACHE}").read_bytes()
        except FileNotFoundError:
            return None
        self._used(key)
        return value

    def put(self, key: str, value: bytes) -> None:
        if not key:
            raise ValueError("key cannot be empty")
        target = self._path / f"{key}{_CACHE}"
        if len(value) > self.max_bytes or target.exists():
            return
        self._used(key)  # the access time first: JAX's own scan reads it for every entry
        write_atomic(target, value, durable=False)
        self._puts += 1
        if self._bytes is None or self._puts % RESCAN_PUTS == 0:
            self._bytes = sum(size for _, _, size in self.entries(times=False))
        else:
            self._bytes += len(value)
        if self._bytes > self.max_bytes:
            self.evict(int(EVICT_TO * self.max_bytes))

    def clear(self) -> None:
        for key, _, _ in self.entries(times=False):
            self._remove(key)

    def entries(self, times: bool = True) -> list[tuple[str, int, int]]:
        """(key, last use in ns, bytes) of every entry (last use 0 where its time is missing,
        or with `times=False`); deletes stale temporary files on the way."""
        found, now = [], time.time()
        for path in self._path.iterdir():
            try:
                if path.name.endswith(_TEMP):
                    if now - path.stat().st_mtime > STALE_TEMP_SECS:
                        path.unlink(missing_ok=True)
                    continue
                if not path.name.endswith(_CACHE):
                    continue
                size = path.stat().st_size
            except FileNotFoundError:  # removed by another process meanwhile
                continue
            key = path.name[: -len(_CACHE)]
            found.append((key, self._last_use(key) if times else 0, size))
        return found

    def evict(self, target_bytes: int) -> None:
        """Remove the least recently used entries until the directory holds at most
        `target_bytes`."""
        entries = sorted(self.entries(), key=lambda e: (e[1], e[0]))
        total = sum(size for _, _, size in entries)
        for key, _, size in entries:
            if total <= target_bytes:
                break
            self._remove(key)
            total -= size
        self._bytes = total

    def _used(self, key: str) -> None:
        stamp = time.time_ns().to_bytes(8, "little")
        write_atomic(self._path / f"{key}{_ATIME}", stamp, durable=False)

    def _last_use(self, key: str) -> int:
        try:
            stamp = (self._path / f"{key}{_ATIME}").read_bytes()
        except FileNotFoundError:
            return 0
        return int.from_bytes(stamp, "little") if len(stamp) == 8 else 0

    def _remove(self, key: str) -> None:
        (self._path / f"{key}{_CACHE}").unlink(missing_ok=True)
        (self._path / f"{key}{_ATIME}").unlink(missing_ok=True)


def _install(store: SharedDirectoryCache) -> bool:
    """Make `store` the cache JAX reads and writes; False (JAX's own cache stays) where JAX's
    internals are not those this was written against, or JAX's content check is on (its
    VerificationCache wraps its own cache)."""
    if _jax_cache is None or not all(hasattr(_jax_cache, n) for n in _JAX_NAMES):
        return False
    if getattr(jax.config, "jax_compilation_cache_check_contents", False):
        return False
    with _jax_cache._cache_initialized_mutex:
        _jax_cache._cache = store
        _jax_cache._cache_initialized = True
    return True


def installed() -> SharedDirectoryCache | None:
    """The SharedDirectoryCache JAX uses, or None (JAX's own cache, or none)."""
    store = getattr(_jax_cache, "_cache", None)
    return store if isinstance(store, SharedDirectoryCache) else None
