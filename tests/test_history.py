"""history.py: a solve's per-generation figures, in chunk parts, and history.csv."""

import numpy as np
import pytest

from jaxbump.evolution.ga import Metrics
from jaxbump.search import history


def _metrics(active):
    n = len(active)
    return Metrics(
        best_energy=np.arange(n, dtype=np.float32) + 10,
        mean_energy=np.arange(n, dtype=np.float32) + 20,
        cycle_time=np.arange(n, dtype=np.float32) + 30,
        flatness=np.zeros(n, np.float32),
        position_error=np.zeros(n, np.float32),
        active=np.asarray(active),
    )


def test_a_chunk_keeps_its_active_generations_with_even_wall_times():
    part = history.of_chunk(2, _metrics([True, True, True, False]), 1.0, 4.0, 7, 10)
    np.testing.assert_allclose(part.wall_s, [2.0, 3.0, 4.0])
    assert part.run.tolist() == [2, 2, 2]
    assert part.best_energy.tolist() == [10, 11, 12] and part.cycle_time.tolist() == [30, 31, 32]
    assert part.evaluations.tolist() == [7 * 14, 7 * 15, 7 * 16]  # 10 done, 3 runs started


def test_parts_and_stages_round_trip_through_the_csv(tmp_path):
    a = history.of_chunk(0, _metrics([True, True]), 0.0, 1.0, 8, 0)
    b = history.of_chunk(1, _metrics([True, False]), 1.0, 2.5, 8, 2)
    joined = history.joined([a, b])
    assert joined.run.tolist() == [0, 0, 1]
    assert len(history.joined([]).wall_s) == 0
    stages = [
        history.Stage("runs", 2.75, 3, 48, 31.5),
        history.Stage("refine_pool", 3.5, 3, 48, float("nan")),
        history.Stage("choice", 4.0, 3, 48, 29.25),
    ]
    path = tmp_path / "history.csv"
    path.write_text(history.to_csv(joined, stages))
    lines = path.read_text().splitlines()
    assert lines[0] == ",".join(history.COLUMNS) and len(lines) == 1 + 3 + 3
    assert lines[4].split(",")[3:5] == ["", ""]  # a stage has no energies
    back = history.read_csv(path)
    for field in history.FIELDS:
        np.testing.assert_allclose(getattr(back, field), getattr(joined, field), rtol=1e-6)
    again = history.read_stages(path)
    assert [s.name for s in again] == ["runs", "refine_pool", "choice"]
    for s, t in zip(again, stages, strict=True):
        assert (s.generations, s.evaluations) == (t.generations, t.evaluations)
        np.testing.assert_allclose([s.wall_s, s.cycle_time], [t.wall_s, t.cycle_time])


def test_a_csv_from_before_the_stages_still_reads(tmp_path):
    path = tmp_path / "history.csv"
    path.write_text(
        "generation,run,wall_s,best_energy,mean_energy,cycle_time\n1,0,0.5,2.0,3.0,9.5\n"
    )
    back = history.read_csv(path)
    assert back.cycle_time.tolist() == [9.5] and np.isnan(back.evaluations).all()
    assert history.read_stages(path) == []


@pytest.mark.parametrize("text", ["", "generation,run\n1,0\n", "not,a,history\n"])
def test_a_malformed_csv_is_one_error(tmp_path, text):
    path = tmp_path / "history.csv"
    path.write_text(text)
    with pytest.raises(history.HistoryError, match="not a jaxbump history.csv"):
        history.read_csv(path)
    with pytest.raises(history.HistoryError):
        history.read_csv(tmp_path / "missing.csv")
