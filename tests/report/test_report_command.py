"""`bench report` end to end: a smoke sweep reported from the store and shown by a
real MLflow server, and a report against another sweep."""

import dataclasses
import json
import urllib.request
from pathlib import Path

import pandas as pd
import pytest

from bench import tracking
from bench.sweep import claims, executors, files
from bench.sweep.cells import cell_id
from tests.helpers import bench, mlflow_server
from tests.report_data import assert_markdown_tables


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
    # the report and its verdict table are on the sweep's parent run, read back by MLflow
    import mlflow

    client = mlflow.MlflowClient(env["MLFLOW_TRACKING_URI"])
    parent = tracking.sweep_parent(client, client.get_experiment_by_name(
        "viewbench").experiment_id, "ci")
    files = {f.path for f in client.list_artifacts(parent.info.run_id, "reports")}
    assert {"reports/ci.md", "reports/ci_verdicts.json"} <= files
    report = client.download_artifacts(parent.info.run_id, "reports/ci.md", str(tmp_path))
    assert Path(report).read_text() == text
    logged = json.loads(Path(client.download_artifacts(
        parent.info.run_id, "reports/ci_verdicts.json", str(tmp_path))).read_text())
    table = pd.DataFrame(logged["data"], columns=logged["columns"])
    assert len(table) == 3 * 2 and table.verdict.str.match(
        r"(B ahead|A ahead|equivalent|undecided)").all()
    _check_mlflow_server(env, tmp_path)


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


MARKUP = "</details><script>alert(1)</script> a | b `x` ``y``\nnext line"


def test_markup_in_record_and_sweep_file_text_is_shown_as_text(tmp_path, capfd):
    """Questions' names, texts and --where values, the sweep's commands and the runs'
    stopping rules carry HTML, bars, backticks and a line break: the report, its
    --summary and the index show them as text, and every table keeps its columns (fuzz
    cases 285 and 432)."""
    from markdown_it import MarkdownIt

    from bench.cli import main
    from bench.report import records
    from bench.verdicts.rule import Question
    from tests.report_data import report_records

    # two questions: the verdict table then names each row's question
    questions = [Question(name=name + MARKUP, text=MARKUP, where=(("labels", ("10",)),))
                 for name in ("q", "r")]
    made = report_records(questions=[dataclasses.asdict(q) for q in questions])
    made.runs["stopping_rule"] = MARKUP
    made = records.Records(made.sweep, made.runs, made.curves, [f"bench sweep {MARKUP}"],
                           made.preset, made.figures, made.questions)
    folder = tmp_path / "reports" / "data" / "ci"
    records.write(made, folder)
    out = tmp_path / "reports"
    assert main(["report", "ci", "--from", str(folder), "--out", str(out), "--summary"]) == 0
    summary = capfd.readouterr().out
    assert main(["index", "--out", str(out)]) == 0
    parser = MarkdownIt("commonmark").enable("table")
    for text in (summary, (out / "ci.md").read_text(), (out / "README.md").read_text()):
        tokens = parser.parse(text)
        inline = [child for token in tokens for child in token.children or []]
        assert not [t for t in [*tokens, *inline] if t.type.startswith("html")]
        html = parser.render(text)
        assert "<script>" not in html
        for table in html.split("<table>")[1:]:
            body = table.split("</table>")[0]
            widths = {row.count("<td") + row.count("<th") for row in body.split("<tr>")[1:]}
            assert len(widths) == 1, widths  # no row split by a bar from the text
    assert "&lt;script&gt;alert(1)&lt;/script&gt;" in parser.render((out / "ci.md").read_text())


def test_records_read_from_a_folder_that_cannot_be_written_are_left_as_they_are(
        tmp_path, monkeypatch):
    """Fuzz case 423: --from a read-only folder wrote the report, then failed writing the
    records back (exit 1); the report is made and the records are left untouched."""
    import shutil

    from bench.cli import main
    from bench.cli import report as report_command
    from tests.helpers import REPO

    records = tmp_path / "ro" / "tuning_fishermatch"
    shutil.copytree(REPO / "reports" / "data" / "tuning_fishermatch", records)
    before = {p.name: p.read_bytes() for p in records.iterdir()}
    real_access = report_command.os.access
    monkeypatch.setattr(report_command.os, "access",
                        lambda path, mode: False if Path(path) == records
                        else real_access(path, mode))
    real_write = report_command.records_.write

    def read_only_write(made, folder):  # what a read-only mount does to a write
        if Path(folder) == records:
            raise OSError(30, "Read-only file system", str(folder))
        return real_write(made, folder)

    monkeypatch.setattr(report_command.records_, "write", read_only_write)
    out = tmp_path / "out"
    assert main(["report", "tuning_fishermatch", "--from", str(records), "--out",
                 str(out)]) == 0
    assert (out / "tuning_fishermatch.md").is_file()
    assert {p.name: p.read_bytes() for p in records.iterdir()} == before
