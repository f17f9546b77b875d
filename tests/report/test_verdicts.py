"""The verdict engine on made-up records: each verdict word, the pairs needed, the family
a question fixes whatever a report shows, and reports that regenerate from records."""

import dataclasses
import re

import numpy as np
import pandas as pd
import pytest
from statsmodels.stats.power import TTestPower
from statsmodels.stats.weightstats import ttost_paired

from bench.report import records
from bench.report.build import build_report
from bench.verdicts import stats
from bench.verdicts.rule import Question, decide, verdict_rows
from tests.report_data import report_records


def _pair(gains, base=60.0, labels=1.0):
    """regression and ours over seeds, ours ahead by ``gains`` seed by seed."""
    rows = []
    for seed, gain in enumerate(gains):
        for method, acc in (("regression", base), ("ours", base + gain)):
            rows.append(dict(method=method, seed=seed, label_seed=seed, category="car",
                             labels=labels, views=10, lam="", test_acc30=acc,
                             test_mederr=100 - acc, cell=f"{method}{labels}{seed}"))
    return pd.DataFrame(rows)


def _word(frame, **question):
    (row,) = [r for r in verdict_rows(frame, questions=[Question(**question)]) if r["planned"]]
    return row["test_acc30"]


def test_each_verdict_word_comes_from_its_own_test():
    ahead = _word(_pair([5.0, 6.0, 5.5, 5.2, 5.8, 6.1]))
    assert ahead["verdict"] == "B ahead"
    behind = _word(_pair([-5.0, -6.0, -5.5, -5.2, -5.8, -6.1]))
    assert behind["verdict"] == "A ahead"
    # a difference near zero with little spread: equivalent within the margin, by TOST
    gains = [0.3, -0.2, 0.1, 0.0, -0.3, 0.2, 0.1, -0.1]
    equal = _word(_pair(gains))
    assert equal["verdict"] == "equivalent within ±3"
    expected = ttost_paired(60.0 + np.array(gains), np.full(8, 60.0), -3.0, 3.0)[0]
    assert equal["p_tost"] == pytest.approx(expected)
    # the same data with a tight margin is not equivalent: undecided, with a plan
    tight = _word(_pair(gains), margin=0.05)
    # ... and its 8 pairs would have found δ: it says the difference it saw, not "needs"
    assert tight["verdict"] == "undecided (8 pairs would find δ = 3; the difference seen is +0.0)"
    # a wide spread: undecided, and the pairs needed are statsmodels' for δ at α/K
    noisy = [12.0, -9.0, 4.0, -3.0, 8.0, -6.0]
    result = _word(_pair(noisy))
    sd = np.std(noisy, ddof=1)
    needed = int(result["verdict"].split("≈")[1].split()[0])
    power = TTestPower()
    assert power.power(3.0 / sd, needed, 0.05, alternative="two-sided") >= 0.8
    assert power.power(3.0 / sd, needed - 1, 0.05, alternative="two-sided") < 0.8
    # under five pairs, no verdict however clear
    assert _word(_pair([5.0, 6.0, 5.5, 5.2]))["verdict"].startswith("undecided: n < 5")


def test_equivalence_is_tested_on_the_verdicts_metric_not_on_the_secondary_one():
    # Acc@30 equal within the margin, while ours' median error is far worse on every seed
    gains = [0.3, -0.2, 0.1, 0.0, -0.3, 0.2, 0.1, -0.1]
    frame = _pair(gains)
    worse = frame.method == "ours"
    frame.loc[worse, "test_mederr"] += 20.0 + np.arange(worse.sum())
    equal = _word(frame)
    expected = ttost_paired(60.0 + np.array(gains), np.full(8, 60.0), -3.0, 3.0)[0]
    assert equal["p_tost"] == pytest.approx(expected)
    assert equal["verdict"] == "equivalent within ±3"


def test_the_pairs_needed_grow_with_the_family():
    one = stats.seeds_needed(10.0, 3.0, 0.05)
    assert one == stats.seeds_needed(10.0, 3.0, 0.05 / 1)
    assert stats.seeds_needed(10.0, 3.0, 0.05 / 36) > one
    assert stats.seeds_needed(None, 3.0, 0.05) is None
    assert stats.seeds_needed(1000.0, 3.0, 0.05, most=50) == 50  # "more than that"


def test_a_report_that_shows_part_of_a_question_keeps_its_whole_family(tmp_path):
    # two label percents, one question: a family of 2. A report of 1% alone must keep
    # the Holm p (and verdict) of the family of 2, not redo it as a family of 1.
    frame = pd.concat([_pair([3.0, 4.5, 2.0, 5.0, 3.5]),
                       _pair([0.5, -1.0, 1.5, 0.0, 2.0], labels=10.0)], ignore_index=True)
    whole = {r["labels"]: r["test_acc30"] for r in verdict_rows(frame) if r["planned"]}
    assert whole[1.0]["p_t_holm"] == pytest.approx(stats.holm(
        [whole[1.0]["p_t"], whole[10.0]["p_t"]])[0])
    made = report_records(frame.assign(run_id=frame.cell, profile="smoke", dataset_hash="ab",
                                 git_commit="x", wall_s=1.0, steps=10.0, lr_cuts=0.0,
                                 stopped_by="step_cap", stopping_rule="r", start_time=0))
    build_report(made, tmp_path, where={"labels": {"1"}}, name="part")
    text = (tmp_path / "part.md").read_text()
    assert f"| {stats.fmt_p(whole[1.0]['p_t_holm'], 5, alpha=0.05)} |" in text
    assert "| planned | every planned contrast of the sweep | all | 0.05 | 3 | 3 | 2 | 1 |" \
        in text
    # a question of its own over 1% only has a family of 1, and says so
    own = decide(frame, [Question(name="one", where=(("labels", ("1",)),))])
    assert [r["family"] for r in own] == [1] and own[0]["test_acc30"]["p_t_holm"] == \
        pytest.approx(own[0]["test_acc30"]["p_t"])


def test_a_sweep_part_way_through_is_adjusted_for_its_declared_family():
    # Only 1% has run of a sweep file that plans 6 contrasts: the 5 not run yet count as
    # p = 1, so the one that has run is adjusted as one of 6, not as one of 1.
    frame = _pair([3.0, 4.5, 2.0, 5.0, 3.5])
    alone, = decide(frame, [Question()])
    declared, = decide(frame, [Question(family=6)])
    assert (alone["family"], declared["family"]) == (1, 6)
    p = alone["test_acc30"]["p_t"]
    assert alone["test_acc30"]["p_t_holm"] == pytest.approx(p)
    assert declared["test_acc30"]["p_t_holm"] == pytest.approx(min(1.0, 6 * p))
    # a declared family smaller than the runs' (a stale count) never shrinks it
    assert decide(frame, [Question(family=0)])[0]["family"] == 1


def test_the_declared_family_is_the_whole_sweep_files():
    from bench.sweep.files import declared_families

    # the realistic Table 2: 36 planned contrasts, as its committed report counts them
    assert declared_families("table2_realistic") == {"table2": 36}
    assert declared_families("headroom") == {"headroom": 10}


def test_a_report_regenerates_byte_for_byte_from_its_records(tmp_path):
    made = report_records()
    made.runs["test_acc30_by_model"] = [{"m1": a, "m2": a - 10.0, "m3": 100.0 - a}
                                        for a in made.runs.test_acc30]
    first = tmp_path / "first"
    records.write(made, first / "data" / "ci")
    build_report(records.read(first / "data" / "ci"), first)
    again = records.read(first / "data" / "ci")
    assert again.runs.test_acc30_by_model.iloc[0] == made.runs.test_acc30_by_model.iloc[0]
    second = tmp_path / "second"
    build_report(again, second)
    assert (second / "ci.md").read_text() == (first / "ci.md").read_text()
    assert "95% CI with the test models" in (first / "ci.md").read_text()


def test_records_that_are_not_records_are_refused(tmp_path):
    from bench.errors import ConfigError

    with pytest.raises(ConfigError, match="not a sweep's run records"):
        records.read(tmp_path)


def test_variance_components_match_the_unbalanced_anova_estimator_by_hand():
    # groups of 2, 3 and 4 values: N = 9, k = 3, n0 = (9 - 29/9) / 2 = 26/9
    groups = [[1.0, 3.0], [4.0, 6.0, 8.0], [10.0, 11.0, 12.0, 13.0]]
    between, within = stats.variance_components(groups)
    # within: (2 + 8 + 5) / (9 - 3); between: (MSB - MSW) / n0 with the grand mean 68/9
    grand = 68 / 9
    msb = (2 * (2 - grand) ** 2 + 3 * (6 - grand) ** 2 + 4 * (11.5 - grand) ** 2) / 2
    assert within == pytest.approx(15 / 6)
    assert between == pytest.approx((msb - 15 / 6) / (26 / 9))
    # balanced, it is the familiar var(means) - within / n
    balanced = [[1.0, 2.0], [5.0, 7.0]]
    b, w = stats.variance_components(balanced)
    assert w == pytest.approx(np.mean([np.var(g, ddof=1) for g in balanced]))
    assert b == pytest.approx(np.var([1.5, 6.0], ddof=1) - w / 2)


def test_a_p_value_within_rounding_of_alpha_says_which_side():
    assert stats.fmt_p(0.0491, 10, alpha=0.05) == "0.049 (< 0.05, within rounding)"
    assert stats.fmt_p(0.0506, 10, alpha=0.05) == "0.051 (≥ 0.05, within rounding)"
    assert stats.fmt_p(0.2, 10, alpha=0.05) == "0.200"


def test_the_index_is_generated_from_records_and_the_legacy_list(tmp_path):
    from bench.report.index import write_index

    made = report_records(_pair([5.0, 6.0, 5.5, 5.2, 5.8, 6.1]).assign(
        run_id=lambda f: f.cell, profile="smoke", dataset_hash="ab", git_commit="x",
        wall_s=1.0, steps=10.0, lr_cuts=0.0, stopped_by="step_cap", stopping_rule="r",
        start_time=0))
    build_report(made, tmp_path)
    records.write(made, tmp_path / "data" / "ci")
    (tmp_path / "legacy.toml").write_text(
        '[[report]]\nfile = "old.md"\nquestion = "q?"\ncommands = "`bench sweep old`"\n'
        'most_pairs = 3\nold_headline = "ours ahead"\n')
    text = write_index(tmp_path).read_text()
    assert "| [ci.md](ci.md) | every planned contrast of the sweep | 1 of 1 | 12 |" in text
    assert "- car, 1% labels: ours > regression (+5.6)" in text  # what is known
    assert "≈" not in text and len(text.encode()) < 10_000
    archive = (tmp_path / "archive" / "README.md").read_text()
    assert "| [old.md](../old.md) | q? | `bench sweep old` |" in archive
    assert "| old.md | ours ahead | no verdict: at most 3 pairs, under the 5 a verdict " \
           "needs; every contrast is undecided |" in archive
    # a legacy report made again from new runs leaves the list of the unregenerable and
    # keeps its old headline beside its verdicts now
    (tmp_path / "legacy.toml").write_text(
        '[[report]]\nfile = "ci.md"\nquestion = "q?"\ncommands = "`bench sweep ci`"\n'
        'most_pairs = 3\nold_headline = "regression ahead"\n')
    write_index(tmp_path)
    archive = (tmp_path / "archive" / "README.md").read_text()
    assert "[ci.md]" not in archive.split("## History")[0]
    assert "| ci.md | regression ahead | regenerated from new runs: **planned** " \
           "(family of 1): 1 of the 1 shown decided<br>car 1%: ours > regression (+5.6) |" \
        in archive


def test_a_report_is_made_without_importing_any_method(tmp_path):
    import subprocess
    import sys

    from tests.helpers import REPO

    made = report_records()
    records.write(made, tmp_path / "data" / "ci")
    code = ("import sys; from pathlib import Path; from bench.report import records, build; "
            f"build.build_report(records.read(Path({str(tmp_path / 'data' / 'ci')!r})), "
            f"Path({str(tmp_path)!r})); "
            "print(sorted(m for m in sys.modules if m.startswith('methods')))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         cwd=REPO, timeout=300)
    assert out.returncode == 0, out.stderr[-2000:]
    assert out.stdout.strip() == "[]"


def test_the_committed_index_is_the_generated_one(tmp_path):
    import shutil

    from bench.report.index import write_index
    from tests.helpers import REPO

    reports = REPO / "reports"
    if (reports / "data").is_dir():
        shutil.copytree(reports / "data", tmp_path / "data")
    shutil.copy(reports / "legacy.toml", tmp_path / "legacy.toml")
    assert write_index(tmp_path).read_text() == (reports / "README.md").read_text()
    assert (tmp_path / "archive" / "README.md").read_text() == \
        (reports / "archive" / "README.md").read_text()


def test_runs_with_an_uncertainty_get_a_selective_prediction_table_and_figure(tmp_path):
    made = report_records()
    fisher = made.runs.method == made.runs.method.iloc[-1]
    for share, acc in ((25, 99.0), (50, 95.0), (75, 90.0)):
        made.runs.loc[fisher, f"test_acc30_surest{share}"] = acc
        made.runs.loc[fisher, f"test_mederr_surest{share}"] = 100.0 - acc
    made.runs.loc[fisher, "test_uncertainty_auroc"] = np.linspace(0.7, 0.8, fisher.sum())
    records.write(made, tmp_path / "data" / "ci")
    build_report(records.read(tmp_path / "data" / "ci"), tmp_path)
    text = (tmp_path / "ci.md").read_text()
    section = text.split("## Selective prediction")[1].split("\n## ")[0]
    assert "| Acc@30, surest 25% |" in section and "99.0 ± 0.0" in section
    aurocs = [float(v) for v in re.findall(r"\| (0\.\d{3}) ± ", section)]
    assert "| AUROC |" in section and aurocs and all(0.7 <= v <= 0.8 for v in aurocs)
    assert (tmp_path / "ci_selective.png").stat().st_size > 0
    assert all(f"| {m} |" not in section for m in made.runs.method[~fisher].unique())


def test_the_contrast_figure_shows_each_method_against_regression_with_its_verdict(tmp_path):
    from bench.report.figures import contrast_figure
    from bench.verdicts.rule import Question

    frame = _pair([5.0, 6.0, 5.5, 5.2, 5.8, 6.1])
    rows = verdict_rows(frame)
    methods = {"regression": "regression", "ours": "ours"}
    written = contrast_figure(rows, {"planned": 3.0}, methods, tmp_path, "ci")
    assert list(written) == ["ci_contrasts.png"] and "±δ" in written["ci_contrasts.png"]
    assert (tmp_path / "ci_contrasts.png").stat().st_size > 0
    # without a regression arm there is nothing to draw against
    assert contrast_figure(rows, {"planned": 3.0}, {"regression": "ours2", "ours": "ours"},
                           tmp_path, "none") == {}
    assert not (tmp_path / "none_contrasts.png").exists()
    # in a report, the figure is listed with the others
    made = report_records(frame.assign(run_id=frame.cell, profile="smoke", dataset_hash="ab",
                                 git_commit="x", wall_s=1.0, steps=10.0, lr_cuts=0.0,
                                 stopped_by="step_cap", stopping_rule="r", start_time=0),
                    [dataclasses.asdict(Question())])
    build_report(made, tmp_path / "report")
    assert "![ci_contrasts.png](ci_contrasts.png)" in (tmp_path / "report" / "ci.md").read_text()


def test_a_file_written_atomically_is_whole_or_as_it_was(tmp_path):
    from bench.paths import write_atomically

    target = tmp_path / "ci.md"
    target.write_text("the old report\n")

    def interrupted(path):
        path.write_text("half of the new")
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        write_atomically(target, interrupted)
    assert target.read_text() == "the old report\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ci.md"]  # no temporary left
    write_atomically(target, lambda path: path.write_text("the new report\n"))
    assert target.read_text() == "the new report\n"
    # a whole report leaves no temporary file behind either
    build_report(report_records(), tmp_path / "out")
    assert not [p for p in (tmp_path / "out").rglob("*") if ".tmp" in p.name]


def test_the_index_orders_each_settings_arms_by_their_decided_contrasts():
    from bench.report.index import ordering

    def row(category, b, a, mean, verdict):
        return {"category": category, "labels": 1.0, "b": b, "a": a,
                "test_acc30": {"mean": mean, "verdict": verdict}}

    lines = ordering([row("car", "ours", "regression", 6.0, "B ahead"),
                      row("car", "fixmatch", "mean_teacher", 4.0, "B ahead"),
                      row("car", "mean_teacher", "fixmatch", -2.5, "A ahead"),  # = fixmatch
                      row("car", "fixmatch", "regression", 1.0, "equivalent within ±3"),
                      row("chair", "ours", "regression", -5.0, "A ahead")], 3.0)
    assert lines == ["car 1%: fixmatch > mean_teacher (+4.0), mean_teacher (+2.5); "
                     "ours > regression (+6.0); fixmatch within ±3 of regression (+1.0)",
                     "chair 1%: regression > ours (+5.0)"]


@pytest.mark.slow
def test_every_committed_report_is_what_its_records_make(tmp_path):
    import shutil

    from bench.cli import main
    from bench.report.index import report_commands
    from tests.helpers import REPO

    reports = REPO / "reports"
    shutil.copytree(reports / "data", tmp_path / "data")
    for figure in reports.glob("*.png"):  # the per-run figures a report names, if present
        shutil.copy(figure, tmp_path)
    commands = report_commands(tmp_path)
    assert len(commands) >= 10
    for command in commands:
        assert main(command) == 0, command
        name = command[command.index("--as") + 1] if "--as" in command else command[1]
        assert (tmp_path / f"{name}.md").read_text() == (reports / f"{name}.md").read_text()
