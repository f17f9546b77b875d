"""Small helpers for tests that drive the command line."""

from __future__ import annotations

import contextlib
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def make_method(name, splits, seed=0, **overrides):
    """A registered method built for ``splits`` on the smoke profile, and one batch."""
    from bench.registry import METHODS
    from bench.sdk.testing import build

    method, sampler = build(METHODS.load(name), splits, seed, **overrides)
    return method, sampler.next(0.5)


def bench(*args, env=None, timeout=600):
    """Run ``bench`` in a subprocess; returns the CompletedProcess (text)."""
    return subprocess.run([sys.executable, "-m", "bench.cli", *map(str, args)],
                          capture_output=True, text=True, cwd=REPO, env=env, timeout=timeout)


@contextlib.contextmanager
def mlflow_server(backend_uri: str, artifacts: Path, env: dict | None = None):
    """A real `mlflow server` on 127.0.0.1, started as `bench ui` starts it; yields its
    URL and stops it by its process group when done."""
    from bench.cli.ui import mlflow_server as started

    with started(backend_uri, Path(artifacts), env=env, timeout_s=90) as server:
        yield server.base


def finished_children(uri, name):
    from bench import tracking

    store = tracking.client(uri)
    exp = store.get_experiment_by_name("viewbench")
    if exp is None:
        return []
    runs = store.search_runs([exp.experiment_id], f"tags.`{tracking.SWEEP_TAG}` = '{name}'",
                             max_results=1000)
    return [r for r in runs if r.data.tags.get("kind") != "sweep"]


def learning_rates_set(monkeypatch, method_cls) -> list[float]:
    """The learning rates the runner sets on ``method_cls``'s instances, in order (they
    still reach the optimiser)."""
    rates = []
    original = method_cls.set_learning_rate

    def spy(self, rate):
        rates.append(rate)
        original(self, rate)

    monkeypatch.setattr(method_cls, "set_learning_rate", spy)
    return rates
