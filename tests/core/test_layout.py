"""The shape of the code: which package may import which, and how big a piece may grow."""

import ast
from pathlib import Path

import pytest

from tests.helpers import REPO

# Lowest first: a module may import its own layer and those below, never one above. The
# core (the method contract, config, registry, geometry, augmentations, the teacher
# schedules, errors, signals, paths and the store) imports no plugin.
CORE = {"bench", "bench.api", "bench.augment", "bench.config", "bench.errors",
        "bench.geometry", "bench.paths", "bench.registry", "bench.signals", "bench.teacher",
        "bench.tracking"}
LAYERS = (("bench.data",), ("bench.run",), ("bench.report",), ("bench.sweep",),
          ("bench.cli", "bench.testing"))
LONGEST_MODULE, LONGEST_FUNCTION = 400, 60
LONG_ON_PURPOSE = {"build_parser"}  # the argument parser: one flag after another


def layer(module: str) -> int | None:
    if module in CORE or module.startswith("bench.__"):
        return 0
    for level, packages in enumerate(LAYERS, start=1):
        if any(module == p or module.startswith(p + ".") for p in packages):
            return level
    return None


def module_name(path: Path) -> str:
    parts = path.relative_to(REPO).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def imported_modules(tree: ast.AST) -> list[str]:
    """Every module a file imports, at any depth (a lazy import counts too)."""
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found += [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            found += ([f"bench.{alias.name}" for alias in node.names]
                      if node.module == "bench" else [node.module])
    return [name for name in found if name.split(".")[0] in ("bench", "methods")]


SOURCES = sorted((REPO / "bench").rglob("*.py")) + sorted((REPO / "methods").rglob("*.py"))


def upward_imports(sources) -> list[str]:
    wrong = []
    for path in sources:
        me = module_name(path)
        for other in imported_modules(ast.parse(path.read_text())):
            if me.startswith("methods."):
                if other.startswith("bench") and layer(other) != 0:
                    wrong.append(f"{me} -> {other} (a method imports only the core)")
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
        "def f():\n    from bench.report import stats\n")
    (tmp_path / "bench" / "config.py").write_text("import methods.regression\n")
    assert rules.upward_imports(sorted((tmp_path / "bench").rglob("*.py"))) == [
        "bench.config -> methods.regression (bench imports no plugin)",
        "bench.data.spec -> bench.report (upward)"]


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


def test_docs_layout_names_every_module():
    drawn = (REPO / "docs" / "layout.md").read_text()
    missing = [str(path.relative_to(REPO)) for path in SOURCES
               if path.name != "__init__.py" and path.name not in drawn]
    assert missing == []
