"""What a researcher sees in MLflow: experiment kind, source tags, dataset input, groups."""

import json
import os
import re

import pytest

from bench import tracking
from bench.run import mlflow_run
from tests.helpers import bench


def test_runs_carry_what_the_mlflow_ui_shows(store_env, monkeypatch):
    env = store_env
    out = bench("sweep", "smoke", "--methods", "ours", "--labels-list", "50", "--seeds", "2",
                "--name", "ui", "--json", env=env)
    assert out.returncode == 0, out.stderr[-2000:]
    store = tracking.client(env["MLFLOW_TRACKING_URI"])
    experiment = store.get_experiment_by_name("viewbench")
    assert experiment.tags[tracking.EXPERIMENT_KIND_TAG] == tracking.MODEL_TRAINING
    assert json.loads(out.stdout)["counts"]["ran"] == 2
    runs = [r for r in tracking.search_all(store, [experiment.experiment_id])
            if r.data.tags.get(tracking.KIND_TAG) != "sweep"]
    assert len(runs) == 2
    for run in runs:
        tags = run.data.tags
        assert tags["mlflow.source.name"] == "bench" and tags["mlflow.user"]
        assert len(tags["mlflow.source.git.commit"]) in (40, len("unknown"))
        (dataset,) = run.inputs.dataset_inputs
        assert dataset.dataset.name == "smoke/car"
        assert json.loads(dataset.dataset.profile)["test"] > 0
        metrics = run.data.metrics
        assert {"best_val_acc30", "best_val_mederr", "identity_ratio"} <= set(metrics)
        # smoke: 50% of 14 training models; a budget of 28 images gets both validation
        # models, 4 views each
        assert (metrics["labelled_models"], metrics["val_images"]) == (7, 8)
        # one validation point per evaluation: the restored best is not logged again
        steps = [m.step for m in store.get_metric_history(run.info.run_id, "val_acc30")]
        assert len(steps) == len(set(steps))
    groups = {r.data.tags[tracking.GROUP_TAG] for r in runs}
    cells = {r.data.tags[tracking.CELL_TAG] for r in runs}
    assert len(groups) == 1 and len(cells) == 2  # seeds differ in cell, not in group

    monkeypatch.setattr(tracking, "PAGE", 1)  # searches page through every run
    assert len(tracking.search_all(store, [experiment.experiment_id])) == 3


def test_a_run_that_loses_the_race_to_create_its_dataset_still_logs_it(new_store):
    # Two processes logging one new dataset at once: MLflow's check-then-insert lets both
    # miss it, and the later insert fails on the UNIQUE constraint (seen in CI).
    from mlflow.exceptions import MlflowException

    store = tracking.client(new_store)
    experiment = store.create_experiment("race")
    winner, loser = (store.create_run(experiment).info.run_id for _ in range(2))
    entities = tracking.mlflow_module().entities
    dataset = entities.DatasetInput(entities.Dataset(name="smoke/car", digest="d1",
                                                     source_type="local", source="{}"))

    class LosesOnce:
        lost = False

        def log_inputs(self, run_id, datasets):
            if not self.lost:
                self.lost = True
                store.log_inputs(winner, datasets=datasets)  # the other process wins
                raise MlflowException("(sqlite3.IntegrityError) UNIQUE constraint failed: "
                                      "datasets.experiment_id, datasets.name, datasets.digest")
            store.log_inputs(run_id, datasets=datasets)

    mlflow_run.log_inputs(LosesOnce(), loser, [dataset])
    for run_id in (winner, loser):
        (logged,) = store.get_run(run_id).inputs.dataset_inputs
        assert logged.dataset.digest == "d1"

    class AlwaysBroken:
        def log_inputs(self, run_id, datasets):
            raise MlflowException("disk I/O error")

    with pytest.raises(MlflowException, match="disk I/O"):  # any other failure propagates
        mlflow_run.log_inputs(AlwaysBroken(), loser, [dataset])


def test_a_tracking_server_that_never_answers_is_an_error_within_the_timeout(monkeypatch,
                                                                             capsys):
    import socket
    import time

    from bench.cli import main

    with socket.socket() as silent:  # accepts connections (the backlog), never replies
        silent.bind(("127.0.0.1", 0))
        silent.listen(1)
        uri = f"http://127.0.0.1:{silent.getsockname()[1]}"
        monkeypatch.setenv(tracking.SERVER_TIMEOUT_VARIABLE, "1")
        started = time.monotonic()
        assert main(["report", "x", "--tracking-uri", uri]) == 2
        assert time.monotonic() - started < 30  # MLflow's own retries take minutes
    err = capsys.readouterr().err
    assert err.strip().splitlines() == [f"bench: error: the tracking server at {uri} does "
                                        f"not answer within 1 s (timed out); start it, or "
                                        f"raise ${tracking.SERVER_TIMEOUT_VARIABLE}"]
    monkeypatch.setenv(tracking.SERVER_TIMEOUT_VARIABLE, "soon")
    assert main(["report", "x", "--tracking-uri", uri]) == 2
    assert "must be a positive number of seconds" in capsys.readouterr().err


def _serve(mode: str):
    """A local server that misbehaves as ``mode`` says: it answers /health but never the
    API, sends its answer a byte every half second, sends bytes that are not HTTP, or
    answers the API with 200 and HTML. Returns the server and its URI."""
    import http.server
    import threading
    import time

    class Handler(http.server.BaseHTTPRequestHandler):
        def log_message(self, *args):
            pass

        def do_GET(self):
            if mode == "garbage":
                self.wfile.write(b"\x00\x01\x02 not http\r\n\r\n")
                return
            if mode == "drip":
                self.wfile.write(b"HTTP/1.0 200 OK\r\n")
                for byte in b"Content-Length: 2\r\n\r\nOK":
                    time.sleep(0.5)
                    self.wfile.write(bytes([byte]))
                    self.wfile.flush()
                return
            if self.path != "/health" and mode == "health_only":
                time.sleep(30)
                return
            if mode == "api_hangs":  # passes the checks, then never answers again
                if self.path == "/health" or "experiments/search" in self.path:
                    body = b"OK" if self.path == "/health" else b'{"experiments": []}'
                    self.send_response(200)
                    self.send_header("Content-Length", str(len(body)))
                    self.end_headers()
                    self.wfile.write(body)
                    return
                time.sleep(30)
                return
            body = b"OK" if self.path == "/health" else b"<html>not an API</html>"
            self.send_response(200)
            self.send_header("Content-Length", str(len(body)))
            self.end_headers()
            self.wfile.write(body)

    server = http.server.ThreadingHTTPServer(("127.0.0.1", 0), Handler)
    server.daemon_threads = True
    threading.Thread(target=server.serve_forever, daemon=True).start()
    return server, f"http://127.0.0.1:{server.server_address[1]}"


@pytest.mark.parametrize("mode, reason", [
    ("health_only", "does not answer within 2 s (timed out)"),
    ("drip", "does not answer within 2 s (timed out)"),
    ("garbage", "does not answer within 2 s (not HTTP"),
    ("not_json", "answers, but not as an MLflow tracking server"),
])
def test_a_server_that_hangs_drips_or_is_not_mlflow_is_refused_within_the_deadline(
        mode, reason, monkeypatch):
    import time

    from bench.errors import ConfigError

    server, uri = _serve(mode)
    monkeypatch.setenv(tracking.SERVER_TIMEOUT_VARIABLE, "2")
    started = time.monotonic()
    try:
        with pytest.raises(ConfigError, match=re.escape(reason)) as caught:
            tracking.answering(uri)
    finally:
        server.shutdown()
    assert time.monotonic() - started < 2 * 2 + 1  # two requests, each within the deadline
    assert "\x00" not in str(caught.value)


def test_a_store_given_by_a_relative_sqlite_path_keeps_its_artifacts_beside_it(
        new_store, tmp_path, monkeypatch):
    # sqlite:///mlflow.db is a path relative to the working folder, which MLflow accepts
    monkeypatch.chdir(tmp_path)
    store = tracking.client("sqlite:///mlflow.db")
    experiment = tracking.experiment_id(store, "relative", "sqlite:///mlflow.db")
    assert store.get_experiment(experiment).artifact_location == (tmp_path / "artifacts").as_uri()


def test_a_server_that_stops_answering_after_the_checks_ends_the_command_within_a_deadline(
        tmp_path, capfd):
    """Fuzz cases 107-108: every later call of the store is held to the same deadline (and
    one retry), so `report` ends with one line and exit 2 instead of hanging."""
    import time

    server, uri = _serve("api_hangs")
    env = {**os.environ, tracking.SERVER_TIMEOUT_VARIABLE: "1"}
    env.pop("MLFLOW_HTTP_REQUEST_TIMEOUT", None)
    started = time.monotonic()
    try:
        out = bench("report", "x", "--tracking-uri", uri, "--out", tmp_path / "r", env=env,
                    timeout=120)
    finally:
        server.shutdown()
    assert out.returncode == 2, out.stderr
    assert out.stderr.strip().splitlines() == [
        f"bench: error: the tracking server stopped answering within 1 s ({uri}/api/2.0/"
        f"mlflow/experiments/get-by-name)"]
    assert time.monotonic() - started < 60
    assert not (tmp_path / "r").exists()
