"""`--json` means JSON: stdout is exactly one JSON document, for every command."""

import json
import os

import pytest

from tests.helpers import bench


def one_document(out):
    assert out.returncode == 0, out.stderr[-2000:]
    return json.loads(out.stdout)  # the whole of stdout, nothing before or after


def one_document_in_process(argv, capfd):
    """The same, from `bench` called in this process (stdout read at the file
    descriptor, so a library's print would show too)."""
    from bench.cli import main

    capfd.readouterr()
    code = main(list(map(str, argv)))
    out = capfd.readouterr()
    assert code == 0, out.err[-2000:]
    return json.loads(out.out)


def test_ls_and_options_as_json():
    listing = one_document(bench("ls", "--json"))
    assert {m["name"] for m in listing["methods"]} >= {"regression", "ours", "ours_jax"}
    assert "smoke" in {d["name"] for d in listing["datasets"]} and "paper" in listing["profiles"]
    options = one_document(bench("ls", "--options", "ours", "--json"))
    assert {o["name"] for o in options["options"]} == {"lam", "points", "recon_loss",
                                                       "vgg_weights", "colour_offset"}


@pytest.mark.slow  # a run, a sweep and a report, end to end through fresh processes
def test_run_score_sweep_and_report_as_json(tmp_path, store_env, capfd, monkeypatch):
    env = store_env
    monkeypatch.setenv("MLFLOW_TRACKING_URI", env["MLFLOW_TRACKING_URI"])
    run = one_document(bench("run", "--method", "regression", "--profile", "smoke", "--labels",
                             "50", "--json", "--quiet", env=env))
    assert run["method"] == "regression"
    assert set(run["test"]) == {"acc30", "mederr", "flip_share", "acc30_folded"}
    assert run["test"]["acc30_folded"] >= run["test"]["acc30"]
    numerics = run["numerics"]  # what else changes per-seed numbers, tagged on the run
    assert int(numerics["threads"]) >= 1 and numerics["compile"] == "eager"
    assert numerics["precision"] == "fp32" and numerics["cpu_capability"]

    csv = tmp_path / "p.csv"
    csv.write_text("gt_azimuth,gt_elevation,pred_azimuth,pred_elevation\n10,0,12,0\n")
    score = one_document_in_process(["score", csv, "--json"], capfd)
    assert score["n"] == 1 and score["acc30"] == 100.0

    sweep = one_document(bench("sweep", "smoke", "--methods", "regression", "--labels-list",
                               "50", "--seeds", "2", "--name", "j", "--json", env=env))
    assert sweep["counts"] == {"total": 2, "already_finished": 0, "ran": 2, "reused": 0,
                               "failed": 0, "running_elsewhere": 0}
    assert [c["status"] for c in sweep["cells"]] == ["FINISHED", "FINISHED"]
    assert sweep["parent_run_id"]
    dry = one_document_in_process(["sweep", "smoke", "--dry-run", "--json"], capfd)
    assert dry["counts"]["total"] == len(dry["cells"]) == 4 * 2 * 3  # methods, labels, seeds

    report = one_document_in_process(["report", "j", "--out", tmp_path / "reports", "--json"],
                                     capfd)
    assert report["written"][0].endswith("j.md") and os.path.exists(report["written"][0])
    (row,) = report["tables"]["results"]
    assert row["method"] == "regression" and row["n"] == 2 and row["seeds"] == [0, 1]
    low, high = row["test_acc30_ci95"]
    assert low <= row["test_acc30_mean"] <= high
    assert report["tables"]["verdicts"] == []  # one method: nothing to pair
