"""Notebook 02 runs top to bottom (small settings); any cell error fails the test. One file
per notebook, so that the test workers (pytest-xdist, --dist loadfile) run them side by side."""

import pytest
from conftest import NOTEBOOKS, execute_notebook


@pytest.mark.filterwarnings("ignore::DeprecationWarning")
@pytest.mark.filterwarnings("ignore::RuntimeWarning")
def test_notebook_runs(monkeypatch):
    path = next(p for p in NOTEBOOKS if p.name.startswith("02_"))
    assert not execute_notebook(path, monkeypatch)


def test_there_are_notebooks():
    assert {p.name[:3] for p in NOTEBOOKS} >= {"01_", "02_"}, NOTEBOOKS
