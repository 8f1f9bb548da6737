"""jaxbump sweep --dask (jaxbump/tools/dask_sweep.py): the batches as Dask tasks on loopback, the
rows a local sweep writes run for run, a killed worker's batch retried, a batch that fails twice
reported with the other rows kept."""

import csv
import json
import os
import signal
import threading
import time

import pytest
from collision_oracle import collides
from conftest import SWEEP_GA

from jaxbump import load_result, load_scene
from jaxbump.tools import dask_sweep
from jaxbump.tools import sweep as sweep_lib
from jaxbump.tools.cli import main
from jaxbump.tools.sweep import SweepError

distributed = pytest.importorskip("dask.distributed")

# Two scenes of different shapes.
SPEC = 'scenes = ["{configs}/scene1.toml", "{configs}/scene2.toml"]\nseeds = [0, 1]\n' + SWEEP_GA
# Scene 1, four seeds by two rates in batches of four runs: two batches, one per worker of
# local:2, each test_sweep.py's compiled program (scene 1, two seeds by two rates).
RATES = (
    'scenes = ["{configs}/scene1.toml"]\nseeds = [0, 1, 2, 3]\nmutation_rate = [0.02, 0.08]\n'
    "batch = 4\n" + SWEEP_GA
)


def rows_of(folder):
    with open(folder / "sweep.csv") as f:
        return list(csv.DictReader(f))


def without_wall(row):
    return {k: v for k, v in row.items() if k != "wall_time_s"}


def result_of(path):
    data = json.loads(path.read_text())
    data.pop("wall_time_s")
    return data


def test_local_two_workers_give_the_local_rows_even_when_one_dies(configs, tmp_path):
    spec_file = tmp_path / "spec.toml"
    spec_file.write_text(RATES.format(configs=configs))
    assert main(["sweep", str(spec_file), "--out", str(tmp_path / "local"), "--quiet"]) == 0
    local = rows_of(tmp_path / "local")
    assert len(local) == 8 and [r["batch"] for r in local] == ["0"] * 4 + ["1"] * 4

    client, cluster = dask_sweep.connect("local:2")
    try:
        pids = client.run(os.getpid)
        assert len(pids) == 2
        spec = sweep_lib.load_spec(spec_file)
        done = {}
        thread = threading.Thread(
            target=lambda: done.update(
                out=dask_sweep.sweep_on_dask(spec, tmp_path / "dask", client)
            )
        )
        thread.start()
        deadline = time.monotonic() + 300
        busy = []
        while not busy and time.monotonic() < deadline:
            busy = [w for w, tasks in client.processing().items() if tasks]
            time.sleep(0.2)
        assert busy, "no batch started on the cluster"
        os.kill(pids[busy[0]], signal.SIGKILL)  # mid-batch: it is compiling or running
        thread.join(timeout=600)
        assert not thread.is_alive()
        assert pids[busy[0]] not in client.run(os.getpid).values()  # it did die (and restart)
    finally:
        client.close()
        cluster.close()
    rows, failures = done["out"]
    scene = load_scene(configs / "scene1.toml")
    assert failures == []
    assert not (tmp_path / "dask" / dask_sweep.FAILED_FILE).exists()
    remote = rows_of(tmp_path / "dask")
    assert [without_wall(r) for r in remote] == [without_wall(r) for r in local]
    assert (tmp_path / "dask" / "sweep.png").stat().st_size > 10_000
    for r in remote:
        path = tmp_path / "dask" / r["result"]
        assert result_of(path) == result_of(tmp_path / "local" / r["result"])
        assert r["scene"] == "scene-i"
        # the row's flag against shapely (collision_oracle), not against the checker it came from
        doc = load_result(path).to_dict()
        assert (r["feasible"] == "True") == (not collides(scene, doc, max_step=1e-3))


def fake_rows(number, runs, spec, *, chunk=25, on_chunk=None):
    if number == 1:
        raise RuntimeError("boom\nsecond line")
    row = dict.fromkeys(sweep_lib.COLUMNS, 0)
    out = []
    for r in runs:
        row = {**row, "run": r.index, "scene": r.scene.name, "seed": r.seed, "batch": number}
        row.update(crossover_rate=0.5, mutation_rate=0.1, mutation_sigma=0.3, feasible=True)
        row.update(cycle_time=1.0 + r.index, result=f"runs/{r.index:04d}.json")
        out.append((row, "{}\n"))
    return out


def test_a_batch_that_fails_twice_is_reported_and_the_other_rows_are_kept(
    configs, tmp_path, monkeypatch, capsys
):
    """In-process workers (threads), so the batch function can be replaced: batch 1 raises on
    every try; it is run twice (RETRIES), reported, and batches 0 and 2 still write their rows.
    The cluster is named by its scheduler's address, as a remote one is."""
    calls = []

    def counting(number, runs, spec, **kw):
        calls.append(number)
        return fake_rows(number, runs, spec, **kw)

    monkeypatch.setattr(sweep_lib, "run_rows", counting)
    spec_file = tmp_path / "spec.toml"
    body = SPEC.format(configs=configs).replace("seeds = [0, 1]", "seeds = [0, 1, 2]\nbatch = 2")
    spec_file.write_text(body)
    spec = sweep_lib.load_spec(spec_file)
    assert [len(b) for b in sweep_lib.batches(spec)] == [2, 1, 2, 1]
    cluster = distributed.LocalCluster(
        n_workers=1,
        threads_per_worker=2,
        processes=False,
        protocol="tcp://",
        host="127.0.0.1",
        dashboard_address=None,
    )
    try:
        address = cluster.scheduler_address
        assert address.startswith("tcp://127.0.0.1:")
        rows, failures = dask_sweep.sweep_on_dask(spec, tmp_path / "out", address)
    finally:
        cluster.close()
    assert calls.count(1) == 1 + dask_sweep.RETRIES and sorted(set(calls)) == [0, 1, 2, 3]
    assert [f.batch for f in failures] == [1] and failures[0].runs == (2,)
    assert failures[0].error == "RuntimeError: boom second line"
    assert [r["run"] for r in rows] == [0, 1, 3, 4, 5]
    assert [int(r["run"]) for r in rows_of(tmp_path / "out")] == [0, 1, 3, 4, 5]
    failed = json.loads((tmp_path / "out" / dask_sweep.FAILED_FILE).read_text())
    assert failed == [{"batch": 1, "runs": [2], "error": "RuntimeError: boom second line"}]


def test_bad_cluster_addresses_are_one_line(configs, tmp_path, capsys):
    for address in ("local:0", "local:two", "local:-1"):
        with pytest.raises(SweepError, match="expected local:K with K >= 1"):
            dask_sweep.connect(address)
    with pytest.raises(SweepError, match="tcp://127.0.0.1:1: cannot reach the scheduler"):
        dask_sweep.connect("tcp://127.0.0.1:1", timeout="1s")
    spec_file = tmp_path / "spec.toml"
    spec_file.write_text(SPEC.format(configs=configs))
    args = ["sweep", str(spec_file), "--out", str(tmp_path / "o"), "--dask", "local:0"]
    assert main([*args, "--quiet"]) == 2
    err = capsys.readouterr().err
    assert err == "jaxbump: --dask local:0: expected local:K with K >= 1 workers\n"
    assert not (tmp_path / "o").exists()
    # the flag's former name still works: the same one line for a bad address, and a note that
    # it is deprecated once the address is accepted
    args[args.index("--dask")] = "--cluster"
    assert main([*args, "--quiet"]) == 2
    err = capsys.readouterr().err
    assert err == "jaxbump: --dask local:0: expected local:K with K >= 1 workers\n"
    args[args.index("local:0")] = "tcp://127.0.0.1:1"
    assert main([*args, "--quiet"]) == 2
    lines = capsys.readouterr().err.splitlines()
    assert len(lines) == 2 and lines[0] == "jaxbump: --cluster is deprecated, use --dask"
    assert lines[1].startswith("jaxbump: --dask tcp://127.0.0.1:1: cannot reach the scheduler")


def make_credentials(folder, name):
    """A CA and one certificate it signs (for the scheduler, the workers and the client alike),
    as PEM files in FOLDER: what docs/usage.md's openssl lines make, made with `cryptography`."""
    import datetime

    from cryptography import x509
    from cryptography.hazmat.primitives import hashes, serialization
    from cryptography.hazmat.primitives.asymmetric import ec
    from cryptography.x509.oid import NameOID

    now = datetime.datetime.now(datetime.UTC)
    span = (now - datetime.timedelta(days=1), now + datetime.timedelta(days=1))

    def signed(subject, issuer, public_key, signing_key, ca):
        builder = x509.CertificateBuilder().subject_name(subject).issuer_name(issuer)
        builder = builder.public_key(public_key).serial_number(x509.random_serial_number())
        builder = builder.not_valid_before(span[0]).not_valid_after(span[1])
        builder = builder.add_extension(x509.BasicConstraints(ca=ca, path_length=None), True)
        return builder.sign(signing_key, hashes.SHA256())

    ca_key, key = ec.generate_private_key(ec.SECP256R1()), ec.generate_private_key(ec.SECP256R1())
    ca_name = x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, f"{name}-ca")])
    leaf_name = x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, name)])
    ca = signed(ca_name, ca_name, ca_key.public_key(), ca_key, True)
    leaf = signed(leaf_name, ca_name, key.public_key(), ca_key, False)
    pem = serialization.Encoding.PEM
    files = {"ca": folder / f"{name}-ca.pem", "cert": folder / f"{name}.pem"}
    files["key"] = folder / f"{name}.key"
    files["ca"].write_bytes(ca.public_bytes(pem))
    files["cert"].write_bytes(leaf.public_bytes(pem))
    files["key"].write_bytes(
        key.private_bytes(pem, serialization.PrivateFormat.PKCS8, serialization.NoEncryption())
    )
    return files


def tls_flags(files):
    return [
        "--tls-ca-file",
        str(files["ca"]),
        "--tls-cert",
        str(files["cert"]),
        "--tls-key",
        str(files["key"]),
    ]


def test_a_tls_scheduler_with_two_tls_workers_gives_the_local_rows_and_refuses_strangers(
    configs, tmp_path, capsys
):
    """Mutual TLS on loopback: a scheduler and two workers (in-process, so the programs the
    local sweep compiled are reused) that hold the cluster's certificate; the CLI with the
    same CA and certificate gets the local sweep's rows; a client with another CA's
    certificate, or none, submits nothing."""
    spec_file = tmp_path / "spec.toml"
    spec_file.write_text(RATES.format(configs=configs))
    assert main(["sweep", str(spec_file), "--out", str(tmp_path / "local"), "--quiet"]) == 0
    ours = make_credentials(tmp_path, "cluster")
    theirs = make_credentials(tmp_path, "stranger")
    security = distributed.Security(
        require_encryption=True,
        tls_ca_file=str(ours["ca"]),
        **{
            f"tls_{role}_{part}": str(ours[part])
            for role in ("scheduler", "worker", "client")
            for part in ("cert", "key")
        },
    )
    cluster = distributed.LocalCluster(
        n_workers=2,
        threads_per_worker=1,
        processes=False,
        protocol="tls://",
        security=security,
        host="127.0.0.1",
        dashboard_address=None,
    )
    try:
        address = cluster.scheduler_address
        assert address.startswith("tls://127.0.0.1:")
        with distributed.Client(cluster) as observer:
            assert len(observer.scheduler_info()["workers"]) == 2
            base = ["sweep", str(spec_file), "--quiet", "--dask", address]
            # another CA's certificate: the scheduler ends the handshake
            out = tmp_path / "stranger"
            assert main([*base, "--out", str(out), *tls_flags(theirs)]) == 2
            err = capsys.readouterr().err
            assert err.startswith(f"jaxbump: --dask {address}: cannot reach the scheduler")
            assert err.count("\n") == 1 and not out.exists()
            with pytest.raises(OSError):
                distributed.Client(address, timeout="3s", security=distributed.Security.temporary())
            # no certificate at all: refused before a connection is tried
            assert main([*base, "--out", str(out)]) == 2
            assert "needs --tls-ca-file and --tls-cert" in capsys.readouterr().err
            tasks = observer.run_on_scheduler(lambda dask_scheduler: len(dask_scheduler.tasks))
            assert tasks == 0
            # the cluster's own certificate: the local rows
            assert main([*base, "--out", str(tmp_path / "tls"), *tls_flags(ours)]) == 0
    finally:
        cluster.close()
    local, remote = rows_of(tmp_path / "local"), rows_of(tmp_path / "tls")
    assert [without_wall(r) for r in remote] == [without_wall(r) for r in local]
    for r in remote:
        assert result_of(tmp_path / "tls" / r["result"]) == result_of(
            tmp_path / "local" / r["result"]
        )


NOT_LOOPBACK = (
    "tcp://cluster.invalid:8786",
    "cluster.invalid:8786",  # no scheme: Dask's default, tcp
    "TCP://scheduler.lab.invalid",
    "tcp://192.0.2.17:8786",  # documentation addresses (RFC 5737, RFC 3849)
    "tcp://[2001:db8::1]:8786",
    "tcp://0.0.0.0:8786",
    "ws://198.51.100.4:8786",
    "tcp://127.0.0.1.nip.invalid:8786",  # a name, however it looks, is not a literal
    "tcp://localhost.invalid:8786",
)


def test_plain_tcp_beyond_loopback_is_refused_from_the_text_without_a_socket(
    configs, tmp_path, monkeypatch, capsys
):
    opened = []

    def no_network(*args, **kwargs):
        opened.append(args)
        raise AssertionError("a socket was opened")

    import socket

    monkeypatch.setattr(socket, "getaddrinfo", no_network)
    monkeypatch.setattr(socket, "create_connection", no_network)
    monkeypatch.setattr(socket.socket, "connect", no_network)
    monkeypatch.setattr(socket.socket, "connect_ex", no_network)
    spec_file = tmp_path / "spec.toml"
    spec_file.write_text(SPEC.format(configs=configs))
    for address in NOT_LOOPBACK:
        for flag in ("--dask", "--cluster"):
            out = tmp_path / "o"
            assert main(["sweep", str(spec_file), "--out", str(out), flag, address]) == 2
            err = capsys.readouterr().err
            assert err.count("\n") == 1, err
            assert err.startswith(f"jaxbump: --dask {address}: refused: plain ")
            assert "unauthenticated and unencrypted" in err and "--insecure" in err
            assert not out.exists()
    assert opened == []
    # from the text alone: loopback literals pass, and --insecure lets the others through
    for address in (
        "tcp://127.0.0.1:8786",
        "tcp://127.3.2.1:1",
        "tcp://[::1]:8786",
        "tcp://localhost:8786",
        "LOCALHOST:8786",
    ):
        assert dask_sweep.check_address(address) == "tcp"
    for address in NOT_LOOPBACK:
        assert dask_sweep.check_address(address, insecure=True) == "tcp"
    for address in ("tls://cluster.invalid:8786", "tls://192.0.2.17:8786"):
        assert dask_sweep.check_address(address) == "tls"
    with pytest.raises(SweepError, match="unsupported scheme ucx://"):
        dask_sweep.check_address("ucx://127.0.0.1:8786")
    with pytest.raises(SweepError, match="TLS credentials are for a tls:// address"):
        dask_sweep.connect("tcp://127.0.0.1:1", security=distributed.Security())
    assert opened == []
