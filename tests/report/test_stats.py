"""Intervals, paired tests, Holm, the verdict rule and the bold it allows, paired spread."""

from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from scipy import stats as scipy_stats

from bench.report.contrast_tables import paired_table, transfer_table, verdict_table
from bench.report.tables import markdown_table
from bench.verdicts import stats
from bench.verdicts.rule import verdict_rows
from tests.conftest import GOLDEN
from tests.report_data import two_methods


def test_t_interval_by_hand():
    low, high = stats.t_interval([1.0, 2.0, 3.0])
    half = 4.302652729911275 * 1.0 / np.sqrt(3)  # t(0.975, 2) * s / sqrt(n)
    assert np.isclose(low, 2 - half) and np.isclose(high, 2 + half)
    assert np.isnan(stats.t_interval([5.0])[0])


def test_paired_matches_scipy_and_refuses_wilcoxon_below_five_pairs():
    rng = np.random.default_rng(1)
    a = rng.normal(50, 5, 6)
    b = a + rng.normal(2, 1, 6)
    result = stats.paired(a, b)
    assert np.isclose(result["mean"], (b - a).mean())
    assert np.isclose(result["p_t"], scipy_stats.ttest_rel(b, a).pvalue)
    assert np.isclose(result["p_wilcoxon"], scipy_stats.wilcoxon(b - a).pvalue)
    low, high = result["ci"]
    assert low < result["mean"] < high
    small = stats.paired(a[:4], b[:4])
    assert small["p_wilcoxon"] is None and small["p_t"] is not None
    assert stats.fmt_p(None, 4, stats.WILCOXON_MIN_N) == "n too small (4 < 5)"
    assert stats.paired(a[:1], b[:1])["p_t"] is None  # one pair: no test at all


def test_two_near_equal_pairs_are_not_called_certain():
    # Two seeds that moved by +2.00 and +2.01: the t-test alone would say p < 0.01.
    assert scipy_stats.ttest_rel([52.0, 62.01], [50.0, 60.0]).pvalue < 0.01
    two = stats.paired([50.0, 60.0], [52.0, 62.01])
    assert two["mean"] == pytest.approx(2.005)
    assert two["p_t"] is None and two["ci"] is None and two["p_wilcoxon"] is None
    assert stats.fmt_p(two["p_t"], two["n"]) == "n too small (2 < 3)"
    assert stats.paired([50.0, 60.0, 70.0], [52.0, 62.1, 71.9])["p_t"] is not None


def test_holm_by_hand_keeps_order_and_skips_untested():
    # sorted 0.01, 0.02, 0.04 (m = 3): 3 x 0.01, max(0.03, 2 x 0.02), max(0.04, 1 x 0.04)
    assert stats.holm([0.04, None, 0.01, 0.02]) == pytest.approx([0.04, None, 0.03, 0.04])
    assert stats.holm([0.5, 0.9]) == [1.0, 1.0]  # capped at 1
    assert stats.holm([]) == [] and stats.holm([None]) == [None]


def test_one_family_of_t_and_tost_hypotheses_by_hand():
    # pairs (t1, e1), (t2, e2): sorted t1 0.001, e1 0.002, t2 0.03, e2 0.5. Both of pair 1
    # go first at K = 2, so after them at most one hypothesis can be true: t2 is x 1
    t, e = stats.holm_with_exclusive_pairs([0.001, 0.03], [0.002, 0.5])
    assert t == pytest.approx([0.002, 0.03]) and e == pytest.approx([0.004, 0.5])
    # the same p spread over the pairs: no pair rejected twice before t2, which stays x 2
    t, e = stats.holm_with_exclusive_pairs([0.001, 0.03], [0.5, 0.002])
    assert t == pytest.approx([0.002, 0.06]) and e == pytest.approx([0.5, 0.004])
    # one contrast: its two nulls cannot both be true, so neither is adjusted
    assert stats.holm_with_exclusive_pairs([0.03], [0.04]) == ([0.03], [0.04])
    # never below plain Holm over the t-tests alone at the first step, never above 2K x p
    rng = np.random.default_rng(0)
    for _ in range(50):
        first, second = rng.uniform(0, 0.1, 6).tolist(), rng.uniform(0, 0.1, 6).tolist()
        t, e = stats.holm_with_exclusive_pairs(first, second)
        assert min(t + e) == pytest.approx(min(1.0, 6 * min(first + second)))
        assert all(a <= min(1.0, 12 * p) + 1e-12 for a, p in zip(t + e, first + second,
                                                                  strict=True))
    with pytest.raises(ValueError, match="pairs"):
        stats.holm_with_exclusive_pairs([0.1], [])


def test_pairing_uses_the_seed_not_the_row_order():
    # The same per-seed gain of +1 listed in different orders: paired, it is exact.
    a = pd.DataFrame({"method": "regression", "seed": [0, 1, 2], "test_acc30": [10., 50., 90.]})
    b = pd.DataFrame({"method": "ours", "seed": [2, 0, 1], "test_acc30": [91., 11., 51.]})
    frame = pd.concat([a, b]).assign(category="car", labels=10.0, views=10, lam="auto",
                                     test_mederr=lambda f: 100 - f.test_acc30)
    row = verdict_rows(frame)[0]
    assert row["a"] == "regression" and row["b"] == "ours"
    assert row["test_acc30"]["mean"] == 1.0 and row["test_acc30"]["p_t"] == 0.0


def _bold_table(frame):
    return markdown_table(frame, contrasts=verdict_rows(frame))


def test_only_a_decided_best_is_bold():
    consistent = _bold_table(two_methods([5.0, 6.0, 5.5, 5.2, 5.8]))
    assert "| ours | 10 | **55.5" in consistent
    assert consistent.count("**") == 2  # Acc@30 only, never MedErr
    noisy = _bold_table(two_methods([15.0, -9.0, 6.0, -4.0, 12.0]))  # p well above 0.05
    assert "**" not in noisy
    # three seeds in perfect agreement still decide nothing: under five pairs, no verdict
    assert "**" not in _bold_table(two_methods([5.0, 6.0, 5.5]))
    assert markdown_table(two_methods([5.0, 6.0, 5.5, 5.2, 5.8])).count("**") == 0


def test_paired_table_matches_the_golden_file(golden):  # noqa: F811
    from tests.report_data import report_frame

    golden(GOLDEN / "paired.md", paired_table(verdict_rows(report_frame())))


def _six_arms(gains: dict, seeds: int = 5):
    """Three methods, each without and with augmentation; ``gains[(method, augment)]`` is
    added to a seed-specific base, with a little noise per run."""
    rng = np.random.default_rng(3)
    rows = []
    for seed in range(seeds):
        base = 50 + 5 * seed
        for (method, augment), gain in gains.items():
            acc = base + gain + rng.normal(0, 0.3)
            rows.append(dict(method=method, augment=augment, seed=seed, category="car",
                             labels=1.0, views=10, lam="auto" if method == "ours" else "",
                             test_acc30=acc, test_mederr=100 - acc))
    return pd.DataFrame(rows)


def test_holm_runs_over_the_planned_contrasts_and_the_rest_are_exploratory():
    gains = {("regression", "none"): 0, ("regression", "light"): 10,
             ("mean_teacher", "none"): 12, ("mean_teacher", "light"): 14,
             ("ours", "none"): 5, ("ours", "light"): 20}
    rows = verdict_rows(_six_arms(gains))
    assert len(rows) == 15
    planned = [(r["a"], r["b"]) for r in rows if r["planned"]]
    # within an augmentation arm, every method against every other; and each method's
    # augmentation effect: 3 + 3 + 3
    assert len(planned) == 9
    assert ("regression [augment=none]", "ours [augment=light]") not in planned
    exploratory = [r for r in rows if not r["planned"]]
    assert all(r["test_acc30"]["p_t_holm"] is None and r["test_acc30"]["verdict"] ==
               "exploratory" for r in exploratory)
    family = [[r["test_acc30"][key] for r in rows if r["planned"]] for key in ("p_t", "p_tost")]
    adjusted = stats.holm_with_exclusive_pairs(*family)
    assert [r["test_acc30"]["p_t_holm"] for r in rows if r["planned"]] == adjusted[0]
    assert [r["test_acc30"]["p_tost_holm"] for r in rows if r["planned"]] == adjusted[1]
    by_pair = {(r["a"], r["b"]): r["test_acc30"]["verdict"] for r in rows}
    assert by_pair[("regression [augment=light]", "ours [augment=light]")] == "B ahead"
    assert by_pair[("mean_teacher [augment=none]", "ours [augment=none]")] == "A ahead"
    assert "| ours [augment=light] − regression [augment=light] | car | 1 | 5 |" in \
        verdict_table(verdict_rows(_six_arms(gains)))
    # a method at its own tuned learning rate is still one thing away from another method
    tuned = _six_arms(gains).assign(lr=lambda f: np.where(f.method == "ours", 3e-3, 1e-3))
    assert sum(r["planned"] for r in verdict_rows(tuned)) == 9


def test_bold_needs_the_holm_adjusted_p():
    # ours ahead of regression by a noisy margin whose unadjusted p is under 0.05 while
    # Holm, over the 9 planned contrasts, lifts it above
    def best_is_bold(noise):
        rng = np.random.default_rng(7)
        frame = _six_arms({("regression", "none"): 0, ("regression", "light"): 0,
                           ("mean_teacher", "none"): -20, ("mean_teacher", "light"): -20,
                           ("ours", "none"): 0, ("ours", "light"): 0})
        ours = (frame.method == "ours") & (frame.augment == "light")
        frame.loc[ours, "test_acc30"] += 3 + rng.normal(0, noise, ours.sum())
        rows = {(r["a"], r["b"]): r["test_acc30"] for r in verdict_rows(frame)}
        contrast = rows[("regression [augment=light]", "ours [augment=light]")]
        return contrast, "**" in _bold_table(frame).split("ours | light")[1].split("|")[1]

    clear, bold = best_is_bold(0.5)
    assert clear["p_t_holm"] < 0.05 and bold
    noisy, bold = best_is_bold(3.0)
    assert noisy["p_t"] < 0.05 < noisy["p_t_holm"] and not bold


def test_welch_matches_scipy_on_the_per_seed_differences():
    rng = np.random.default_rng(4)
    first, second = rng.normal(2, 1, 5), rng.normal(5, 3, 8)
    gap = stats.welch(stats.sample(first), stats.sample(second))
    expected = scipy_stats.ttest_ind(second, first, equal_var=False)
    assert gap["mean"] == pytest.approx(second.mean() - first.mean())
    assert gap["p"] == pytest.approx(expected.pvalue)
    low, high = expected.confidence_interval()
    assert gap["ci"] == pytest.approx([low, high])
    assert stats.welch(stats.sample([1, 2]), stats.sample(first)) is None
    # a paired difference is a sample of differences, in the same form
    differences = stats.paired(np.zeros(5), first)
    assert {k: differences[k] for k in ("n", "mean", "sem")} == pytest.approx(
        stats.sample(first))


def test_each_arm_on_two_datasets_gets_the_gap_between_them():
    from bench.report.contrast_tables import dataset_gap_table

    same = {("regression", "none"): 0, ("regression", "light"): 10,
            ("mean_teacher", "none"): 12, ("mean_teacher", "light"): 14,
            ("ours", "none"): 5, ("ours", "light"): 20}
    procedural = _six_arms(same).assign(category="car@procedural")
    real = _six_arms({**same, ("mean_teacher", "light"): 8}).assign(category="car@real")
    # and a full-supervision reference of one arm, whose settings vary in the report only
    full = [frame[(frame.method == "regression") & (frame.augment == "light")].assign(
        labels=100.0) for frame in (procedural, real)]
    lines = dataset_gap_table(pd.concat([procedural, real, *full])).strip().splitlines()
    assert len(lines) == 2 + 1 + 6  # each arm once
    assert lines[2].startswith("| regression | car | 100 | procedural, real | ")
    row = {line.split(" | ")[0].lstrip("| "): line.split(" | ") for line in lines[2:]}
    teacher = row["mean_teacher [augment=light]"]
    assert teacher[1:4] == ["car", "1", "procedural, real"]
    # the same seeds and noise on both: the gap is the −6 put in, Welch's over the seeds
    arm = procedural[(procedural.method == "mean_teacher") & (procedural.augment == "light")]
    expected = scipy_stats.ttest_ind(arm.test_acc30 - 6, arm.test_acc30, equal_var=False)
    low, high = expected.confidence_interval()
    assert teacher[6] == f"-6.0 [{low:+.1f}, {high:+.1f}]"
    assert row["ours [augment=light]"][6].startswith("+0.0 [")
    assert dataset_gap_table(procedural) is None  # one dataset


def test_a_contrast_on_two_datasets_says_whether_its_verdict_carries_over():
    same = {("regression", "none"): 0, ("regression", "light"): 10,
            ("mean_teacher", "none"): 12, ("mean_teacher", "light"): 14,
            ("ours", "none"): 5, ("ours", "light"): 20}
    other = {**same, ("ours", "none"): 18, ("mean_teacher", "light"): 20.2}
    frame = pd.concat([_six_arms(same).assign(category="car@procedural"),
                       _six_arms(other).assign(category="car@real")])
    lines = transfer_table(verdict_rows(frame)).strip().splitlines()
    assert len(lines) == 2 + 9  # every planned contrast, once
    row = {line.split(" | ")[0].lstrip("| "): line for line in lines[2:]}
    # ours over regression with augmentation holds on both, by the same amount
    assert row["ours [augment=light] − regression [augment=light]"].endswith(
        "| yes (B ahead) |")
    assert "B ahead | +0.0 [" in row["ours [augment=light] − regression [augment=light]"]
    # unaugmented, Mean Teacher beats ours on one dataset and loses on the other
    assert row["ours [augment=none] − mean_teacher [augment=none]"].endswith("| reversed |")
    # with augmentation ours beats Mean Teacher on procedural (+6) and is equivalent to it
    # on real (+0, well inside ±3 at this noise): decided both times, differently
    assert row["ours [augment=light] − mean_teacher [augment=light]"].endswith(
        "equivalent within ±3 | -6.2 [-7.1, -5.3] | < 0.001 | differs |")
    assert transfer_table(verdict_rows(_six_arms(same))) is None  # one dataset


@pytest.mark.parametrize("label_effect, init_noise, share", [(10.0, 0.5, (0.9, 1.0)),
                                                            (0.0, 5.0, (0.0, 0.3))])
def test_the_spread_splits_into_the_labelled_set_and_the_initialisation(
        label_effect, init_noise, share):
    from bench.report.contrast_tables import spread_rows
    from bench.report.tables import per_seed_table

    rng = np.random.default_rng(0)
    rows = []
    for label_seed in range(10):
        offset = label_effect * rng.normal()
        for seed in range(6):
            for method, gain in (("regression", 0.0), ("ours", 5.0)):
                acc = 60 + gain + offset + init_noise * rng.normal()
                rows.append(dict(method=method, label_seed=label_seed, seed=seed,
                                 category="car", labels=1.0, views=10, lam="",
                                 test_acc30=acc, test_mederr=100 - acc))
    frame = pd.DataFrame(rows)
    spread = spread_rows(frame)
    assert [(r["arm"], r["label_seeds"], r["seeds"]) for r in spread] == [
        ("regression", 10, 6), ("ours", 10, 6)]
    assert all(share[0] <= r["labelled_set_share"] <= share[1] for r in spread)
    # pairs share both seeds: 60 of them, and the per-seed table names each
    assert verdict_rows(frame)[0]["test_acc30"]["n"] == 60
    assert "| labels 1, seed 0 |" in per_seed_table(frame).splitlines()[0] + "|"


def test_with_many_arms_every_two_methods_under_the_same_settings_are_still_compared():
    gains = {(method, augment): 0.0 for method in ("regression", "mean_teacher", "ours")
             for augment in ("none", "light", "other")}
    pairs = {(r["a"], r["b"]): r["planned"] for r in verdict_rows(_six_arms(gains))}
    for augment in ("none", "light", "other"):  # 9 arms: more than every pair is listed for
        assert pairs[(f"mean_teacher [augment={augment}]", f"ours [augment={augment}]")]
    assert ("mean_teacher [augment=light]", "ours [augment=other]") not in pairs


def test_the_test_models_widen_an_interval_only_by_their_own_spread():
    rng = np.random.default_rng(3)
    per_seed = rng.normal(5.0, 2.0, size=5)
    flat = np.repeat(per_seed[:, None], 12, axis=1)  # every model moved alike
    assert stats.with_test_models(flat) == pytest.approx(list(stats.t_interval(per_seed)))
    varied = flat + rng.normal(0.0, 10.0, size=12)  # the same models in every seed
    low, high = stats.with_test_models(varied)
    seed_low, seed_high = stats.t_interval(varied.mean(axis=1))
    assert low < seed_low and high > seed_high  # wider: the test split is a sample too
    assert stats.with_test_models(flat[:2]) is None  # under three seeds: nothing


def test_a_verdict_needs_the_gap_beyond_the_test_splits_noise_too():
    from bench.verdicts.rule import Question, verdict

    ahead = {"planned": True, "p_t_holm": 0.01, "mean": 4.0, "n": 8, "sd": 2.0}
    assert verdict(ahead, Question(), family=3) == "B ahead"
    assert verdict({**ahead, "ci_test": [0.5, 7.5]}, Question(), 3) == "B ahead"
    assert verdict({**ahead, "ci_test": [-1.0, 9.0]}, Question(), 3).startswith("undecided")
    assert verdict({**ahead, "n": 4}, Question(), 3).startswith("undecided: n < 5")


def test_the_report_pairs_each_test_model_across_arms(tmp_path):
    from bench.report.records import with_angle_errors
    from tests.report_data import report_frame

    frame = report_frame()
    models = [f"car-{i:05d}" for i in range(6)]

    class Store:  # ours is right on every model; regression misses on models 0-2
        def download_artifacts(self, run_id, artifact, folder):
            wrong = 90.0 if run_id.startswith("regression") else 0.0
            error = [wrong if i < 3 else 0.0 for i in range(6)]
            path = Path(folder) / artifact
            pd.DataFrame({"model_id": models, "gt_azimuth": 0.0, "gt_elevation": 5.0,
                          "pred_azimuth": error, "pred_elevation": 5.0, "error_deg": error}
                         ).to_csv(path, index=False)
            return str(path)

    frame = with_angle_errors(Store(), frame)
    regression = frame[frame.method == "regression"].test_acc30_by_model.iloc[0]
    assert regression == {m: (0.0 if i < 3 else 100.0) for i, m in enumerate(models)}
    rows = [r for r in verdict_rows(frame) if r["category"] == "car" and r["labels"] == 10]
    (row,) = [r for r in rows if {r["a"], r["b"]} == {"regression", "ours"}]
    assert row["test_acc30"]["ci_test"] is not None
    assert "95% CI with the test models" in verdict_table(verdict_rows(frame))


def test_a_learning_rate_that_varies_is_an_arm_with_the_default_first():
    from bench.report.tables import markdown_table
    from bench.verdicts.arms import arm_labels
    from tests.report_data import report_frame

    frame = report_frame()
    tuned = frame[frame.method == "regression"].assign(lr=3e-3, cell=lambda f: f.cell + "t")
    frame = pd.concat([frame.assign(lr=1e-3), tuned], ignore_index=True)
    assert set(arm_labels(frame)) == {"regression [lr=0.001]", "regression [lr=0.003]",
                                      "ours [lr=0.001]"}
    rows = [line for line in markdown_table(frame).splitlines() if "| regression" in line]
    assert [line.split("|")[3].strip() for line in rows[:2]] == ["0.001", "0.003"]
