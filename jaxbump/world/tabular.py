"""CSV text, the one writer of every CSV file jaxbump writes: history.csv (history.py),
trajectory.csv (export.py), sweep.csv (sweep.py) and compare.csv (compare.py).

A float is written with its column's format spec when one is given, else the writer's
`float_format`, else `repr` of it as a Python float (the shortest text that reads back to the
same float); None is an empty cell; anything else is `str` of it, quoted by the csv module
where it must be.
"""

from __future__ import annotations

import csv
import io
from collections.abc import Iterable, Mapping, Sequence


def to_csv(
    columns: Sequence[str],
    rows: Iterable,
    *,
    formats: Mapping[str, str] | None = None,
    float_format: str | None = None,
) -> str:
    """The header `columns`, then one line per row: a mapping (its values for `columns`, a
    missing one empty, others ignored) or a sequence in column order. Lines end in "\\n"."""
    formats = formats or {}
    specs = [formats.get(c) for c in columns]
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(columns)
    for row in rows:
        values = [row.get(c) for c in columns] if isinstance(row, Mapping) else list(row)
        if len(values) != len(columns):
            raise ValueError(f"a row of {len(values)} values for {len(columns)} columns")
        cells = zip(values, specs, strict=True)
        writer.writerow([_cell(v, spec, float_format) for v, spec in cells])
    return buf.getvalue()


def _cell(value, spec: str | None, float_format: str | None):
    if value is None:
        return ""
    if spec is not None:
        return format(value, spec)
    if isinstance(value, float):
        return repr(float(value)) if float_format is None else format(value, float_format)
    return value
