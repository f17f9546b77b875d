"""Content-addressed cache of rendered categories, with verified manifests.

Layout: ``<cache>/<spec name>-<spec hash[:12]>/<category>/`` holding ``images.npy``
(M, V, H, W, 3) uint8, ``views.npz`` (model names, angles, camera positions),
``contact_sheet.png`` and ``manifest.json`` (file hashes, backend, library versions).
A category is written into a temporary folder and renamed into place, so an interrupted
render leaves nothing that looks finished. Loading re-hashes every file. Rendering holds a
file lock per category (``.<category>.lock`` beside it), so of several processes that
find a category missing at once one renders and the others wait, then load its arrays.
"""

from __future__ import annotations

import hashlib
import json
import os
import platform
import shutil
import sys
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from bench import geometry
from bench.data import packages, realism, render, sources
from bench.data.spec import DatasetSpec, split_sizes
from bench.errors import ConfigError


class CacheError(RuntimeError):
    pass


@dataclass
class RenderedCategory:
    category: str
    model_names: list[str]
    images: np.ndarray  # (M, V, H, W, 3) uint8
    azimuth: np.ndarray  # (M, V) degrees
    elevation: np.ndarray  # (M, V) degrees
    positions: np.ndarray  # (M, V, 3) camera positions, harness convention
    manifest: dict
    folder: Path


SIDE_VIEW = (90.0, 15.0)  # azimuth, elevation: the camera on the model's right (+x), a bit up
SIDE_VIEW_SHEET = "side_views.png"


def category_dir(spec: DatasetSpec, cache_root: Path, category: str) -> Path:
    return Path(cache_root) / f"{spec.name}-{spec.digest()[:12]}" / category


def model_sources(spec: DatasetSpec, category: str
                  ) -> tuple[list[tuple[str, tuple]], dict[int, str]]:
    """(model name, source) for every model of a category, in a fixed order, and index ->
    why for each whose mesh cannot be loaded (found before anything is rendered;
    procedural models always load)."""
    if spec.source == "procedural":
        family = spec.realism.family(category)
        # a narrowed list of kinds travels with each model (all of them, the default,
        # keeps the sources as they were)
        kinds = spec.realism.kinds_of(category)
        return [(f"{category}-{i:05d}", ("procedural", family, i, *([kinds] if kinds else [])))
                for i in range(spec.models(category))], {}
    if spec.source == "package":
        return _distinct_package_models(spec, category)
    found = sources.discover(spec.path, spec.up)
    if category not in found:
        raise ConfigError(f"category {category!r} not in {spec.path}; found: "
                          f"{', '.join(sorted(found))}")
    models = found[category][: spec.models(category)]
    return models, sources.unrenderable(source for _, source in models)


def _distinct_package_models(spec: DatasetSpec, category: str
                             ) -> tuple[list[tuple[str, tuple]], dict[int, str]]:
    """A category's package models, one per geometry, and why any cannot be loaded. A
    model whose shape repeats an earlier one's (packages.distinct) is left out, and so
    named on stderr. Each mesh is loaded once, for both checks."""
    packages.check_reader()
    found = [(name, ("package", path, p.up, p.front)) for p in spec.packages
             if p.category == category for name, path in packages.model_files(p)]
    readable, unreadable = [], {}
    for name, source in found:
        try:
            readable.append((name, packages.surface_points(sources.load_meshes(source))))
        except sources.UnreadableMesh as err:
            unreadable[name] = str(err)  # kept in the list: the render names or skips it
    _, duplicates = packages.distinct(readable)
    if duplicates:
        print(f"bench: {category}: {len(duplicates)} of {len(found)} package models repeat "
              f"an earlier one's geometry and are left out (e.g. {min(duplicates)} = "
              f"{duplicates[min(duplicates)]})", file=sys.stderr)
    models = [(name, source) for name, source in found
              if name not in duplicates][: spec.models(category)]
    return models, {i: unreadable[name] for i, (name, _) in enumerate(models)
                    if name in unreadable}


def draw_views(spec: DatasetSpec, category: str, count: int) -> tuple[np.ndarray, np.ndarray]:
    """Azimuth and elevation (count, views), uniform in the spec's ranges."""
    rng = np.random.default_rng([spec.seed, stable_int(category), 1])
    azimuth = rng.uniform(*spec.azimuth, size=(count, spec.views)) % 360.0
    elevation = rng.uniform(*spec.elevation, size=(count, spec.views))
    return azimuth, elevation


def _tasks(spec: DatasetSpec, category: str, models, keep, azimuth, elevation) -> list:
    """One render task per kept model: its source, view angles, per-view scene draws
    (None for a plain render) and material seed. Imported meshes get one more view each,
    from their right side: one sheet of those shows at a glance whether every model faces
    the same way (procedural ones do). Scenes and materials are drawn for every model, so
    leaving one out changes no other model's."""
    side = spec.source != "procedural"
    words = [spec.seed, stable_int(category)]
    scenes = realism.draw_scenes(spec.realism, words, (len(models), spec.views + side)) \
        if spec.realism.scene_varies() else None
    return [(models[i][1], np.r_[azimuth[i], SIDE_VIEW[0]] if side else azimuth[i],
             np.r_[elevation[i], SIDE_VIEW[1]] if side else elevation[i],
             None if scenes is None else realism.views_of(scenes, i), [*words, 3, i])
            for i in keep]


def stable_int(text: str) -> int:
    return int.from_bytes(hashlib.sha256(text.encode()).digest()[:4], "little")


def _sha256(path: Path) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as handle:
        for block in iter(lambda: handle.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def render_category(spec: DatasetSpec, cache_root: Path, category: str, workers: int = 1,
                    backend: str = "auto", force: bool = False, quiet: bool = False,
                    skip_bad: bool = False) -> Path:
    """Render one category into the cache (unless a verified copy is there). A mesh that
    cannot be rendered is a ConfigError naming it, unless ``skip_bad`` leaves such meshes
    out with a one-line count."""
    from filelock import FileLock

    target = category_dir(spec, cache_root, category)
    if not force and _verified(target):
        return target
    made = [p for p in (target.parent, target.parent.parent) if not p.exists()]
    target.parent.mkdir(parents=True, exist_ok=True)
    lock = target.parent / f".{category}.lock"
    try:
        with FileLock(str(lock)):
            # Another process may have rendered it while this one waited for the lock.
            if not force and _verified(target, quiet):
                return target
            return _render(spec, target, category, workers, backend, quiet, skip_bad)
    except BaseException:
        # A failed render leaves the cache as it found it. Unlinking a lock file another
        # process waits on can let two render at once; their results are renamed into
        # place whole, so that costs time, never a corrupt cache.
        lock.unlink(missing_ok=True)
        for folder in made:
            if folder.exists() and not any(folder.iterdir()):
                folder.rmdir()
        raise


def _verified(target: Path, quiet: bool = True) -> bool:
    if not target.exists():
        return False
    try:
        verify(target)
        return True
    except CacheError:
        if not quiet:
            print(f"cache at {target} failed verification; re-rendering", file=sys.stderr)
        return False


def _render(spec: DatasetSpec, target: Path, category: str, workers: int, backend: str,
            quiet: bool, skip_bad: bool) -> Path:
    from tqdm.auto import tqdm

    models, bad = model_sources(spec, category)
    # views are drawn for every model, so leaving one out changes no other model's views
    azimuth, elevation = draw_views(spec, category, len(models))
    if bad:  # found before anything is rendered or written
        first = bad[min(bad)]
        if not skip_bad:
            raise ConfigError(f"{category}: {len(bad)} of {len(models)} meshes cannot be "
                              f"rendered (first: {first}); fix or remove them, or leave them "
                              f"out with bench render --skip-bad-meshes")
        print(f"bench: warning: {category}: left out {len(bad)} of {len(models)} meshes "
              f"that cannot be rendered (first: {first})", file=sys.stderr)
    keep = [i for i in range(len(models)) if i not in bad]
    if min(split_sizes(spec.split, len(keep))) < 1:
        raise ConfigError(f"{category}: {len(keep)} renderable meshes of {len(models)} are too "
                          f"few for split {list(spec.split)} to give every split a model")
    backend = render.pick_backend(backend)
    settings = render.RenderSettings(spec.image_size, spec.background, backend, spec.realism)
    tasks = _tasks(spec, category, models, keep, azimuth, elevation)
    started = time.perf_counter()
    with tqdm(total=len(tasks), desc=f"render {category}", unit="model", disable=quiet,
              mininterval=1.0) as bar:
        images, errors = render.render_models(settings, tasks, workers, bar)
    seconds = time.perf_counter() - started
    if errors:  # the meshes loaded above, so this is the renderer's failure, not the input's
        raise CacheError(f"{category}: {len(errors)} meshes failed to render (first: "
                         f"{errors[min(errors)]})")
    stacked = np.stack(images)
    side = spec.source != "procedural"  # _tasks added a side view to each
    side_views = stacked[:, -1] if side else None
    stacked = stacked[:, :-1] if side else stacked
    names = [models[i][0] for i in keep]
    positions = geometry.camera_position(azimuth[keep], elevation[keep]).astype(np.float32)
    _write(target, spec, category, stacked, names, azimuth[keep], elevation[keep], positions,
           backend, seconds, len(bad), side_views)
    return target


def _write(target, spec, category, images, names, azimuth, elevation, positions, backend,
           seconds, skipped, side_views=None):
    from bench.data.contact import contact_sheet, side_view_sheet

    tmp = target.parent / f".{target.name}.tmp-{os.getpid()}"
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir(parents=True)
    np.save(tmp / "images.npy", images)
    np.savez(tmp / "views.npz", model_names=np.array(names), azimuth=azimuth,
             elevation=elevation, positions=positions)
    contact_sheet(images, azimuth, elevation, names).save(tmp / "contact_sheet.png")
    if side_views is not None:
        side_view_sheet(side_views, names).save(tmp / SIDE_VIEW_SHEET)
    manifest = {
        "spec": asdict(spec), "spec_hash": spec.digest(), "category": category,
        "models": len(names), "views": int(images.shape[1]), "skipped_models": skipped,
        "backend": backend, "render_seconds": round(seconds, 2),
        "images_per_second": round(images.shape[0] * images.shape[1] / max(seconds, 1e-9), 1),
        "versions": _versions(),
        "files": {name: _sha256(tmp / name) for name in ("images.npy", "views.npz")},
    }
    (tmp / "manifest.json").write_text(json.dumps(manifest, indent=2))
    if target.exists():
        shutil.rmtree(target)
    os.replace(tmp, target)


def _versions() -> dict:
    from importlib.metadata import version

    out = {"python": platform.python_version()}
    for package in ("numpy", "trimesh", "pyrender", "PyOpenGL"):
        out[package] = version(package)
    return out


def verify(folder: Path) -> dict:
    """The manifest, if every file is there with its recorded hash; else CacheError."""
    manifest_path = Path(folder) / "manifest.json"
    if not manifest_path.exists():
        raise CacheError(f"{folder}: no manifest (incomplete render)")
    try:
        manifest = json.loads(manifest_path.read_text())
        files = dict(manifest["files"])
    except (ValueError, KeyError, TypeError) as err:
        raise CacheError(f"{manifest_path}: not a cache manifest ({type(err).__name__}); "
                         f"run `bench render --force` to rebuild it") from None
    for name, expected in files.items():
        path = Path(folder) / name
        if not path.exists() or _sha256(path) != expected:
            raise CacheError(f"{path}: missing or its hash does not match the manifest; the "
                             f"cache is corrupt: run `bench render --force` to rebuild it")
    return manifest


def load_category(spec: DatasetSpec, cache_root: Path, category: str) -> RenderedCategory:
    folder = category_dir(spec, cache_root, category)
    manifest = verify(folder)
    views = np.load(folder / "views.npz")
    return RenderedCategory(category, [str(n) for n in views["model_names"]],
                            np.load(folder / "images.npy"), views["azimuth"],
                            views["elevation"], views["positions"], manifest, folder)
