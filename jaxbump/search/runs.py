"""The successive GA runs of a solve (paper section 5.4), on the host between compiled chunks.

`successive` is the runs loop itself, shared by `run_all` (a solve's runs) and the sweep (a
vmapped batch of runs, sweep.run_batch): every run's key split off one chain, the run, then
what the next run starts from (`Start`). Run k + 1 starts from a random population whose
first `seeding_fraction` share is run k's best
(the best-ever chromosome, then the best of its final population); with `[ga] cluster_seed`
(the default) it starts instead from a cluster seed on a fixed tour (candidates.
with_cluster_seed). After every chunk: the history grows (history.py), the progress bar moves
(progress.py), a non-finite best stops the solve (guard.py), and every `checkpoint_every`
chunks the loop's state is saved (checkpoint.py), so that `resume` continues exactly.
"""

from __future__ import annotations

import time
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from jaxbump.evolution import ga
from jaxbump.evolution.settings import GAConfig, GAParams, Settings
from jaxbump.model import chromosome as chrom_lib
from jaxbump.model.chromosome import Chromosome
from jaxbump.search import checkpoint as checkpoint_lib
from jaxbump.search import history as history_lib
from jaxbump.search import pool as cand
from jaxbump.search import progress as progress_lib
from jaxbump.search.guard import check_objective
from jaxbump.search.history import History
from jaxbump.world.problem import Problem
from jaxbump.world.scene import Scene


class Job(NamedTuple):
    """What every run of a solve shares. tour: (M,) int32, 0-based, when the caller fixed it
    (the GA then searches the configurations only), else None. starts: (first run's, later
    runs') start tours (`start_tours`; the fixed tour twice when there is one)."""

    scene: Scene
    problem: Problem
    settings: Settings
    config: GAConfig
    params: GAParams
    tour: jax.Array | None
    starts: tuple
    chunk: int


class Runs(NamedTuple):
    """What the runs leave: the key after them, every run's candidates ([ga] candidates each,
    refined ones with them), the history in parts, and the generations run."""

    key: jax.Array
    candidates: list[Chromosome]
    history: list[History]
    generations: int
    start: float  # time.perf_counter() at the solve's start (earlier by a resumed elapsed time)


def start_tours(scene: Scene, s: Settings):
    """(first run's, later runs') `start_tour` arrays for ga.init: with euclidean_start the
    first run's population all starts on the shortest Euclidean tour (baseline.euclidean_tour),
    so the joint search begins where the decoupled one does and goes on from there; later runs
    (and every run without the option) start on random tours (-1s)."""
    from jaxbump.search.baseline import euclidean_tour

    none = jnp.full((scene.num_tasks,), -1, jnp.int32)
    if not s.euclidean_start:
        return none, none
    return jnp.asarray(np.asarray(euclidean_tour(scene)) - 1, jnp.int32), none


class Start(NamedTuple):
    """What a run starts from: seeds (Chromosome, leading axis k; None: none), the start tour
    (ga.init's `start_tour`; -1s: random tours) and the traced rates. For a batch of runs
    (the sweep) every field has a leading run axis."""

    seeds: Chromosome | None
    tour: jax.Array | None
    params: GAParams


def successive(
    key, num_runs: int, start: Start, one_run, after_run, *, split, first_run=0, resumed=False
):
    """The runs loop of a solve and of a sweep: for run = first_run .. num_runs - 1, the run's
    key split off the chain (`split(key) -> (key, key_run)`; not for the first run when
    `resumed`: it continues a saved state, key_run None), `one_run(run, key, key_run, start)
    -> state` (key: the chain's, after the split), then, before every run but the last,
    `after_run(run, key, state) -> Start` of the next. Returns (the chain's key after the runs,
    the last run's final state)."""
    state = None
    for run in range(first_run, num_runs):
        key_run = None
        if not (resumed and run == first_run):
            key, key_run = split(key)
        state = one_run(run, key, key_run, start)
        if run + 1 < num_runs:
            start = after_run(run, key, state)
    return key, state


def best_seeds(top, state, s: Settings):
    """The plain next-run seeds (no cluster seed): the run's `seeding_fraction` share of the
    population, its best first (`top(state, k)`: cand.top_individuals_jit for a run, a jitted
    vmap of pool.top_individuals for a sweep's batch), or None when that share is no individual."""
    k = int(s.seeding_fraction * s.population)
    return top(state, k) if k > 0 else None


def job(scene: Scene, problem: Problem, s: Settings, config, params, tour, chunk: int) -> Job:
    starts = start_tours(scene, s) if tour is None else (tour, tour)
    return Job(scene, problem, s, config, params, tour, starts, chunk)


def fixed_tour_params(params: GAParams) -> GAParams:
    """The rates with every tour kept (free_tour 0): a fixed tour is a traced parameter, so
    the runs with and without one share one compiled program."""
    return params._replace(free_tour=jnp.float32(0.0))


def first_params(j: Job) -> GAParams:
    """The first run's rates (and the retry's): the tour fixed when the caller fixed it."""
    return j.params if j.tour is None else fixed_tour_params(j.params)


def fixed_tour_list(j: Job):
    return None if j.tour is None else np.asarray(j.tour).tolist()


def load_checkpoint(folder, j: Job) -> checkpoint_lib.Checkpoint:
    """The newest checkpoint in `folder`, checked against this job (checkpoint.load)."""
    problem, config = j.problem, j.config
    template = ga.init_shapes(problem, config, j.starts[0])
    return checkpoint_lib.load(
        folder, problem=problem, settings=j.settings, template=template, tour=fixed_tour_list(j)
    )


def stack_candidates(candidates, state):
    """The finished runs' best individuals as one Chromosome (k,), k = 0 before the first."""
    if candidates:
        return cand.joined(*candidates)
    return cand.rows(cand.one_row(state.best), slice(0, 0))


def next_start(j: Job, candidates: list, run: int, key, state) -> Start:
    """What the run after `run` starts from: a cluster seed on a fixed tour (its run's
    candidates, the last of `candidates`, refined first and replaced in place) or the run's
    best individuals."""
    s, problem, config = j.settings, j.problem, j.config
    if cand.cluster_seeding(s, j.tour):
        key_seed = jax.random.fold_in(key, 1000 + run)  # the same after a resume
        if s.refine_pool and s.refine_between_runs:
            k = min(s.refine_pool, s.refine_between_runs)
            candidates[-1], best = cand.refined_best(
                problem, config, candidates[-1], k, cand.refinement_of(s)
            )
            state = state._replace(best=best)
        seeds, seed_tour = cand.with_cluster_seed(
            key_seed, problem, config, state, s, min(s.cluster_seed_plans, s.population - 1)
        )
        return Start(seeds, seed_tour, fixed_tour_params(j.params))
    return Start(best_seeds(cand.top_individuals_jit, state, s), j.tour, first_params(j))


def run_all(
    j: Job, ck=None, *, progress: bool = False, checkpoint=None, checkpoint_every: int = 4
) -> Runs:
    """Every run of the settings (from checkpoint `ck`'s run on, when given)."""
    scene, problem, s, config = j.scene, j.problem, j.settings, j.config
    tour, fixed = j.tour, fixed_tour_list(j)
    key = jax.random.key(s.seed) if ck is None else ck.key
    first_run = 0 if ck is None else ck.run
    candidates = [] if ck is None or ck.candidates.tour.shape[0] == 0 else [ck.candidates]
    parts = [] if ck is None else [History(**ck.history)]
    total = 0 if ck is None else ck.generations  # generations of the finished runs
    start = time.perf_counter() - (0.0 if ck is None else ck.elapsed_s)
    bar = progress_lib.bar(scene, s) if progress else None
    first = Start(None, tour, first_params(j))
    if ck is not None and ck.run > 0 and cand.cluster_seeding(s, tour):
        # the run after a cluster seed keeps the tour it was given (every individual's)
        first = Start(None, ck.state.best.tour, fixed_tour_params(j.params))

    def one_run(run, key, key_run, begin: Start):
        nonlocal total
        resumed = ck is not None and run == ck.run
        state0 = ck.state if resumed else None
        bar_update = (
            None if bar is None else progress_lib.updater(bar, scene, problem, config, run, s)
        )
        mark = [0 if state0 is None else int(state0.generation), time.perf_counter() - start, 0]

        def on_chunk(state, metrics):
            now = time.perf_counter() - start
            done = total + mark[0]  # generations before the chunk, over all runs
            parts.append(history_lib.of_chunk(run, metrics, mark[1], now, s.population, done))
            mark[:] = [int(state.generation), now, mark[2] + 1]
            if not np.isfinite(float(state.best_energy)):
                plan = chrom_lib.decode(problem, state.best, config.encoding)
                where = f"for every individual (run {run + 1}, generation {mark[0]})"
                check_objective(scene, problem, plan, config, where)
            if bar_update is not None:
                bar_update(state, metrics)
            if checkpoint is not None and mark[2] % checkpoint_every == 0:
                ckpt = checkpoint_lib.Checkpoint(
                    run=run,
                    key=key,
                    state=state,
                    candidates=stack_candidates(candidates, state),
                    history=history_lib.joined(parts)._asdict(),
                    generations=total,
                    elapsed_s=now,
                )
                checkpoint_lib.save(checkpoint, ckpt, problem=problem, settings=s, tour=fixed)

        state, _ = ga.run(
            key_run,
            problem,
            begin.params,
            config,
            generations=s.generations,
            stall_generations=s.stall_generations,
            chunk=j.chunk,
            seeds=begin.seeds,
            on_chunk=on_chunk,
            state=state0,
            start_tour=j.starts[min(run, 1)] if begin.tour is None else begin.tour,
        )
        total += int(state.generation)
        candidates.append(cand.top_individuals_jit(state, s.candidates))
        return state

    key, _ = successive(
        key,
        s.runs,
        first,
        one_run,
        lambda run, key, state: next_start(j, candidates, run, key, state),
        split=jax.random.split,
        first_run=first_run,
        resumed=ck is not None,
    )
    if bar is not None:
        bar.close()
    return Runs(key, candidates, parts, total, start)
