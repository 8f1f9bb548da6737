"""The persistent compilation cache (tools/cache.py): shared by processes, on by default, off
on request. Each case runs fresh interpreters, since the cache is per process state."""

import json
import os
import subprocess
import sys
import threading
import time
from concurrent.futures import ThreadPoolExecutor

import pytest
from conftest import ROOT

from jaxbump.search.result import write_atomic
from jaxbump.tools import cache

# A short solve of scene 1 (one run, the paper's GA): its chunk, init, decoding and the checker
# compile. Prints the result and how many compilations missed and hit the persistent cache.
_SCRIPT = """
import json, sys
import jax.monitoring as monitoring
counts = {"miss": 0, "hit": 0}
def listen(event, **kwargs):
    if event == "/jax/compilation_cache/cache_misses":
        counts["miss"] += 1
    elif event == "/jax/compilation_cache/cache_hits":
        counts["hit"] += 1
monitoring.register_event_listener(listen)
import jaxbump
if sys.argv[2] == "solve":
    scene = jaxbump.load_scene(sys.argv[1])
    # the cache is under test, not the search: the paper's GA alone (no cluster seeding, no
    # refinement, no motion samples: the fewest programs)
    sol = jaxbump.solve(scene, seed=0, population=16, generations=4, runs=1, preset="paper")
    found = {"cycle_time": sol.result.cycle_time, "tour": list(sol.result.tour)}
else:  # one small program
    import jax, jax.numpy as jnp
    found = {"value": float(jax.jit(lambda x: jnp.sin(x).sum() * 3.0)(jnp.arange(5.0)))}
store = type(jaxbump._cache.installed()).__name__
print(json.dumps({"directory": str(jaxbump._cache.directory()), "store": store, **found, **counts}))
"""


def _run(env_extra, cache_dir=None, work="solve"):
    env = {k: v for k, v in os.environ.items() if not k.startswith(("JAX_", "JAXBUMP_"))}
    env.update(env_extra)
    if cache_dir is not None:
        env["JAXBUMP_CACHE_DIR"] = str(cache_dir)
    out = subprocess.run(
        [sys.executable, "-c", _SCRIPT, str(ROOT / "configs" / "scene1.toml"), work],
        env=env,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert out.returncode == 0, out.stderr[-2000:]
    return json.loads(out.stdout.strip().splitlines()[-1])


def _entries(path):
    """The XLA executables in a cache folder (not the stored programs beside them)."""
    return sorted(p.name for p in path.glob("*-cache") if not p.name.startswith("program-"))


def _programs(path):
    """The stored programs (jaxbump.world.programs) in a cache folder."""
    return sorted(p.name for p in path.glob("program-*-cache"))


def test_two_processes_share_one_cache_and_the_second_compiles_nothing(tmp_path):
    cache_dir = tmp_path / "xla"
    # two processes at once on an empty cache: each compiles or reads the same entries, neither
    # reads half a file (the store's renames; the torn-file test below reads 200 times)
    with ThreadPoolExecutor(2) as pool:
        pair = list(pool.map(lambda _: _run({}, cache_dir, work="small"), range(2)))
    small = _entries(cache_dir)
    assert small and all(p["store"] == "SharedDirectoryCache" for p in pair)
    assert all(p["miss"] + p["hit"] == len(small) for p in pair)
    assert max(p["miss"] for p in pair) > 0
    assert pair[0]["value"] == pair[1]["value"]
    # a solve writes its programs; a second process compiles none of them again
    first = _run({}, cache_dir)
    assert first["directory"] == str(cache_dir) and first["store"] == "SharedDirectoryCache"
    assert first["miss"] > 0 and len(_entries(cache_dir)) > len(small)
    stored, programs = _entries(cache_dir), _programs(cache_dir)
    assert programs  # the GA's init and chunk at least
    second = _run({}, cache_dir)
    assert second["miss"] == 0 and second["hit"] >= len(stored) - len(small)
    assert (second["cycle_time"], second["tour"]) == (first["cycle_time"], first["tour"])
    assert _entries(cache_dir) == stored and _programs(cache_dir) == programs


def test_cache_off_by_environment(tmp_path):
    cache_dir = tmp_path / "xla"
    out = _run({"JAXBUMP_CACHE": "off"}, cache_dir, work="small")
    assert out["directory"] == "None" and out["hit"] == 0
    assert not cache_dir.exists() or not _entries(cache_dir)


def test_a_cache_the_user_configured_is_left_alone(tmp_path):
    theirs = tmp_path / "theirs"
    out = _run({"JAX_COMPILATION_CACHE_DIR": str(theirs)}, tmp_path / "ours", work="small")
    assert out["directory"] == str(theirs)
    assert not (tmp_path / "ours").exists()


def test_cli_no_cache_and_the_cache_command(tmp_path):
    env = {k: v for k, v in os.environ.items() if not k.startswith(("JAX_", "JAXBUMP_"))}
    env["JAXBUMP_CACHE_DIR"] = str(tmp_path / "xla")
    cli = [sys.executable, "-m", "jaxbump.tools.cli"]
    out = subprocess.run(cli + ["cache"], env=env, capture_output=True, text=True, check=True)
    assert str(tmp_path / "xla") in out.stdout and "0 files" in out.stdout
    out = subprocess.run(
        cli + ["--no-cache", "cache"], env=env, capture_output=True, text=True, check=True
    )
    assert "off" in out.stdout
    (tmp_path / "xla" / "x-cache").write_bytes(b"1234")
    out = subprocess.run(
        cli + ["cache", "--clear"], env=env, capture_output=True, text=True, check=True
    )
    assert "1 files" in out.stdout and "cleared" in out.stdout
    assert not _entries(tmp_path / "xla")


def test_jaxs_own_cache_and_ours_read_each_others_entries(tmp_path):
    from jax._src import lru_cache  # in every JAX the package supports (>= 0.4.36)

    theirs = lru_cache.LRUCache(str(tmp_path), max_size=1 << 20)
    ours = cache.SharedDirectoryCache(tmp_path)
    theirs.put("a", b"from jax")
    ours.put("b", b"from us")
    assert ours.get("a") == b"from jax" and theirs.get("b") == b"from us"
    theirs.put("c", b"x" * 1000)  # JAX's eviction scan reads every entry's access time
    assert sorted(k for k, _, _ in ours.entries()) == ["a", "b", "c"]
    assert ours.get("missing") is None
    with pytest.raises(ValueError):
        ours.get("")


def test_the_least_recently_used_entries_go_past_the_limit(tmp_path):
    store = cache.SharedDirectoryCache(tmp_path, max_bytes=1000)
    for key in "abcd":
        store.put(key, b"x" * 200)
        time.sleep(0.002)
    assert store.get("a") == b"x" * 200  # a is now the most recently used
    store.put("e", b"y" * 200)  # 1000 bytes: at the limit, nothing goes
    assert sorted(k for k, _, _ in store.entries()) == list("abcde")
    store.put("f", b"z" * 200)  # past it: down to EVICT_TO of the limit, oldest use first
    kept = sorted(k for k, _, _ in store.entries())
    assert kept == ["a", "d", "e", "f"] and sum(s for _, _, s in store.entries()) <= 800
    store.put("big", b"w" * 1001)  # larger than the whole limit: not kept
    assert store.get("big") is None
    store.put("e", b"other")  # an entry is never rewritten
    assert store.get("e") == b"y" * 200
    store.clear()
    assert store.entries() == []


def test_a_reader_sees_a_whole_entry_or_none_and_no_temporary_file_stays(tmp_path):
    """Two writers replace one file with values of 4 MB while a reader reads it: every read is
    one of the values, whole (the rename is atomic); a stale temporary file (a killed writer)
    goes at the next scan."""
    target = tmp_path / "k-cache"
    values = [bytes([i]) * (4 << 20) for i in range(2)]
    stop, seen = threading.Event(), []

    def write(value):
        while not stop.is_set():
            write_atomic(target, value, durable=False)

    def read():
        for _ in range(200):
            seen.append(target.read_bytes())

    write_atomic(target, values[0], durable=False)
    writers = [threading.Thread(target=write, args=(v,)) for v in values]
    for w in writers:
        w.start()
    read()
    stop.set()
    for w in writers:
        w.join()
    assert all(v in values for v in seen)
    assert [p.name for p in tmp_path.iterdir()] == ["k-cache"]
    stale = tmp_path / ".x-cache.1.tmp"
    stale.write_bytes(b"half")
    fresh = tmp_path / ".y-cache.2.tmp"
    fresh.write_bytes(b"half")
    old = time.time() - cache.STALE_TEMP_SECS - 10
    os.utime(stale, (old, old))
    assert [k for k, _, _ in cache.SharedDirectoryCache(tmp_path).entries()] == ["k"]
    assert not stale.exists() and fresh.exists()
