"""Dataset specs: small TOML files in datasets/, one per dataset version."""

from __future__ import annotations

import dataclasses
import hashlib
import json
import tomllib
from dataclasses import dataclass
from pathlib import Path

from bench.data.procedural import FAMILIES
from bench.errors import ConfigError, check_name
from bench.paths import SPEC_DIR

# Bump when rendering or mesh generation changes, so old caches are never reused.
RENDER_VERSION = 1


@dataclass(frozen=True)
class DatasetSpec:
    name: str
    categories: tuple[str, ...]
    models_per_category: int
    views: int = 10
    image_size: int = 32
    azimuth: tuple[float, float] = (0.0, 360.0)
    elevation: tuple[float, float] = (-20.0, 40.0)
    background: tuple[float, float, float] = (1.0, 1.0, 1.0)
    seed: int = 0
    split: tuple[float, float, float] = (0.7, 0.1, 0.2)
    source: str = "procedural"  # or "collection"
    path: str = ""  # for collections: a ShapeNet or plain folder, or a zip
    up: str = "z"
    version: int = 1
    description: str = ""

    def digest(self) -> str:
        payload = dataclasses.asdict(self)
        payload.pop("description")
        payload["render_version"] = RENDER_VERSION
        return hashlib.sha256(json.dumps(payload, sort_keys=True).encode()).hexdigest()

    def splits_path(self) -> Path:
        return SPEC_DIR / f"{self.name}.splits.json"


def spec_names() -> list[str]:
    return sorted(p.stem for p in SPEC_DIR.glob("*.toml"))


def load_spec(name_or_path: str, **overrides) -> DatasetSpec:
    path = Path(name_or_path)
    if path.suffix != ".toml":
        path = SPEC_DIR / f"{name_or_path}.toml"
        if not path.exists():
            raise ConfigError(f"unknown dataset {name_or_path!r}; known: "
                              f"{', '.join(spec_names())} (or give a path to a .toml spec)")
    try:
        raw = tomllib.loads(path.read_text())
    except (OSError, tomllib.TOMLDecodeError) as err:
        raise ConfigError(f"cannot read dataset spec {path}: {err}") from None
    raw.setdefault("name", path.stem)
    raw.update({k: v for k, v in overrides.items() if v is not None})
    known = {f.name for f in dataclasses.fields(DatasetSpec)}
    unknown = set(raw) - known
    if unknown:
        raise ConfigError(f"{path}: unknown spec keys {', '.join(sorted(unknown))}")
    for key in ("categories", "azimuth", "elevation", "background", "split"):
        if key in raw:
            raw[key] = tuple(raw[key])
    if raw.get("path") and not Path(raw["path"]).is_absolute():
        raw["path"] = str((path.parent / raw["path"]).resolve())
    spec = DatasetSpec(**raw)
    validate_spec(spec)
    return spec


def validate_spec(spec: DatasetSpec) -> None:
    def fail(message):
        raise ConfigError(f"dataset {spec.name}: {message}")

    try:  # it names the cache folder and the split manifest
        check_name("name", spec.name)
    except ConfigError as err:
        fail(str(err))
    if spec.image_size <= 0:
        fail(f"image_size must be > 0, got {spec.image_size}")
    low, high = spec.elevation
    if not -90 < low <= high < 90:
        fail(f"elevation range must satisfy -90 < low <= high < 90, got [{low}, {high}]")
    if not spec.azimuth[0] <= spec.azimuth[1]:
        fail(f"azimuth range is inverted: [{spec.azimuth[0]}, {spec.azimuth[1]}]")
    if spec.views < 2:
        fail(f"views must be >= 2 (pairs need two views of a model), got {spec.views}")
    if spec.models_per_category < 3:
        fail("models_per_category must be >= 3 (one per split at least)")
    if abs(sum(spec.split) - 1.0) > 1e-6 or min(spec.split) <= 0:
        fail(f"split fractions must be positive and sum to 1, got {spec.split}")
    if spec.source == "procedural":
        for category in spec.categories:
            FAMILIES.entry(category)
    elif spec.source == "collection":
        if not spec.path:
            fail("a collection needs path = a folder or zip of meshes")
    else:
        fail(f"source must be 'procedural' or 'collection', got {spec.source!r}")
