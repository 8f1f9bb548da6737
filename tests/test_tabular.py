"""tabular.to_csv, the one CSV writer: floats read back exactly, formats, empty cells, quoting."""

import csv
import io
import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from jaxbump.world import tabular


@given(st.lists(st.floats(allow_nan=False), min_size=1, max_size=5))
def test_floats_read_back_to_the_same_value(values):
    columns = [f"c{i}" for i in range(len(values))]
    text = tabular.to_csv(columns, [values, [np.float64(v) for v in values]])
    header, *rows = list(csv.reader(io.StringIO(text)))
    assert header == columns and len(rows) == 2
    for row in rows:
        assert [float(x) for x in row] == values


def test_formats_empty_cells_quoting_and_mappings():
    text = tabular.to_csv(
        ("name", "x", "y", "ok", "n"),
        [
            {"name": 'a, "b"', "x": 1 / 3, "y": 2.0, "ok": True, "n": 7, "other": "left out"},
            {"name": "c", "x": math.nan, "ok": False, "n": None},  # y missing: empty
        ],
        formats={"y": ".3f"},
        float_format=".4g",
    )
    assert text == 'name,x,y,ok,n\n"a, ""b""",0.3333,2.000,True,7\nc,nan,,False,\n'
    # no float_format: repr, the shortest exact text
    assert tabular.to_csv(["v"], [[0.1], [1e-300], [math.inf]]) == "v\n0.1\n1e-300\ninf\n"


def test_a_row_of_the_wrong_length_is_an_error():
    with pytest.raises(ValueError, match="a row of 1 values for 2 columns"):
        tabular.to_csv(["a", "b"], [[1.0]])
