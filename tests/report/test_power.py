"""The exact power of bench/verdicts/power.py: statsmodels' where statsmodels gives a number,
a simulation of the tests where it gives NaN, and plans that are the fewest pairs enough."""

import itertools
import math

import numpy as np
import pytest
from statsmodels.stats.power import TTestPower

from bench.verdicts import power, stats

# the levels the sweeps use: one look, four looks, a family of 39, both
LEVELS = (0.05, 0.05 / 4, 0.05 / 39, 0.05 / 39 / 4)
DRAWS = 40_000  # Monte Carlo error of a share near 0.5: 0.0025; 4 of them: 0.01


def _grid():
    for sd in (1.0, 2.5, 6.0, 8.449, 15.0, 30.0):
        for n in (2, 3, 5, 9, 20, 60):
            for level in LEVELS:
                for delta in (3.0, 10.0):
                    yield sd, n, level, delta


def test_the_t_power_is_statsmodels_wherever_statsmodels_gives_a_number():
    finite = nan = 0
    for sd, n, level, delta in _grid():
        exact = power.t_power(delta / sd, n, level)
        assert 0.0 <= exact <= 1.0
        theirs = TTestPower().power(delta / sd, n, level, alternative="two-sided")
        if math.isfinite(theirs):
            finite += 1
            assert exact == pytest.approx(theirs, abs=1e-6), (sd, n, level, delta)
        else:
            nan += 1
        one_sided = TTestPower().power(delta / sd, n, level, alternative="larger")
        if math.isfinite(one_sided):
            assert power.t_power(delta / sd, n, level, "larger") == pytest.approx(
                one_sided, abs=1e-6)
    assert finite > 200 and nan > 20  # the grid reaches the inputs where statsmodels fails


@pytest.mark.parametrize("sd,n,level,delta", [
    (8.449, 20, 0.05 / 4 / 39, 10.0),  # Table 2's aeroplane spread
    (2.5, 20, 0.05 / 4 / 39, 3.0),
    (2.5, 5, 0.05 / 39, 10.0),
    (1.0, 3, 0.05 / 4 / 39, 10.0)])
def test_where_statsmodels_gives_nan_the_power_is_the_tests_rejection_rate(sd, n, level,
                                                                          delta):
    assert math.isnan(TTestPower().power(delta / sd, n, level, alternative="two-sided"))
    exact = power.t_power(delta / sd, n, level)
    simulated = power.monte_carlo_power("two-sided", delta, sd, n, level, DRAWS, seed=n)
    assert exact == pytest.approx(simulated, abs=4 * math.sqrt(0.25 / DRAWS))
    assert 0.0 < exact < 1.0  # NaN is neither "enough" nor 1


@pytest.mark.parametrize("sd,n,level,true", [
    (6.0, 20, 0.05, 0.0), (6.0, 45, 0.05 / 4, 1.0), (2.5, 9, 0.05 / 39, 0.0),
    (10.0, 60, 0.05 / 6, 2.0), (8.0, 5, 0.05, 0.0)])
def test_the_tost_power_is_the_rejection_rate_of_both_one_sided_tests(sd, n, level, true):
    margin = 3.0
    exact = power.tost_power(margin / sd, n, level, true / sd)
    simulated = power.monte_carlo_power("tost", true, sd, n, level, DRAWS, seed=n,
                                        margin=margin)
    assert exact == pytest.approx(simulated, abs=4 * math.sqrt(0.25 / DRAWS) + 1e-3)
    # the usual bound from each one-sided test's power, P_upper + P_lower - 1, is below it
    upper = power.t_power((margin - true) / sd, n, level, "larger")
    lower = power.t_power((margin + true) / sd, n, level, "larger")
    assert exact >= upper + lower - 1 - 1e-9


def test_the_plans_are_the_fewest_pairs_with_the_power_asked_for():
    for sd, _, level, delta in _grid():
        needed = stats.seeds_needed(sd, delta, level, most=500)
        if needed < 500:
            assert power.t_power(delta / sd, needed, level) >= 0.8
            assert needed == 2 or power.t_power(delta / sd, needed - 1, level) < 0.8
        pairs = stats.pairs_for_equivalence(sd, delta, level, most=500)
        if pairs < 500:
            assert power.tost_power(delta / sd, pairs, level) >= 0.8
            assert pairs == 2 or power.tost_power(delta / sd, pairs - 1, level) < 0.8
    # Table 2's aeroplane ours - regression: the NaN read as "enough" planned 5 pairs
    assert stats.seeds_needed(8.449, 10.0, 0.05 / 4 / 39) > 5
    assert stats.seeds_needed(None, 3.0, 0.05) is None
    assert stats.seeds_needed(0.0, 3.0, 0.05) == 2
    assert stats.seeds_needed(1000.0, 3.0, 0.05, most=50) == 50


def test_fewest_pairs_searches_every_size_it_may_answer():
    for threshold, guess in itertools.product((2, 3, 7, 64, 65, 99, 100), (2, 5, 64, 100)):
        assert power.fewest_pairs(lambda n, t=threshold: float(n >= t), 0.8, 100, guess) \
            == threshold
    assert power.fewest_pairs(lambda n: 0.0, 0.8, 100) == 100


def test_the_power_rejects_what_it_cannot_compute():
    assert math.isnan(power.t_power(1.0, 1, 0.05))
    with pytest.raises(ValueError, match="alternative"):
        power.t_power(1.0, 5, 0.05, "smaller")
    assert power.tost_power(0.01, 2, 1e-4) < 1e-6  # a region only at a spread near 0
    assert np.isclose(power.t_power(0.0, 10, 0.05), 0.05)
