"""The answer across categories: aggregate gain and probability of improvement, each with
a stratified bootstrap interval."""

import numpy as np
import pandas as pd
import pytest
from scipy import stats

from bench.verdicts import aggregate
from bench.verdicts.arms import label_column, with_arm_names
from tests.report_data import report_records


def test_the_probability_of_improvement_is_mann_whitneys_u_over_n_m():
    rng = np.random.default_rng(1)
    x, y = rng.integers(0, 5, 7).astype(float), rng.integers(0, 5, 9).astype(float)  # ties
    u = stats.mannwhitneyu(x, y).statistic
    assert aggregate.improvement_probability(x, y) == pytest.approx(u / (7 * 9))
    assert aggregate.improvement_probability(x + 100, y) == 1.0
    # two categories: the mean of the two
    assert aggregate.improvement_probability(x, y, y, x) == pytest.approx(0.5)


def test_the_bootstrap_never_mixes_categories():
    # Each category's runs agree exactly, so a resample within categories cannot move the
    # mean of the means; resampling the pooled runs would.
    flat = [np.full(5, 1.0), np.full(5, 3.0)]
    assert aggregate.interval(aggregate.mean_of_means, flat) == (2.0, 2.0, 2.0)
    rng = np.random.default_rng(2)
    noisy = [rng.normal(0, 1, 20), rng.normal(10, 1, 20)]
    value, low, high = aggregate.interval(aggregate.mean_of_means, noisy)
    assert low < value < high and high - low < 1.5
    pooled = stats.bootstrap([np.concatenate(noisy)], np.mean, method="percentile",
                             rng=np.random.default_rng(0)).confidence_interval
    assert pooled.high - pooled.low > 2 * (high - low)


def test_the_aggregate_is_the_mean_over_categories_of_the_paired_gain():
    runs = with_arm_names(report_records().runs)
    (at_10, at_1) = sorted(aggregate.aggregate_rows(runs, "labels"),
                           key=lambda r: -r["setting"])
    assert (at_10["arm"], at_10["reference"], at_10["categories"]) == ("ours", "regression", 2)
    gains = []
    for category in ("car", "chair"):
        rows = runs[(runs.labels == 10.0) & (runs.category == category)]
        wide = rows.pivot(index="seed", columns="method", values="test_acc30")
        gains.append((wide.ours - wide.regression).mean())
    assert at_10["gain"][0] == pytest.approx(np.mean(gains))
    assert at_10["gain"][1] <= at_10["gain"][0] <= at_10["gain"][2]
    assert at_10["probability"][0] == 1.0  # ours is 10 points up on every run
    # one category alone is no aggregate
    assert aggregate.aggregate_rows(runs[runs.category == "car"], "labels") == []


def test_a_grid_of_model_counts_lines_categories_up_by_count():
    runs = pd.DataFrame({"category": ["car", "car", "chair", "chair"],
                         "labels": [0.39, 0.97, 0.21, 0.53],
                         "labelled_models": [10.0, 25.0, 10.0, 25.0]})
    assert label_column(runs) == ("labelled_models", "Labelled models")
    same = runs.assign(labels=[1.0, 10.0, 1.0, 10.0])
    assert label_column(same) == ("labels", "Labels (%)")
