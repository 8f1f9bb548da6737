import importlib.util
import os
import sys
from pathlib import Path

import pytest

os.environ.setdefault("XLA_FLAGS", "--xla_cpu_multi_thread_eigen=false")

ROOT = Path(__file__).resolve().parents[1]
CONFIGS = ROOT / "configs"

# One persistent XLA compilation cache for the whole run (jaxbump/tools/cache.py, the one users get,
# in a folder of its own): the xdist workers and the CLI subprocesses the tests start (they
# inherit the environment) compile many of the same programs (a solve of scene 1 at a small
# population, say); each is then compiled once, not once per process. JAXBUMP_TEST_CACHE=
# (empty) turns it off.
_cache = os.environ.setdefault("JAXBUMP_TEST_CACHE", str(ROOT / ".pytest_cache" / "jax"))
if _cache:
    os.environ.setdefault("JAXBUMP_CACHE_DIR", _cache)
else:
    os.environ.setdefault("JAXBUMP_CACHE", "off")

def pinned_module():
    """benchmarks/pinned.py as a module (it imports only the standard library and its folder's
    `cli_args`)."""
    path = ROOT / "benchmarks" / "pinned.py"
    spec = importlib.util.spec_from_file_location("pinned", path)
    module = importlib.util.module_from_spec(spec)
    sys.path.insert(0, str(path.parent))  # its `cli_args`
    try:
        spec.loader.exec_module(module)
    finally:
        sys.path.remove(str(path.parent))
    return module


# The small solve of tests/data/pinned_small.json (benchmarks/pinned.py SMALL, defined there
# once; test_pinned.py checks the file was written with it): every stage of the default solve
# on a small GA. A test that solves a shipped scene with these settings loads the pinned test's
# compiled programs from the shared cache instead of compiling its own.
SMALL = pinned_module().SMALL


def scene_with_ga(folder: Path, name: str, keys: dict) -> Path:
    """A copy of configs/<name>.toml in `folder` whose [ga] table also sets `keys`."""
    text = (CONFIGS / f"{name}.toml").read_text()
    if "\n[ga]" not in text:
        text += "\n[ga]\n"
    lines = text.splitlines()
    at = lines.index("[ga]") + 1
    lines[at:at] = [f"{k} = {v}" for k, v in keys.items()]
    path = Path(folder) / f"{name}.toml"
    path.write_text("\n".join(lines) + "\n")
    return path


def small_scene(folder: Path, name: str) -> tuple[Path, list[str]]:
    """SMALL for the CLI: a copy of configs/<name>.toml in `folder` whose [ga] table sets
    the keys the CLI has no flag for (cluster_seed, roadmap, ...), and the `jaxbump solve`
    arguments that set the rest. A CLI solve of it is the pinned test's solve of that scene, on
    its compiled programs."""
    flags = ("population", "generations")
    path = scene_with_ga(folder, name, {k: v for k, v in SMALL.items() if k not in flags})
    args = ["--population", str(SMALL["population"]), "--generations", str(SMALL["generations"])]
    return path, args


def small_config(scene):
    """The GAConfig of a solve of `scene` with SMALL: GA unit tests on it (chunks of 25
    generations, the solve's) run the pinned test's compiled init and chunk."""
    from jaxbump.evolution.settings import resolve

    return resolve(scene, **SMALL).config


# The sweeps' small GA, without motion samples ([ga] of a sweep spec): tests/test_sweep.py's
# scene 1 x 2 seeds x 2 rates and each of tests/test_dask_sweep.py's batches of 4 runs of scene 1
# are one compiled program. No refinement: the sweep's own mechanics are under test there (one
# test runs the solve's stages after the GA, test_sweep.test_each_run_is_the_solves_search).
SWEEP_GA = """[ga]
population = 16
generations = 6
stall_generations = 6
runs = 1
motion_samples = 0
two_opt = 0
elbow_flip = false
refine_pool = 0
roadmap = 0
descent = 0
"""


# The files that take longest on 2 cores from a clean cache, longest first; the rest follow in
# their own order. xdist hands whole files to the workers (--dist loadfile, pyproject.toml) in
# collection order (--no-loadscope-reorder): the long ones start first and short ones fill the
# end, so that no worker runs one long file alone at the end (longest processing time first).
# test_pinned.py and test_colliding.py open: no program in common, so the two workers do not
# compile the same one at the same time; the later files load scene 1's from the cache.
LONGEST_FIRST = (
    "test_pinned.py",
    "test_colliding.py",
    "test_islands.py",
    "test_ga.py",
    "test_refine.py",
    "test_cluster.py",
    "test_roadmap.py",
    "test_notebook_02.py",
    "test_sweep.py",
    "test_constraint.py",
    "test_choose.py",
    "test_checkpoint.py",
    "test_oracle.py",
    "test_wheel.py",
    "test_cache.py",
    "test_cli.py",
    "test_guards.py",
    "test_dask_sweep.py",
    "test_notebook_01.py",
    "test_export.py",
)


# The only skips the suite accepts: a test of an optional extra's feature where that extra is not
# installed (pytest.importorskip of one of these modules). Any other skip fails the run, so that a
# skip cannot hide the regression its test guards; `bash .ci/run` installs every extra, so there
# it skips nothing.
OPTIONAL_MODULES = {
    "numba": "bench",
    "dask.distributed": "dask",
    "mkdocstrings": "docs",
    "nbformat": "test",
    "nbclient": "test",
}
_SKIPS: list[str] = []


def pytest_runtest_logreport(report):
    if report.skipped and not hasattr(report, "wasxfail"):
        reason = report.longrepr[2] if isinstance(report.longrepr, tuple) else str(report.longrepr)
        allowed = any(f"could not import '{m}'" in reason for m in OPTIONAL_MODULES)
        if not allowed:
            _SKIPS.append(f"{report.nodeid}: {reason}")


def pytest_sessionfinish(session, exitstatus):
    if _SKIPS and not hasattr(session.config, "workerinput"):  # the controller's account
        session.config.pluginmanager.get_plugin("terminalreporter").write_line(
            "skipped for a reason other than a missing optional extra:\n  " + "\n  ".join(_SKIPS),
            red=True,
        )
        if session.exitstatus == 0:
            session.exitstatus = 1


def pytest_collection_modifyitems(session, config, items):
    rank = {name: i for i, name in enumerate(LONGEST_FIRST)}
    items.sort(key=lambda item: rank.get(item.path.name, len(rank)))  # stable: within a file


@pytest.fixture(scope="session")
def configs():
    return CONFIGS


NOTEBOOKS = sorted((ROOT / "notebooks").glob("*.ipynb"))


def execute_notebook(path, monkeypatch):
    """Run a notebook top to bottom with small settings (JAXBUMP_NOTEBOOK_SMALL=1); returns the
    error outputs of its cells (none when it ran)."""
    nbformat = pytest.importorskip("nbformat")
    nbclient = pytest.importorskip("nbclient")
    monkeypatch.setenv("JAXBUMP_NOTEBOOK_SMALL", "1")
    monkeypatch.setenv("MPLBACKEND", "Agg")
    nb = nbformat.read(path, as_version=4)
    client = nbclient.NotebookClient(
        nb, timeout=600, kernel_name="python3", resources={"metadata": {"path": str(path.parent)}}
    )
    client.execute()
    return [
        out
        for cell in nb.cells
        if cell.cell_type == "code"
        for out in cell.get("outputs", [])
        if out.get("output_type") == "error"
    ]
