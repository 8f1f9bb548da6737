"""History: the per-generation figures of a solve over all its runs, and history.csv.

The one field list (`History._fields`) serves the solve (one part per compiled chunk, joined at
the end), the checkpoints (history.<field> arrays) and the CSV that `jaxbump solve` writes and
`jaxbump plot` reads back for convergence.png.
"""

from __future__ import annotations

from pathlib import Path
from typing import NamedTuple

import numpy as np

from jaxbump.world import tabular


class History(NamedTuple):
    """Per-generation figures over all runs, NumPy arrays of equal length."""

    wall_s: np.ndarray  # seconds since solve started (compilation included), per generation
    run: np.ndarray  # 0-based run of each generation
    best_energy: np.ndarray  # E of the best individual so far (the run's), surface's view
    mean_energy: np.ndarray  # the population's mean E
    cycle_time: np.ndarray  # the best individual's eq. 7 cycle time, s


FIELDS = History._fields
# history.csv: a 1-based generation counter over all runs, then the fields
COLUMNS = ("generation", "run", "wall_s", "best_energy", "mean_energy", "cycle_time")


class HistoryError(ValueError):
    """A history.csv that cannot be read."""


def of_chunk(run: int, metrics, wall_from: float, wall_to: float) -> History:
    """The generations a chunk did (ga.Metrics, its `active` ones), their wall times spread
    evenly over (wall_from, wall_to]."""
    active = np.asarray(metrics.active)
    done = int(active.sum())
    return History(
        wall_s=wall_from + (wall_to - wall_from) * np.arange(1, done + 1) / done,
        run=np.full(done, run),
        best_energy=np.asarray(metrics.best_energy)[active],
        mean_energy=np.asarray(metrics.mean_energy)[active],
        cycle_time=np.asarray(metrics.cycle_time)[active],
    )


def joined(parts) -> History:
    """The parts one after another (empty arrays when there are none)."""
    parts = list(parts)
    if not parts:
        return History(*(np.zeros(0) for _ in FIELDS))
    return History(*(np.concatenate(column) for column in zip(*parts, strict=True)))


# history.csv's number formats: wall seconds to 0.1 ms, E and tc to 9 significant digits
FORMATS = {"wall_s": ".4f", "best_energy": ".9g", "mean_energy": ".9g", "cycle_time": ".9g"}


def to_csv(history: History) -> str:
    rows = zip(
        range(1, len(history.best_energy) + 1),
        (int(r) for r in history.run),
        history.wall_s,
        history.best_energy,
        history.mean_energy,
        history.cycle_time,
        strict=True,
    )
    return tabular.to_csv(COLUMNS, rows, formats=FORMATS)


def read_csv(path) -> History:
    """history.csv back into a History; HistoryError on a malformed file."""
    try:
        rows = Path(path).read_text().strip().splitlines()
        if rows[0].split(",") != list(COLUMNS):
            raise ValueError("unexpected header")
        data = np.array([[float(x) for x in r.split(",")] for r in rows[1:]])
        data = data.reshape(-1, len(COLUMNS))
    except (OSError, ValueError, IndexError) as err:
        raise HistoryError(f"{path}: not a jaxbump history.csv: {err}") from None
    return History(
        wall_s=data[:, 2],
        run=data[:, 1].astype(int),
        best_energy=data[:, 3],
        mean_energy=data[:, 4],
        cycle_time=data[:, 5],
    )
