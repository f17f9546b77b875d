"""Where things live: the repository, the dataset specs, the cache and the tracking store."""

from __future__ import annotations

import os
from pathlib import Path

REPO_ROOT = Path(__file__).resolve().parents[1]
SPEC_DIR = REPO_ROOT / "datasets"


def default_tracking_uri() -> str:
    if os.environ.get("MLFLOW_TRACKING_URI"):
        return os.environ["MLFLOW_TRACKING_URI"]
    return f"sqlite:///{REPO_ROOT / 'results' / 'mlflow.db'}"


def default_cache_dir() -> Path:
    return Path(os.environ.get("VIEWBENCH_CACHE", REPO_ROOT / ".cache"))
