"""Name -> plugin tables with lazy imports.

Entries are "module:attr" strings, so listing names (``bench ls``) or running a torch
method never imports JAX. Third-party plugins call ``METHODS.add`` themselves.
"""

from __future__ import annotations

import difflib
import importlib
from dataclasses import dataclass


class RegistryError(KeyError):
    def __str__(self) -> str:  # KeyError would quote the message
        return str(self.args[0])


@dataclass(frozen=True)
class Entry:
    name: str
    target: str  # "module:attr"
    description: str


class Registry:
    def __init__(self, kind: str):
        self.kind = kind
        self._entries: dict[str, Entry] = {}

    def add(self, name: str, target: str, description: str) -> None:
        if name in self._entries:
            raise RegistryError(f"{self.kind} {name!r} is already registered "
                                f"({self._entries[name].target})")
        self._entries[name] = Entry(name, target, description)

    def names(self) -> list[str]:
        return sorted(self._entries)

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
        return getattr(importlib.import_module(module_name), attr)


METHODS = Registry("method")
METHODS.add("regression", "methods.regression:Regression",
            "supervised regression of the camera position (f_v alone)")
METHODS.add("mean_teacher", "methods.mean_teacher:MeanTeacher",
            "Mean Teacher adapted to viewpoint regression (EMA teacher, consistency)")
METHODS.add("ours", "methods.ours_torch:Ours",
            "geometry-aware conditional generation (Mariotti & Bilen 2020), PyTorch")
METHODS.add("ours_jax", "methods.ours_jax:OursJax",
            "the same method in JAX/Flax (flax.nnx, optax)")

FAMILIES = Registry("dataset family")
FAMILIES.add("aeroplane", "bench.data.procedural:aeroplane",
             "procedural aeroplanes: fuselage, swept wings, tail, engines")
FAMILIES.add("car", "bench.data.procedural:car",
             "procedural cars: body, offset cabin, wheels, lights")
FAMILIES.add("chair", "bench.data.procedural:chair",
             "procedural chairs: seat, backrest, 3-5 legs, optional arms")
FAMILIES.add("car_symmetric", "bench.data.procedural:car_symmetric",
             "cars that are exactly front/back symmetric (degenerate-solution studies)")
FAMILIES.add("octahedron", "bench.data.procedural:octahedron",
             "one octahedron with a colour per face (unsupervised toy experiment)")
