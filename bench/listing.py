"""Text for `bench ls`."""

from __future__ import annotations

import dataclasses


def dataset_line(name: str) -> str:
    from bench.data.spec import load_spec

    try:
        spec = load_spec(name)
    except Exception as err:
        return f"(unreadable: {err})"
    return (f"{spec.description} [{', '.join(spec.categories)}; {spec.models_per_category} "
            f"models x {spec.views} views]")


def method_options(method: str) -> str:
    from bench.registry import METHODS

    cls = METHODS.load(method)
    fields = dataclasses.fields(cls.Options)
    if not fields:
        return f"{method}: no method options (shared settings are bench run flags)"
    return "\n".join(f"{f.name}={f.default!r}  {f.metadata.get('help', '')}" for f in fields)
