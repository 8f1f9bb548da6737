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
  a worker death allowed once per batch, and closes it at the end. It speaks mutual TLS with
  throwaway credentials (`distributed.Security.temporary`), so that no other user of this
  machine can submit to it.
- ``tls://host:8786`` is a scheduler that speaks mutual TLS: the client presents a certificate
  signed by the cluster's CA (--tls-ca-file, --tls-cert, --tls-key, or Dask's
  ``distributed.comm.tls`` configuration) and accepts only a scheduler whose certificate that
  CA signed. Its workers need jaxbump installed (``pip install "jaxbump[dask]"``), of the same
  version. Its own `allowed-failures` setting applies (Dask's default: 3).
- ``tcp://host:8786`` is plain: unauthenticated and unencrypted, so anyone who reaches the port
  runs code on the workers (a scheduler runs the pickled functions its clients send). It is
  accepted for a loopback literal (localhost, 127.0.0.0/8, ::1) and refused elsewhere, from the
  address text alone and before any connection, unless --insecure is given.

A batch whose worker dies is retried elsewhere; one that raises is retried once; one that fails
twice is reported (one line each on stderr, and DIR/failed.json) and the other batches' rows
are kept. Progress is per batch.
"""

from __future__ import annotations

import ipaddress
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
# Address schemes: encrypted and authenticated (mutual TLS), and plain.
ENCRYPTED = ("tls", "wss")
PLAIN = ("tcp", "ws")
# The client's credentials, named as `dask scheduler` and `dask worker` name theirs.
TLS_FLAGS = ("--tls-ca-file", "--tls-cert", "--tls-key")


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


def host_of(address: str) -> str:
    """The host part of a scheduler address's text: [v6]:port, host:port or host after the
    scheme (if any)."""
    rest = address.partition("://")[2] if "://" in address else address
    if rest.startswith("["):
        return rest[1 : rest.find("]")] if "]" in rest else rest[1:]
    if rest.count(":") > 1:  # a bare IPv6 literal, no port
        return rest
    return rest.split(":", 1)[0]


def is_loopback(host: str) -> bool:
    """Whether HOST is a loopback literal: localhost, 127.0.0.0/8 or ::1. Decided from the text
    alone: a name is never resolved, so that a name that resolves to loopback here (or is made
    to) is still treated as the other machine it may be elsewhere."""
    if host.lower() == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def check_address(address: str, *, insecure: bool = False) -> str:
    """The kind of ADDRESS, "local", "tls" or "tcp", from its text alone (no name resolved, no
    socket opened). Raises SweepError with one line for a malformed address, a scheme Dask
    sweeps do not use, or a plain (unauthenticated, unencrypted) address beyond this machine
    without INSECURE: a Dask scheduler runs the pickled functions any client sends it, so
    whoever reaches a plain port can run code on every worker."""
    if address.startswith("local:"):
        text = address.removeprefix("local:")
        if not text.isdigit() or int(text) < 1:
            raise SweepError(f"--dask {address}: expected local:K with K >= 1 workers")
        return "local"
    scheme, sep, rest = address.partition("://")
    if not sep:  # host:port, Dask's default scheme
        scheme, rest = "tcp", address
    scheme = scheme.lower()
    host = host_of(rest)
    if not host:
        raise SweepError(f"--dask {address}: expected local:K, tls://HOST:PORT or tcp://HOST:PORT")
    if scheme in ENCRYPTED:
        return "tls"
    if scheme not in PLAIN:
        raise SweepError(
            f"--dask {address}: unsupported scheme {scheme}://, expected tls:// (or tcp:// on "
            "this machine)"
        )
    if not insecure and not is_loopback(host):
        raise SweepError(
            f"--dask {address}: refused: plain {scheme}:// is unauthenticated and unencrypted, "
            "and anyone who reaches that scheduler can run code on its workers; use tls:// with "
            "--tls-ca-file/--tls-cert/--tls-key, or --insecure on a network you trust"
        )
    return "tcp"


def tls_security(ca=None, cert=None, key=None):
    """A client's mutual-TLS `distributed.Security` from the CA, certificate and key files
    given, each falling back to Dask's own configuration (distributed.comm.tls.ca-file,
    .client.cert, .client.key). Raises SweepError when the CA or the certificate is missing."""
    _, distributed = _dask()
    given = {"tls_ca_file": ca, "tls_client_cert": cert, "tls_client_key": key}
    for path, flag in zip(given.values(), TLS_FLAGS, strict=True):
        if path is not None and not Path(path).is_file():
            raise SweepError(f"{flag} {path}: no such file")
    security = distributed.Security(
        require_encryption=True, **{k: str(v) for k, v in given.items() if v is not None}
    )
    if not security.tls_ca_file or not security.tls_client_cert:
        raise SweepError(
            "a tls:// scheduler needs --tls-ca-file and --tls-cert (and --tls-key unless the key "
            "is in the certificate file), or Dask's distributed.comm.tls configuration"
        )
    return security


def connect(address: str, timeout: str = "10s", *, security=None, insecure: bool = False):
    """(Client, owned cluster or None) for ADDRESS: ``local:K`` (a loopback cluster with
    temporary mutual-TLS credentials), ``tls://HOST:PORT`` (SECURITY, or `tls_security()` from
    Dask's configuration) or a plain ``tcp://`` address on this machine (beyond it only with
    INSECURE, see `check_address`). Raises SweepError with one line for a refused or
    malformed address or a scheduler not reached."""
    kind = check_address(address, insecure=insecure)
    dask, distributed = _dask()
    if kind == "local":
        try:
            credentials = distributed.Security.temporary()
        except ImportError:
            raise SweepError(
                f"--dask {address}: its TLS credentials need `cryptography`: "
                "pip install 'jaxbump[dask]'"
            ) from None
        with dask.config.set({"distributed.scheduler.allowed-failures": ALLOWED_FAILURES}):
            cluster = distributed.LocalCluster(
                n_workers=int(address.removeprefix("local:")),
                threads_per_worker=1,
                processes=True,
                protocol="tls://",
                security=credentials,
                host="127.0.0.1",
                dashboard_address=None,
                silence_logs=logging.ERROR,
            )
        return distributed.Client(cluster), cluster
    if kind == "tls":
        security = security if security is not None else tls_security()
    elif security is not None:
        raise SweepError(f"--dask {address}: TLS credentials are for a tls:// address")
    try:
        return distributed.Client(address, timeout=timeout, security=security), None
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
    spec: SweepSpec,
    out,
    cluster,
    *,
    progress: bool = False,
    chunk: int = 25,
    security=None,
    insecure: bool = False,
) -> tuple[list[dict], list[BatchFailure]]:
    """Run a sweep's batches on a Dask cluster (an address, see `connect`, with its SECURITY
    and INSECURE; or a Client) and write out/ as `sweep.sweep` does, plus out/failed.json when
    a batch failed twice. Returns (the rows of sweep.csv, the failed batches)."""
    _, distributed = _dask()
    out = Path(out)
    groups = sweep_lib.batches(spec)
    own_client = isinstance(cluster, str)  # else the caller's Client, left open
    if own_client:
        client, owned = connect(cluster, security=security, insecure=insecure)
    else:
        client, owned = cluster, None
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
