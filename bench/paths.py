"""Where things live: the dataset specs, the cache and the tracking store.

The cache and the store default to ``.cache/`` and ``results/`` in the current folder
(``$VIEWBENCH_CACHE`` and ``$MLFLOW_TRACKING_URI`` override them), so an installed
`bench` writes next to the user's work, never into site-packages.
"""

from __future__ import annotations

import importlib.util
import os
from pathlib import Path

REPO_ROOT = Path(__file__).resolve().parents[1]  # a source checkout, or site-packages


def shipped_folder(folder: str, package: str, marker: str) -> Path:
    """``folder`` of a source checkout, else the same files installed as the package data
    ``package``; ``marker``: a file that folder always has."""
    checkout = REPO_ROOT / folder
    if (checkout / marker).is_file():
        return checkout
    installed = importlib.util.find_spec(package)
    folders = [Path(p) for p in (installed.submodule_search_locations or [])] if installed else []
    return next((f for f in folders if (f / marker).is_file()), checkout)


def spec_dir() -> Path:
    """datasets/ of a source checkout, else the specs installed as package data."""
    return shipped_folder("datasets", "viewbench_datasets", "default.toml")


SPEC_DIR = spec_dir()


def sweep_dir() -> Path:
    """sweeps/ of a source checkout, else the sweep files installed as package data."""
    return shipped_folder("sweeps", "viewbench_sweeps", "smoke.toml")


SWEEP_DIR = sweep_dir()
# The shipped sweep files by name; `bench sweep PATH.toml` runs a user's own.
PRESETS = sorted(path.stem for path in SWEEP_DIR.glob("*.toml"))


def sweep_file(preset: str) -> Path:
    """The file of a shipped preset's name, or a user's sweep file given by its path."""
    from bench.errors import ConfigError

    if preset.endswith(".toml"):
        path = Path(preset)
        if not path.is_file():
            raise ConfigError(f"no sweep file {preset}")
        return path
    if preset not in PRESETS:
        raise ConfigError(f"unknown sweep preset {preset!r}; known: {', '.join(PRESETS)} "
                          "(or a sweep file, PATH.toml)")
    return SWEEP_DIR / f"{preset}.toml"


def sweep_name(preset: str) -> str:
    """The name a sweep of ``preset`` goes by in the store: a file's stem."""
    return Path(preset).stem if preset.endswith(".toml") else preset


def is_source_checkout() -> bool:
    """Whether bench runs from a source checkout (REPO_ROOT holds pyproject.toml), not from
    an installed package in site-packages, where it must never write."""
    return (REPO_ROOT / "pyproject.toml").is_file()


def default_tracking_uri() -> str:
    if os.environ.get("MLFLOW_TRACKING_URI"):
        return os.environ["MLFLOW_TRACKING_URI"]
    return f"sqlite:///{Path.cwd() / 'results' / 'mlflow.db'}"


def default_cache_dir() -> Path:
    return Path(os.environ.get("VIEWBENCH_CACHE", Path.cwd() / ".cache"))


def check_writable_folder(folder: Path, what: str) -> None:
    """Refuse, before anything is written, a folder that cannot be written to: one that is
    a file or a device, or a path whose nearest existing part is not a writable folder."""
    from bench.errors import ConfigError

    folder = Path(folder)
    existing = next((p for p in (folder, *folder.parents) if p.exists()), None)
    if existing is None:
        raise ConfigError(f"{what} {folder}: no part of the path exists")
    if not existing.is_dir():
        raise ConfigError(f"{what} {folder}: {existing} is not a folder")
    if not os.access(existing, os.W_OK | os.X_OK):
        raise ConfigError(f"{what} {folder}: {existing} is not writable")


def write_atomically(path: Path, write) -> None:
    """``write(temporary)`` then the temporary file renamed to ``path`` (same folder, same
    suffix), so that neither a reader nor a signal in the middle leaves half a file: the
    old file stays whole until the new one is."""
    path = Path(path)
    temporary = path.with_name(f".{path.stem}.{os.getpid()}.tmp{path.suffix}")
    try:
        write(temporary)
        os.replace(temporary, path)
    finally:
        temporary.unlink(missing_ok=True)


# Folders of the system, never a place for a report (their sub-folders neither).
SYSTEM_FOLDERS = tuple(Path(p) for p in ("/bin", "/boot", "/dev", "/etc", "/lib", "/lib64",
                                         "/proc", "/sbin", "/sys", "/usr", "/var/lib"))


PACKAGE_FOLDERS = ("bench", "methods", "datasets", "sweeps")  # code and shipped data


def check_output_folder(folder: Path, what: str) -> None:
    """Refuse an output folder bench should not write into: the filesystem root, a system
    folder, the installed package (site-packages), the package's own folders in a source
    checkout, or one that cannot be written."""
    from bench.errors import ConfigError

    resolved = Path(folder).resolve()
    inside = [resolved, *resolved.parents]
    if resolved == Path("/") or any(s in inside for s in SYSTEM_FOLDERS):
        raise ConfigError(f"{what} {folder}: not into the filesystem root or a system folder")
    if not is_source_checkout() and REPO_ROOT.resolve() in inside:
        raise ConfigError(f"{what} {folder}: not into the installed package ({REPO_ROOT})")
    code = [REPO_ROOT.resolve() / name for name in PACKAGE_FOLDERS]
    if any(folder_of_code in inside for folder_of_code in code):  # a checkout's, too
        raise ConfigError(f"{what} {folder}: not into the package's own folders "
                          f"({', '.join(f'{name}/' for name in PACKAGE_FOLDERS)})")
    check_writable_folder(folder, what)
