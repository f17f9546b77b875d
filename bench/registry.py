"""Name -> plugin tables with lazy imports, and the method registry.

Entries are "module:attr" strings, so listing names (``bench ls``) or running a torch
method never imports JAX. Methods come from the entry-point group ``viewbench.methods``
(the built-ins are declared in pyproject.toml, a plugin package declares its own) and from
the modules named in ``VIEWBENCH_PLUGINS=module,module`` (code that is not installed):
every bench.api.Method subclass such a module defines is registered under its ``name``.
A method's description is the first line of its class (or module) docstring and its place
in reports its ``report_order``, both read without importing the module.
"""

from __future__ import annotations

import ast
import difflib
import importlib
import importlib.util
import os
from dataclasses import dataclass
from importlib.metadata import entry_points
from pathlib import Path

from bench.errors import RegistryError, missing_extra

METHODS_GROUP = "viewbench.methods"
PLUGINS_VARIABLE = "VIEWBENCH_PLUGINS"


@dataclass(frozen=True)
class Entry:
    name: str
    target: str  # "module:attr"
    description: str
    order: int = 50  # where reports put it: baselines first, as the paper does


class Registry:
    def __init__(self, kind: str):
        self.kind = kind
        self._entries: dict[str, Entry] = {}

    def add(self, name: str, target: str, description: str, order: int = 50) -> None:
        if name in self._entries:
            raise RegistryError(f"{self.kind} {name!r} is already registered "
                                f"({self._entries[name].target})")
        self._entries[name] = Entry(name, target, description, order)

    def names(self) -> list[str]:
        return sorted(self._entries)

    def ordered(self, names) -> list[str]:
        """``names`` in report order (registry order, then name); unknown names last."""
        def rank(name):
            entry = self._entries.get(name)
            return (entry.order if entry else 1000, name)

        self.names()  # a lazily filled registry fills itself here
        return sorted(names, key=rank)

    def entries(self) -> list[Entry]:
        return [self._entries[n] for n in self.names()]

    def entry(self, name: str) -> Entry:
        if name not in self._entries:
            close = difflib.get_close_matches(name, self.names(), n=1)
            hint = f"; did you mean {close[0]!r}?" if close else ""
            raise RegistryError(f"unknown {self.kind} {name!r}; known: "
                                f"{', '.join(self.names())}{hint}")
        return self._entries[name]

    def load(self, name: str):
        module_name, attr = self.entry(name).target.split(":")
        try:
            module = importlib.import_module(module_name)
        except ModuleNotFoundError as err:
            raise missing_extra(err, f"{self.kind} {name}") from None
        return getattr(module, attr)


def module_source(module_name: str) -> Path:
    """The source file of a module, found without importing it or its parent packages
    (importlib.util.find_spec would run every parent's __init__)."""
    top, *rest = module_name.split(".")
    spec = importlib.util.find_spec(top)
    if not rest:
        return Path(spec.origin)
    for folder in spec.submodule_search_locations or ():
        path = Path(folder, *rest[:-1])
        for candidate in (path / f"{rest[-1]}.py", path / rest[-1] / "__init__.py"):
            if candidate.is_file():
                return candidate
    raise ImportError(f"no source for {module_name}")


def describe(target: str) -> tuple[str, int]:
    """The first docstring line of "module:Class" (or of its module) and the class's
    literal ``report_order``, read from the source without importing it."""
    module_name, attr = target.split(":")
    try:
        with open(module_source(module_name), encoding="utf-8") as handle:
            tree = ast.parse(handle.read())
    except (ImportError, AttributeError, TypeError, OSError, SyntaxError, ValueError):
        return "", 50
    classes = [n for n in tree.body if isinstance(n, ast.ClassDef) and n.name == attr]
    text = (ast.get_docstring(classes[0]) if classes else None) or ast.get_docstring(tree)
    order = 50
    for node in classes[0].body if classes else []:
        if (isinstance(node, ast.Assign) and isinstance(node.value, ast.Constant)
                and any(getattr(t, "id", "") == "report_order" for t in node.targets)):
            order = int(node.value.value)
    return (text.strip().splitlines()[0] if text else ""), order


class MethodRegistry(Registry):
    """Filled on first use from entry points and VIEWBENCH_PLUGINS."""

    def __init__(self):
        super().__init__("method")
        self._loaded = False

    def _fill(self) -> None:
        if self._loaded:
            return
        self._loaded = True
        for point in entry_points(group=METHODS_GROUP):
            if point.name not in self._entries:  # an editable and a built install
                self.add(point.name, point.value, *describe(point.value))
        for module_name in filter(None, os.environ.get(PLUGINS_VARIABLE, "").split(",")):
            self._add_module(module_name.strip())

    def _add_module(self, module_name: str) -> None:
        from bench.api import Method

        try:
            module = importlib.import_module(module_name)
        except (ImportError, SyntaxError) as err:  # a plugin that is missing or not Python
            raise RegistryError(f"{PLUGINS_VARIABLE} names {module_name!r}, which cannot "
                                f"be imported: {type(err).__name__}: {err}") from None
        found = [value for value in vars(module).values()
                 if isinstance(value, type) and issubclass(value, Method)
                 and value.__module__ == module.__name__ and value.name != Method.name]
        if not found:
            raise RegistryError(f"{PLUGINS_VARIABLE} module {module_name!r} defines no "
                                "bench.api.Method subclass with a name")
        for cls in found:  # imported already: read its docstring and order directly
            text = (cls.__doc__ or module.__doc__ or "").strip()
            self.add(cls.name, f"{module_name}:{cls.__name__}",
                     text.splitlines()[0] if text else "", cls.report_order)

    def load(self, name: str):
        """The class registered as ``name``; refused where the class calls itself by
        another name, since runs, reports and check_method would then disagree on it."""
        cls = super().load(name)
        if getattr(cls, "name", name) != name:
            raise RegistryError(f"method entry point {name!r} ({self.entry(name).target}) "
                                f"loads a class named {cls.name!r}: give both one name")
        return cls

    def add(self, name, target: str, description: str, order: int = 50) -> None:
        # a method's name becomes part of run names, file names and report paths
        if not isinstance(name, str) or not name.isidentifier() or not name.isascii():
            raise RegistryError(f"method {target} is named {name!r}: a method's name is "
                                "letters, digits and underscores, not starting with a digit")
        super().add(name, target, description, order)

    def names(self) -> list[str]:
        self._fill()
        return super().names()

    def entry(self, name: str) -> Entry:
        self._fill()
        return super().entry(name)


METHODS = MethodRegistry()
