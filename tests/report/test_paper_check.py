"""Verdicts set beside the paper's Tables 1-2: the published numbers looked up, the
agreement rule, only contrasts of two published methods, and the sweep file's setting."""

import pandas as pd
import pytest

from bench.errors import ConfigError
from bench.verdicts.paper_check import (
    AGREES,
    DISAGREES,
    OPEN,
    agreement,
    paper_rows,
    paper_summary,
    published_acc30,
)
from bench.verdicts.questions import paper_labels
from bench.verdicts.rule import Question, verdict_rows


def test_the_published_numbers_are_the_papers():
    assert published_acc30("ours", 1, "car") == 62.4  # Table 1
    assert published_acc30("mean_teacher", 1, "chair") == 34.3  # Table 2
    assert published_acc30("fixmatch", 1, "car") is None  # not in the paper


@pytest.mark.parametrize("verdict, paper, expected", [
    ("B ahead", 5.0, AGREES), ("B ahead", -1.0, DISAGREES),
    ("A ahead", -2.0, AGREES), ("A ahead", 0.5, DISAGREES),
    ("equivalent within ±3", 2.0, AGREES), ("equivalent within ±3", -10.0, DISAGREES),
    ("undecided (needs ≈12 pairs for δ = 3)", 5.0, OPEN)])
def test_a_verdict_agrees_when_it_says_what_the_papers_difference_says(verdict, paper,
                                                                       expected):
    assert agreement(verdict, paper, margin=3.0) == expected


def _runs(gains: dict[str, list[float]]) -> pd.DataFrame:
    """regression at 50 on car 1%, and each other method ahead of it by its gains."""
    rows = []
    for method, by_seed in {"regression": [0.0] * 6, **gains}.items():
        for seed, gain in enumerate(by_seed):
            acc = 50.0 + gain
            rows.append(dict(method=method, seed=seed, label_seed=seed, category="car",
                             labels=1.0, views=10, lam="", test_acc30=acc,
                             test_mederr=100 - acc, cell=f"{method}{seed}"))
    return pd.DataFrame(rows)


def test_only_contrasts_of_two_published_methods_are_set_beside_the_paper():
    frame = _runs({"ours": [-8.0, -9.0, -8.5, -9.5, -8.2, -8.8],
                   "fixmatch": [20.0, 21.0, 19.5, 20.5, 20.2, 19.8]})
    found = paper_rows(verdict_rows(frame, questions=[Question()]), frame, 1.0,
                       {"planned": 3.0})
    assert [(r["b"], r["a"]) for r in found] == [("ours", "regression")]
    (row,) = found
    assert row["paper"] == pytest.approx(62.4 - 45.1)
    assert row["verdict"] == "A ahead" and row["agreement"] == DISAGREES
    summary = paper_summary(found, 1.0)
    assert summary.startswith("against the paper's Tables 1-2 at 1%: 0 agree, 1 disagree")
    assert "ours − regression, car: A ahead here, +17.3 in the paper" in summary


def test_each_paper_difference_counts_once_the_variant_it_did_not_run_is_named():
    # ours and regression, each plain and augmented: two contrasts of ours - regression,
    # one number in the paper. The plain one answers for it; the augmented one is shown
    plain = _runs({"ours": [8.0, 9.0, 8.5, 9.5, 8.2, 8.8]}).assign(augment="none")
    light = _runs({"ours": [-8.0, -9.0, -8.5, -9.5, -8.2, -8.8]}).assign(
        augment="light", cell=lambda f: f.cell + "light")
    frame = pd.concat([plain, light], ignore_index=True)
    found = paper_rows(verdict_rows(frame, questions=[Question()]), frame, 1.0,
                       {"planned": 3.0})
    pairs = {(r["b"], r["a"]): r for r in found}
    assert pairs[("ours [augment=none]", "regression [augment=none]")]["counted"]
    assert not pairs[("ours [augment=light]", "regression [augment=light]")]["counted"]
    summary = paper_summary(found, 1.0)
    assert "1 agree, 0 disagree, 0 undecided of the 1 distinct paper differences" in summary
    assert "1 contrasts of variants the paper did not run not counted" in summary


def test_same_labels_sets_each_contrast_beside_the_paper_at_its_own_percent():
    from bench.verdicts.paper_check import paper_table
    from bench.verdicts.questions import SAME_LABELS

    one = _runs({"ours": [8.0, 9.0, 8.5, 9.5, 8.2, 8.8]})
    ten = _runs({"ours": [-8.0, -9.0, -8.5, -9.5, -8.2, -8.8]}).assign(
        labels=10.0, cell=lambda f: f.cell + "ten")
    frame = pd.concat([one, ten], ignore_index=True)
    found = paper_rows(verdict_rows(frame, questions=[Question()]), frame, SAME_LABELS,
                       {"planned": 3.0})
    by_labels = {r["labels"]: r for r in found}
    assert by_labels[1.0]["paper"] == pytest.approx(62.4 - 45.1)  # Table 1, car 1%
    assert by_labels[10.0]["paper"] == pytest.approx(
        published_acc30("ours", 10, "car") - published_acc30("regression", 10, "car"))
    assert all(r["counted"] for r in found)  # two paper numbers, not one and a variant
    summary = paper_summary(found, SAME_LABELS)
    assert summary.startswith("against the paper's Tables 1-2 at each contrast's label "
                              "percent: 1 agree, 1 disagree, 0 undecided of the 2 distinct")
    assert "ours − regression, car 10%: A ahead here" in summary
    header, _, *body = paper_table(found, SAME_LABELS).splitlines()
    assert "Labels (%)" in header and {line.split(" | ")[2] for line in body} == {"1", "10"}


def test_a_sweep_file_names_a_label_percent_the_paper_has(tmp_path):
    path = tmp_path / "mine.toml"
    grid = '[[grid]]\nmethod = ["ours"]\nlabels = [1]\ncategory = ["car"]\n'
    path.write_text(grid)
    assert paper_labels(str(path)) is None
    path.write_text("paper_labels = 1\n" + grid)
    assert paper_labels(str(path)) == 1.0
    path.write_text('paper_labels = "same"\n' + grid)
    assert paper_labels(str(path)) == "same"
    for value in ("3", "true", '"1"', '"Same"'):
        path.write_text(f"paper_labels = {value}\n" + grid)
        with pytest.raises(ConfigError, match="paper_labels is one of the paper's"):
            paper_labels(str(path))


def test_a_contrast_of_too_few_pairs_for_an_interval_still_gets_its_row():
    from bench.verdicts.paper_check import paper_table

    found = [{"b": "ours", "a": "regression", "category": "car", "mean": 4.0, "ci": None,
              "verdict": "undecided: n < 5", "paper": 17.3, "agreement": OPEN, "counted": True},
             {"b": "ours", "a": "mean_teacher", "category": "car", "mean": None, "ci": None,
              "verdict": "undecided: n < 5", "paper": 53.9, "agreement": OPEN, "counted": True}]
    body = paper_table(found, 1.0).splitlines()[2:]
    assert body == ["| ours − regression | car | +4.0 | undecided: n < 5 | +17.3 | "
                    "undecided here |",
                    "| ours − mean_teacher | car | – | undecided: n < 5 | +53.9 | "
                    "undecided here |"]
