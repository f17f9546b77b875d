"""Shared fixtures: a private cache and MLflow store per test session, the smoke dataset."""

from __future__ import annotations

import os
import shutil
from pathlib import Path

import pytest

os.environ.setdefault("PYOPENGL_PLATFORM", "egl")


def pytest_addoption(parser):
    parser.addoption("--update-golden", action="store_true",
                     help="rewrite tests/golden/ from the current code (review the diff!)")


def session_folder(tmp_path_factory) -> Path:
    """A folder of this pytest session that all its xdist workers share."""
    base = tmp_path_factory.getbasetemp()
    return base.parent if os.environ.get("PYTEST_XDIST_WORKER") else base


@pytest.fixture(scope="session", autouse=True)
def isolated_store(tmp_path_factory):
    """A store of each worker's own, and one cache for the whole session: rendered data
    and compiled XLA steps are made once, not once per worker (the cache's file locks
    are the ones parallel sweep cells rely on)."""
    root = tmp_path_factory.mktemp("viewbench")
    os.environ["VIEWBENCH_CACHE"] = str(session_folder(tmp_path_factory) / "viewbench-cache")
    os.environ["MLFLOW_TRACKING_URI"] = f"sqlite:///{root / 'mlflow' / 'mlflow.db'}"
    yield root


@pytest.fixture(scope="session")
def empty_store_file(tmp_path_factory):
    """An MLflow sqlite store with its schema and nothing else, made once per session
    (tracking.client creates it under a file lock): creating one runs MLflow's
    migrations, which takes seconds every time."""
    from bench import tracking

    path = session_folder(tmp_path_factory) / "empty-store" / "mlflow.db"
    tracking.client(f"sqlite:///{path}")
    return path


@pytest.fixture()
def new_store(empty_store_file, tmp_path):
    """The URI of a store of this test's own (a copy of the empty one) in tmp_path."""
    path = tmp_path / "mlflow.db"
    shutil.copyfile(empty_store_file, path)
    return f"sqlite:///{path}"


@pytest.fixture()
def store_env(new_store):
    """The environment of a subprocess that logs to this test's own store."""
    return {**os.environ, "MLFLOW_TRACKING_URI": new_store}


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
    from bench.data.splits import LabelRequest, make_splits

    return make_splits(smoke_spec, smoke_car, LabelRequest(50, views=4))


GOLDEN = Path(__file__).parent / "golden"


@pytest.fixture()
def golden(request):
    """Compare text with a golden file; `pytest --update-golden` rewrites it on purpose."""
    def check(path: Path, text: str) -> None:
        if request.config.getoption("--update-golden"):
            path.write_text(text)
        assert text == path.read_text()

    return check
