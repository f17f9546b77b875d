"""A sweep cell's identity: which runs are the same experiment, and which code made them."""

from __future__ import annotations

import dataclasses
import hashlib
import inspect
import json
from functools import cache
from importlib import metadata
from pathlib import Path

from bench.config import RunConfig
from bench.registry import METHODS

NOT_IN_IDENTITY = ("tracking_uri", "threads", "compile", "workers", "device", "cache_dir",
                   "experiment")

# Settings added after sweeps were first stored: at these defaults they are left out of a
# cell's identity, so a store written before them still resumes instead of rerunning.
ADDED_WITH_DEFAULT = {"augment": "none", "precision": "fp32", "label_seed": -1,
                      "val_labels": "full", "select": "best", "labelled_models": 0}


def cell_id(cfg: RunConfig, without: tuple = ()) -> str:
    """The hash of the settings that make a run what it is (not where it ran or logged)."""
    if cfg.label_seed == cfg.seed:  # the same run as one seed setting both
        cfg = dataclasses.replace(cfg, label_seed=ADDED_WITH_DEFAULT["label_seed"])
    identity = {k: v for k, v in cfg.to_dict().items()
                if k not in NOT_IN_IDENTITY and k not in without
                and not (k in ADDED_WITH_DEFAULT and v == ADDED_WITH_DEFAULT[k])}
    return hashlib.sha256(json.dumps(identity, sort_keys=True).encode()).hexdigest()[:16]


def group_id(cfg: RunConfig) -> str:
    """The cell without its seed: the runs that a table averages."""
    return cell_id(cfg, without=("seed", "label_seed"))


def describe_cell(cfg: RunConfig) -> str:
    options = ",".join(f"{k}={v}" for k, v in cfg.method_options) or "-"
    protocol = [f"{k}={getattr(cfg, k)}" for k in ("label_seed", "val_labels", "select",
                                                  "labelled_models")
                if getattr(cfg, k) != ADDED_WITH_DEFAULT[k]]
    if cfg.dataset != RunConfig.dataset:
        protocol.append(f"dataset={cfg.dataset}")
    return " ".join(map(str, (cell_id(cfg), cfg.method, cfg.category, cfg.labels, cfg.views,
                              options, cfg.augment, cfg.seed, cfg.profile, *protocol)))


# Modules that list, report or schedule runs: editing them cannot change a run's numbers,
# so the code version that a reused cell must match leaves them out (and bench/report/,
# all of which reports).
NOT_NUMERIC = {"cli", "listing", "report", "tables", "figures", "stats", "paper_numbers",
               "score", "presets", "cells", "claims", "executors", "sweep", "ray_executor",
               "testing"}
# The libraries whose versions change a run's numbers.
NUMERIC_LIBRARIES = ("numpy", "torch", "jax", "jaxlib", "flax", "optax", "pyrender", "trimesh")
PACKAGE_ROOT = Path(__file__).resolve().parent.parent


def code_version(cfg: RunConfig) -> str:
    """What a cell's numbers depend on besides its config: the source of bench/ and
    methods/ (less NOT_NUMERIC), the folder of a plugin method's module, the dataset
    spec and the numeric libraries' versions. Two runs of one cell identity and code
    version are the same experiment, so a sweep may reuse one for the other."""
    from bench.data.spec import load_spec

    method_folder = Path(inspect.getsourcefile(METHODS.load(cfg.method))).resolve().parent
    payload = [_source_digest(folder) for folder in
               sorted({PACKAGE_ROOT / "bench", PACKAGE_ROOT / "methods", method_folder})]
    payload += [load_spec(cfg.dataset).digest(), *map(_library_version, NUMERIC_LIBRARIES)]
    return hashlib.sha256(json.dumps(payload).encode()).hexdigest()[:16]


@cache
def _source_digest(folder: Path) -> str:
    digest = hashlib.sha256()
    for path in sorted(folder.rglob("*.py")):
        reporting = path.parent.name == "report" and path.parent.parent.name == "bench"
        if not reporting and (path.stem not in NOT_NUMERIC or path.parent.name != "bench"):
            digest.update(path.relative_to(folder).as_posix().encode())
            digest.update(path.read_bytes())
    return digest.hexdigest()


def _library_version(name: str) -> str:
    try:
        return f"{name}=={metadata.version(name)}"
    except metadata.PackageNotFoundError:
        return f"{name} absent"
