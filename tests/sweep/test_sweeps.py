"""Sweeps: expansion of the shipped files, resume after kill -9, failures, claims
between processes, reuse of finished cells and the code version."""

import dataclasses
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pandas as pd
import pytest

from bench import tracking
from bench.config import resolve
from bench.errors import ConfigError
from bench.sweep import claims, executors, files
from bench.sweep.cells import cell_id, group_id
from tests.helpers import REPO, bench, finished_children
from tests.report_data import report_frame


def test_presets_expand_to_the_papers_grids():
    cells = files.expand("table1", 3, {}, {})
    assert len(cells) == 2 * 5 * 3 * 3
    assert {c.labels for c in cells} == {100.0, 25.0, 10.0, 5.0, 1.0}
    narrowed = files.expand("table1", 3, {}, {"category": ["car"], "labels": ["10", "1"]})
    assert len(narrowed) == 12 and {c.category for c in narrowed} == {"car"}
    # seed-major, so a sweep stopped after its first k cells holds whole seeds
    assert [c.seed for c in narrowed] == sorted(c.seed for c in narrowed)
    assert {(c.method, c.labels) for c in narrowed[:4]} == {
        (m, x) for m in ("regression", "ours") for x in (10.0, 1.0)}
    views = files.expand("table3", 1, {}, {"category": ["car"]})
    assert sorted((c.method, c.views) for c in views) == [
        (m, v) for m in ("ours", "regression") for v in (2, 5, 10)]
    assert {c.truncate_to_views for c in views} == {2}
    lambdas = files.own_options_only(files.expand("lambda", 2, {}, {"category": ["car"]}))
    # six λ of ours and one regression (λ is not its option) per label percent and seed
    assert sorted((c.method, c.labels) for c in lambdas if c.seed == 1) == sorted(
        [("ours", x) for x in (10.0, 1.0) for _ in range(6)] + [("regression", 10.0),
                                                                  ("regression", 1.0)])
    assert len(lambdas) == 2 * 14 and len({cell_id(c) for c in lambdas}) == 28
    assert [c.seed for c in lambdas] == sorted(c.seed for c in lambdas)
    # λ = auto restates ours' default: that arm is table2's unaugmented ours cell, so the
    # two sweeps share its runs; 3*auto is an option of its own
    table2 = {cell_id(c) for c in files.own_options_only(files.expand(
        "table2", 2, {}, {"category": ["car"], "augment": ["none"]}))}
    assert {c.method_options for c in lambdas if cell_id(c) in table2} == {()}
    assert len({cell_id(c) for c in lambdas} & table2) == 2 * 2 * 2  # ours, regression
    explicit = files.own_options_only([resolve({"method": "ours", "profile": "smoke",
                                                  "method_options": (("points", 64),)})])
    assert explicit[0].method_options == (("points", 64),)  # smoke's default is 8
    octahedron = files.expand("unsupervised", 2, {}, {})
    assert {(c.labels, c.dataset, c.category) for c in octahedron} == {
        (0.0, "octahedron", "octahedron")}
    # the preset's dataset is a default that a flag replaces, not an axis that it narrows
    cars = files.expand("unsupervised", 2, {}, {"dataset": ["default"], "category": ["car"]})
    assert {(c.labels, c.dataset, c.category) for c in cars} == {(0.0, "default", "car")}
    jax_cells = files.expand("table1", 3, {}, {"category": ["car"], "method": ["ours_jax"]})
    assert {c.method for c in jax_cells} == {"ours_jax"} and len(jax_cells) == 15
    ids = {cell_id(c) for c in cells}
    assert len(ids) == len(cells)  # distinct configs, distinct cells
    # the protocol preset sets val_labels and select together; its budget arm is the
    # cell of every other preset (a store's finished cells still count)
    protocol = files.expand("protocol", 1, {}, {"method": ["fixmatch"]})
    assert [(c.val_labels, c.select) for c in protocol] == [
        ("full", "best"), ("budget", "best"), ("full", "last")]
    assert cell_id(protocol[1]) in {cell_id(c) for c in files.expand(
        "fixmatch", 1, {}, {"method": ["fixmatch"], "labels": ["1"]})}
    # --label-seeds crosses which models are labelled with the initialisation; the cell
    # whose label seed is its seed is the plain one
    plain = files.expand("fixmatch", 2, {}, {"method": ["fixmatch"], "labels": ["1"]})
    crossed = files.expand("fixmatch", 2, {}, {"method": ["fixmatch"], "labels": ["1"]}, 3)
    assert [(c.seed, c.label_seed) for c in crossed] == [(s, k) for s in range(2)
                                                         for k in range(3)]
    assert len({cell_id(c) for c in crossed}) == 6
    assert {cell_id(c) for c in plain} <= {cell_id(c) for c in crossed}
    assert len({group_id(c) for c in crossed}) == 1
    # the tuning preset: every method the same number of trials, each its own knobs, on
    # a budgeted validation set and label seeds that no test sweep uses
    tuning = files.own_options_only(files.expand("tuning", None, {}, {}))
    per_method = {m: [c for c in tuning if c.method == m] for m in {c.method for c in tuning}}
    assert {m: len(c) for m, c in per_method.items()} == dict.fromkeys(
        ["regression", "mean_teacher", "ours", "fixmatch", "fishermatch"], 4 * 2)
    assert {(c.label_seed, c.seed, c.val_labels) for c in tuning} == {
        (100, 0, "budget"), (101, 0, "budget")}
    assert sorted(c.lr for c in per_method["regression"][:4]) == [3e-4, 1e-3, 3e-3, 1e-2]
    assert len({cell_id(c) for c in tuning}) == len(tuning) == 40
    # the trials name what they tried: weight 1 was the default then, 0.3 (chosen) is now
    assert {c.method_options for c in per_method["fixmatch"][:4]} == {
        (("weight", 1.0),), (("tau", 20.0), ("weight", 1.0)), (), (("weight", 3.0),)}
    assert sorted(c.lr for c in per_method["ours"][:4]) == [1e-3, 1e-3, 1e-3, 3e-3]
    # a preset of two grids: the semi-supervised arms and a full-supervision reference;
    # a flag narrows each grid, leaves out one it empties, and --method narrows there
    real = files.expand("real_aeroplane", None, {}, {})
    assert len(real) == (5 * 2 * 2 + 2) * 5 and len({cell_id(c) for c in real}) == 110
    assert {(c.method, c.augment) for c in real if c.labels == 100} == {("regression",
                                                                         "light")}
    assert {cell_id(c) for c in files.expand("real_aeroplane_full", None, {}, {})} <= {
        cell_id(c) for c in real}
    assert {c.labels for c in files.expand("real_aeroplane", None, {},
                                             {"labels": ["25"]})} == {25.0}
    assert {(c.method, c.labels) for c in files.expand(
        "real_aeroplane", None, {}, {"method": ["ours"]})} == {("ours", 10.0), ("ours", 25.0)}
    with pytest.raises(ConfigError, match="--labels leaves no cells in preset real_aeroplane"):
        files.expand("real_aeroplane", None, {}, {"labels": ["5"]})
    again = files.expand("table1", 3, {"tracking_uri": "http://elsewhere"}, {})
    assert {cell_id(c) for c in again} == ids  # where results go is not identity
    with pytest.raises(ConfigError, match="unknown sweep preset"):
        files.expand("table9", 1, {}, {})
    with pytest.raises(ConfigError, match="leaves no cells"):
        files.expand("table1", 1, {}, {"labels": ["3"]})


@pytest.mark.slow
def test_a_sweep_killed_midway_resumes_without_duplicates_or_losses(store_env):
    env = store_env
    uri = env["MLFLOW_TRACKING_URI"]
    args = [sys.executable, "-m", "bench.cli", "sweep", "smoke", "--seeds", "2",
            "--methods", "regression,ours", "--labels-list", "50", "--name", "killed"]
    process = subprocess.Popen(args, cwd=REPO, env=env, stdout=subprocess.DEVNULL,
                               stderr=subprocess.DEVNULL)
    deadline = time.time() + 300
    while time.time() < deadline:
        done = [r for r in finished_children(uri, "killed") if r.info.status == "FINISHED"]
        if done:
            break
        time.sleep(0.5)
    os.kill(process.pid, signal.SIGKILL)
    process.wait()
    before = {r.info.run_id: r.data.tags[tracking.CELL_TAG]
              for r in finished_children(uri, "killed") if r.info.status == "FINISHED"}
    assert 1 <= len(before) < 4
    out = subprocess.run(args, cwd=REPO, env=env, capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stderr[-2000:]
    assert f"{len(before)} already finished" in out.stderr
    runs = finished_children(uri, "killed")
    finished = [r for r in runs if r.info.status == "FINISHED"]
    cells = [r.data.tags[tracking.CELL_TAG] for r in finished]
    assert len(cells) == len(set(cells)) == 4  # every cell once, none twice
    assert set(before) <= {r.info.run_id for r in finished}  # nothing finished was lost
    assert all(r.info.status in ("FINISHED", "KILLED") for r in runs)
    out = subprocess.run(args, cwd=REPO, env=env, capture_output=True, text=True, timeout=600)
    assert "4 already finished, 0 to run" in out.stderr


def test_a_failing_cell_is_marked_failed_and_the_sweep_goes_on(store_env):
    env = store_env
    out = bench("sweep", "smoke", "--seeds", "1", "--methods", "regression",
                "--labels-list", "50", "--lr", "1e30", "--name", "nan", env=env)
    assert out.returncode == 1
    assert "FAILED" in out.stderr and "1 failed" in out.stdout
    runs = finished_children(env["MLFLOW_TRACKING_URI"], "nan")
    assert [r.info.status for r in runs] == ["FAILED"]
    assert "non-finite" in runs[0].data.tags["failure_reason"]


@pytest.mark.slow
def test_sweep_on_a_real_local_ray_cluster(store_env):
    env = store_env
    out = bench("sweep", "smoke", "--seeds", "2", "--methods", "regression",
                "--labels-list", "50", "--executor", "ray", "--name", "ray", env=env)
    assert out.returncode == 0, out.stderr[-3000:]
    runs = finished_children(env["MLFLOW_TRACKING_URI"], "ray")
    assert sorted(r.info.status for r in runs) == ["FINISHED", "FINISHED"]
    assert {r.data.params["seed"] for r in runs} == {"0", "1"}
    assert all(r.data.params["threads"] == "1" for r in runs)  # one CPU per Ray task


def test_a_sweep_leaves_cells_that_a_live_process_runs_and_reclaims_dead_ones(new_store):
    # Two `bench sweep` commands of one name side by side: neither may mark the other's
    # running cells KILLED, nor run them a second time.
    uri = new_store
    store = claims.SweepStore(uri, "viewbench", "side", "smoke", "bench sweep smoke")
    gone = subprocess.Popen([sys.executable, "-c", "pass"])
    gone.wait()
    dead = f"{claims.this_process().split(':')[0]}:{gone.pid}:1"
    for cell, process in (("live", claims.this_process()), ("dead", dead),
                          ("untagged", None), ("elsewhere", "another-host:1:1")):
        tags = {tracking.SWEEP_TAG: "side", tracking.CELL_TAG: cell}
        if process:
            tags[tracking.PROCESS_TAG] = process
        store.store.create_run(store.experiment, tags=tags)
    finished = store.store.create_run(store.experiment, tags={tracking.SWEEP_TAG: "side",
                                                              tracking.CELL_TAG: "done"})
    store.store.set_terminated(finished.info.run_id, "FINISHED")
    done, running = store.claimed_cells()
    assert done == {"done"} and running == {"live"}
    status = {r.data.tags[tracking.CELL_TAG]: r.info.status
              for r in tracking.search_all(store.store, [store.experiment])
              if tracking.CELL_TAG in r.data.tags}
    assert status == {"live": "RUNNING", "dead": "KILLED", "untagged": "KILLED",
                      "elsewhere": "KILLED", "done": "FINISHED"}
    assert not claims.is_alive("") and not claims.is_alive("garbage")


def test_a_cell_another_sweep_finished_is_reused_not_trained_again(tmp_path, capfd, new_store):
    # The same regression cell in two sweeps of different names (as table2 and lambda
    # share theirs): the second links the first's run instead of training it, its report
    # says so and reads the first run's predictions; --no-reuse trains it again.
    uri = new_store
    shared, own = files.expand("smoke", 1, {"tracking_uri": uri},
                                 {"method": ["regression"]})

    def sweep(name, cells, reuse=True):
        store = claims.SweepStore(uri, "viewbench", name, "smoke", f"bench sweep {name}")
        return executors.execute(cells, store, parallel="1", reuse=reuse)

    assert sweep("first", [shared]) == (1, {cell_id(shared): "FINISHED"})
    ran, status = sweep("second", [shared, own])
    assert ran == 1 and status == {cell_id(shared): "REUSED", cell_id(own): "FINISHED"}
    assert "1 reused from other sweeps, 1 to run" in capfd.readouterr().err
    (original,), second = finished_children(uri, "first"), finished_children(uri, "second")
    copy = next(r for r in second if r.data.tags[tracking.CELL_TAG] == cell_id(shared))
    assert copy.data.tags[tracking.REUSED_TAG] == original.info.run_id
    assert copy.data.tags[tracking.REUSED_SWEEP_TAG] == "first"
    assert copy.data.metrics == original.data.metrics
    assert copy.data.params == original.data.params
    assert copy.data.tags["mlflow.parentRunId"] != original.data.tags["mlflow.parentRunId"]
    trained = [r for r in second if r is not copy]
    assert trained[0].data.tags[tracking.CODE_TAG] == original.data.tags[tracking.CODE_TAG]
    # a sweep resumed later counts the linked run as its own finished cell
    assert sweep("second", [shared, own]) == (0, dict.fromkeys(
        [cell_id(shared), cell_id(own)], "FINISHED"))
    from bench.report import records
    from bench.report.build import build_report

    store = tracking.client(uri)
    experiment = store.get_experiment_by_name("viewbench").experiment_id
    text = Path(build_report(records.from_store(store, experiment, "second"),
                             tmp_path / "reports")["written"][0])
    assert "1 of them reused from the same cells (identity and code version) of other " \
           "sweeps: `first` (1)" in text.read_text()
    assert sweep("third", [shared], reuse=False) == (1, {cell_id(shared): "FINISHED"})
    assert sweep("fourth", [shared]) == (0, {cell_id(shared): "REUSED"})
    # another code version (an edited method, a new library) is another experiment
    with_other_code = {cell_id(shared): "0" * 16}
    store = claims.SweepStore(uri, "viewbench", "fifth", "smoke", "bench sweep fifth")
    assert store.reuse(with_other_code) == {}


def test_the_code_version_follows_the_code_that_makes_the_numbers(tmp_path, monkeypatch):
    from bench.sweep import cells

    cfg = files.expand("smoke", 1, {}, {"method": ["regression"]})[0]
    before = cells.code_version(cfg)
    assert cells.code_version(dataclasses.replace(cfg, seed=7)) == before
    assert cells.code_version(dataclasses.replace(cfg, method="ours")) == before  # one folder
    loop = '"""The loop."""\nfrom bench.geometry import EPS\nsteps = 1\n'
    for folder in ("bench", "methods"):
        (tmp_path / folder / "report").mkdir(parents=True)
        (tmp_path / folder / "loop.py").write_text(loop)
        (tmp_path / folder / "report" / "tables.py").write_text("bold = True\n")
    monkeypatch.setattr(cells, "REPO_ROOT", tmp_path)

    def version_after(path, text):
        cells.source_digest.cache_clear()
        (tmp_path / path).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / path).write_text(text)
        return cells.code_version(cfg)

    edited = version_after("bench/loop.py", loop)
    assert edited != before
    assert version_after("bench/report/tables.py", "bold = False\n") == edited  # reporting only
    (tmp_path / "bench/loop.py").unlink()  # moved, its import and docstring changed with it
    assert version_after("bench/run/loop.py", '"""One loop, moved."""\n'
                         "from bench.core.geometry import EPS\nsteps = 1\n") == edited
    assert version_after("bench/run/loop.py", "from bench.geometry import EPS\nsteps = 2\n") \
        != edited
    assert version_after("bench/run/loop.py", "from bench.geometry import PI\nsteps = 1\n") \
        != edited  # another name imported
    assert version_after("methods/report/tables.py", "bold = False\n") != edited  # a method's
    cells.source_digest.cache_clear()


def test_a_cell_taken_after_the_sweep_started_is_not_run_again(tmp_path, new_store):
    # Another command of the sweep finished one cell and is running another after this
    # command made its claims: checked again just before each run, neither runs twice.
    uri = new_store
    first, second = files.expand("smoke", 1, {"tracking_uri": uri,
                                              "cache_dir": str(tmp_path / "cache")},
                                 {"method": ["regression"]})
    store = claims.SweepStore(uri, "viewbench", "late", "smoke", "bench sweep smoke")
    for cfg, process, status in ((first, "another-host:1:1", "FINISHED"),
                                 (second, claims.this_process(), None)):
        run = store.store.create_run(store.experiment, tags={
            tracking.SWEEP_TAG: "late", tracking.CELL_TAG: cell_id(cfg),
            tracking.PROCESS_TAG: process})
        if status:
            store.store.set_terminated(run.info.run_id, status)
    store.claimed_cells = lambda: (set(), set())  # the claims this command made at start
    ran, status = executors.execute([first, second], store, parallel="1")
    assert ran == 0
    assert status == {cell_id(first): "FINISHED", cell_id(second): "RUNNING"}
    assert len(finished_children(uri, "late")) == 2  # the two runs made above, no more
    # a cell whose only run was left by a dead process is free again, and that run KILLED
    gone = store.store.search_runs([store.experiment], "", max_results=10)
    running = next(r for r in gone if r.info.status == "RUNNING")
    store.store.set_tag(running.info.run_id, tracking.PROCESS_TAG, "another-host:1:1")
    assert claims.claim(second, "late", cell_id(second)) is None
    assert store.store.get_run(running.info.run_id).info.status == "KILLED"


def test_a_sweep_sees_the_other_bench_commands_that_share_its_cores():
    other = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)",
                              "/somewhere/bin/bench", "sweep", "table1"])
    try:
        time.sleep(0.2)
        assert other.pid in executors.other_bench_commands()
        assert os.getpid() not in executors.other_bench_commands()
    finally:
        other.kill()
        other.wait()
    assert other.pid not in executors.other_bench_commands()


def test_a_lambda_sweep_lists_lambda_by_size_and_pairs_each_with_regression():
    from bench.report.tables import markdown_table
    from bench.verdicts.rule import paired_rows

    frame = report_frame()
    frame = frame[(frame.category == "car") & (frame.labels == 10.0)]
    regression = frame[frame.method == "regression"].assign(lam="")  # it has no λ
    ours = frame[frame.method == "ours"]
    lambdas = ["10*auto", "auto", "0", "0.1*auto", "3*auto", "0.3*auto"]
    frame = pd.concat([regression, *[ours.assign(lam=lam, run_id=ours.run_id + lam,
                                                 cell=ours.cell + lam) for lam in lambdas]])
    rows = [line.split(" | ")[:2] for line in markdown_table(frame).splitlines()[2:]]
    assert rows == [["| regression", ""]] + [["| ours", lam] for lam in (
        "0", "0.1*auto", "0.3*auto", "auto", "3*auto", "10*auto")]
    pairs = [(r["a"], r["b"]) for r in paired_rows(frame)]
    # seven arms: each λ against the first, the supervised baseline, and against λ = auto
    assert pairs == [("regression", f"ours [lam={lam}]") for lam in (
        "0", "0.1*auto", "0.3*auto", "auto", "3*auto", "10*auto")] + [
        ("ours [lam=auto]", f"ours [lam={lam}]") for lam in (
            "0", "0.1*auto", "0.3*auto", "3*auto", "10*auto")]
