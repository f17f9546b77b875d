"""`bench ui`: MLflow's web UI on a tracking store, started the safe way.

The server listens on 127.0.0.1 only, with one worker and MLflow's job execution off; the
addresses printed open the experiment's runs table (MLflow 3 otherwise may open on its
GenAI overview) and, given a sweep, the sweep's parent run. Ctrl-C stops the server's
whole process group.
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import os
import signal
import socket
import subprocess
import sys
import tempfile
import time
import typing
import urllib.error
import urllib.parse
import urllib.request
from pathlib import Path

from bench import tracking
from bench.errors import ConfigError, check_name

START_TIMEOUT_S = 120.0


def runs_table(base: str, experiment_id: str) -> str:
    return f"{base}/#/experiments/{experiment_id}/runs{tracking.TRAINING_VIEW}"


def free_port() -> int:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]


def check_port(port: int) -> None:
    """A --port that can be listened on: 0 (a free one) or 1-65535, and free on 127.0.0.1
    (else the server would fail to start while another one there answered for it)."""
    if not 0 <= port <= 65535:
        raise ConfigError(f"--port must be in [0, 65535] (0: a free one), got {port}")
    if port:
        with socket.socket() as probe:
            try:
                probe.bind(("127.0.0.1", port))
            except OSError as err:
                raise ConfigError(f"--port {port}: cannot listen there ({err.strerror}); "
                                  "choose another, or 0 for a free one") from None


def _get(url: str) -> dict:
    with urllib.request.urlopen(url, timeout=10) as response:
        return json.loads(response.read())


def _search(base: str, body: dict) -> list:
    request = urllib.request.Request(f"{base}/api/2.0/mlflow/runs/search",
                                     json.dumps(body).encode(),
                                     {"Content-Type": "application/json"})
    with urllib.request.urlopen(request, timeout=10) as response:
        return json.loads(response.read()).get("runs", [])


def store_path(uri: str) -> Path:
    """The sqlite file of a local store; a store that does not exist is an error (the UI
    reads a store, it does not make one)."""
    if not uri.startswith("sqlite:///"):
        raise ConfigError(f"bench ui serves a local sqlite store; got {uri} (a server "
                          f"already has its own UI)")
    return Path(tracking.existing_store(uri).removeprefix("sqlite:///"))


@dataclasses.dataclass
class Server:
    """A running MLflow server: its address, its process and where it writes."""

    base: str
    process: subprocess.Popen
    log: typing.IO[bytes]

    def last_line(self) -> str:
        self.log.seek(0)
        lines = self.log.read().decode(errors="replace").strip().splitlines()
        return lines[-1] if lines else f"exit status {self.process.returncode}"


@contextlib.contextmanager
def mlflow_server(uri: str, artifacts: Path, port: int = 0, env: dict | None = None,
                  timeout_s: float = START_TIMEOUT_S):
    """MLflow's server on the store ``uri``, on 127.0.0.1 with one worker and job
    execution off; yields it once it answers, and stops its whole process group after."""
    port = port or free_port()
    env = {**(env or os.environ), "MLFLOW_SERVER_ENABLE_JOB_EXECUTION": "false"}
    mlflow = Path(sys.executable).parent / "mlflow"
    with tempfile.TemporaryFile() as log:  # the server's own messages, read if it fails
        process = subprocess.Popen(
            [str(mlflow), "server", "--backend-store-uri", uri, "--artifacts-destination",
             str(artifacts), "--host", "127.0.0.1", "--port", str(port), "--workers", "1"],
            env=env, stdout=log, stderr=log, start_new_session=True)
        server = Server(f"http://127.0.0.1:{port}", process, log)
        try:
            _wait_until_up(server, timeout_s)
            yield server
        finally:
            _stop(process)


def serve(uri: str, port: int, experiment: str, sweep: str | None) -> int:
    """Start the server, print where to look, wait for Ctrl-C; returns the exit code."""
    check_name("--experiment", experiment)
    if sweep is not None:
        check_name("--sweep", sweep)
    check_port(port)
    path = store_path(uri)
    # SIGTERM stops the server as Ctrl-C does, and so does SIGINT where the shell that
    # started this command in the background set it to be ignored
    for signum in (signal.SIGINT, signal.SIGTERM):
        signal.signal(signum, _interrupt)
    try:
        with mlflow_server(uri, path.parent / "artifacts", port) as server:
            base = server.base
            found = _get(f"{base}/api/2.0/mlflow/experiments/get-by-name?"
                         + urllib.parse.urlencode({"experiment_name": experiment}))
            experiment_id = found["experiment"]["experiment_id"]
            print(f"bench ui: runs table: {runs_table(base, experiment_id)}", flush=True)
            if sweep is not None:
                parents = _search(base, {
                    "experiment_ids": [experiment_id], "max_results": 1,
                    "filter": f"tags.`{tracking.SWEEP_TAG}` = '{sweep}' "
                              f"and tags.{tracking.KIND_TAG} = 'sweep'"})
                if not parents:
                    raise ConfigError(f"no sweep {sweep!r} in {uri}")
                parent = parents[0]["info"]["run_id"]
                print(f"bench ui: sweep {sweep}: "
                      f"{tracking.run_address(base, experiment_id, parent)}", flush=True)
            print("bench ui: Ctrl-C stops the server", flush=True)
            server.process.wait()
            raise ConfigError(f"the MLflow server stopped: {server.last_line()}")
    except urllib.error.HTTPError as err:
        if err.code == 404:
            raise ConfigError(f"no experiment {experiment!r} in {uri}") from None
        raise
    except KeyboardInterrupt:
        print("bench ui: stopped", file=sys.stderr)
        return 0


def _wait_until_up(server: Server, timeout_s: float) -> None:
    deadline = time.monotonic() + timeout_s
    while True:
        try:
            urllib.request.urlopen(f"{server.base}/health", timeout=2).close()
            return
        except OSError:
            if server.process.poll() is not None:
                raise ConfigError(f"the MLflow server did not start: {server.last_line()}")\
                    from None
            if time.monotonic() > deadline:
                raise ConfigError(f"the MLflow server did not answer at {server.base} "
                                  f"within {timeout_s:.0f} s") from None
            time.sleep(0.3)


def _interrupt(signum, frame):
    raise KeyboardInterrupt


def _stop(process: subprocess.Popen) -> None:
    if process.poll() is not None:
        return
    os.killpg(process.pid, signal.SIGTERM)
    try:
        process.wait(timeout=20)
    except subprocess.TimeoutExpired:
        os.killpg(process.pid, signal.SIGKILL)
        process.wait()
