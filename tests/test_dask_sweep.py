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
from conftest import SWEEP_GA

from jaxbump import load_result, load_scene, verify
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
        assert verify(scene, load_result(path)).collision_free == (r["feasible"] == "True")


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
    # the flag's former name still works, and says it is deprecated
    args[args.index("--dask")] = "--cluster"
    assert main([*args, "--quiet"]) == 2
    err = capsys.readouterr().err
    assert err == (
        "jaxbump: --cluster is deprecated, use --dask\n"
        "jaxbump: --dask local:0: expected local:K with K >= 1 workers\n"
    )
