"""Sweep files: the shipped presets are files, and a user's own file with a label percent
no preset names runs, resumes and reports like one."""

import pytest

from bench import paths
from bench.errors import ConfigError
from bench.sweep import files
from bench.sweep.cells import cell_id
from bench.verdicts import questions
from tests.helpers import bench

USER_SWEEP = """
about = "regression at 20% labels, which no shipped sweep has"

[[grid]]
method = ["regression"]
labels = [20]
category = ["car"]
profile = ["smoke"]
seeds = {"20" = 2}

[[question]]
name = "twenty"
text = "Nothing to compare: one arm"
delta = 5.0
"""


def test_every_shipped_sweep_is_a_file_that_expands():
    assert {"table1", "table2_realistic", "smoke", "tuning"} <= set(paths.PRESETS)
    for name in paths.PRESETS:
        assert files.expand(name, 1, {}, {}), name
    (question,) = questions.declared_questions("fixmatch")
    assert question.name == "fixmatch_vs_regression" and question.delta == 3.0


def test_a_users_sweep_file_expands_and_declares_its_questions(tmp_path):
    path = tmp_path / "twenty.toml"
    path.write_text(USER_SWEEP)
    cells = files.expand(str(path), None, {}, {})
    assert [(c.labels, c.seed, c.profile) for c in cells] == [(20.0, 0, "smoke"),
                                                              (20.0, 1, "smoke")]
    # the same config is the same cell, whichever file it comes from
    shipped = files.expand("smoke", 2, {}, {"method": ["regression"], "labels": ["50"]})
    fifty = tmp_path / "fifty.toml"
    fifty.write_text(USER_SWEEP.replace("20", "50"))
    assert [cell_id(c) for c in files.expand(str(fifty), 2, {}, {})] == [
        cell_id(c) for c in shipped]
    assert paths.sweep_name(str(path)) == "twenty"
    (question,) = questions.declared_questions(str(path))
    assert (question.name, question.delta, question.margin) == ("twenty", 5.0, 3.0)


def test_a_grid_of_labelled_model_counts_names_each_count_and_the_percent_it_is(tmp_path):
    path = tmp_path / "counts.toml"
    path.write_text(USER_SWEEP.replace("labels = [20]", "labelled_models = [2, 7]")
                    .replace('seeds = {"20" = 2}', 'seeds = {"2" = 2, "7" = 1}'))
    cells = files.expand(str(path), None, {}, {})
    # the smoke set has 20 models a category, 14 of them for training
    assert [(c.labelled_models, c.labels, c.seed) for c in cells] == [
        (2, 14.29, 0), (7, 50.0, 0), (2, 14.29, 1)]
    assert len({cell_id(c) for c in cells}) == 3
    narrowed = files.expand(str(path), 1, {}, {"labelled_models": [7]})
    assert [c.labelled_models for c in narrowed] == [7]
    path.write_text(path.read_text().replace("[2, 7]", "[15]").replace(
        'seeds = {"2" = 2, "7" = 1}', 'seeds = {"15" = 1}'))
    with pytest.raises(ConfigError, match="exceeds the 14 training models of car"):
        files.expand(str(path), 1, {}, {})


@pytest.mark.parametrize("text, message", [
    ("[[grid]]\nmethod = ['regression']\ncategory = ['car']\n", "lists its labels"),
    ("about = 'x'\n", "at least one [[grid]]"),
    ("grids = 1\n", "unknown key(s) grids"),
    ("[[grid]]\nmethod = ['regression']\nlabels = [1]\ncategory = ['car']\nlr = 0.1\n",
     "grid axis lr is a non-empty array"),
    ("[[grid]]\nmethod = ['regression']\nlabels = [1]\ncategory = ['car']\n"
     "[[question]]\nname = 'q'\nalpha = 2.0\n", "0 < alpha < 1"),
    ("[[grid]]\nmethod = ['regression']\nlabels = [1]\ncategory = ['car']\n"
     "[[question]]\ncolour = 'red'\n", "has no setting(s) colour"),
    ("[[grid\n", "not a readable sweep file"),
])
def test_a_bad_sweep_file_gets_one_line_and_exit_2(tmp_path, text, message):
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(ConfigError, match=message.replace("[", r"\[").replace("(", r"\(")
                       .replace(")", r"\)")):
        files.expand(str(path), None, {}, {})
        questions.declared_questions(str(path))
    out = bench("sweep", str(path), "--dry-run")
    assert out.returncode == 2 and len(out.stderr.strip().splitlines()) == 1, out.stderr


@pytest.mark.slow
def test_a_users_sweep_file_runs_resumes_and_reports_from_its_records(tmp_path, store_env):
    path = tmp_path / "twenty.toml"
    path.write_text(USER_SWEEP)
    first = bench("sweep", str(path), "--parallel", "1", env=store_env)
    assert first.returncode == 0, first.stderr[-2000:]
    again = bench("sweep", str(path), "--parallel", "1", env=store_env)
    assert again.returncode == 0 and "2 already finished" in again.stdout + again.stderr, \
        again.stdout[-2000:] + again.stderr[-2000:]
    out = tmp_path / "reports"
    assert bench("report", "twenty", "--out", out, env=store_env).returncode == 0
    made = (out / "twenty.md").read_text()
    assert "| twenty | Nothing to compare: one arm | all | 0.05 | 5 | 3 | 0 | 0 |" in made
    assert (out / "data" / "twenty" / "runs.csv").is_file()
    again = bench("report", "twenty", "--from", out / "data" / "twenty", "--out", out,
                  env={k: v for k, v in store_env.items() if k != "MLFLOW_TRACKING_URI"})
    assert again.returncode == 0, again.stderr
    assert (out / "twenty.md").read_text() == made


def test_the_runs_of_two_arms_never_share_a_name():
    from bench.run.mlflow_run import run_name

    cells = files.expand("protocol", 1, {}, {"method": ["ours"]})
    names = [run_name(c) for c in cells]
    assert len(set(names)) == len(names) == 3
    assert "ours-car-1pct-augment=light-val_labels=full-select=last-s0" in names
    tuned = files.expand("tuning", None, {}, {"method": ["fixmatch"]})
    assert len({run_name(c) for c in tuned}) == len(tuned)


def test_a_shipped_sweep_file_given_by_its_path_is_recorded_by_its_name(tmp_path):
    # a record that names /home/someone/viewbench/sweeps/x.toml breaks every other checkout
    assert files.portable_preset(str(paths.SWEEP_DIR / "smoke.toml")) == "smoke"
    assert files.portable_preset("smoke") == "smoke"
    own = tmp_path / "smoke.toml"  # a user's file of the same name is not the shipped one
    own.write_text((paths.SWEEP_DIR / "smoke.toml").read_text())
    assert files.portable_preset(str(own)) == str(own)
