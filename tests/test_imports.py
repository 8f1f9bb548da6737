"""No import cycles in the package: every module's jaxbump imports (at the top or inside a
function) form a graph without cycles, and a fresh interpreter imports every module in that
order, leaves first."""

import ast
import re
import subprocess
import sys
from graphlib import CycleError, TopologicalSorter

import pytest
from conftest import ROOT

PACKAGE = ROOT / "jaxbump"


def import_graph(package=PACKAGE) -> dict[str, set[str]]:
    """Module name -> the package's modules it imports (any `import`, anywhere in the file)."""
    names = {p.stem for p in package.glob("*.py")}
    graph = {}
    for path in sorted(package.glob("*.py")):
        deps = set()
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(node, ast.ImportFrom) and node.module == "jaxbump":
                deps |= {a.name for a in node.names if a.name in names}
            elif isinstance(node, ast.ImportFrom) and (node.module or "").startswith("jaxbump."):
                deps.add(node.module.split(".")[1])
            elif isinstance(node, ast.Import):
                deps |= {a.name.split(".")[1] for a in node.names if a.name.startswith("jaxbump.")}
        graph[path.stem] = deps - {path.stem}
    return graph


def test_the_graph_sees_imports_of_every_form():
    graph = import_graph()
    assert {"scene", "problem"} <= graph["solver"]  # from jaxbump.x import y
    assert "ga" in graph["solver"]  # from jaxbump import x
    assert "solver" in graph["__init__"]
    assert "sweep" in graph["cli"]  # inside a function


def dependency_order(graph) -> list[str]:
    """Leaves first; AssertionError naming the cycle when there is one."""
    try:
        return list(TopologicalSorter(graph).static_order())
    except CycleError as err:
        raise AssertionError(f"import cycle: {' -> '.join(err.args[1])}") from None


def test_no_import_cycles_and_each_module_imports_in_order():
    order = dependency_order(import_graph())
    modules = [m for m in order if m != "__init__"]
    code = "import importlib\n" + "".join(
        f"importlib.import_module('jaxbump.{m}')\n" for m in modules
    )
    done = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, timeout=300
    )
    assert done.returncode == 0, done.stderr[-2000:]


def test_a_cycle_through_a_function_level_import_fails(tmp_path):
    (tmp_path / "a.py").write_text("from jaxbump.b import f\n")
    (tmp_path / "b.py").write_text("def f():\n    from jaxbump import a\n")
    (tmp_path / "c.py").write_text("import jaxbump.a\n")
    graph = import_graph(tmp_path)
    assert graph == {"a": {"b"}, "b": {"a"}, "c": {"a"}}
    with pytest.raises(AssertionError, match="import cycle"):
        dependency_order(graph)


def test_no_module_is_shadowed_by_an_exported_name():
    """Modules are named for what they hold, exported functions for what they do: `jaxbump.X`
    is then always the same thing, whether or not the package was imported first."""
    import jaxbump

    modules = {p.stem for p in PACKAGE.glob("*.py")}
    assert modules & set(jaxbump.__all__) == set()


def architecture_groups() -> dict[str, int]:
    """Module -> its group's rank in docs/architecture.md's module map (first group 0)."""
    rank, current = {}, -1
    for line in (ROOT / "docs" / "architecture.md").read_text(encoding="utf-8").splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if not line.startswith("|") or len(cells) < 3 or cells[0] in ("group", "---"):
            continue
        if cells[0]:
            current += 1
        for name in re.findall(r"`(\w+)`", cells[1]):
            rank[name] = current
    return rank


def test_the_module_map_names_every_module_and_imports_point_up():
    """docs/architecture.md matches the code: every module in its map once, and no module
    imports one from a group below its own."""
    rank = architecture_groups()
    graph = import_graph()
    modules = set(graph) - {"__init__"}
    assert modules <= set(rank), f"not in docs/architecture.md: {sorted(modules - set(rank))}"
    assert set(rank) <= modules, f"not modules: {sorted(set(rank) - modules)}"
    upward = [(m, d) for m in modules for d in graph[m] if rank[d] > rank[m]]
    assert upward == [], f"imports from a later group of the map: {upward}"
