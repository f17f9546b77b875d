"""Dataset specs: small TOML files in datasets/, one per dataset version."""

from __future__ import annotations

import dataclasses
import hashlib
import json
import tomllib
from dataclasses import dataclass
from pathlib import Path

from bench.config import KIND_WORDS, is_kind
from bench.data import realism as realism_knobs
from bench.data.packages import PackageSource, check_axes
from bench.data.procedural import FAMILIES
from bench.data.realism import Realism
from bench.errors import ConfigError, check_name
from bench.paths import SPEC_DIR

MIN_IMAGE_SIZE, MAX_IMAGE_SIZE = 8, 1024  # pixels; the offscreen framebuffer's sane range
MAX_VIEWS = 1000
MAX_MODELS = 1_000_000  # per category: the model list and its splits are held in memory
# A collection's up axis, as the (up, front) it means: ShapeNet's y-up models face -z.
COLLECTION_AXES = {"y": ("+y", "-z"), "z": ("+z", "+y")}

# Bump when rendering or mesh generation changes, so old caches are never reused.
RENDER_VERSION = 1


@dataclass(frozen=True)
class DatasetSpec:
    name: str
    categories: tuple[str, ...]
    models_per_category: int
    # (category, count) pairs: a category named here has its own count (the paper's
    # ShapeNet categories differ in size); the others have models_per_category
    category_models: tuple[tuple[str, int], ...] = ()
    views: int = 10
    image_size: int = 32
    azimuth: tuple[float, float] = (0.0, 360.0)
    elevation: tuple[float, float] = (-20.0, 40.0)
    background: tuple[float, float, float] = (1.0, 1.0, 1.0)
    seed: int = 0
    split: tuple[float, float, float] = (0.7, 0.1, 0.2)
    source: str = "procedural"  # or "collection" or "package"
    path: str = ""  # for collections: a ShapeNet or plain folder, or a zip
    up: str = "z"
    packages: tuple[PackageSource, ...] = ()  # for source = "package": [[packages]] tables
    version: int = 1
    realism: Realism = Realism()  # the [realism] table: bench/data/realism.py
    description: str = ""
    splits_file: str = ""  # set by load_spec for a spec outside datasets/; not a TOML key

    def digest(self) -> str:
        payload = dataclasses.asdict(self)
        payload.pop("description")
        payload.pop("splits_file")
        for key in ("packages", "category_models"):  # specs from before them keep their digest
            if not payload[key]:
                payload.pop(key)
        if self.realism.plain:
            payload.pop("realism")
        elif not self.realism.kinds:  # sets from before the kinds knob keep their digest
            payload["realism"].pop("kinds")
        payload["render_version"] = RENDER_VERSION
        return hashlib.sha256(json.dumps(payload, sort_keys=True).encode()).hexdigest()

    def models(self, category: str) -> int:
        """How many models the spec asks for in ``category``."""
        return dict(self.category_models).get(category, self.models_per_category)

    def training_models(self, category: str) -> int:
        """How many of ``category``'s models the split puts in training."""
        return split_sizes(self.split, self.models(category))[0]

    def check_category(self, category: str) -> None:
        """A ConfigError unless the spec has ``category``."""
        if category not in self.categories:
            raise ConfigError(f"dataset {self.name} has no category {category!r}; it has "
                              f"{', '.join(self.categories)}")

    def splits_path(self) -> Path:
        """The committed split manifest: in datasets/ for a shipped spec, beside the spec
        file for a user's."""
        return Path(self.splits_file or SPEC_DIR / f"{self.name}.splits.json")


def split_sizes(fractions: tuple[float, float, float], models: int) -> tuple[int, int, int]:
    """Train, validation and test model counts of ``models`` split by ``fractions``."""
    train = int(round(fractions[0] * models))
    val = max(1, int(round(fractions[1] * models)))
    return train, val, models - train - val


def with_label_percent(cfg):
    """``cfg`` with --labelled-models N turned into the label percent N is of its
    category's training models (to four figures: splits use the count itself), so that
    tables and names that show percents show what the count means; else ``cfg``."""
    if not cfg.labelled_models:
        return cfg
    spec = load_spec(cfg.dataset)
    spec.check_category(cfg.category)
    return dataclasses.replace(cfg, labels=labelled_percent(spec, cfg.category,
                                                            cfg.labelled_models))


def labelled_percent(spec, category: str, count: int) -> float:
    """The label percent ``count`` labelled models are of the category's training models,
    to four figures: what tables, run names and cell identities show for
    --labelled-models (the split uses the count); a ConfigError where there are fewer."""
    train = spec.training_models(category)
    if count > train:
        raise ConfigError(f"--labelled-models {count} exceeds the {train} training models "
                          f"of {category} in dataset {spec.name}")
    return float(f"{100 * count / train:.4g}")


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
        raw = tomllib.loads(path.read_text(encoding="utf-8"))
    except (OSError, tomllib.TOMLDecodeError, UnicodeDecodeError) as err:
        raise ConfigError(f"cannot read dataset spec {path}: {err}") from None
    raw.setdefault("name", path.stem)
    raw.update({k: v for k, v in overrides.items() if v is not None})
    unknown = set(raw) - set(SPEC_TYPES) - {"realism"}
    if unknown:
        raise ConfigError(f"{path}: unknown spec keys {', '.join(sorted(unknown))}")
    realism = raw.pop("realism", None)
    for key, value in raw.items():
        raw[key] = _typed(raw["name"], key, value)
    if realism is not None:
        raw["realism"] = _realism(raw["name"], realism, path)
    raw["category_models"] = tuple(sorted(raw.get("category_models", {}).items()))
    if raw.get("path") and not Path(raw["path"]).is_absolute():
        raw["path"] = str((path.parent / raw["path"]).resolve())
    raw["packages"] = tuple(
        dataclasses.replace(p, root=str((path.parent / p.root).resolve()))
        for p in raw.get("packages", ()))
    if path.resolve().parent != SPEC_DIR.resolve():
        # a user's spec keeps its split manifest beside it, never in the shipped datasets/
        raw["splits_file"] = str(path.resolve().with_suffix(".splits.json"))
    spec = DatasetSpec(**raw)
    validate_spec(spec)
    return spec


# The TOML type of every spec key: a scalar kind, or (kind, item count; 0: one or more).
SPEC_TYPES = {"name": "str", "categories": ("str", 0), "models_per_category": "int",
              "views": "int", "image_size": "int", "azimuth": ("float", 2),
              "elevation": ("float", 2), "background": ("float", 3), "seed": "int",
              "split": ("float", 3), "source": "str", "path": "str", "up": "str",
              "version": "int", "description": "str", "packages": ("table", 0),
              "category_models": "counts"}
# The keys of one [[packages]] table (bench.data.packages.PackageSource).
PACKAGE_TYPES = {"package": "str", "root": "str", "include": ("str", 0), "category": "str",
                 "exclude": ("str", 0), "up": "str", "front": "str"}
PACKAGE_REQUIRED = ("package", "root", "include", "category")


def _typed(spec_name: str, key: str, value, kind=None):
    """``value`` of spec key ``key`` (of TOML type ``kind``, by default the key's) as the
    DatasetSpec field wants it, or a ConfigError."""
    kind = kind or SPEC_TYPES[key]
    if kind == "counts":
        if not isinstance(value, dict) or not all(is_kind("int", v, finite=True)
                                                  for v in value.values()):
            raise ConfigError(f"dataset {spec_name}: {key} takes a table of category = "
                              f"model count, got {value!r}")
        return value
    if kind == ("table", 0):
        if not isinstance(value, list) or not value or not all(isinstance(v, dict)
                                                               for v in value):
            raise ConfigError(f"dataset {spec_name}: {key} takes one or more [[{key}]] "
                              f"tables, got {value!r}")
        return tuple(_package(spec_name, table) for table in value)
    if isinstance(kind, str):
        if not is_kind(kind, value, finite=True):
            raise ConfigError(f"dataset {spec_name}: {key} takes {_KIND_WORDS[kind]}, got "
                              f"{value!r}")
        return value
    kind, count = kind
    if not isinstance(value, list) or not all(is_kind(kind, v, finite=True) for v in value) \
            or (len(value) != count if count else not value):
        items = f"{count} {_PLURALS[kind]}" if count else f"one or more {_PLURALS[kind]}"
        raise ConfigError(f"dataset {spec_name}: {key} takes a list of {items}, got {value!r}")
    return tuple(value)


def _realism(spec_name: str, table, path: Path) -> Realism:
    def fail(message):
        raise ConfigError(f"dataset {spec_name}: {message}")

    if isinstance(table, dict) and table.get("photos"):
        photos = Path(str(table["photos"]))
        table = {**table, "photos": str(photos if photos.is_absolute()
                                        else (path.parent / photos).resolve())}
    return realism_knobs.from_table(table, fail)


def _package(spec_name: str, table: dict) -> PackageSource:
    unknown = sorted(set(table) - set(PACKAGE_TYPES))
    missing = [key for key in PACKAGE_REQUIRED if key not in table]
    if unknown or missing:
        problem = f"unknown keys {', '.join(unknown)}" if unknown else \
            f"needs {', '.join(missing)}"
        raise ConfigError(f"dataset {spec_name}: a [[packages]] table {problem}")
    return PackageSource(**{key: _typed(spec_name, f"packages.{key}", value,
                                        PACKAGE_TYPES[key]) for key, value in table.items()})


_KIND_WORDS = {**KIND_WORDS, "float": "a finite number"}
_PLURALS = {"str": "strings", "int": "integers", "float": "finite numbers"}


def validate_spec(spec: DatasetSpec) -> None:
    def fail(message):
        raise ConfigError(f"dataset {spec.name}: {message}")

    try:  # it names the cache folder and the split manifest
        check_name("name", spec.name)
    except ConfigError as err:
        fail(str(err))
    if not MIN_IMAGE_SIZE <= spec.image_size <= MAX_IMAGE_SIZE:
        fail(f"image_size must be in [{MIN_IMAGE_SIZE}, {MAX_IMAGE_SIZE}] pixels, got "
             f"{spec.image_size}")
    if not 0 <= spec.seed < 2**32:
        fail(f"seed must be >= 0 and < 2**32 (numpy's seed range), got {spec.seed}")
    if not all(0 <= c <= 1 for c in spec.background):
        fail(f"background takes three values in [0, 1], got {list(spec.background)}")
    low, high = spec.elevation
    if not -90 < low <= high < 90:
        fail(f"elevation range must satisfy -90 < low <= high < 90, got [{low}, {high}]")
    if not spec.azimuth[0] <= spec.azimuth[1]:
        fail(f"azimuth range is inverted: [{spec.azimuth[0]}, {spec.azimuth[1]}]")
    if not (-360 <= spec.azimuth[0] and spec.azimuth[1] <= 720):
        fail(f"azimuth range must lie in [-360, 720] degrees, got [{spec.azimuth[0]}, "
             f"{spec.azimuth[1]}]")
    if spec.views < 2:
        fail(f"views must be >= 2 (pairs need two views of a model), got {spec.views}")
    if spec.views > MAX_VIEWS:
        fail(f"views must be <= {MAX_VIEWS}, got {spec.views}")
    if not spec.categories:
        fail("categories must name at least one category")
    if abs(sum(spec.split) - 1.0) > 1e-6 or min(spec.split) <= 0:
        fail(f"split fractions must be positive and sum to 1, got {list(spec.split)}")
    strays = sorted(set(dict(spec.category_models)) - set(spec.categories))
    if strays:
        fail(f"category_models names {', '.join(strays)}, which is not in categories")
    for category in spec.categories:
        count = spec.models(category)
        if not 1 <= count <= MAX_MODELS:
            fail(f"models_per_category must be in [1, {MAX_MODELS}], got {count}"
                 + (f" for {category}" if category in dict(spec.category_models) else ""))
        sizes = split_sizes(spec.split, count)
        if min(sizes) < 1:
            fail(f"{count} {category} models with split {list(spec.split)}: that "
                 f"leaves a split empty (train, val, test models: "
                 f"{', '.join(map(str, sizes))})")
    check_source(spec, fail)


def check_source(spec: DatasetSpec, fail) -> None:
    """Where the spec's meshes come from exists and names its categories; ``fail`` raises."""
    if spec.realism.shapes != "basic" and spec.source != "procedural":
        fail(f"realism.shapes = {spec.realism.shapes!r} is for procedural sets; this one's "
             f"source is {spec.source!r}")
    if spec.source == "procedural":
        for category in spec.categories:
            FAMILIES.entry(spec.realism.family(category))
    elif spec.source == "collection":
        if not spec.path:
            fail("a collection needs path = a folder or zip of meshes")
        where = Path(spec.path)
        if not (where.is_dir() or (where.is_file() and where.suffix == ".zip")):
            fail(f"path must be a folder or a .zip of meshes, got {spec.path}"
                 + ("" if where.exists() else " (it does not exist)"))
        if spec.up not in COLLECTION_AXES:
            fail(f"up must be one of {', '.join(COLLECTION_AXES)}, got {spec.up!r}")
    elif spec.source == "package":
        if not spec.packages:
            fail("a package source needs one or more [[packages]] tables")
        for package in spec.packages:
            if package.category not in spec.categories:
                fail(f"package {package.package} gives category {package.category!r}, which "
                     f"is not in categories")
            try:
                check_axes(package.up, package.front)
            except ConfigError as err:
                fail(f"package {package.package}: {err}")
        bare = set(spec.categories) - {p.category for p in spec.packages}
        if bare:
            fail(f"no [[packages]] table gives category {', '.join(sorted(bare))}")
    else:
        fail(f"source must be 'procedural', 'collection' or 'package', got {spec.source!r}")
