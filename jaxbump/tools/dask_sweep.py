"""`jaxbump sweep SPEC --out DIR --dask ADDRESS`: a sweep's batches as tasks on Dask.

A sweep (jaxbump/tools/sweep.py) is embarrassingly parallel at the level of its batches: each batch
is one compiled program over its runs, and its rows depend on nothing but the spec and the
batch. So a Dask sweep sends each batch to a Dask distributed worker as one task
(`sweep.run_rows`: compile, run, check every candidate exactly) and the client writes DIR
exactly as a local sweep does: the same runs/NNNN.json, sweep.csv and sweep.png, the same rows
run for run (only `wall_time_s` differs; a worker compiles the same program a local sweep
does, so the plans are bit for bit the local ones).

Why Dask distributed and not Ray: it is pure Python (one pip install, no daemon or object
store to run), its `LocalCluster` gives worker processes on one machine with one call, a
remote scheduler is one `dask scheduler` / `dask worker ADDRESS` command per machine, and it
retries work by itself: a task whose worker dies is rescheduled on another worker (the
scheduler's `distributed.scheduler.allowed-failures`), and a task that raises is resubmitted
(`retries`). That is all a batch farm needs; Ray's actors and object store would go unused.

- ``local:K`` starts a local cluster of K worker processes (one thread each) on loopback, with
  a worker death allowed once per batch, and closes it at the end.
- anything else is a scheduler address (``tcp://host:8786``); its workers need jaxbump
  installed (``pip install "jaxbump[dask]"``), of the same version. Its own
  `allowed-failures` setting applies (Dask's default: 3).

A batch whose worker dies is retried elsewhere; one that raises is retried once; one that fails
twice is reported (one line each on stderr, and DIR/failed.json) and the other batches' rows
are kept. Progress is per batch.
"""

from __future__ import annotations

import json
import logging
from pathlib import Path
from typing import NamedTuple

from jaxbump.search.result import write_atomic
from jaxbump.tools import cache
from jaxbump.tools import sweep as sweep_lib
from jaxbump.tools.sweep import SweepError, SweepSpec

# A batch that raises is run once more; a batch whose worker dies is moved once (local:K).
RETRIES = 1
ALLOWED_FAILURES = 1
FAILED_FILE = "failed.json"


class BatchFailure(NamedTuple):
    batch: int
    runs: tuple[int, ...]  # the run indices of the batch (the rows that are missing)
    error: str  # one line


def _dask():
    try:
        import dask
        from dask import distributed
    except ImportError:
        raise SweepError("--dask needs Dask distributed: pip install 'jaxbump[dask]'") from None
    return dask, distributed


def connect(address: str, timeout: str = "10s"):
    """(Client, owned cluster or None) for ADDRESS: ``local:K`` or a scheduler address.
    Raises SweepError with one line for a malformed address or a scheduler not reached."""
    dask, distributed = _dask()
    if address.startswith("local:"):
        text = address.removeprefix("local:")
        if not text.isdigit() or int(text) < 1:
            raise SweepError(f"--dask {address}: expected local:K with K >= 1 workers")
        with dask.config.set({"distributed.scheduler.allowed-failures": ALLOWED_FAILURES}):
            cluster = distributed.LocalCluster(
                n_workers=int(text),
                threads_per_worker=1,
                processes=True,
                host="127.0.0.1",
                dashboard_address=None,
                silence_logs=logging.ERROR,
            )
        return distributed.Client(cluster), cluster
    try:
        return distributed.Client(address, timeout=timeout), None
    except (OSError, TimeoutError, ValueError) as err:
        raise SweepError(f"--dask {address}: cannot reach the scheduler: {err}") from None


def run_task(number: int, runs, spec: SweepSpec, chunk: int, use_cache: bool):
    """One batch on a worker: `sweep.run_rows`, the rows and result texts sent back."""
    if not use_cache:
        cache.disable()
    return sweep_lib.run_rows(number, runs, spec, chunk=chunk)


def _one_line(err: BaseException) -> str:
    text = " ".join(str(err).split()) or "(no message)"
    return f"{type(err).__name__}: {text}"[:300]


def sweep_on_dask(
    spec: SweepSpec, out, cluster, *, progress: bool = False, chunk: int = 25
) -> tuple[list[dict], list[BatchFailure]]:
    """Run a sweep's batches on a Dask cluster (an address, see `connect`, or a Client) and
    write out/ as `sweep.sweep` does, plus out/failed.json when a batch failed twice.
    Returns (the rows of sweep.csv, the failed batches)."""
    _, distributed = _dask()
    out = Path(out)
    groups = sweep_lib.batches(spec)
    own_client = isinstance(cluster, str)  # else the caller's Client, left open
    client, owned = connect(cluster) if own_client else (cluster, None)
    bar = None
    if progress:
        from tqdm.auto import tqdm

        bar = tqdm(total=len(groups), desc="sweep", unit="batch", dynamic_ncols=True)
    rows, failures = [], []
    try:
        use_cache = cache.directory() is not None
        futures = {
            client.submit(
                run_task, number, runs, spec, chunk, use_cache, retries=RETRIES, pure=False
            ): number
            for number, runs in enumerate(groups)
        }
        for future in distributed.as_completed(futures):
            number = futures[future]
            try:
                rows += sweep_lib.write_runs(out, future.result())
            except Exception as err:  # failed twice (raised, or its workers died)
                runs = tuple(r.index for r in groups[number])
                failures.append(BatchFailure(number, runs, _one_line(err)))
            if bar is not None:
                bar.update(1)
                bar.set_postfix(runs=len(rows), failed=len(failures))
    finally:
        if bar is not None:
            bar.close()
        if own_client:
            client.close()
        if owned is not None:
            owned.close()
    failures.sort()
    if rows:
        rows = sweep_lib.write_summary(out, rows)
    else:  # every batch failed: a header, no picture
        write_atomic(out / "sweep.csv", sweep_lib.to_csv([]))
    failed = out / FAILED_FILE
    if failures:
        text = json.dumps([f._asdict() for f in failures], indent=2) + "\n"
        write_atomic(failed, text)
    else:
        failed.unlink(missing_ok=True)
    return rows, failures
