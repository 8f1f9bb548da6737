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

Sharing: two processes may use one directory at once. JAX's LRU file cache takes a file lock
(the `filelock` package) around every read and write when a size limit is set, so we always set
one (`MAX_BYTES`); without a limit JAX writes entries unlocked, and a reader could load half a
file. Least recently used entries are evicted past the limit. A lost or corrupt entry only
costs a recompilation: JAX treats cache errors as misses.
"""

from __future__ import annotations

import os
from pathlib import Path

import jax

# Past this many bytes on disk, the least recently used executables are evicted. A solve of
# a shipped scene writes about 2 MB (some 230 entries).
MAX_BYTES = 1 << 30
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
    return path


def disable() -> None:
    """No persistent cache for the rest of this process (compilations already loaded stay)."""
    jax.config.update("jax_enable_compilation_cache", False)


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
