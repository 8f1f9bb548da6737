"""History: the per-generation figures of a solve over all its runs, the stages after them,
and history.csv.

The one field list (`History._fields`) serves the solve (one part per compiled chunk, joined at
the end), the checkpoints (history.<field> arrays) and the CSV that `jaxbump solve` writes and
`jaxbump plot` reads back for convergence.png and anytime.png.

history.csv holds one row per GA generation (stage "ga"), then one row per stage after the
runs (`Stage`): the anytime view of a solve, the best cycle time against wall time and
evaluations. Its last row ("choice") is the returned plan, with result.json's cycle time.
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
    evaluations: np.ndarray  # objective evaluations of the GA so far (each run's start included)


class Stage(NamedTuple):
    """One stage of a solve after the GA runs, as the anytime view shows it.

    name:        "runs" (the runs' candidates), "mirror", "final_dp", "refine_pool",
                 "roadmap", "descent", "retry" or "choice" (the returned plan);
    wall_s:      seconds since the solve started, at the stage's end;
    generations: GA generations done by then (the retry's included);
    evaluations: the GA's objective evaluations by then, as result.json counts them;
    cycle_time:  s: the pool's fastest candidate that the search finds clear (violation at
                 most [ga] refine_pool_violation; NaN if none), and for "choice" the returned
                 plan's eq. 7 cycle time (result.json's).
    """

    name: str
    wall_s: float
    generations: int
    evaluations: int
    cycle_time: float


FIELDS = History._fields
# history.csv: a generation counter over all runs (GA generations done, for a stage row), the
# fields, and the stage ("ga" for a generation)
COLUMNS = (
    "generation",
    "run",
    "wall_s",
    "best_energy",
    "mean_energy",
    "cycle_time",
    "evaluations",
    "stage",
)
# the columns of files written before the evaluations and stages (read back the same)
_OLD_COLUMNS = COLUMNS[:6]


class HistoryError(ValueError):
    """A history.csv that cannot be read."""


def of_chunk(
    run: int, metrics, wall_from: float, wall_to: float, population: int = 0, before: int = 0
) -> History:
    """The generations a chunk did (ga.Metrics, its `active` ones), their wall times spread
    evenly over (wall_from, wall_to], and the GA's objective evaluations after each: a
    `population` for each generation (`before` of them over all runs before the chunk) and for
    the start of each run up to `run`."""
    active = np.asarray(metrics.active)
    done = int(active.sum())
    return History(
        wall_s=wall_from + (wall_to - wall_from) * np.arange(1, done + 1) / done,
        run=np.full(done, run),
        best_energy=np.asarray(metrics.best_energy)[active],
        mean_energy=np.asarray(metrics.mean_energy)[active],
        cycle_time=np.asarray(metrics.cycle_time)[active],
        evaluations=population * (before + run + 1 + np.arange(1, done + 1, dtype=np.int64)),
    )


def joined(parts) -> History:
    """The parts one after another (empty arrays when there are none)."""
    parts = list(parts)
    if not parts:
        return History(*(np.zeros(0) for _ in FIELDS))
    return History(*(np.concatenate(column) for column in zip(*parts, strict=True)))


# history.csv's number formats: wall seconds to 0.1 ms, E and tc to 9 significant digits
FORMATS = {"wall_s": ".4f", "best_energy": ".9g", "mean_energy": ".9g", "cycle_time": ".9g"}


def to_csv(history: History, stages=()) -> str:
    """The generations, then the stages (`Stage` rows; their energies empty)."""
    gens = zip(
        range(1, len(history.best_energy) + 1),
        (int(r) for r in history.run),
        history.wall_s,
        history.best_energy,
        history.mean_energy,
        history.cycle_time,
        (int(e) for e in history.evaluations),
        ("ga" for _ in history.run),
        strict=True,
    )
    last_run = int(history.run[-1]) if len(history.run) else 0
    after = (
        (s.generations, last_run, s.wall_s, None, None, s.cycle_time, s.evaluations, s.name)
        for s in stages
    )
    return tabular.to_csv(COLUMNS, [*gens, *after], formats=FORMATS)


def _table(path):
    """(header, rows of cells) of a history.csv; HistoryError on a malformed file."""
    try:
        lines = Path(path).read_text().strip().splitlines()
        header = tuple(lines[0].split(","))
        if header not in (COLUMNS, _OLD_COLUMNS):
            raise ValueError("unexpected header")
        rows = [line.split(",") for line in lines[1:]]
        if any(len(r) != len(header) for r in rows):
            raise ValueError("a row of another length than the header")
    except (OSError, ValueError, IndexError) as err:
        raise HistoryError(f"{path}: not a jaxbump history.csv: {err}") from None
    return header, rows


def read_csv(path) -> History:
    """history.csv's generations back into a History (a file without evaluations: NaN
    there); HistoryError on a malformed file."""
    header, rows = _table(path)
    if header == COLUMNS:
        rows = [r for r in rows if r[7] == "ga"]
    try:
        data = np.array([[float(x) for x in r[:6]] for r in rows]).reshape(-1, 6)
        evals = np.array([float(r[6]) for r in rows]) if header == COLUMNS else None
    except ValueError as err:
        raise HistoryError(f"{path}: not a jaxbump history.csv: {err}") from None
    return History(
        wall_s=data[:, 2],
        run=data[:, 1].astype(int),
        best_energy=data[:, 3],
        mean_energy=data[:, 4],
        cycle_time=data[:, 5],
        evaluations=np.full(len(data), np.nan) if evals is None else evals,
    )


def read_stages(path) -> list[Stage]:
    """history.csv's stage rows (none in a file written before them)."""
    header, rows = _table(path)
    if header != COLUMNS:
        return []
    try:
        return [
            Stage(r[7], float(r[2]), int(r[0]), int(r[6]), float(r[5]))
            for r in rows
            if r[7] != "ga"
        ]
    except ValueError as err:
        raise HistoryError(f"{path}: not a jaxbump history.csv: {err}") from None
