"""`bench ui`: MLflow's UI on the store, on 127.0.0.1, stopped cleanly by Ctrl-C."""

import os
import signal
import subprocess
import sys
import urllib.request

import pytest

from bench.sweep import claims
from tests.helpers import REPO, bench


def test_bench_ui_serves_the_runs_table_and_the_sweep_and_stops_on_ctrl_c(new_store):
    uri = new_store
    store = claims.SweepStore(uri, "viewbench", "demo", "smoke", "bench sweep smoke")
    ui = subprocess.Popen([sys.executable, "-m", "bench.cli", "ui", "--tracking-uri", uri,
                           "--sweep", "demo"], cwd=REPO, stdout=subprocess.PIPE,
                          stderr=subprocess.PIPE, text=True)
    try:
        runs_line, sweep_line = ui.stdout.readline(), ui.stdout.readline()
        assert runs_line.startswith("bench ui: runs table: http://127.0.0.1:"), runs_line
        table = runs_line.split(": ", 2)[2].strip()
        assert table.endswith(f"/#/experiments/{store.experiment}/runs"
                              "?workflowType=machine_learning")
        assert sweep_line.strip().endswith(f"/runs/{store.parent}?workflowType=machine_learning")
        base = table.split("/#/")[0]
        assert urllib.request.urlopen(f"{base}/health", timeout=10).status == 200
        assert urllib.request.urlopen(table, timeout=10).status == 200
        ui.send_signal(signal.SIGINT)
        assert ui.wait(timeout=60) == 0
        assert "bench ui: stopped" in ui.stderr.read()
        try:
            urllib.request.urlopen(f"{base}/health", timeout=5)
            raise AssertionError("the server still answers")
        except OSError:
            pass  # gone with the command
    finally:
        if ui.poll() is None:
            ui.kill()


def test_bench_ui_refuses_a_store_that_does_not_exist_and_creates_nothing(tmp_path, new_store):
    missing = tmp_path / "nowhere" / "mlflow.db"
    out = bench("ui", "--tracking-uri", f"sqlite:///{missing}",
                env={**os.environ, "MLFLOW_TRACKING_URI": f"sqlite:///{missing}"})
    assert out.returncode == 2 and out.stderr.strip() == f"bench: error: no tracking store " \
        f"at sqlite:///{missing}"
    assert not (tmp_path / "nowhere").exists()
    out = bench("ui", "--tracking-uri", "http://127.0.0.1:9")
    assert out.returncode == 2 and "a server already has its own UI" in out.stderr
    out = bench("ui", "--tracking-uri", new_store)  # a store without the experiment
    assert out.returncode == 2 and "no experiment 'viewbench'" in out.stderr, out.stderr


def test_a_port_in_use_or_out_of_range_is_refused_before_the_server_starts():
    import socket

    from bench.cli.ui import check_port
    from bench.errors import ConfigError

    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen(1)
        port = taken.getsockname()[1]
        with pytest.raises(ConfigError, match=f"--port {port}: cannot listen there"):
            check_port(port)
    with pytest.raises(ConfigError, match=r"--port must be in \[0, 65535\]"):
        check_port(70000)
    check_port(0)
