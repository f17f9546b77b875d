"""Mesh sources: procedural families and real collections on disk.

A *source* is a small picklable tuple naming one model, so that worker processes can
load it themselves:

* ``("procedural", family, model_id)``, or with the kinds a varied family draws from
* ``("file", path, up)`` -- any format trimesh reads
* ``("zip", zip_path, member, up)`` -- the same inside a zip archive
* ``("package", path, up, front)`` -- a file a Debian package installed (packages.py)

Real collections come in two layouts: ShapeNetCore
(``<synset>/<model_id>/models/model_normalized.obj``, v1 and v2) and plain
(``<category>/<model>.{obj,glb,gltf,ply,off,stl}``, or that tree inside a ``.zip``).
"""

from __future__ import annotations

import io
import zipfile
from pathlib import Path

import numpy as np
import trimesh

from bench.data import packages
from bench.data.procedural import FAMILIES
from bench.data.spec import COLLECTION_AXES
from bench.errors import ConfigError

MESH_SUFFIXES = (".obj", ".glb", ".gltf", ".ply", ".off", ".stl")
SHAPENET_FILE = "model_normalized.obj"
# ShapeNet names categories by WordNet synset; the three of the paper get readable names.
SHAPENET_SYNSETS = {"02691156": "aeroplane", "02958343": "car", "03001627": "chair"}


# Any real model's units (metres, millimetres) fit far below this; near 1e154 and above,
# the squared distances of normalisation overflow float64.
MAX_COORDINATE = 1e12


class UnreadableMesh(Exception):
    pass


def load_meshes(source: tuple) -> list[trimesh.Trimesh]:
    kind = source[0]
    if kind == "procedural":
        _, family, model_id, *kinds = source  # kinds: varied shapes' narrowed list
        return [FAMILIES.load(family)(int(model_id), *kinds)]
    try:
        if kind == "package":
            _, path, up, front = source
            meshes = packages.read_meshes(path)
        elif kind == "file":
            _, path, up = source
            loaded = trimesh.load(path, force="scene", process=False)
        elif kind == "zip":
            _, archive, member, up = source
            with zipfile.ZipFile(archive) as zf:
                data = zf.read(member)
            loaded = trimesh.load(io.BytesIO(data), file_type=Path(member).suffix[1:],
                                  force="scene", process=False)
        else:
            raise ValueError(f"unknown mesh source kind {kind!r}")
        if kind != "package":
            meshes = [g for g in loaded.dump()
                      if isinstance(g, trimesh.Trimesh) and len(g.faces)]
            up, front = COLLECTION_AXES[up]
    except Exception as err:  # trimesh raises many types on bad files
        raise UnreadableMesh(f"{source[1]}: {type(err).__name__}: {err}") from None
    if not meshes:
        raise UnreadableMesh(f"{source[1]}: no triangles")
    if not all(np.isfinite(m.vertices).all() for m in meshes):
        raise UnreadableMesh(f"{source[1]}: vertex coordinates that are NaN or infinite")
    if max(np.abs(m.vertices).max() for m in meshes) > MAX_COORDINATE:
        raise UnreadableMesh(f"{source[1]}: vertex coordinates beyond ±{MAX_COORDINATE:g}, "
                             "which normalising to the unit sphere would overflow")
    if sum(m.area for m in meshes) <= 0:
        raise UnreadableMesh(f"{source[1]}: no surface (every triangle has zero area)")
    return normalize_collection([_renderable(m) for m in meshes], up, front)


def unrenderable(model_sources) -> dict[int, str]:
    """Index -> why, for each source that load_meshes refuses (loading is cheap next to
    rendering, so a collection is checked whole before any of it is rendered)."""
    bad = {}
    for index, source in enumerate(model_sources):
        try:
            load_meshes(source)
        except UnreadableMesh as err:
            bad[index] = str(err)
    return bad


def _renderable(mesh: trimesh.Trimesh) -> trimesh.Trimesh:
    """Replace textured visuals the renderer cannot use (no UVs, no image) by a colour."""
    visual = mesh.visual
    if visual.kind == "texture":
        uv = getattr(visual, "uv", None)
        material = getattr(visual, "material", None)
        image = getattr(material, "image", None) or getattr(material, "baseColorTexture", None)
        if uv is None or len(uv) != len(mesh.vertices) or image is None:
            colour = _material_colour(material)
            mesh = mesh.copy()
            mesh.visual = trimesh.visual.ColorVisuals(mesh, face_colors=colour)
    return mesh


def _material_colour(material) -> np.ndarray:
    for attr in ("main_color", "diffuse", "baseColorFactor"):
        value = getattr(material, attr, None)
        if value is not None:
            value = np.asarray(value, dtype=np.float64).ravel()
            if value.size >= 3:
                scale = 255.0 if value.max() <= 1.0 else 1.0
                return np.clip(np.r_[value[:3] * scale, 255], 0, 255).astype(np.uint8)
    return np.array([180, 180, 180, 255], np.uint8)


def normalize_collection(meshes, up: str, front: str) -> list[trimesh.Trimesh]:
    """Turn the signed ``up`` axis into +z and ``front`` into +y (the procedural frame),
    centre on the joint bounding box, scale to the unit sphere."""
    to_canonical = np.eye(4)
    to_canonical[:3, :3] = packages.canonical_rotation(up, front)
    meshes = [m.copy() for m in meshes]
    for mesh in meshes:
        mesh.apply_transform(to_canonical)
    vertices = np.concatenate([m.vertices for m in meshes])
    centre = (vertices.min(axis=0) + vertices.max(axis=0)) / 2
    radius = float(np.linalg.norm(vertices - centre, axis=1).max()) or 1.0
    for mesh in meshes:
        mesh.apply_translation(-centre)
        mesh.apply_scale(1.0 / radius)
    return meshes


def discover(root: str, up: str) -> dict[str, list[tuple[str, tuple]]]:
    """Category -> [(model name, source)] for a ShapeNet or plain collection (or zip)."""
    path = Path(root)
    if not path.exists():
        raise FileNotFoundError(f"mesh collection {root} does not exist")
    try:
        return _discover(path, root, up)
    except FileNotFoundError:
        raise
    except (zipfile.BadZipFile, OSError) as err:  # not a zip; a symlink loop; unreadable
        raise ConfigError(f"mesh collection {root} cannot be read: "
                          f"{type(err).__name__}: {err}") from None


def _discover(path: Path, root: str, up: str) -> dict[str, list[tuple[str, tuple]]]:
    if path.is_file() and path.suffix == ".zip":
        with zipfile.ZipFile(path) as zf:
            members = sorted(m for m in zf.namelist() if m.lower().endswith(MESH_SUFFIXES))
        found: dict[str, list] = {}
        for member in members:
            parts = Path(member).parts
            if len(parts) >= 2:
                found.setdefault(parts[-2], []).append(
                    (Path(member).stem, ("zip", str(path), member, up)))
        return _non_empty(found, root)
    shapenet = sorted(path.glob(f"*/*/models/{SHAPENET_FILE}")) + sorted(
        path.glob(f"*/*/{SHAPENET_FILE.replace('_normalized', '')}"))  # v1 keeps model.obj
    found = {}
    if shapenet:
        for obj in shapenet:
            model_dir = obj.parent.parent if obj.parent.name == "models" else obj.parent
            synset = model_dir.parent.name
            category = SHAPENET_SYNSETS.get(synset, synset)
            found.setdefault(category, []).append((model_dir.name, ("file", str(obj), up)))
    else:
        for category_dir in sorted(p for p in path.iterdir() if p.is_dir()):
            for mesh in sorted(category_dir.iterdir()):
                if mesh.suffix.lower() in MESH_SUFFIXES:
                    found.setdefault(category_dir.name, []).append(
                        (mesh.stem, ("file", str(mesh), up)))
    return _non_empty(found, root)


def _non_empty(found: dict, root: str) -> dict:
    if not found:
        raise FileNotFoundError(f"no meshes found under {root} (expected "
                                f"<synset>/<model>/models/{SHAPENET_FILE} or "
                                f"<category>/<model>.obj|glb|gltf|ply|off|stl)")
    return found
