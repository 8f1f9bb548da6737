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
    part = history.of_chunk(2, _metrics([True, True, True, False]), 1.0, 4.0)
    np.testing.assert_allclose(part.wall_s, [2.0, 3.0, 4.0])
    assert part.run.tolist() == [2, 2, 2]
    assert part.best_energy.tolist() == [10, 11, 12] and part.cycle_time.tolist() == [30, 31, 32]


def test_parts_join_and_round_trip_through_the_csv(tmp_path):
    a = history.of_chunk(0, _metrics([True, True]), 0.0, 1.0)
    b = history.of_chunk(1, _metrics([True, False]), 1.0, 2.5)
    joined = history.joined([a, b])
    assert joined.run.tolist() == [0, 0, 1]
    assert len(history.joined([]).wall_s) == 0
    path = tmp_path / "history.csv"
    path.write_text(history.to_csv(joined))
    assert path.read_text().splitlines()[0] == ",".join(history.COLUMNS)
    back = history.read_csv(path)
    for field in history.FIELDS:
        np.testing.assert_allclose(getattr(back, field), getattr(joined, field), rtol=1e-6)


@pytest.mark.parametrize("text", ["", "generation,run\n1,0\n", "not,a,history\n"])
def test_a_malformed_csv_is_one_error(tmp_path, text):
    path = tmp_path / "history.csv"
    path.write_text(text)
    with pytest.raises(history.HistoryError, match="not a jaxbump history.csv"):
        history.read_csv(path)
    with pytest.raises(history.HistoryError):
        history.read_csv(tmp_path / "missing.csv")
