"""`jaxbump sweep`: many solves (scenes x seeds x rates), their GA runs as few compiled programs.

A sweep spec (TOML) names scenes, seeds and rates; every combination is one run, the search
`jaxbump solve` makes for that seed and those rates, with its keys and random draws (the batched
program rounds float32 in another order, so after many generations a run's plan is not bit for
bit solve's). Runs whose scenes give Problems of one shape and whose settings give one static
GAConfig form a batch: its GA runs are `ga.init` and `ga.chunk_generations` vmapped over the runs
(problems, keys, rates and generation limits are traced, so they batch), one compiled program per
batch whatever the number of seeds and rates. A run that terminates early idles (no-op steps)
until its batch is done. Between GA runs each run gets the solve's next start (its cluster seed,
`runs.next_start`), and after them the solve's stages and exact choice (`solver.finish`).

    scenes = ["../configs/scene1.toml"]   # paths relative to the spec file
    seeds = [0, 1]                        # or "0-9"
    crossover_rate = [0.6, 0.9]           # optional lists; default: each scene's [ga] value
    mutation_rate = [0.02, 0.05]
    mutation_sigma = [0.3]
    batch = 0                             # at most this many runs per program (0: no limit)
    [ga]                                  # any [ga] key, for every run (not seed or the rates)
    population = 200
    generations = 100
"""

from __future__ import annotations

import dataclasses
import itertools
import math
import time
import tomllib
from functools import partial
from pathlib import Path
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from jaxbump.evolution import ga, memory
from jaxbump.evolution import settings as settings_lib
from jaxbump.search import pool as cand
from jaxbump.search import runs as runs_lib
from jaxbump.search.pool import top_individuals
from jaxbump.search.result import write_atomic
from jaxbump.search.runs import Start, best_seeds, start_tours, successive
from jaxbump.search.solver import finish
from jaxbump.world import programs, tabular
from jaxbump.world.problem import make_problem
from jaxbump.world.scene import Scene, SceneError, check_ga_table, load_scene

RATES = ("crossover_rate", "mutation_rate", "mutation_sigma")
COLUMNS = (
    "run",
    "scene",
    "seed",
    "crossover_rate",
    "mutation_rate",
    "mutation_sigma",
    "tour",
    "cycle_time",
    "objective",
    "feasible",
    "max_position_error",
    "generations",
    "wall_time_s",
    "batch",
    "batch_runs",
    "result",
)


class SweepError(ValueError):
    """A malformed sweep spec; the message is one line: `file: key: what is wrong`."""


class SweepSpec(NamedTuple):
    source: str
    scenes: tuple[Scene, ...]
    seeds: tuple[int, ...]
    rates: dict  # rate name -> tuple of values, or None: each scene's own value
    ga: dict  # [ga] overrides for every run
    batch: int  # most runs per compiled program, 0: no limit


class RunSpec(NamedTuple):
    index: int
    scene: Scene
    seed: int
    rates: dict  # rate name -> value, or None: the scene's


def load_spec(path) -> SweepSpec:
    """Read and validate a sweep spec. Raises SweepError (or SceneError for a named scene)."""
    path = Path(path)
    try:
        text = path.read_bytes().decode("utf-8")
    except OSError as err:
        raise SweepError(f"{path}: cannot read file: {err.strerror or err}") from None
    except UnicodeDecodeError as err:
        raise SweepError(f"{path}: not UTF-8 text (byte {err.start})") from None
    return parse_spec(text, str(path), path.parent)


def _seeds(value, fail) -> tuple[int, ...]:
    if isinstance(value, str):
        try:
            return tuple(settings_lib.parse_seeds(value))
        except settings_lib.SeedError as err:
            fail(str(err))
    if not isinstance(value, list) or not value:
        fail("expected a non-empty list of integers or a range like '0-9'")
    for v in value:
        if not isinstance(v, int) or isinstance(v, bool) or not 0 <= v < 2**31:
            fail(f"seeds must be integers in [0, 2^31), got {v!r}")
    if len(set(value)) != len(value):
        fail("seeds repeat")
    return tuple(value)


def _rate(value, fail, name) -> tuple[float, ...]:
    if not isinstance(value, list) or not value:
        fail("expected a non-empty list of numbers")
    out = []
    for v in value:
        if not isinstance(v, int | float) or isinstance(v, bool) or not math.isfinite(v):
            fail(f"expected finite numbers, got {v!r}")
        if name != "mutation_sigma" and not 0.0 <= v <= 1.0:
            fail(f"a probability must be in [0, 1], got {v}")
        if name == "mutation_sigma" and v < 0.0:
            fail(f"must be >= 0, got {v}")
        out.append(float(v))
    if len(set(out)) != len(out):
        fail("values repeat")
    return tuple(out)


def parse_spec(text: str, source: str = "<string>", base=".") -> SweepSpec:
    """Validate sweep TOML text; scene paths are relative to `base`."""
    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as err:
        raise SweepError(f"{source}: invalid TOML: {' '.join(str(err).split())}") from None

    def failer(key):
        def fail(msg):
            raise SweepError(f"{source}: {key}: {msg}")

        return fail

    known = {"scenes", "seeds", "batch", "ga", *RATES}
    for key in doc:
        if key not in known:
            raise SweepError(f"{source}: {key}: unknown key (expected {', '.join(sorted(known))})")
    for key in ("scenes", "seeds"):
        if key not in doc:
            raise SweepError(f"{source}: {key}: missing required key")
    names = doc["scenes"]
    if not isinstance(names, list) or not names or not all(isinstance(n, str) for n in names):
        failer("scenes")("expected a non-empty list of scene file paths")
    scenes = []
    for name in names:
        try:
            scenes.append(load_scene(Path(base) / name))
        except SceneError as err:
            raise SweepError(f"{source}: scenes: {err}") from None
    labels = [s.name for s in scenes]
    if len(set(labels)) != len(labels):
        failer("scenes")(f"two scenes have the same name ({', '.join(labels)})")
    seeds = _seeds(doc["seeds"], failer("seeds"))
    rates = {k: _rate(doc[k], failer(k), k) if k in doc else None for k in RATES}
    batch = doc.get("batch", 0)
    if not isinstance(batch, int) or isinstance(batch, bool) or batch < 0:
        failer("batch")(f"expected an integer >= 0, got {batch!r}")
    table = doc.get("ga", {})
    if not isinstance(table, dict):
        failer("ga")("expected a table")
    for key in ("seed", *RATES):
        if key in table:
            failer(f"ga.{key}")(f"set {key} at the top level of a sweep (a list), not in [ga]")
    if table.get("variant") == "ga+refine":
        failer("ga.variant")("a sweep runs 'ga' or 'memetic' (use compare for ga+refine)")
    try:
        overrides = check_ga_table(table, source, label="ga.")
    except SceneError as err:
        raise SweepError(str(err)) from None
    for scene in scenes:
        if scene.ga.get("variant") == "ga+refine" and "variant" not in overrides:
            failer("scenes")(f"{scene.name}: variant 'ga+refine' cannot be swept (set ga.variant)")
    return SweepSpec(source, tuple(scenes), seeds, rates, overrides, batch)


def runs_of(spec: SweepSpec) -> list[RunSpec]:
    """Every (scene, seed, rates) combination, scenes outermost, in a fixed order."""
    axes = [spec.rates[k] or (None,) for k in RATES]
    out = []
    for scene, seed, values in itertools.product(spec.scenes, spec.seeds, itertools.product(*axes)):
        rates = {k: v for k, v in zip(RATES, values, strict=True) if v is not None}
        out.append(RunSpec(len(out), scene, seed, rates))
    return out


def _resolved(run: RunSpec, spec: SweepSpec) -> settings_lib.Resolved:
    return settings_lib.resolve(run.scene, **spec.ga, seed=run.seed, **run.rates)


def _shape_key(problem) -> tuple:
    return tuple((x.shape, str(x.dtype)) for x in jax.tree_util.tree_leaves(problem))


def batches(spec: SweepSpec) -> list[list[RunSpec]]:
    """Runs grouped into batches that share one compiled program: the same Problem shapes and
    the same static settings (GAConfig, candidates, runs and their seeding: plain or cluster
    seeds, and how many), at most spec.batch runs each."""
    groups: dict = {}
    for run in runs_of(spec):
        s, config, _ = _resolved(run, spec)
        # what the batch's runs share between GA runs: the seeds' shape and kind (after_run)
        seeding = (s.runs, s.seeding_fraction, cand.cluster_seeding(s, None), s.cluster_seed_plans)
        key = (_shape_key(make_problem(run.scene)), config, s.candidates, *seeding)
        groups.setdefault(key, []).append(run)
    out = []
    for runs in groups.values():
        size = spec.batch or len(runs)
        out += [runs[i : i + size] for i in range(0, len(runs), size)]
    return out


# -------------------------------------------------------------------------------------------
# The batched GA: ga.init and ga.chunk_generations vmapped over runs.


def _init_batch(keys, problems, seeds, starts, *, config):
    init = lambda k, p, s, t: ga.init(k, p, config, s, t)  # noqa: E731
    return jax.vmap(init)(keys, problems, seeds, starts)


def _chunk_batch(states, problems, params, max_gen, max_stall, *, config, length):
    step = partial(ga.chunk_generations, config=config, length=length)
    return jax.vmap(step)(states, problems, params, max_gen, max_stall)


init_batch = programs.jit(_init_batch, static_argnames="config")
chunk_batch = programs.jit(_chunk_batch, static_argnames=("config", "length"))
_top_batch = programs.jit(jax.vmap(top_individuals, in_axes=(0, None)), static_argnums=1)
_split_batch = programs.jit(jax.vmap(jax.random.split))


def _stack(trees):
    return jax.tree_util.tree_map(lambda *x: jnp.stack([jnp.asarray(v) for v in x]), *trees)


def _check_memory(states, problems, params, limits, config, chunk, size):
    """MemoryNeeded before any generation when the batch's compiled chunk would not fit."""
    compiled, _ = memory.compiled(
        chunk_batch, states, problems, params, *limits, config=config, length=chunk
    )
    m = compiled.memory_analysis()
    if m is None:
        return
    memory.refuse_if_short(
        memory.program_bytes(m),
        f"a sweep batch of {size} runs x population {config.population} needs about {{need}} "
        "(XLA's estimate) and {have} are available: set batch = N in the spec to run fewer "
        "runs per program",
    )


def _next_keys(keys):
    """As solve does per run: key, key_run = split(key), for every run of the batch."""
    pair = _split_batch(keys)
    return pair[:, 0], pair[:, 1]


def _batch_inputs(runs: list[RunSpec], spec: SweepSpec):
    resolved = [_resolved(r, spec) for r in runs]
    sets = [r.settings for r in resolved]
    config = resolved[0].config
    problems = _stack([make_problem(r.scene) for r in runs])
    keys = jax.vmap(jax.random.key)(jnp.asarray([s.seed for s in sets], jnp.int32))
    return sets, config, problems, keys


def initial_states(runs: list[RunSpec], spec: SweepSpec) -> ga.GAState:
    """The first run's initial populations of a batch (GAState with a leading run axis)."""
    sets, config, problems, keys = _batch_inputs(runs, spec)
    return init_batch(_next_keys(keys)[1], problems, None, _starts(runs, sets, 0), config=config)


def _starts(runs, sets, run: int):
    """(runs, M) start tours of a batch's `run`-th GA run, as solve draws them
    (runs.start_tours)."""
    return jnp.stack(
        [start_tours(r.scene, s)[min(run, 1)] for r, s in zip(runs, sets, strict=True)]
    )


def _row(tree, b: int):
    """Run b's slice of a batched pytree."""
    return jax.tree_util.tree_map(lambda x: x[b], tree)


def run_batch(runs: list[RunSpec], spec: SweepSpec, *, chunk: int = 25, on_chunk=None):
    """Solve the runs of one batch together. Returns (Results in the order of runs, wall s)."""
    start = time.perf_counter()
    sets, config, problems, keys = _batch_inputs(runs, spec)
    s0 = sets[0]
    params = _stack([settings_lib.params_of(s) for s in sets])
    jobs = [  # each run's solve: its stages after the GA runs are the solve's programs
        runs_lib.job(
            r.scene, make_problem(r.scene), s, config, settings_lib.params_of(s), None, chunk
        )
        for r, s in zip(runs, sets, strict=True)
    ]
    max_gen = jnp.asarray([s.generations for s in sets], jnp.int32)
    max_stall = jnp.asarray([s.stall_generations for s in sets], jnp.int32)
    candidates, total = [[] for _ in runs], np.zeros(len(runs), int)

    def done(s):
        return bool(np.all(np.asarray(ga.finished(s, max_gen, max_stall))))

    def one_run(run, _, run_keys, begin: Start):
        states = init_batch(run_keys, problems, begin.seeds, begin.tour, config=config)
        if run == 0:
            _check_memory(states, problems, params, (max_gen, max_stall), config, chunk, len(runs))

        def advance(s):
            step = chunk_batch(
                s, problems, begin.params, max_gen, max_stall, config=config, length=chunk
            )
            return step[0], None

        def report(s, _):
            on_chunk(run, np.asarray(s.generation))

        states, _ = ga.drive(states, advance, done, None if on_chunk is None else report)
        np.add(total, np.asarray(states.generation), out=total)
        top = _top_batch(states, s0.candidates)
        for b, own in enumerate(candidates):
            own.append(cand.rows(top, b))
        return states

    def after_run(run, keys, states) -> Start:
        if not cand.cluster_seeding(s0, None):  # the solve's plain seeding, batched
            return Start(best_seeds(_top_batch, states, s0), _starts(runs, sets, run + 1), params)
        starts = [  # the solve's cluster seed, run by run
            runs_lib.next_start(j, candidates[b], run, keys[b], _row(states, b))
            for b, j in enumerate(jobs)
        ]
        return Start(*(_stack(part) for part in zip(*starts, strict=True)))

    first = Start(None, _starts(runs, sets, 0), params)
    keys, _ = successive(keys, s0.runs, first, one_run, after_run, split=_next_keys)
    results = []
    for b, (r, s) in enumerate(zip(runs, sets, strict=True)):
        done_runs = runs_lib.Runs(keys[b], candidates[b], [], int(total[b]), start)
        where = f"for run {r.index} (seed {r.seed}, rates {s.crossover_rate:g}/{s.mutation_rate:g})"
        results.append((finish(jobs[b], done_runs, where).result, s))
    wall = time.perf_counter() - start
    return [(dataclasses.replace(res, wall_time_s=round(wall, 3)), s) for res, s in results], wall


def run_rows(number: int, runs: list[RunSpec], spec: SweepSpec, *, chunk: int = 25, on_chunk=None):
    """Solve batch `number` (runs of one compiled program) and return, for each run in order,
    its sweep.csv row and its result file's JSON text. What a worker of a cluster sweep runs
    (jaxbump/tools/dask_sweep.py): the rows depend on nothing but the spec and the batch."""
    results, _ = run_batch(runs, spec, chunk=chunk, on_chunk=on_chunk)
    out = []
    for r, (res, s) in zip(runs, results, strict=True):
        row = {
            "run": r.index,
            "scene": r.scene.name,
            "seed": r.seed,
            "crossover_rate": s.crossover_rate,
            "mutation_rate": s.mutation_rate,
            "mutation_sigma": s.mutation_sigma,
            "tour": "-".join(map(str, res.tour)),
            "cycle_time": res.cycle_time,
            "objective": res.objective,
            "feasible": res.collision_free,
            "max_position_error": res.max_position_error,
            "generations": res.generations,
            "wall_time_s": res.wall_time_s,
            "batch": number,
            "batch_runs": len(runs),
            "result": f"runs/{r.index:04d}.json",
        }
        out.append((row, res.to_json() + "\n"))
    return out


def write_runs(out, rows_and_texts) -> list[dict]:
    """Write each run's result file under out/ (the row's `result` path); return the rows."""
    out = Path(out)
    for row, text in rows_and_texts:
        write_atomic(out / row["result"], text)
    return [row for row, _ in rows_and_texts]


def write_summary(out, rows: list[dict]) -> list[dict]:
    """out/sweep.csv (rows in run order) and out/sweep.png. Returns the sorted rows."""
    out = Path(out)
    rows = sorted(rows, key=lambda row: row["run"])
    write_atomic(out / "sweep.csv", to_csv(rows))
    import matplotlib.pyplot as plt

    from jaxbump.tools import plot

    fig = plot.sweep(rows)
    fig.savefig(out / "sweep.png", dpi=110, bbox_inches="tight")
    plt.close(fig)
    return rows


def total_generations(spec: SweepSpec, groups) -> int:
    """Generations of every batch's GA runs, for a progress bar."""
    first = [_resolved(b[0], spec).settings for b in groups]
    return sum(s.generations * s.runs for s in first)


def sweep(spec: SweepSpec, out, *, progress: bool = False, chunk: int = 25) -> list[dict]:
    """Run every batch; write out/sweep.csv, out/runs/NNNN.json (each run's result, for
    `jaxbump verify`) and out/sweep.png. Returns the rows of sweep.csv."""
    groups = batches(spec)
    bar = None
    if progress:
        from tqdm.auto import tqdm

        bar = tqdm(
            total=total_generations(spec, groups), desc="sweep", unit="gen", dynamic_ncols=True
        )
    rows, done = [], 0
    for number, runs in enumerate(groups):
        s0 = _resolved(runs[0], spec).settings

        def on_chunk(run, generation, done=done, s0=s0, number=number, runs=runs):
            bar.n = done + run * s0.generations + int(generation.max())
            bar.set_postfix(batch=f"{number + 1}/{len(groups)}", runs=len(runs))
            bar.refresh()

        hook = on_chunk if bar else None
        rows += write_runs(out, run_rows(number, runs, spec, chunk=chunk, on_chunk=hook))
        done += s0.generations * s0.runs
    if bar is not None:
        bar.n = bar.total
        bar.close()
    return write_summary(out, rows)


def to_csv(rows: list[dict]) -> str:
    """sweep.csv: COLUMNS, floats as repr (exact)."""
    return tabular.to_csv(COLUMNS, rows)


def summary(rows: list[dict]) -> list[dict]:
    """Per scene and rates: runs, feasible runs, median and best cycle time of feasible runs."""
    groups: dict = {}
    for row in rows:
        key = (row["scene"], row["crossover_rate"], row["mutation_rate"], row["mutation_sigma"])
        groups.setdefault(key, []).append(row)
    out = []
    for (scene, cr, mr, sigma), group in groups.items():
        ok = [r["cycle_time"] for r in group if r["feasible"]]
        out.append(
            {
                "scene": scene,
                "crossover_rate": cr,
                "mutation_rate": mr,
                "mutation_sigma": sigma,
                "runs": len(group),
                "feasible": len(ok),
                "median_cycle_time": float(np.median(ok)) if ok else math.nan,
                "best_cycle_time": min(ok) if ok else math.nan,
            }
        )
    return out
