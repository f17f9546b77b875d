"""Small helpers for tests that drive the command line."""

from __future__ import annotations

import contextlib
import os
import signal
import socket
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def make_method(name, splits, seed=0, **overrides):
    """A registered method built for ``splits`` on the smoke profile, and one batch."""
    from bench.registry import METHODS
    from bench.testing import build

    method, sampler = build(METHODS.load(name), splits, seed, **overrides)
    return method, sampler.next(0.5)


def bench(*args, env=None, timeout=600):
    """Run ``bench`` in a subprocess; returns the CompletedProcess (text)."""
    return subprocess.run([sys.executable, "-m", "bench.cli", *map(str, args)],
                          capture_output=True, text=True, cwd=REPO, env=env, timeout=timeout)


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@contextlib.contextmanager
def mlflow_server(backend_uri: str, artifacts: Path, env: dict | None = None):
    """A real `mlflow server` on 127.0.0.1 (one worker, no job execution); yields its URL
    and stops it by its process group when done."""
    port = free_port()
    env = {**(env or os.environ), "MLFLOW_SERVER_ENABLE_JOB_EXECUTION": "false"}
    server = subprocess.Popen(
        [str(Path(sys.executable).parent / "mlflow"), "server", "--backend-store-uri",
         backend_uri, "--artifacts-destination", str(artifacts), "--host", "127.0.0.1",
         "--port", str(port), "--workers", "1"], env=env, stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL, start_new_session=True)
    base = f"http://127.0.0.1:{port}"
    try:
        deadline = time.time() + 90
        while True:
            try:
                urllib.request.urlopen(f"{base}/health", timeout=2)
                break
            except OSError:
                if time.time() > deadline:
                    raise RuntimeError("MLflow server did not come up") from None
                time.sleep(0.5)
        yield base
    finally:
        os.killpg(server.pid, signal.SIGTERM)
        try:
            server.wait(timeout=20)
        except subprocess.TimeoutExpired:
            os.killpg(server.pid, signal.SIGKILL)
