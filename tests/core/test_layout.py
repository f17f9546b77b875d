"""The shape of the code: which package may import which, and how big a piece may grow."""

import ast
import re
from pathlib import Path

import pytest

from tests.helpers import REPO

# Lowest first: a module may import its own layer and those below, never one above. The
# core (the method contract, config, registry, geometry, metrics, augmentations, the
# teacher schedules, errors, signals, paths and the store) imports no plugin; bench.sdk, the
# package method authors import, gathers the core's contract with the framework bases and
# the test kit, so it sits on top.
CORE = {"bench", "bench.api", "bench.augment", "bench.config", "bench.errors",
        "bench.geometry", "bench.metrics", "bench.paths", "bench.registry", "bench.signals",
        "bench.teacher", "bench.tracking"}
LAYERS = (("bench.data",), ("bench.run",), ("bench.verdicts",), ("bench.report",),
          ("bench.sweep",), ("bench.cli", "bench.sdk"))
SDK = "bench.sdk"  # the one package a method imports (besides its own modules)
LONGEST_MODULE, LONGEST_FUNCTION = 400, 60
LONG_ON_PURPOSE = {"build_parser"}  # the argument parser: one flag after another


def layer(module: str) -> int | None:
    if module in CORE or module.startswith("bench.__"):
        return 0
    for level, packages in enumerate(LAYERS, start=1):
        if any(module == p or module.startswith(p + ".") for p in packages):
            return level
    return None


def module_name(path: Path, root: Path | None = None) -> str:
    parts = path.relative_to(REPO if root is None else root).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def is_module(name: str, root: Path) -> bool:
    path = root.joinpath(*name.split("."))
    return path.with_suffix(".py").is_file() or (path / "__init__.py").is_file()


def imported_modules(tree: ast.AST, root: Path | None = None) -> list[str]:
    """Every module a file imports, at any depth (a lazy import counts too); ``from
    package import module`` names the module."""
    root = REPO if root is None else root
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found += [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            found += [f"{node.module}.{alias.name}"
                      if is_module(f"{node.module}.{alias.name}", root) else node.module
                      for alias in node.names]
    return [name for name in found if name.split(".")[0] in ("bench", "methods")]


SOURCES = sorted((REPO / "bench").rglob("*.py")) + sorted((REPO / "methods").rglob("*.py"))


def upward_imports(sources) -> list[str]:
    wrong = []
    for path in sources:
        me = module_name(path)
        for other in imported_modules(ast.parse(path.read_text())):
            if me.startswith("methods."):
                if other.startswith("bench") and not (other == SDK or
                                                      other.startswith(SDK + ".")):
                    wrong.append(f"{me} -> {other} (a method imports only {SDK})")
            elif other.startswith("methods"):
                wrong.append(f"{me} -> {other} (bench imports no plugin)")
            elif layer(me) is None or layer(other) is None:
                wrong.append(f"{me} -> {other} (a module in no layer)")
            elif layer(other) > layer(me):
                wrong.append(f"{me} -> {other} (upward)")
    return wrong


def test_nothing_imports_upward_and_the_core_imports_no_plugin():
    assert upward_imports(SOURCES) == []


def test_the_import_rule_sees_an_upward_or_plugin_import(tmp_path, monkeypatch):
    import tests.core.test_layout as rules

    monkeypatch.setattr(rules, "REPO", tmp_path)
    (tmp_path / "bench" / "data").mkdir(parents=True)
    (tmp_path / "bench" / "data" / "spec.py").write_text(
        "def f():\n    from bench.report import records\n")
    (tmp_path / "bench" / "config.py").write_text("import methods.regression\n")
    (tmp_path / "methods").mkdir()
    (tmp_path / "methods" / "mine.py").write_text(
        "from bench.config import RunConfig\nfrom bench.sdk import Method\n"
        "from bench.sdk.torch_base import TorchMethod\nfrom methods import helper\n")
    assert rules.upward_imports(sorted(tmp_path.rglob("*.py"))) == [
        "bench.config -> methods.regression (bench imports no plugin)",
        "bench.data.spec -> bench.report (upward)",
        "methods.mine -> bench.config (a method imports only bench.sdk)"]


def import_cycles(sources, root: Path) -> list[list[str]]:
    """Each cycle of the graph of imports among ``sources`` (lazy imports count: a cycle
    hidden in a function is still two modules that need each other), as its modules."""
    graph = {module_name(path, root): set(imported_modules(ast.parse(path.read_text()), root))
             for path in sources}
    cycles, done = [], set()

    def visit(module, trail):
        if module in trail:
            cycle = trail[trail.index(module):]
            turned = cycle.index(min(cycle))
            cycle = cycle[turned:] + cycle[:turned]
            if cycle not in cycles:
                cycles.append(cycle)
            return
        if module in done or module not in graph:
            return
        for other in sorted(graph[module] - {module}):
            visit(other, [*trail, module])
        done.add(module)

    for module in sorted(graph):
        visit(module, [])
    return cycles


def test_no_import_cycle():
    assert import_cycles(SOURCES, REPO) == []


def test_the_cycle_rule_sees_a_cycle_inside_one_package(tmp_path):
    (tmp_path / "bench" / "report").mkdir(parents=True)
    (tmp_path / "bench" / "report" / "__init__.py").write_text("")
    (tmp_path / "bench" / "report" / "build.py").write_text(
        "from bench.report import plan\n")
    (tmp_path / "bench" / "report" / "plan.py").write_text(
        "def f():\n    from bench.report.build import x\n")
    (tmp_path / "bench" / "report" / "tables.py").write_text("from bench.report import plan\n")
    assert import_cycles(sorted((tmp_path / "bench").rglob("*.py")), tmp_path) == [
        ["bench.report.build", "bench.report.plan"]]


@pytest.mark.parametrize("path", SOURCES, ids=lambda p: str(p.relative_to(REPO)))
def test_no_module_or_function_is_too_long_to_read(path):
    text = path.read_text()
    assert len(text.splitlines()) <= LONGEST_MODULE
    long = [f"{node.name}: {node.end_lineno - node.lineno + 1} lines"
            for node in ast.walk(ast.parse(text))
            if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef)
            and node.end_lineno - node.lineno + 1 > LONGEST_FUNCTION
            and node.name not in LONG_ON_PURPOSE]
    assert long == []


def undocumented(sources, root: Path) -> list[str]:
    """The modules whose full path (bench/run/loop.py) docs/layout.md does not name."""
    named = set(re.findall(r"[\w/]+\.py", (root / "docs" / "layout.md").read_text()))
    return [str(path.relative_to(root)) for path in sources
            if str(path.relative_to(root)) not in named]


def test_docs_layout_names_every_module_by_its_path():
    assert undocumented(SOURCES, REPO) == []


def test_the_docs_rule_wants_the_path_not_the_name(tmp_path):
    (tmp_path / "docs").mkdir()
    (tmp_path / "docs" / "layout.md").write_text("bench/cli/command.py  the command\n")
    sources = [tmp_path / "bench" / "cli" / "command.py", tmp_path / "bench" / "run" /
               "command.py"]
    assert undocumented(sources, tmp_path) == ["bench/run/command.py"]
