"""Sweeps (expansion, resume after kill -9, failures), reports and the MLflow UI server."""

import dataclasses
import json
import os
import signal
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from bench import tracking
from bench.config import resolve
from bench.errors import ConfigError
from bench.sweep import claims, executors, files
from bench.sweep.cells import cell_id, group_id
from tests.helpers import REPO, bench, mlflow_server

GOLDEN = Path(__file__).parent / "golden"
NO_CURVES = pd.DataFrame(columns=["cell", "step", "val_acc30"])  # runs with no curve logged


@pytest.fixture()
def golden(request):
    """Compare text with a golden file; `pytest --update-golden` rewrites it on purpose."""
    def check(path: Path, text: str) -> None:
        if request.config.getoption("--update-golden"):
            path.write_text(text)
        assert text == path.read_text()

    return check


def finished_children(uri, name):
    store = tracking.client(uri)
    exp = store.get_experiment_by_name("viewbench")
    if exp is None:
        return []
    runs = store.search_runs([exp.experiment_id], f"tags.`{tracking.SWEEP_TAG}` = '{name}'",
                             max_results=1000)
    return [r for r in runs if r.data.tags.get("kind") != "sweep"]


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


def _frame():
    rows = []
    rng = np.random.default_rng(0)
    for method, base in (("regression", 50.0), ("ours", 60.0)):
        for labels in (10.0, 1.0):
            for category in ("car", "chair"):
                for seed in range(3):
                    acc = round(base - (10 - labels) * 2 + rng.normal(0, 2), 3)
                    rows.append(dict(run_id=f"{method}{labels}{category}{seed}",
                                     cell=f"c{len(rows)}",
                                     method=method, category=category, labels=labels, views=10,
                                     lam="auto", seed=seed, profile="default", dataset_hash="ab",
                                     git_commit="x", test_acc30=acc, test_mederr=round(
                                         80 - acc, 3), wall_s=100.0 + seed,
                                     train_flops=5e12, steps=1000 + 100 * seed,
                                     lr_cuts=float(seed > 0), stopped_by="early_stopping",
                                     stopping_rule="r",
                                     start_time=len(rows)))
    return pd.DataFrame(rows)


def test_table_text_matches_the_golden_file(golden):
    from bench.report.tables import markdown_table

    golden(GOLDEN / "table1.md", markdown_table(_frame()))


def test_a_one_seed_cell_shows_its_value_without_a_spread():
    from bench.report.tables import markdown_table

    frame = _frame()
    one_seed = frame[(frame.method == "ours") & (frame.labels == 10)].index[1:]
    text = markdown_table(frame.drop(one_seed))
    ours_10 = next(line for line in text.splitlines() if line.startswith("| ours | 10 "))
    assert "(1)" in ours_10 and "± 0.0" not in ours_10 and "[" not in ours_10


def test_figures_work_when_a_category_has_one_method(tmp_path):
    from bench.report.figures import write_figures

    frame = _frame()
    frame = frame[(frame.category == "car") | (frame.method == "regression")]
    written, _ = write_figures(frame, NO_CURVES, tmp_path, "partial")
    assert list(written) == ["partial_vs_labels.png"]  # no store: no artifacts to copy
    assert (tmp_path / "partial_vs_labels.png").stat().st_size > 1000


def test_methods_follow_the_registry_order_and_categories_the_spec_order():
    from bench.report.tables import markdown_table

    frame = _frame()
    frame.loc[frame.method == "ours", "method"] = "mean_teacher"
    rows = [line.split(" | ")[0] for line in markdown_table(frame).splitlines()[2:]]
    assert rows[:2] == ["| regression", "| mean_teacher"]  # baselines first (report_order)
    header = markdown_table(frame, categories=["chair", "car"]).splitlines()[0]
    assert header.index("chair Acc@30") < header.index("car Acc@30")


def test_the_preset_of_a_sweep_made_before_the_preset_tag_is_read_from_its_command():
    from bench.report.records import legacy_preset

    assert legacy_preset("bench sweep --seeds 3 table1 --category car", "x") == "table1"
    assert legacy_preset("bench sweep table3 ; bench sweep table3 --seeds 5", "x") == "table3"
    assert legacy_preset("?", "lambda") == "lambda"


def test_stopping_rule_in_words_for_new_and_old_runs():
    from bench.report.records import stopping_rule

    new = dict(max_steps="5000", patience="4", eval_every="100", min_delta="1.0",
               lr_drops="1", lr_drop_factor="0.1")
    assert stopping_rule(new) == ("cap 5000 steps; plateau = 4 evaluations (every 100 steps) "
                                  "without a val Acc@30 gain over 1 points; 1 learning-rate "
                                  "cut(s) x0.1, then stop")
    old = {k: new[k] for k in ("max_steps", "patience", "eval_every")}
    assert stopping_rule(old).endswith("gain over 0 points; stop at the first plateau")


def test_the_header_names_each_validation_set_and_selection_the_runs_used():
    from bench.report.build import protocol_line

    frame = pd.DataFrame(dict(val_labels=["budget", "full", "30", "full"],
                              select=["best", "best", "last", "best"]))
    assert protocol_line(frame) == (
        "- validation: 30 labelled validation images (`--val-labels 30`); as many labelled "
        "validation images as labelled training images (`--val-labels budget`); the whole "
        "validation split; selection: the checkpoint with the best validation Acc@30 is "
        "tested; no early stopping; the last state is tested (`--select last`)")


def test_compute_table_counts_stopping_reasons(golden):
    from bench.report.tables import compute_table

    frame = _frame()
    frame.loc[0, "stopped_by"] = "step_cap"
    text = compute_table(frame)
    golden(GOLDEN / "compute.md", text)
    # 12 runs of 100-102 s: 20 min in all; seeds 1 and 2 made a cut
    assert "| regression | 12 | 101 | 20 | 1100 | 5000 | 11 | 1 | 8 |" in text
    frame.loc[frame.method == "regression", "lam"] = ""  # λ is not a regression setting
    frame.loc[(frame.method == "ours") & (frame.labels == 1), ["lam", "steps"]] = ["0", 700]
    by_arm = compute_table(frame)
    arms = [line.split(" | ")[:2] for line in by_arm.splitlines()[2:]]
    assert arms == [["| regression", "12"], ["| ours [lam=0]", "6"], ["| ours [lam=auto]", "6"]]
    assert "| ours [lam=0] | 6 | 101 | 10 | 700 |" in by_arm


@pytest.mark.slow
def test_smoke_sweep_report_and_mlflow_server(tmp_path, store_env, capsys, monkeypatch):
    from bench.cli import main

    env = store_env
    out = bench("sweep", "smoke", "--seeds", "2", "--methods", "regression,ours,mean_teacher",
                "--name", "ci", env=env)
    assert out.returncode == 0, out.stderr[-2000:]
    monkeypatch.setenv("MLFLOW_TRACKING_URI", env["MLFLOW_TRACKING_URI"])
    assert main(["report", "ci", "--out", str(tmp_path / "reports")]) == 0
    text = (tmp_path / "reports" / "ci.md").read_text()
    assert "| mean_teacher | 50 |" in text and "| ours | 10 |" in text
    assert "(2)" in text and "**" in text
    assert "bench sweep smoke" in text and "Compute" in text
    assert "- validation: as many labelled validation images as labelled training images" \
        in text and "selection: the checkpoint with the best validation Acc@30" in text
    assert "Identity ratio" in text and "| ours | car | 50 |" in text
    assert "## Azimuth or elevation?" in text and "| regression | car | 50 |" in text
    assert "## Mirror folds" in text and "a → 180° − a forgiven |" in text
    for figure in ("ci_vs_labels.png", "ci_val_curves.png", "ci_novel_views_ours_car_10.png"):
        assert f"]({figure})" in text and (tmp_path / "reports" / figure).stat().st_size > 1000
    capsys.readouterr()
    assert main(["report", "ci", "--out", str(tmp_path / "reports"), "--summary"]) == 0
    assert_markdown_tables(capsys.readouterr().out, results=3 * 2, verdicts=3 * 2)
    _check_mlflow_server(env, tmp_path)


def assert_markdown_tables(text: str, results: int, verdicts: int) -> None:
    """``text`` parses as Markdown into a results table and a verdict table with these
    many body rows (GitHub's table extension, as markdown-it implements it)."""
    from markdown_it import MarkdownIt

    tokens = MarkdownIt("commonmark").enable("table").parse(text)
    rows, table = [], None
    for token in tokens:
        if token.type == "table_open":
            table = 0
        elif token.type == "tr_open" and table is not None:
            table += 1
        elif token.type == "table_close":
            rows.append(table - 1)  # less the header row
            table = None
    assert rows == [results, verdicts], rows


def _records(frame=None, questions=()):
    """Made-up run records of a sweep ``ci`` (every column a real run has)."""
    from bench.report import records

    frame = _frame() if frame is None else frame
    full = pd.DataFrame({column: frame[column] if column in frame else np.nan
                         for column in records.COLUMNS})
    text = {"reused_from": "", "augment": "none", "precision": "fp32", "val_labels": "budget",
            "select": "best", "options": "", "dataset": "default", "lam": "auto"}
    for column, value in text.items():
        full[column] = frame[column] if column in frame else value
    full["label_seed"] = full.seed
    full["lr"] = frame["lr"] if "lr" in frame else 1e-3
    full["test_acc30_by_model"] = None
    full["test_azimuth_by_model"] = None
    curves = pd.DataFrame([{"cell": cell, "step": 100 * k, "val_acc30": 10.0 * k}
                           for cell in full.cell for k in range(1, 4)])
    return records.Records("ci", full, curves, ["bench sweep smoke --name ci"], "smoke", {},
                           list(questions))


def test_the_summary_is_two_markdown_tables_and_a_pointer(tmp_path):
    from bench.report.build import build_report

    text = build_report(_records(), tmp_path)["summary"]
    assert_markdown_tables(text, results=2 * 2, verdicts=2 * 2)
    assert text.startswith("### viewbench: `ci`") and f"`{tmp_path / 'ci.md'}`" in text


def _check_mlflow_server(env, tmp_path):
    with mlflow_server(env["MLFLOW_TRACKING_URI"], tmp_path / "served", env) as base:
        def post(path, body):
            request = urllib.request.Request(f"{base}{path}", json.dumps(body).encode(),
                                             {"Content-Type": "application/json"})
            return json.loads(urllib.request.urlopen(request, timeout=10).read())

        experiment = json.loads(urllib.request.urlopen(
            f"{base}/api/2.0/mlflow/experiments/get-by-name?experiment_name=viewbench",
            timeout=10).read())["experiment"]
        runs = post("/api/2.0/mlflow/runs/search",
                    {"experiment_ids": [experiment["experiment_id"]],
                     "filter": f"tags.`{tracking.SWEEP_TAG}` = 'ci'", "max_results": 100})["runs"]
        parents = [r for r in runs if any(t["key"] == "kind" and t["value"] == "sweep"
                                          for t in r["data"].get("tags", []))]
        assert len(parents) == 1
        parent_id = parents[0]["info"]["run_id"]
        children = [r for r in runs if r not in parents]
        assert len(children) == 12
        for child in children:
            tags = {t["key"]: t["value"] for t in child["data"]["tags"]}
            assert tags["mlflow.parentRunId"] == parent_id
            metrics = {m["key"] for m in child["data"]["metrics"]}
            assert {"test_acc30", "test_mederr", "val_acc30"} <= metrics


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


def test_options_that_vary_name_the_arms_and_an_older_run_shows_default():
    from bench.report.records import varying_options

    # the first run predates colour_offset: it ran at the default of its day, which a
    # report names as such rather than import the method to look the default up
    frame = pd.DataFrame({"method": ["ours", "ours", "ours", "regression", "gone", "gone"],
                          "options": [{"points": "64"},
                                      {"points": "64", "colour_offset": "False"},
                                      {"points": "64", "colour_offset": "True"}, {},
                                      {}, {"width": "2"}]})
    assert varying_options(frame) == ["colour_offset=default", "colour_offset=False",
                                      "colour_offset=True", "", "width=default", "width=2"]


class RunNamingStore:
    """A tracking store where every run has every artifact, whose bytes name the run."""

    def download_artifacts(self, run_id, artifact, folder):
        path = Path(folder) / artifact
        path.write_text(run_id)
        return str(path)

    def get_metric_history(self, run_id, metric):
        return []


def test_each_arm_gets_its_own_azimuth_and_novel_view_figures(tmp_path):
    from bench.report.figures import write_figures

    frame = _frame()
    frame = pd.concat([frame.assign(augment="none"),
                       frame.assign(augment="light", run_id=frame.run_id + "aug")])
    frame["identity_ratio"] = np.where(frame.method == "ours", 0.6, np.nan)

    written, _ = write_figures(frame, NO_CURVES, tmp_path, "arms", RunNamingStore())
    azimuth = sorted(f for f in written if "_azimuth_" in f)
    novel = sorted(f for f in written if "_novel_views_" in f)
    # 2 methods x 2 augment arms x 2 categories x 2 label percents; novel views: ours only
    assert len(azimuth) == 16 and len(novel) == 4
    assert "arms_azimuth_ours_augment_light_chair_1.png" in azimuth
    assert "arms_novel_views_ours_augment_none_car_10.png" in novel
    for figure in azimuth + novel:  # each file holds its own arm's run, at the lowest seed
        run_id = (tmp_path / figure).read_text()
        assert run_id.endswith("aug") == ("augment_light" in figure)
        assert run_id.removesuffix("aug").endswith("0")
    assert "seed 0" in written["arms_azimuth_regression_augment_none_car_10.png"]


class CurveStore:
    """A tracking store whose runs logged val Acc@30 every 100 steps up to 100 x (seed + 2),
    the last step twice (training, then the restored best state)."""

    def get_metric_history(self, run_id, metric):
        from mlflow.entities import Metric

        steps = range(100, 100 * (int(run_id[-1]) + 3), 100)
        history = [Metric(metric, float(step), index, step) for index, step in enumerate(steps)]
        return history + [Metric(metric, -1.0, len(history), steps[-1])]


def test_validation_curves_end_where_half_of_an_arms_runs_have_stopped():
    from bench.report.figures import validation_curves
    from bench.report.records import curves_from_store

    frame = _frame().assign(arm=lambda f: f.method)  # seeds 0, 1, 2 stop at 200, 300, 400
    curves = validation_curves(frame, curves_from_store(CurveStore(), frame))
    per_cell = curves.groupby(["arm", "category", "labels"])
    assert len(per_cell) == 8 and (per_cell.step.max() == 300).all()
    # steps 100-200 keep all three runs, step 300 the two that got there
    assert per_cell.step.value_counts().unstack().iloc[0].to_dict() == {100: 3, 200: 3, 300: 2}
    assert (curves.val_acc30 == curves.step).all()  # the restored state's repeat is dropped
    assert set(curves.labels) == {"10%", "1%"}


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


def test_a_report_against_another_sweep_pairs_the_same_cells(tmp_path, capfd, new_store):
    # Two sweeps of the same cells (as before and after a change to a method): --against
    # pairs them cell by cell, per arm; here the same code, so every difference is 0.
    from bench.cli import main
    from bench.sweep import cells as cells_module

    uri = new_store
    cells = files.expand("smoke", 3, {"tracking_uri": uri},
                           {"method": ["regression"], "labels": ["50"]})
    before = claims.SweepStore(uri, "viewbench", "before", "smoke", "bench sweep before")
    executors.execute(cells, before, parallel="1")
    after = claims.SweepStore(uri, "viewbench", "after", "smoke", "bench sweep after")
    after.reuse({cell_id(c): cells_module.code_version(c) for c in cells})  # the same runs
    capfd.readouterr()
    out = tmp_path / "reports"
    args = ["report", "after", "--against", "before", "--tracking-uri", uri, "--out", str(out)]
    assert main([*args, "--summary"]) == 0
    summary = capfd.readouterr().out
    against = summary[summary.index("against the other sweep"):]
    row = next(line for line in against.splitlines() if line.startswith("| regression |"))
    assert row.split(" | ")[3:6] == ["3", "+0.0 [+0.0, +0.0]", "1.000"]
    assert "## Against `before`" in (out / "after.md").read_text()
    assert main(["report", "after", "--against", "nothing", "--tracking-uri", uri,
                 "--out", str(out / "b")]) == 2
    assert "no finished runs of sweep 'nothing'" in capfd.readouterr().err
    assert not (out / "b").exists()
    assert main([*args, "--against-tracking-uri", f"sqlite:///{tmp_path / 'no.db'}"]) == 2
    assert not (tmp_path / "no.db").exists()


def test_the_code_version_follows_the_code_that_makes_the_numbers(tmp_path, monkeypatch):
    from bench.sweep import cells

    cfg = files.expand("smoke", 1, {}, {"method": ["regression"]})[0]
    before = cells.code_version(cfg)
    assert cells.code_version(dataclasses.replace(cfg, seed=7)) == before
    assert cells.code_version(dataclasses.replace(cfg, method="ours")) == before  # one folder
    for folder in ("bench", "methods"):
        (tmp_path / folder).mkdir()
        (tmp_path / folder / "runner.py").write_text("steps = 1\n")
        (tmp_path / folder / "report.py").write_text("bold = True\n")
    monkeypatch.setattr(cells, "PACKAGE_ROOT", tmp_path)
    edited = cells.code_version(cfg)
    assert edited != before
    cells._source_digest.cache_clear()
    (tmp_path / "bench" / "report.py").write_text("bold = False\n")  # reporting only
    assert cells.code_version(cfg) == edited
    cells._source_digest.cache_clear()
    (tmp_path / "methods" / "report.py").write_text("bold = False\n")  # a method's file
    assert cells.code_version(cfg) != edited
    cells._source_digest.cache_clear()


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
    from bench.report.verdicts import paired_rows

    frame = _frame()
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


def test_a_lambda_sweep_draws_lambda_on_the_x_axis_and_few_per_run_figures(tmp_path):
    from PIL import Image

    from bench.report.figures import write_figures

    frame = _frame()
    frame = frame[frame.category == "car"]
    regression = frame[frame.method == "regression"].assign(lam="")
    ours = frame[frame.method == "ours"]
    lambdas = ["0", "0.1*auto", "0.3*auto", "auto", "3*auto", "10*auto"]
    frame = pd.concat([regression, *[ours.assign(lam=lam, run_id=ours.run_id + lam,
                                                 test_acc30=ours.test_acc30 + k)
                                     for k, lam in enumerate(lambdas)]])
    frame["identity_ratio"] = np.where(frame.method == "ours", 0.6, np.nan)

    written, _ = write_figures(frame, NO_CURVES, tmp_path, "lam", RunNamingStore())
    assert "lam_vs_lam.png" in written and "lam_vs_labels.png" not in written
    # two label percents side by side, two metrics stacked
    width, height = Image.open(tmp_path / "lam_vs_lam.png").size
    assert width > height
    azimuth = sorted(f for f in written if "_azimuth_" in f)
    # of six λ only the ends and auto, beside regression, at both label percents
    assert azimuth == sorted(f"lam_azimuth_{arm}_car_{x}.png" for x in (1, 10) for arm in (
        "regression", "ours_lam_0", "ours_lam_auto", "ours_lam_10_auto"))
    assert sorted(f for f in written if "_novel_views_" in f) == sorted(
        f"lam_novel_views_ours_lam_{v}_car_10.png" for v in ("0", "auto", "10_auto"))


def test_the_per_seed_table_shows_every_run_so_a_reader_can_recompute_the_means():
    from bench.report.tables import per_seed_table

    frame = _frame()
    lines = per_seed_table(frame).splitlines()
    assert lines[0] == "| Arm | Category | Labels | seed 0 | seed 1 | seed 2 |"
    rows = {tuple(c.strip() for c in line.strip("|").split("|")[:3]): line
            for line in lines[2:]}
    assert len(rows) == len(frame) // 3  # an arm per method, category and label percent
    for _, run in frame.iterrows():
        cells = rows[(run.method, run.category, f"{run.labels:g}")].strip("|").split("|")
        assert cells[3 + run.seed].strip() == f"{run.test_acc30:.1f} / {run.test_mederr:.1f}"


def test_a_report_can_cover_part_of_a_sweep():
    from bench.errors import ConfigError
    from bench.report.records import parse_where, select_runs

    frame = _frame()
    where = parse_where(["labels=10", "category=car", "category=chair", "method=ours"])
    assert where == {"labels": {"10"}, "category": {"car", "chair"}, "method": {"ours"}}
    kept = select_runs(frame, where)
    assert len(kept) == 6 and set(kept.method) == {"ours"} and set(kept.labels) == {10.0}
    assert select_runs(frame, parse_where(["labels=10.0"])).equals(
        select_runs(frame, parse_where(["labels=10"])))
    for bad in (["lr=1"], ["labels"], ["labels="]):
        with pytest.raises(ConfigError, match="--where takes SETTING=VALUE"):
            parse_where(bad)


def test_a_report_over_two_datasets_keeps_their_categories_apart():
    from bench.report.records import by_dataset, parse_where, select_runs
    from bench.report.tables import markdown_table

    one = _frame().assign(dataset="default")
    assert by_dataset(one).equals(one)  # one dataset: the categories keep their names
    two = pd.concat([one, one.assign(dataset="real", cell=one.cell + "r",
                                     run_id=one.run_id + "r", test_acc30=one.test_acc30 - 30)])
    relabelled = by_dataset(two)
    assert set(relabelled.category) == {"car@default", "chair@default", "car@real",
                                        "chair@real"}
    header = markdown_table(relabelled).splitlines()[0]
    assert "car@real Acc@30" in header and "car@default Acc@30" in header
    kept = select_runs(two, parse_where(["dataset=real"]))
    assert set(kept.dataset) == {"real"} and len(kept) == len(one)


def test_full_supervision_lists_each_test_model_and_flags_one_turned_round():
    from bench.geometry import azimuth_error
    from bench.report.tables import facing_table

    np.testing.assert_allclose(azimuth_error([350.0, 10.0, 0.0], [10.0, 350.0, 180.0]),
                               [20.0, 20.0, 180.0])
    frame = _frame()
    assert facing_table(frame) is None  # no per-model errors read
    frame["test_azimuth_by_model"] = None
    for index in frame.index:
        frame.at[index, "test_azimuth_by_model"] = {"a": 5.0 + frame.seed[index], "b": 170.0}
    assert facing_table(frame) is None  # no run at 100% labels
    full = frame[frame.labels == 10].assign(labels=100.0)
    lines = facing_table(full).strip().splitlines()
    assert lines[2] == "| regression | car | b **turned round?** | 170.0 | 3 |"
    assert lines[3] == "| regression | car | a | 6.0 | 3 |"  # the mean over seeds 0, 1, 2
    assert len(lines) == 2 + 2 * 2 * 2  # two models of two methods in two categories


def test_label_percents_are_given_as_model_counts():
    from bench.report.tables import labelled_table

    frame = _frame().assign(val_labels="budget")
    assert labelled_table(frame) is None  # runs without a dataset input
    frame["labelled_models"] = frame.labels.map({10.0: 50.0, 1.0: 5.0})
    frame["val_images"] = frame.labelled_models * 10
    lines = labelled_table(frame).strip().splitlines()
    assert lines[2:4] == ["| car | 1 | budget | 5 | 50 |", "| car | 10 | budget | 50 | 500 |"]
    assert len(lines) == 2 + 2 * 2
    frame.loc[frame.labels == 1, "labelled_models"] = np.nan  # logged before the sizes
    assert labelled_table(frame).strip().endswith("12 of the 24 runs were logged before runs "
                                                  "recorded these sizes, so they are not "
                                                  "counted here.")
