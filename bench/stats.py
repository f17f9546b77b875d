"""Uncertainty over seeds: t intervals, paired differences and their tests (pure).

The seed fixes the labelled subset, so two methods run with the same seed saw the same
labels; comparing them seed by seed (paired) removes that share of the variance.
"""

from __future__ import annotations

import math

import numpy as np
from scipy import stats

LEVEL = 0.95  # confidence level of every interval
ALPHA = 0.05  # significance level of every test
# Below 5 pairs the signed-rank test is not reported. Even at 5 its smallest exact
# two-sided p is 2/2^5 = 0.0625, so it needs 6 pairs to reach 0.05.
WILCOXON_MIN_N = 5
# Below 3 pairs the t-test and its interval are not reported either: with one degree of
# freedom, two near-equal differences give a near-zero spread and so p < 0.001 and a
# narrow interval, which reads as certainty where there are two seeds.
T_MIN_N = 3


def t_interval(values, level: float = LEVEL) -> tuple[float, float]:
    """The t interval for the mean of ``values`` (NaN, NaN with fewer than two)."""
    values = np.asarray(values, dtype=np.float64)
    if values.size < 2:
        return math.nan, math.nan
    half = stats.t.ppf(0.5 + level / 2, values.size - 1) * stats.sem(values)
    return float(values.mean() - half), float(values.mean() + half)


def paired(a, b) -> dict:
    """``b - a`` over matched seeds: mean, 95% t interval, paired t-test and Wilcoxon
    signed-rank p-values (None where n is too small for the test to say anything: under
    T_MIN_N pairs for the interval and the t-test, under WILCOXON_MIN_N for Wilcoxon)."""
    diff = np.asarray(b, dtype=np.float64) - np.asarray(a, dtype=np.float64)
    n = int(diff.size)
    result = {"n": n, "mean": float(diff.mean()) if n else None, "ci": None, "p_t": None,
              "p_wilcoxon": None, "sem": None}
    if n >= T_MIN_N:
        result["ci"] = list(t_interval(diff))
        result["sem"] = float(stats.sem(diff))
        if np.ptp(diff) == 0:  # every seed moved by the same amount: no spread to test
            result["p_t"] = 1.0 if diff[0] == 0 else 0.0
        else:
            result["p_t"] = float(stats.ttest_rel(b, a).pvalue)
    if n >= WILCOXON_MIN_N:
        result["p_wilcoxon"] = (1.0 if np.all(diff == 0) else
                                float(stats.wilcoxon(diff).pvalue))
    return result


def with_test_models(differences: list, level: float = LEVEL) -> list[float] | None:
    """The interval for a mean paired difference that also covers the sampling of the
    fixed test split: ``differences`` holds, per seed, the difference b - a on each test
    model (the same models, in the same order, for every seed). Its standard error adds
    the seeds' share (the variance over seeds of each seed's mean difference, over the
    number of seeds) to the test split's (the variance over test models of each model's
    difference averaged over seeds, over the number of models), the latter because a
    report's every seed is scored on the same models; t quantile with n - 1 degrees of
    freedom. None under T_MIN_N seeds."""
    table = np.asarray(differences, dtype=np.float64)  # seeds x test models
    if table.ndim != 2 or table.shape[0] < T_MIN_N or table.shape[1] < 2:
        return None
    seeds, models = table.shape
    error = math.sqrt(table.mean(axis=1).var(ddof=1) / seeds
                      + table.mean(axis=0).var(ddof=1) / models)
    half = stats.t.ppf(0.5 + level / 2, seeds - 1) * error
    mean = float(table.mean())
    return [float(mean - half), float(mean + half)]


def sample(values) -> dict:
    """One sample's mean, standard error and size, in the form welch() takes (sem None
    under T_MIN_N values)."""
    values = np.asarray(values, dtype=np.float64)
    n = int(values.size)
    return {"n": n, "mean": float(values.mean()) if n else None,
            "sem": float(stats.sem(values)) if n >= T_MIN_N else None}


def welch(first: dict, second: dict, level: float = LEVEL) -> dict | None:
    """``second - first`` for two means from independent samples, each given as paired()
    gives it (mean, sem, n): the difference, its Welch t interval and two-sided p (the
    Welch-Satterthwaite degrees of freedom). None when either has under T_MIN_N values."""
    if first["sem"] is None or second["sem"] is None:
        return None
    difference = second["mean"] - first["mean"]
    var1, var2 = first["sem"] ** 2, second["sem"] ** 2
    error = math.sqrt(var1 + var2)
    if error == 0:
        return {"mean": difference, "ci": [difference, difference],
                "p": 1.0 if difference == 0 else 0.0}
    dof = (var1 + var2) ** 2 / (var1 ** 2 / (first["n"] - 1) + var2 ** 2 / (second["n"] - 1))
    half = stats.t.ppf(0.5 + level / 2, dof) * error
    return {"mean": difference, "ci": [difference - half, difference + half],
            "p": float(2 * stats.t.sf(abs(difference) / error, dof))}


def holm(p_values: list[float | None]) -> list[float | None]:
    """Holm's step-down adjustment of a family of p-values (None: not tested, left out).
    It keeps the chance of any false "p < 0.05" in the family at 5%, where a report
    compares up to 15 pairs of arms per setting."""
    tested = sorted((p, i) for i, p in enumerate(p_values) if p is not None)
    adjusted: list[float | None] = [None] * len(p_values)
    running = 0.0
    for rank, (p, i) in enumerate(tested):
        running = max(running, min(1.0, (len(tested) - rank) * p))
        adjusted[i] = running
    return adjusted


def significant(comparison: dict) -> bool:
    return comparison["p_t"] is not None and comparison["p_t"] < ALPHA


def fmt_p(p: float | None, n: int, minimum: int = T_MIN_N) -> str:
    if p is None:
        return f"n too small ({n} < {minimum})"
    return "< 0.001" if p < 0.001 else f"{p:.3f}"
