"""Exact power of the paired t-test and of the paired TOST, and the pairs each needs (pure).

statsmodels' TTestPower and scipy's noncentral t both return NaN at ordinary inputs
(a few pairs, a level of 1e-4 and a large standardised difference: the noncentral t's
series loses its terms), so neither can plan seeds. Here the power is one integral over
the sample SD instead: with ``s = S / sd`` (S the pairs' sample SD), ``df s^2`` is
chi-squared with ``df = n - 1`` degrees of freedom independently of the mean, and given
``s`` the rejection region is an interval of the standardised mean, whose normal
probability is closed-form. The integrand is smooth except where that probability steps
from 1 to 0 (over a width of about 1 / critical value in s), so Gauss-Legendre pieces
with edges around each step integrate it to well under 1e-6, far tails included, in one
vectorised call.
"""

import functools
import math

import numpy as np
from scipy import special, stats

_NODES, _WEIGHTS = np.polynomial.legendre.leggauss(48)
_TAIL = 1e-15  # the chi-squared mass left out at each end
_STEP_WIDTHS = (-12.0, -3.0, 0.0, 3.0, 12.0)  # piece edges around a step, in 1 / critical


@functools.cache
def _sd_range(df: int) -> tuple[float, float]:
    """The range of s = sqrt(chi2(df) / df) but for _TAIL at each end."""
    return (math.sqrt(stats.chi2.ppf(_TAIL, df) / df),
            math.sqrt(stats.chi2.isf(_TAIL, df) / df))


@functools.cache
def _critical(level: float, df: int) -> float:
    """The t quantile a one-sided test at ``level`` rejects beyond."""
    return float(stats.t.isf(level, df))


def _over_sd(function, df: int, steps: tuple = (), critical: float = 1.0,
             top: float = math.inf) -> float:
    """E[function(s)] over s = sqrt(chi2(df) / df), ``function`` vectorised, stepping at
    each of ``steps`` (a width of about 1 / critical), zero above ``top``."""
    low, high = _sd_range(df)
    high = min(top, high)
    if high <= low:
        return 0.0
    edges = {low, high} | {step + width / critical for step in steps
                           for width in _STEP_WIDTHS}
    edges = np.array(sorted(e for e in edges if low <= e <= high))
    middle, half = (edges[1:] + edges[:-1]) / 2, (edges[1:] - edges[:-1]) / 2
    s = middle[:, None] + half[:, None] * _NODES[None, :]
    x = s * math.sqrt(df)  # chi with df degrees of freedom, its density in closed form
    density = np.exp((df - 1) * np.log(x) - x * x / 2 - (df / 2 - 1) * math.log(2)
                     - special.gammaln(df / 2)) * math.sqrt(df)
    value = float(np.sum(half[:, None] * _WEIGHTS[None, :] * density * function(s)))
    return min(1.0, max(0.0, value))


def t_power(effect: float, n: int, level: float, alternative: str = "two-sided") -> float:
    """The power of the one-sample (paired) t-test of n values at ``level`` when the true
    mean is ``effect`` standard deviations: P(T > c) (+ P(T < -c) two-sided), T the
    noncentral t with n - 1 degrees of freedom and noncentrality effect * sqrt(n)."""
    if n < 2:
        return math.nan
    df = n - 1
    shift = effect * math.sqrt(n)
    if alternative == "two-sided":
        critical = _critical(level / 2, df)
        return _over_sd(lambda s: special.ndtr(shift - critical * s)
                        + special.ndtr(-shift - critical * s), df,
                        (abs(shift) / critical,), critical)
    if alternative == "larger":
        critical = _critical(level, df)
        return _over_sd(lambda s: special.ndtr(shift - critical * s), df,
                        (shift / critical,), critical)
    raise ValueError(f"alternative is 'two-sided' or 'larger', got {alternative!r}")


def tost_power(margin: float, n: int, level: float, true: float = 0.0) -> float:
    """The power of the paired TOST (each one-sided test at ``level``) to show the mean
    inside ±margin, both margin and the true mean ``true`` in standard deviations: given
    s, it rejects when the standardised mean lies within (lower + c s, upper - c s)."""
    if n < 2:
        return math.nan
    df = n - 1
    critical = _critical(level, df)
    upper, lower = (margin - true) * math.sqrt(n), (-margin - true) * math.sqrt(n)
    widest = (upper - lower) / (2 * critical)  # s above it: the region is empty
    return _over_sd(lambda s: np.maximum(0.0, special.ndtr(upper - critical * s)
                                         - special.ndtr(lower + critical * s)), df,
                    (upper / critical, -lower / critical), critical, widest)


def fewest_pairs(power_of, target: float, most: int, guess: int = 2) -> int:
    """The smallest n in [2, most] with power_of(n) >= target (the power grows with n);
    ``most`` when none is enough. The search gallops from ``guess``, then bisects, so a
    good guess costs two or three evaluations."""
    guess, step = min(max(2, guess), most), 1
    if power_of(guess) >= target:  # down: low is not enough (1 stands for "not enough")
        high = guess
        while high - step >= 2 and power_of(high - step) >= target:
            high, step = high - step, 2 * step
        low = high - step if high - step >= 2 else 1
    else:  # up: high is enough, or the most pairs none of which is
        low = guess
        while True:
            high = min(low + step, most)
            if power_of(high) >= target:
                break
            if high == most:
                return most
            low, step = high, 2 * step
    while high - low > 1:
        middle = (low + high) // 2
        low, high = (low, middle) if power_of(middle) >= target else (middle, high)
    return high


def pairs_for_t(effect: float, level: float, target: float, most: int) -> int:
    """The fewest pairs whose two-sided t-test at ``level`` has power ``target`` at a true
    difference of ``effect`` SDs, searched from the normal approximation's count."""
    normal = ((special.ndtri(1 - level / 2) + special.ndtri(target)) / effect) ** 2
    return fewest_pairs(lambda n: t_power(effect, n, level), target, most,
                        math.ceil(normal))


def pairs_for_tost(margin: float, level: float, target: float, most: int) -> int:
    """The fewest pairs whose TOST at ``level`` shows equivalence within ±margin SDs with
    probability ``target`` at a true difference of 0."""
    normal = ((special.ndtri(1 - level) + special.ndtri((1 + target) / 2)) / margin) ** 2
    return fewest_pairs(lambda n: tost_power(margin, n, level), target, most,
                        math.ceil(normal))


def monte_carlo_power(test: str, difference: float, sd: float, n: int, level: float,
                      draws: int, seed: int = 0, margin: float = 0.0) -> float:
    """The rejection rate of the paired t-test (``test`` "two-sided" or "larger") or of
    the TOST within ±margin ("tost") over ``draws`` simulated samples of n normal
    differences: the check of the integrals above."""
    rng = np.random.default_rng(seed)
    values = rng.normal(difference, sd, size=(draws, n))
    mean, error = values.mean(axis=1), values.std(axis=1, ddof=1) / math.sqrt(n)
    if test == "two-sided":
        return float(np.mean(np.abs(mean / error) > stats.t.isf(level / 2, n - 1)))
    critical = stats.t.isf(level, n - 1)
    if test == "larger":
        return float(np.mean(mean / error > critical))
    return float(np.mean(((mean + margin) / error > critical)
                         & ((mean - margin) / error < -critical)))
