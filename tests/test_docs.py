"""The documentation: the API reference builds from the docstrings with warnings as errors (a
broken docstring or a dead link fails), the version is the changelog's latest, the README stays
a short guide, and nothing in the tree narrates its own history."""

import re
import subprocess
import sys

import pytest
from conftest import ROOT

import jaxbump
from jaxbump.tools.cli import main


def test_the_api_reference_builds_with_warnings_as_errors(tmp_path):
    pytest.importorskip("mkdocstrings")
    done = subprocess.run(
        [sys.executable, "-m", "mkdocs", "build", "--strict", "--site-dir", str(tmp_path)],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert done.returncode == 0, done.stderr[-3000:]
    assert (tmp_path / "api" / "index.html").is_file()
    page = (tmp_path / "api" / "search" / "index.html").read_text(encoding="utf-8")
    assert "choose" in page and "refine_pool" in page  # built from the docstrings


def test_the_version_is_the_changelogs_latest(capsys):
    text = (ROOT / "CHANGELOG.md").read_text(encoding="utf-8")
    latest = re.search(r"^## \[(\d+\.\d+\.\d+)\]", text, re.M).group(1)
    assert jaxbump.__version__ == latest
    with pytest.raises(SystemExit) as done:
        main(["--version"])
    assert done.value.code == 0
    assert capsys.readouterr().out.strip() == f"jaxbump {latest}"


def test_the_readme_is_a_short_guide():
    lines = (ROOT / "README.md").read_text(encoding="utf-8").splitlines()
    assert len(lines) <= 250
    first = "\n".join(lines[:150])
    for heading in ("## Set-up", "## What a solve writes", "## Changing a setting"):
        assert heading in first, heading
    assert "result.json" in first


HISTORY = re.compile(r"\b(?:sess)ions? [0-9]|\b(?:iss)ues? [0-9]", re.I)
TREES = ("docs", "jaxbump", "tests", "benchmarks", "configs", "notebooks")


def tracked_files():
    out = subprocess.run(
        ["git", "ls-files", "README.md", "CHANGELOG.md", *TREES],
        cwd=ROOT,
        capture_output=True,
        text=True,
        check=True,
    ).stdout
    return [ROOT / f for f in out.split()]


def test_nothing_in_the_tree_names_a_work_period_or_an_issue():
    named, text_hits = [], []
    for path in tracked_files():
        rel = path.relative_to(ROOT).as_posix()
        if re.search(r"(?:sess)ion|(?:iss)ue[-_]?\d", rel, re.I):
            named.append(rel)
        if path.suffix in {".py", ".md", ".toml", ".ipynb", ".json", ".csv", ".txt", ".yml"}:
            for number, line in enumerate(path.read_text(encoding="utf-8").splitlines(), 1):
                if HISTORY.search(line):
                    text_hits.append(f"{rel}:{number}: {line.strip()[:80]}")
    assert named == [], named
    assert text_hits == [], text_hits


def test_the_history_check_sees_what_it_looks_for():
    assert HISTORY.search("as measured in " + "sess" + "ion 12")
    assert HISTORY.search("see " + "iss" + "ue 5")
    assert not HISTORY.search("a pytest session fixture")
