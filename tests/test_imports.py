"""The package's layout says its layers: jaxbump/world, model, evolution, search and tools, in
that order. Every module's jaxbump imports (at the top or inside a function) point to its own
layer or an earlier one, form no cycle, and a fresh interpreter imports every module in that
order, leaves first. docs/architecture.md's module map names every module in its layer."""

import ast
import re
import subprocess
import sys
from graphlib import CycleError, TopologicalSorter

import pytest
from conftest import ROOT

PACKAGE = ROOT / "jaxbump"
LAYERS = ["world", "model", "evolution", "search", "tools"]


def module_names(package=PACKAGE) -> dict[str, str]:
    """Dotted name below the package ("world.scene", "__init__") -> its file, for every module."""
    names = {}
    for path in sorted(package.rglob("*.py")):
        parts = path.relative_to(package).with_suffix("").parts
        names[".".join(parts)] = path
    return names


def import_graph(package=PACKAGE) -> dict[str, set[str]]:
    """Module -> the package's modules it imports (any `import`, anywhere in the file), as dotted
    names below the package. `from jaxbump.world import scene` imports `world.scene`."""
    names = module_names(package)
    graph = {}
    for name, path in names.items():
        deps = set()
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(node, ast.ImportFrom) and node.module is not None:
                if node.module != "jaxbump" and not node.module.startswith("jaxbump."):
                    continue
                base = node.module.removeprefix("jaxbump").removeprefix(".")
                for alias in node.names:
                    child = f"{base}.{alias.name}" if base else alias.name
                    if child in names:
                        deps.add(child)
                    elif base in names:
                        deps.add(base)
            elif isinstance(node, ast.Import):
                for alias in node.names:
                    if alias.name.startswith("jaxbump."):
                        deps.add(alias.name.removeprefix("jaxbump."))
        graph[name] = {d for d in deps if d in names} - {name}
    return graph


def layer(module: str) -> int:
    """A module's layer rank (world 0 ... tools 4); the package's own __init__ is above all."""
    head = module.split(".")[0]
    return LAYERS.index(head) if head in LAYERS else len(LAYERS)


def test_the_graph_sees_imports_of_every_form():
    graph = import_graph()
    assert {"world.scene", "world.problem"} <= graph["search.solver"]  # from jaxbump.x.y import z
    assert "evolution.ga" in graph["search.solver"]  # from jaxbump.x import y
    assert "search.solver" in graph["__init__"]
    assert "tools.sweep" in graph["tools.cli"]  # inside a function


def test_every_module_lives_in_a_layer():
    stray = [m for m in module_names() if layer(m) == len(LAYERS) and m != "__init__"]
    assert stray == [], f"modules outside the layers {LAYERS}: {stray}"


def test_imports_point_to_the_same_layer_or_an_earlier_one():
    graph = import_graph()
    upward = sorted((m, d) for m, deps in graph.items() for d in deps if layer(d) > layer(m))
    assert upward == [], f"imports from a later layer: {upward}"


def dependency_order(graph) -> list[str]:
    """Leaves first; AssertionError naming the cycle when there is one."""
    try:
        return list(TopologicalSorter(graph).static_order())
    except CycleError as err:
        raise AssertionError(f"import cycle: {' -> '.join(err.args[1])}") from None


def test_no_import_cycles_and_each_module_imports_in_order():
    order = dependency_order(import_graph())
    modules = [m for m in order if m != "__init__" and not m.endswith("__init__")]
    code = "import importlib\n" + "".join(
        f"importlib.import_module('jaxbump.{m}')\n" for m in modules
    )
    done = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, timeout=300
    )
    assert done.returncode == 0, done.stderr[-2000:]


def test_a_cycle_through_a_function_level_import_fails(tmp_path):
    (tmp_path / "world").mkdir()
    (tmp_path / "world" / "a.py").write_text("from jaxbump.world.b import f\n")
    (tmp_path / "world" / "b.py").write_text("def f():\n    from jaxbump.world import a\n")
    (tmp_path / "world" / "c.py").write_text("import jaxbump.world.a\n")
    graph = import_graph(tmp_path)
    assert graph == {"world.a": {"world.b"}, "world.b": {"world.a"}, "world.c": {"world.a"}}
    with pytest.raises(AssertionError, match="import cycle"):
        dependency_order(graph)


def test_an_upward_import_is_seen(tmp_path):
    for name in ("world", "tools"):
        (tmp_path / name).mkdir()
    (tmp_path / "world" / "a.py").write_text("from jaxbump.tools import b\n")
    (tmp_path / "tools" / "b.py").write_text("")
    graph = import_graph(tmp_path)
    assert graph["world.a"] == {"tools.b"} and layer("tools.b") > layer("world.a")


def test_no_module_is_shadowed_by_an_exported_name():
    """Modules are named for what they hold, exported functions for what they do: `jaxbump.X`
    is then always the same thing, whether or not the package was imported first."""
    import jaxbump

    modules = {m.split(".")[-1] for m in module_names()} | set(LAYERS)
    assert modules & set(jaxbump.__all__) == set()


def architecture_map() -> dict[str, str]:
    """Module -> its layer, as docs/architecture.md's module map gives them."""
    where, current = {}, None
    for line in (ROOT / "docs" / "architecture.md").read_text(encoding="utf-8").splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if not line.startswith("|") or len(cells) < 3 or cells[0] in ("layer", "---"):
            continue
        if cells[0]:
            current = cells[0].strip("`/")
        for name in re.findall(r"`(\w+)`", cells[1]):
            where[f"{current}.{name}"] = current
    return where


def test_the_module_map_names_every_module_in_its_layer():
    documented = set(architecture_map())
    modules = {m for m in module_names() if "." in m and not m.endswith("__init__")}
    assert modules <= documented, f"not in docs/architecture.md: {sorted(modules - documented)}"
    assert documented <= modules, f"not modules: {sorted(documented - modules)}"


def test_no_library_function_is_longer_than_80_lines():
    """A function a reader takes in at once: longer ones are split where a part has a name."""
    long = []
    for name, path in module_names().items():
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
                lines = node.end_lineno - node.lineno + 1
                if lines > 80:
                    long.append(f"{name}.{node.name}: {lines} lines")
    assert long == [], long
