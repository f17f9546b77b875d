"""Shared fixtures: a private cache and MLflow store per test session, the smoke dataset."""

from __future__ import annotations

import os

import pytest

os.environ.setdefault("PYOPENGL_PLATFORM", "egl")


def pytest_addoption(parser):
    parser.addoption("--update-golden", action="store_true",
                     help="rewrite tests/golden/ from the current code (review the diff!)")


@pytest.fixture(scope="session", autouse=True)
def isolated_store(tmp_path_factory):
    root = tmp_path_factory.mktemp("viewbench")
    os.environ["VIEWBENCH_CACHE"] = str(root / "cache")
    os.environ["MLFLOW_TRACKING_URI"] = f"sqlite:///{root / 'mlflow' / 'mlflow.db'}"
    yield root


@pytest.fixture(scope="session")
def smoke_spec():
    from bench.data.spec import load_spec

    return load_spec("smoke")


@pytest.fixture(scope="session")
def smoke_car(smoke_spec, isolated_store):
    """The smoke dataset's car category, rendered once per session."""
    from bench.config import cache_dir
    from bench.data import cache

    cache.render_category(smoke_spec, cache_dir(), "car", workers=1, quiet=True)
    return cache.load_category(smoke_spec, cache_dir(), "car")


@pytest.fixture(scope="session")
def smoke_splits(smoke_spec, smoke_car):
    from bench.data.splits import make_splits

    return make_splits(smoke_spec, smoke_car, labels=50, label_seed=0, views=4)
