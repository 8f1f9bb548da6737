"""What one write to the persistent compilation cache costs with N entries already there: JAX's
own file cache (jax._src.lru_cache.LRUCache with a size limit, which jaxbump used to get) against
jaxbump's SharedDirectoryCache (tools/cache.py). Entries of ENTRY_BYTES, like the small eager
programs that are most of a solve's ~300.

    python benchmarks/cache_put.py [--entries 250,1000,4000] [--puts 20]

Prints the median time of a put and of a get at each size, and their ratio.
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from pathlib import Path

ENTRY_BYTES = 8_000


def _fill(path: Path, n: int) -> None:
    stamp = time.time_ns().to_bytes(8, "little")
    for i in range(n):
        (path / f"fill{i}-cache").write_bytes(b"x" * ENTRY_BYTES)
        (path / f"fill{i}-atime").write_bytes(stamp)


def _median_ms(fn, keys) -> float:
    times = []
    for key in keys:
        start = time.perf_counter()
        fn(key)
        times.append(time.perf_counter() - start)
    return 1000 * statistics.median(times)


def measure(n: int, puts: int) -> dict:
    from jax._src.lru_cache import LRUCache

    from jaxbump.tools.cache import MAX_BYTES, SharedDirectoryCache

    row = {"entries": n}
    value = b"y" * ENTRY_BYTES
    for name, make in (
        ("jax", lambda p: LRUCache(str(p), max_size=MAX_BYTES)),
        ("jaxbump", lambda p: SharedDirectoryCache(p, MAX_BYTES)),
    ):
        with tempfile.TemporaryDirectory() as folder:
            path = Path(folder)
            _fill(path, n)
            store = make(path)
            store.put("warmup", value)  # ours scans the folder's size once, at its first put
            keys = [f"new{i}" for i in range(puts)]
            row[f"{name}_put_ms"] = _median_ms(lambda k, s=store: s.put(k, value), keys)
            row[f"{name}_get_ms"] = _median_ms(store.get, keys)
    return row


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--entries", default="250,1000,4000")
    parser.add_argument("--puts", type=int, default=20)
    args = parser.parse_args(argv)
    print("entries  jax put ms  jaxbump put ms  ratio  jax get ms  jaxbump get ms")
    for n in (int(x) for x in args.entries.split(",")):
        r = measure(n, args.puts)
        print(
            f"{n:7d}  {r['jax_put_ms']:10.2f}  {r['jaxbump_put_ms']:14.2f}  "
            f"{r['jax_put_ms'] / r['jaxbump_put_ms']:5.0f}  {r['jax_get_ms']:10.2f}  "
            f"{r['jaxbump_get_ms']:14.2f}"
        )


if __name__ == "__main__":
    main()
