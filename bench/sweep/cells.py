"""A sweep cell's identity: which runs are the same experiment, and which code made them."""

from __future__ import annotations

import ast
import dataclasses
import hashlib
import inspect
import json
from functools import cache
from importlib import metadata
from pathlib import Path

from bench.config import NOT_ADDED, RunConfig
from bench.paths import REPO_ROOT
from bench.registry import METHODS

FIELDS = [f for f in dataclasses.fields(RunConfig) if f.name != "method_options"]
NOT_IN_IDENTITY = tuple(f.name for f in FIELDS if not f.metadata["identity"])
# Settings added after sweeps were first stored: at the value runs had before them they are
# left out of a cell's identity, so a store written before them still resumes.
ADDED_WITH_DEFAULT = {f.name: f.metadata["before"] for f in FIELDS
                      if f.metadata["before"] is not NOT_ADDED}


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
                                                  "labelled_models", "lr_schedule",
                                                  "warmup_steps")
                if getattr(cfg, k) != ADDED_WITH_DEFAULT[k]]
    if cfg.dataset != RunConfig.dataset:
        protocol.append(f"dataset={cfg.dataset}")
    return " ".join(map(str, (cell_id(cfg), cfg.method, cfg.category, cfg.labels, cfg.views,
                              options, cfg.augment, cfg.seed, cfg.profile, *protocol)))


# Where a run's numbers cannot come from: what lists, reports, schedules or logs runs. The
# code version a reused cell must match leaves these out.
NOT_NUMERIC = ("bench/cli", "bench/verdicts", "bench/report", "bench/sweep",
               "bench/sdk/testing.py", "bench/metrics.py", "bench/tracking.py",
               "bench/run/mlflow_run.py")
# The libraries whose versions change a run's numbers.
NUMERIC_LIBRARIES = ("numpy", "torch", "jax", "jaxlib", "flax", "optax", "pyrender", "trimesh")


def code_version(cfg: RunConfig) -> str:
    """What a cell's numbers depend on besides its config: the code of bench/ and methods/
    (less NOT_NUMERIC), of the folder of a plugin method's module, the dataset spec and
    the numeric libraries' versions. Two runs of one cell identity and code version are
    the same experiment, so a sweep may reuse one for the other."""
    from bench.data.spec import load_spec

    method_folder = Path(inspect.getsourcefile(METHODS.load(cfg.method))).resolve().parent
    folders = sorted({REPO_ROOT / "bench", REPO_ROOT / "methods", method_folder})
    payload = [source_digest(folder) for folder in folders]
    payload += [load_spec(cfg.dataset).digest(), *map(_library_version, NUMERIC_LIBRARIES)]
    return hashlib.sha256(json.dumps(payload).encode()).hexdigest()[:16]


@cache
def source_digest(folder: Path) -> str:
    """The code of the numeric modules under ``folder``, blind to where each file sits
    and what it is called: a module's statements less its imports' module paths and its
    docstrings (the names it imports stay), so moving files between packages keeps a
    stored cell reusable while any change to code that runs does not."""
    digests = sorted(_statements_digest(path) for path in folder.rglob("*.py")
                     if not _is_listed(path, NOT_NUMERIC))
    return hashlib.sha256("".join(digests).encode()).hexdigest()


def _is_listed(path: Path, listed: tuple[str, ...]) -> bool:
    try:
        relative = path.resolve().relative_to(REPO_ROOT).as_posix()
    except ValueError:  # a plugin's folder outside the checkout: all of it counts
        return False
    return any(relative == entry or relative.startswith(entry + "/") for entry in listed)


def _statements_digest(path: Path) -> str:
    tree = ast.parse(path.read_text(encoding="utf-8"))
    imported = []
    for node in ast.walk(tree):
        body = getattr(node, "body", None)
        if not isinstance(body, list):
            continue
        if body and isinstance(body[0], ast.Expr) and isinstance(body[0].value, ast.Constant) \
                and isinstance(body[0].value.value, str):
            body.pop(0)  # a docstring
        for statement in [s for s in body if isinstance(s, ast.Import | ast.ImportFrom)]:
            imported += [alias.asname or alias.name for alias in statement.names]
            body.remove(statement)
    payload = ast.dump(tree) + "|" + ",".join(sorted(imported))
    return hashlib.sha256(payload.encode()).hexdigest()


def _library_version(name: str) -> str:
    try:
        return f"{name}=={metadata.version(name)}"
    except metadata.PackageNotFoundError:
        return f"{name} absent"
