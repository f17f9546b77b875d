"""Uncertainty over seeds: t intervals, paired differences and their tests (pure).

The seed fixes the labelled subset, so two methods run with the same seed saw the same
labels; comparing them seed by seed (paired) removes that share of the variance.
"""

from __future__ import annotations

import functools
import math

import numpy as np
from scipy import stats

LEVEL = 0.95  # confidence level of every interval
ALPHA = 0.05  # significance level of every test
# Below 5 pairs the signed-rank test is not reported. Even at 5 its smallest exact
# two-sided p is 2/2^5 = 0.0625, so it needs 6 pairs to reach 0.05.
WILCOXON_MIN_N = 5
# Below 5 pairs no contrast gets a verdict word: its variance has too few degrees of
# freedom to trust (three near-equal differences give a tiny spread and p).
VERDICT_MIN_N = 5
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


def paired(a, b, wilcoxon: bool = True) -> dict:
    """``b - a`` over matched seeds: mean, 95% t interval, paired t-test and Wilcoxon
    signed-rank p-values (None where n is too small for the test to say anything: under
    T_MIN_N pairs for the interval and the t-test, under WILCOXON_MIN_N for Wilcoxon;
    None too without ``wilcoxon``, the slow part a look's decisions do not read)."""
    diff = np.asarray(b, dtype=np.float64) - np.asarray(a, dtype=np.float64)
    n = int(diff.size)
    result = {"n": n, "mean": float(diff.mean()) if n else None, "ci": None, "p_t": None,
              "p_wilcoxon": None, "sem": None, "sd": None}
    if n >= T_MIN_N:
        result["ci"] = list(t_interval(diff))
        result["sem"] = float(stats.sem(diff))
        result["sd"] = float(diff.std(ddof=1))
        if np.ptp(diff) == 0:  # every seed moved by the same amount: no spread to test
            result["p_t"] = 1.0 if diff[0] == 0 else 0.0
        else:
            result["p_t"] = float(stats.ttest_rel(b, a).pvalue)
    if wilcoxon and n >= WILCOXON_MIN_N:
        result["p_wilcoxon"] = (1.0 if np.all(diff == 0) else
                                float(stats.wilcoxon(diff).pvalue))
    return result


def with_test_models(differences: list, level: float = LEVEL) -> list[float] | None:
    """The interval for a mean paired difference that also covers the sampling of the
    fixed test split: ``differences`` holds, per seed, the difference b - a on each test
    model (the same models, in the same order, for every seed); see sample_with_models.
    t quantile with n - 1 degrees of freedom. None under T_MIN_N seeds."""
    estimate = sample_with_models(differences)
    if estimate is None:
        return None
    half = stats.t.ppf(0.5 + level / 2, estimate["n"] - 1) * estimate["sem"]
    return [estimate["mean"] - half, estimate["mean"] + half]


def sample_with_models(values: list) -> dict | None:
    """A mean over seeds x test models (``values``: per seed, one number per test model,
    the same models in the same order) as welch() takes it. Its standard error adds the
    seeds' share (the variance over seeds of each seed's mean, over the number of seeds)
    to the test split's (the variance over test models of each model's mean over seeds,
    over the number of models), the latter because every seed is scored on the same
    models. None under T_MIN_N seeds or two models."""
    table = np.asarray(values, dtype=np.float64)  # seeds x test models
    if table.ndim != 2 or table.shape[0] < T_MIN_N or table.shape[1] < 2:
        return None
    seeds, models = table.shape
    error = math.sqrt(table.mean(axis=1).var(ddof=1) / seeds
                      + table.mean(axis=0).var(ddof=1) / models)
    return {"n": seeds, "mean": float(table.mean()), "sem": error}


def variance_components(groups: list) -> tuple[float, float]:
    """The between-group and within-group variances of a one-way random-effects model
    (``groups``: one array of values per level of the factor, sizes may differ), by the
    ANOVA (method of moments) estimator for unbalanced designs: the pooled within-group
    mean square, and (MS_between - MS_within) / n0 with n0 = (N - sum n_i^2 / N) / (k - 1)
    the effective group size; the between part clipped at 0."""
    groups = [np.asarray(g, dtype=np.float64) for g in groups]
    sizes = np.array([g.size for g in groups], dtype=np.float64)
    total, levels = sizes.sum(), len(groups)
    grand = np.concatenate(groups).mean()
    within = sum(((g - g.mean()) ** 2).sum() for g in groups) / (total - levels)
    between_square = sum(n * (g.mean() - grand) ** 2 for n, g in zip(sizes, groups,
                                                                       strict=True))
    n0 = (total - (sizes ** 2).sum() / total) / (levels - 1)
    return max(0.0, (between_square / (levels - 1) - within) / n0), float(within)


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


def holm(p_values: list[float | None], alpha: float = ALPHA) -> list[float | None]:
    """Holm's step-down adjustment of a family of p-values (None: not tested, left out of
    the family), by statsmodels. It keeps the chance of any false "p < alpha" in the
    family at alpha."""
    from statsmodels.stats.multitest import multipletests

    tested = [i for i, p in enumerate(p_values) if p is not None]
    adjusted: list[float | None] = [None] * len(p_values)
    if tested:
        corrected = multipletests([p_values[i] for i in tested], alpha=alpha,
                                  method="holm")[1]
        for i, p in zip(tested, corrected, strict=True):
            adjusted[i] = float(p)
    return adjusted


def holm_with_exclusive_pairs(first: list[float], second: list[float]
                              ) -> tuple[list[float], list[float]]:
    """Adjusted p-values of a family of 2K hypotheses that come in K pairs of which at most
    one can be true (a contrast's "no difference" and "outside ±margin" nulls: a true
    difference of 0 lies inside the margin): Holm's step-down with the i-th smallest p
    multiplied not by the 2K - i + 1 hypotheses left but by the most of them that can be
    true when the i - 1 before it are false, K less the pairs already rejected twice
    (Shaffer's rule). Why rejecting where the adjusted p < alpha keeps the chance of any
    false rejection at alpha: at the first true hypothesis rejected, every earlier one was
    false, so the set T of true hypotheses fits the rejections so far and the multiplier
    is at least |T|; that p is the smallest of T's, so the event lies within "the
    smallest p of T is under alpha / |T|", of chance at most alpha (Bonferroni over T).
    One family so covers both verdict words; its first step is alpha / K, as a family of
    the K t-tests alone would have."""
    count = len(first)
    if len(second) != count:
        raise ValueError("the two kinds of hypotheses come in pairs")
    values = [float(p) for p in list(first) + list(second)]
    rejected = [0] * count  # per pair: how many of its two come earlier in the order
    twice, running, adjusted = 0, 0.0, [0.0] * (2 * count)
    for index in sorted(range(2 * count), key=values.__getitem__):
        running = max(running, min(1.0, values[index] * (count - twice)))
        adjusted[index] = running
        rejected[index % count] += 1
        twice += rejected[index % count] == 2
    return adjusted[:count], adjusted[count:]


def tost_paired(a, b, margin: float) -> float | None:
    """The p-value of two one-sided paired t-tests that ``b - a`` lies inside
    (-margin, +margin), by statsmodels (None under T_MIN_N pairs). Small: equivalent."""
    from statsmodels.stats.weightstats import ttost_paired

    diff = np.asarray(b, dtype=np.float64) - np.asarray(a, dtype=np.float64)
    if diff.size < T_MIN_N:
        return None
    if np.ptp(diff) == 0:  # no spread: inside the margin or not, for certain
        return 0.0 if abs(diff[0]) < margin else 1.0
    return float(ttost_paired(np.asarray(b, dtype=np.float64),
                              np.asarray(a, dtype=np.float64), -margin, margin)[0])


@functools.lru_cache(maxsize=4096)  # a look asks twice per contrast: its verdict, its plan
def seeds_needed(sd: float | None, delta: float, alpha: float, power: float = 0.8,
                 most: int = 10_000) -> int | None:
    """How many pairs a two-sided paired t-test at level ``alpha`` needs to find a true
    difference of ``delta`` with probability ``power``, given the paired differences'
    standard deviation ``sd`` (the exact power of bench/verdicts/power.py). None without a
    spread to plan from; ``most`` stands for "more than that"."""
    from bench.verdicts.power import pairs_for_t

    return _fewest_pairs(sd, delta, most, lambda effect: pairs_for_t(effect, alpha, power,
                                                                     most))


@functools.lru_cache(maxsize=4096)
def pairs_for_equivalence(sd: float | None, margin: float, alpha: float,
                          power: float = 0.8, most: int = 10_000) -> int | None:
    """How many pairs the paired TOST at level ``alpha`` (each one-sided test at alpha)
    needs to show equivalence within ±``margin`` with probability ``power`` when the true
    difference is 0 (the exact power of the two tests together, bench/verdicts/power.py)."""
    from bench.verdicts.power import pairs_for_tost

    return _fewest_pairs(sd, margin, most, lambda effect: pairs_for_tost(effect, alpha,
                                                                         power, most))


def _fewest_pairs(sd, delta, most, pairs_at) -> int | None:
    if sd is None or not math.isfinite(sd) or delta <= 0:
        return None
    if sd == 0:
        return 2
    return pairs_at(delta / sd)


def fmt_p(p: float | None, n: int, minimum: int = T_MIN_N, alpha: float | None = None) -> str:
    """A p-value to three decimals; ``alpha`` given, one that rounds to alpha's digits says
    which side of it it lies (0.049 and 0.051 both print near 0.05)."""
    if p is None:
        return f"n too small ({n} < {minimum})"
    text = "< 0.001" if p < 0.001 else f"{p:.3f}"
    if alpha is not None and abs(p - alpha) < 0.0025:
        text += f" ({'<' if p < alpha else '≥'} {alpha:g}, within rounding)"
    return text
