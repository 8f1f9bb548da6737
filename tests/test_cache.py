"""The persistent compilation cache (jaxbump/cache.py): shared by processes, on by default, off
on request. Each case runs fresh interpreters, since the cache is per process state."""

import json
import os
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor

from conftest import ROOT

# A short solve of scene 1 (one run): the GA chunk, init, decoding and the checker compile. Prints
# the result and how many compilations missed and hit the persistent cache.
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
    # the cache is under test, not the search: no polish, no motion samples (fewer programs)
    sol = jaxbump.solve(scene, seed=0, population=16, generations=4, runs=1, polish=0,
                        motion_samples=0)
    found = {"cycle_time": sol.result.cycle_time, "tour": list(sol.result.tour)}
else:  # one small program
    import jax, jax.numpy as jnp
    found = {"value": float(jax.jit(lambda x: jnp.sin(x).sum() * 3.0)(jnp.arange(5.0)))}
print(json.dumps({"directory": str(jaxbump._cache.directory()), **found, **counts}))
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
    return sorted(p.name for p in path.glob("*-cache"))


def test_two_processes_share_one_cache_and_the_second_compiles_nothing(tmp_path):
    cache_dir = tmp_path / "xla"
    # two processes at once on an empty cache: both write, neither reads half a file
    with ThreadPoolExecutor(2) as pool:
        first, second = pool.map(lambda _: _run({}, cache_dir), range(2))
    assert first["directory"] == str(cache_dir)
    assert first["miss"] > 0 and _entries(cache_dir)
    assert (first["cycle_time"], first["tour"]) == (second["cycle_time"], second["tour"])
    stored = _entries(cache_dir)
    third = _run({}, cache_dir)
    assert third["miss"] == 0 and third["hit"] >= len(stored)
    assert (third["cycle_time"], third["tour"]) == (first["cycle_time"], first["tour"])
    assert _entries(cache_dir) == stored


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
    cli = [sys.executable, "-m", "jaxbump.cli"]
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
