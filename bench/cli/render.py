"""`bench render`: render (or verify) a dataset's categories into the cache."""

from __future__ import annotations

import json
from pathlib import Path

from bench.data import cache, packages, splits
from bench.data.spec import load_spec
from bench.errors import ConfigError
from bench.paths import default_cache_dir


def render_dataset(dataset: str, category: str | None, workers: int, backend: str = "auto",
                   force: bool = False, cache_folder: str = "",
                   skip_bad: bool = False, install: bool = False) -> list[Path]:
    spec = load_spec(dataset)
    if workers < 1:
        raise ConfigError(f"--workers must be >= 1, got {workers}")
    if category:
        spec.check_category(category)
    if install and spec.source != "package":
        raise ConfigError(f"--install is for package datasets; {spec.name} is "
                          f"{spec.source}")
    if install:
        packages.install(list(spec.packages))
    for package in spec.packages:  # a missing package stops before anything is written
        packages.model_files(package)
    if spec.packages:
        packages.check_reader()
    root = Path(cache_folder) if cache_folder else default_cache_dir()
    folders = []
    for name in [category] if category else spec.categories:
        folder = cache.render_category(spec, root, name, workers, backend, force,
                                       skip_bad=skip_bad)
        rendered = cache.load_category(spec, root, name)
        splits.manifest_splits(spec, name, rendered.model_names)
        manifest = json.loads((folder / "manifest.json").read_text())
        print(f"{name}: {manifest['models']} models x {manifest['views']} views at "
              f"{spec.image_size}px, {manifest['backend']}, "
              f"{manifest['images_per_second']} images/s -> {folder}")
        folders.append(folder)
    return folders
