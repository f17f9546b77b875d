"""Sweeps on a real two-node Ray cluster (two raylets on this machine) and concurrent
writers to one sqlite store."""

import os
import shutil
import signal
import subprocess
import sys
import time

import pytest

from bench import tracking
from tests.helpers import REPO, bench, mlflow_server

# Two cells, one CPU per node: Ray must place one on each node.
SMOKE_CELLS = ["sweep", "smoke", "--methods", "regression", "--labels-list", "50",
               "--seeds", "2", "--executor", "ray"]


def children(uri: str, sweep: str) -> list:
    store = tracking.client(uri)
    experiment = store.get_experiment_by_name("viewbench")
    if experiment is None:
        return []
    runs = store.search_runs([experiment.experiment_id],
                             f"tags.`{tracking.SWEEP_TAG}` = '{sweep}'", max_results=1000)
    return [r for r in runs if r.data.tags.get(tracking.KIND_TAG) != "sweep"]


def finished_once(runs) -> bool:
    cells = [r.data.tags[tracking.CELL_TAG] for r in runs if r.info.status == "FINISHED"]
    return len(cells) == len(set(cells))


@pytest.fixture()
def two_node_cluster(new_store, smoke_car, monkeypatch):
    """A head and a worker node, one CPU each, sharing the session's rendered smoke data;
    every node's own default store is a decoy that must stay empty."""
    from ray.cluster_utils import Cluster

    decoy = new_store
    monkeypatch.setenv("MLFLOW_TRACKING_URI", decoy)
    cluster = Cluster(initialize_head=True, head_node_args={"num_cpus": 1})
    cluster.add_node(num_cpus=1)
    cluster.wait_for_nodes()
    try:
        yield cluster.address, decoy
    finally:
        cluster.shutdown()


@pytest.mark.slow
def test_a_sweep_spreads_over_two_nodes_into_one_server_and_survives_a_killed_worker(
        tmp_path, two_node_cluster, empty_store_file):
    address, decoy = two_node_cluster
    env = dict(os.environ)
    refused = bench(*SMOKE_CELLS, "--address", address, "--name", "refused", env=env)
    assert refused.returncode == 2 and "--tracking-uri http" in refused.stderr
    served = tmp_path / "served"
    served.mkdir()
    shutil.copyfile(empty_store_file, served / "mlflow.db")
    with mlflow_server(f"sqlite:///{served / 'mlflow.db'}", tmp_path / "artifacts") as url:
        # The two cells start at once, one per node (each has one CPU). Killing the worker
        # process of one of them: the sweep reports it failed, its run never finishes, and
        # running the sweep again completes every cell once.
        args = [*SMOKE_CELLS, "--address", address, "--tracking-uri", url, "--name", "spread"]
        log = tmp_path / "sweep.log"
        with open(log, "w") as output:
            sweep = subprocess.Popen([sys.executable, "-m", "bench.cli", *args], cwd=REPO,
                                     env=env, stdout=output, stderr=subprocess.STDOUT)
            deadline = time.time() + 240
            victim = None
            while victim is None and time.time() < deadline:
                running = [r for r in children(url, "spread") if r.info.status == "RUNNING"]
                if running:  # the Ray worker process that runs it, "machine:pid:start"
                    victim = int(running[0].data.tags[tracking.PROCESS_TAG].split(":")[1])
                time.sleep(0.2)
            assert victim, "no cell was seen running"
            os.kill(victim, signal.SIGKILL)
            assert sweep.wait(timeout=300) == 1  # the sweep saw one cell fail
        runs = children(url, "spread")
        hosts = [r.data.tags[tracking.HOST_TAG] for r in runs]
        print("cells per node:", {h: hosts.count(h) for h in set(hosts)})
        assert len(runs) == 2 and len(set(hosts)) == 2, hosts  # both nodes ran a cell
        text = log.read_text()  # cell-prefixed worker lines reach the driver:
        assert any(f"[{r.data.tags[tracking.CELL_TAG]}] " in text for r in runs), text
        # Its run stays unfinished, unless the kill landed between the run's end and the
        # task's return (then the cell counts as finished and is not run again).
        assert sum(r.info.status != "FINISHED" for r in runs) <= 1
        again = bench(*args, env=env)
        assert again.returncode == 0, again.stderr[-3000:]
        runs = children(url, "spread")
        finished = [r for r in runs if r.info.status == "FINISHED"]
        assert len(finished) == 2 and finished_once(runs)
        parent = tracking.sweep_parent(tracking.client(url), runs[0].info.experiment_id,
                                       "spread")
        assert {r.data.tags["mlflow.parentRunId"] for r in runs} == {parent.info.run_id}
        # on a server, the sweep says where its parent run is shown
        assert f"{url}/#/experiments/{runs[0].info.experiment_id}/runs/" \
            f"{parent.info.run_id}?workflowType=machine_learning" in again.stdout
        assert children(decoy, "spread") == []  # no node fell back to its own store


@pytest.mark.slow
def test_two_sweeps_write_one_sqlite_store_at_once_and_a_killed_run_harms_nothing(
        new_store, store_env, smoke_car):
    uri, env = new_store, store_env
    sweeps = [subprocess.Popen([sys.executable, "-m", "bench.cli", "sweep", preset,
                                "--profile", "smoke", "--seeds", "2", "--parallel", "1",
                                *extra, "--name", preset], cwd=REPO, env=env,
                               stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
              for preset, extra in (("smoke", ["--methods", "regression,ours",
                                               "--labels-list", "50"]),
                                    ("table2", ["--category", "car", "--methods",
                                                "mean_teacher", "--labels-list", "10",
                                                "--augment", "none"]))]
    # Meanwhile a third writer is killed mid-training.
    run = subprocess.Popen([sys.executable, "-m", "bench.cli", "run", "--method", "ours",
                            "--profile", "smoke", "--max-steps", "100000", "--patience", "100000",
                            "--quiet"], cwd=REPO, env=env, stdout=subprocess.DEVNULL,
                           stderr=subprocess.DEVNULL)
    store = tracking.client(uri)
    deadline = time.time() + 240
    while time.time() < deadline:
        experiment = store.get_experiment_by_name("viewbench")
        runs = [] if experiment is None else store.search_runs([experiment.experiment_id])
        if any(alone(r) and r.info.status == "RUNNING" for r in runs):
            break
        time.sleep(0.2)
    time.sleep(3)  # well inside training
    run.send_signal(signal.SIGKILL)
    run.wait()
    for process in sweeps:
        _, err = process.communicate(timeout=900)
        assert process.returncode == 0, err[-3000:]
    store = tracking.client(uri)  # the store still opens
    experiment = store.get_experiment_by_name("viewbench")
    for preset, cells in (("smoke", 4), ("table2", 2)):
        runs = children(uri, preset)
        assert len(runs) == cells and all(r.info.status == "FINISHED" for r in runs)
        assert all("test_acc30" in r.data.metrics for r in runs)
    killed = [r for r in store.search_runs([experiment.experiment_id]) if alone(r)]
    assert [r.info.status for r in killed] == ["RUNNING"]  # never FINISHED


def alone(run) -> bool:
    """A run of `bench run`, not of a sweep."""
    return tracking.SWEEP_TAG not in run.data.tags
