"""What `bench ls` lists, as data (for --json) and as text."""

from __future__ import annotations

import dataclasses


def dataset_info(name: str) -> dict:
    from bench.data.packages import missing_packages
    from bench.data.spec import load_spec

    try:
        spec = load_spec(name)
    except Exception as err:
        return {"name": name, "error": str(err)}
    return {"name": name, "description": spec.description, "categories": list(spec.categories),
            "source": spec.source, "models_per_category": spec.models_per_category,
            "views": spec.views, "image_size": spec.image_size, "hash": spec.digest(),
            "missing_packages": missing_packages(spec.packages)}


def listing() -> dict:
    """Methods, dataset families, datasets and profiles; imports no framework."""
    from bench.config import PROFILES, setting_facts
    from bench.data.procedural import FAMILIES
    from bench.data.spec import spec_names
    from bench.registry import METHODS

    def entries(registry):
        return [{"name": e.name, "description": e.description, "target": e.target}
                for e in registry.entries()]

    return {"methods": entries(METHODS), "families": entries(FAMILIES),
            "datasets": [dataset_info(name) for name in spec_names()],
            "profiles": {name: profile["help"] for name, profile in PROFILES.items()},
            "settings": setting_facts()}


def listing_text(data: dict) -> str:
    lines = ["methods:", *[f"  {e['name']:<14} {e['description']}" for e in data["methods"]],
             "dataset families:",
             *[f"  {e['name']:<14} {e['description']}" for e in data["families"]],
             "datasets (datasets/*.toml):"]
    width = max([14, *(len(d["name"]) for d in data["datasets"])])
    for d in data["datasets"]:
        if "error" in d:
            text = f"(unreadable: {d['error']})"
        else:
            models = ("its package's distinct models" if d["source"] == "package" else
                      f"{d['models_per_category']} models")
            missing = (f"; needs apt-get install -y {' '.join(d['missing_packages'])}"
                       if d["missing_packages"] else "")
            text = (f"{d['description']} [{', '.join(d['categories'])}; {models} x "
                    f"{d['views']} views{missing}]")
        lines.append(f"  {d['name']:<{width}} {text}")
    lines += ["profiles:", *[f"  {name:<14} {text}" for name, text in data["profiles"].items()]]
    return "\n".join(lines)


def method_options(method: str) -> list[dict]:
    from bench.registry import METHODS

    cls = METHODS.load(method)
    return [{"name": f.name, "default": f.default, "help": f.metadata.get("help", "")}
            for f in dataclasses.fields(cls.Options)]


def method_options_text(method: str, options: list[dict]) -> str:
    if not options:
        return f"{method}: no method options (shared settings are bench run flags)"
    return "\n".join(f"{o['name']}={o['default']!r}  {o['help']}" for o in options)
