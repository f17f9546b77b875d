"""Real meshes that Debian packages install: where they are, how to read them, which
ones are the same shape.

A dataset spec with ``source = "package"`` lists ``[[packages]]`` tables. Each names a
Debian package, the folder it installs its models under, glob patterns for the model
files and the files to leave out, and the axes its models use (``up`` and ``front`` as
signed axes, e.g. ``"+y"`` and ``"-x"``). The files are read where the package put them;
nothing is copied into the repository or the cache but the rendered images.

Game formats (AC3D, 3DS) are read by the Open Asset Import Library through ``pyassimp``
over Debian's ``libassimp5``. ``assimp-py`` bundles the library in its wheel, but it
refuses a whole file when any face is not a triangle, and AC3D files carry lines (lights,
antennas): 13 of FlightGear's 157 AI model files failed that way when this was written,
while pyassimp hands over every mesh and the line meshes are dropped here.
"""

from __future__ import annotations

import fnmatch
import os
import shutil
import subprocess
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import trimesh

from bench.errors import ConfigError

SIGNED_AXES = ("+x", "-x", "+y", "-y", "+z", "-z")
DUPLICATE_DISTANCE = 0.01  # mean surface distance (unit-sphere models) under which two
#                            files are one geometry: liveries and freighter variants


@dataclass(frozen=True)
class PackageSource:
    """One Debian package's models of one category."""

    package: str  # the Debian package that installs the files
    root: str  # the folder its models lie under
    include: tuple[str, ...]  # glob patterns, relative to root, of model files
    category: str = "aeroplane"
    exclude: tuple[str, ...] = ()  # fnmatch patterns of relative paths to leave out
    up: str = "+z"  # the model's up axis, turned into +z
    front: str = "+y"  # where the model's nose or bonnet points, turned into +y

    def install_command(self) -> str:
        return f"apt-get install -y {self.package}"


def check_axes(up: str, front: str) -> None:
    for name, axis in (("up", up), ("front", front)):
        if axis not in SIGNED_AXES:
            raise ConfigError(f"{name} must be one of {', '.join(SIGNED_AXES)}, got {axis!r}")
    if up[1] == front[1]:
        raise ConfigError(f"up ({up}) and front ({front}) must be different axes")


def canonical_rotation(up: str, front: str) -> np.ndarray:
    """The rotation (3x3) taking ``up`` to +z and ``front`` to +y, the procedural frame."""
    check_axes(up, front)

    def unit(axis):
        vector = np.zeros(3)
        vector["xyz".index(axis[1])] = 1.0 if axis[0] == "+" else -1.0
        return vector

    z, y = unit(up), unit(front)
    return np.stack([np.cross(y, z), y, z])  # rows: where each new axis comes from


def model_files(source: PackageSource) -> list[tuple[str, str]]:
    """(model name, path) of every model file of ``source``, sorted; a ConfigError with
    the install command when the package's files are not there."""
    root = Path(source.root)
    paths = sorted({p for pattern in source.include for p in root.glob(pattern)
                    if p.is_file()}) if root.is_dir() else []
    if not paths:
        raise ConfigError(f"no model files of Debian package {source.package} under "
                          f"{source.root} (is it installed?); install it with: "
                          f"{source.install_command()}")
    kept = []
    for path in paths:
        relative = path.relative_to(root)
        if not any(fnmatch.fnmatch(relative.as_posix(), pattern) for pattern in source.exclude):
            kept.append((f"{source.package}/{relative.with_suffix('')}", str(path)))
    return kept


def missing_packages(sources) -> list[str]:
    """The Debian packages of ``sources`` whose model files are not there."""
    return sorted({s.package for s in sources if not _has_files(s)})


def install(sources: list[PackageSource]) -> None:
    """apt-get install the packages of ``sources`` that lack their files (root only)."""
    missing = missing_packages(sources)
    if not missing:
        return
    if os.geteuid() != 0 or shutil.which("apt-get") is None:
        raise ConfigError(f"--install needs root and apt-get; install the packages with: "
                          f"sudo apt-get install -y {' '.join(missing)}")
    done = subprocess.run(["apt-get", "install", "-y", *missing])
    if done.returncode:
        raise ConfigError(f"apt-get install -y {' '.join(missing)} failed (exit "
                          f"{done.returncode}); try apt-get update first")


def check_reader() -> None:
    """A ConfigError naming the install command when pyassimp cannot find its library."""
    try:
        import pyassimp  # noqa: F401  (it looks for libassimp when imported)
    except Exception as err:  # ImportError, or pyassimp's AssimpError: library not found
        raise ConfigError(f"package datasets are read with the Open Asset Import Library, "
                          f"which is missing ({type(err).__name__}: {err}); install it with: "
                          f"apt-get install -y libassimp5 && pip install pyassimp") from None


def _has_files(source: PackageSource) -> bool:
    try:
        return bool(model_files(source))
    except ConfigError:
        return False


def read_meshes(path: str) -> list[trimesh.Trimesh]:
    """The triangle meshes of a file the Open Asset Import Library reads, each coloured
    by its material's diffuse colour (textures are applied by the games' own XML, per
    livery, so they are not read). Raises ValueError when assimp cannot read the file or
    it has no triangles."""
    import pyassimp
    from pyassimp import postprocess as steps
    from pyassimp.errors import AssimpError

    # polygons to triangles, every node's transform baked into its mesh (one frame for
    # the model), and meshes split by primitive kind so that lines come alone
    processing = (steps.aiProcess_Triangulate | steps.aiProcess_PreTransformVertices
                  | steps.aiProcess_SortByPType)
    meshes = []
    try:
        with pyassimp.load(path, processing=processing) as scene:
            for mesh in scene.meshes:
                faces = np.asarray(mesh.faces)
                if faces.ndim != 2 or faces.shape[1] != 3 or not len(faces):
                    continue  # points and lines
                colour = _diffuse(scene.materials[mesh.materialindex])
                meshes.append(trimesh.Trimesh(np.asarray(mesh.vertices, np.float64), faces,
                                              face_colors=colour, process=False))
    except AssimpError as err:  # a BaseException, so it would pass `except Exception`
        raise ValueError(f"assimp cannot read it ({err})") from None
    if not meshes:
        raise ValueError("no triangles")
    return meshes


def _diffuse(material) -> np.ndarray:
    value = np.asarray(material.properties.get(("diffuse", 0), (0.7, 0.7, 0.7)), np.float64)
    return np.clip(np.r_[value[:3] * 255, 255], 0, 255).astype(np.uint8)


def surface_points(meshes: list[trimesh.Trimesh], count: int = 2000) -> np.ndarray:
    """A fixed sample of points on a normalised model's surface (for de-duplication)."""
    merged = trimesh.util.concatenate(meshes)
    points, _ = trimesh.sample.sample_surface(merged, count, seed=0)
    return points


def distinct(models: list[tuple[str, np.ndarray]],
             threshold: float = DUPLICATE_DISTANCE) -> tuple[list[str], dict[str, str]]:
    """Models that are not the same geometry as an earlier one, and duplicate -> kept.

    Two models are one geometry when the mean distance from each one's surface sample to
    the other's surface (the symmetric Chamfer distance, in unit-sphere units) is under
    ``threshold``: a repainted or re-windowed file lands far below it, a stretched
    variant of an airliner above it.
    """
    from scipy.spatial import cKDTree

    kept: list[tuple[str, np.ndarray, cKDTree]] = []
    duplicates = {}
    for name, points in models:
        tree = cKDTree(points)
        for other, other_points, other_tree in kept:
            distance = (tree.query(other_points)[0].mean()
                        + other_tree.query(points)[0].mean()) / 2
            if distance < threshold:
                duplicates[name] = other
                break
        else:
            kept.append((name, points, tree))
    return [name for name, _, _ in kept], duplicates
