"""Notebook 01 runs top to bottom (small settings); any cell error fails the test. One file
per notebook, so that the test workers (pytest-xdist, --dist loadfile) run them side by side."""

import pytest
from conftest import NOTEBOOKS, execute_notebook


@pytest.mark.filterwarnings("ignore::DeprecationWarning")
@pytest.mark.filterwarnings("ignore::RuntimeWarning")
def test_notebook_runs(monkeypatch):
    path = next(p for p in NOTEBOOKS if p.name.startswith("01_"))
    assert not execute_notebook(path, monkeypatch)
