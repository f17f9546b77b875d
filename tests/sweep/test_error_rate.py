"""The chance of any false verdict, measured through the engine (tests/sweep/error_rate.py):
under the global null, under a least-favourable mix of true differences at 0, at the
margin and between, and under a heavy-tailed null with collapsed runs, a sweep in rounds
shaped like Table 2 keeps it at α within the Monte Carlo error. The full sizes are slow
(make test-all, CI); the fast test checks the simulation's mechanics on a few."""

import pytest

from bench.verdicts.stats import ALPHA
from tests.sweep import error_rate

NULL, MIXED, EDGES = error_rate.NULL, error_rate.MIXED, error_rate.EDGES
LOOKS = 4


def _within(share: tuple[float, float], level: float) -> bool:
    rate, error = share
    return rate <= level + 2 * error


def _keeps_its_promise(result: dict, kind: str) -> None:
    """No false word of ``kind`` above α over the looks, nor above α/looks at any one look
    (each look spends its share), and a word given at a look stands."""
    assert result["changed"] == 0 and result["report only"][0] == 0.0, result
    assert _within(result[kind], ALPHA), result
    for share in result[f"{kind} by look"]:
        assert _within(share, ALPHA / LOOKS), result


def test_the_simulation_runs_the_sweeps_loop_and_knows_a_false_word():
    # no spread at all: every contrast is decided at look 1 and no arm gets more seeds
    clear = error_rate.simulate(MIXED, 1e-3, 2, seed=0)
    assert clear["arms_run"] == [2 * len(NULL)] and clear["changed"] == 0
    assert clear["any"][0] == 0.0  # every word true: 0, ±10 and 5 apart, all decided
    # a wide spread at the null: the rounds go on, fewer arms each look (the futility cut)
    noisy = error_rate.simulate(NULL, 8.0, 3, seed=1)
    assert len(noisy["arms_run"]) > 1 and noisy["arms_run"] == sorted(noisy["arms_run"],
                                                                      reverse=True)
    row = {"cells_a": ["0|regression[none]|0"], "cells_b": ["0|ours[none]|0"]}
    assert error_rate.false_words("B ahead", row, MIXED, 10.0) == (False, False)
    assert error_rate.false_words("A ahead", row, MIXED, 10.0) == (True, False)
    assert error_rate.false_words("B ahead", row, NULL, 10.0) == (True, False)
    far = {"cells_a": ["0|regression[none]|0"], "cells_b": ["0|fixmatch[light]|0"]}
    assert error_rate.false_words("equivalent within ±10", far, MIXED, 10.0) == (False, True)
    # "ahead, and within ±10" at a true difference of the margin: the second word is false
    assert error_rate.false_words("B ahead", {**far, "also": "within ±10"}, MIXED,
                                  10.0) == (False, True)


@pytest.mark.slow
def test_under_the_global_null_any_false_ahead_stays_at_alpha():
    _keeps_its_promise(error_rate.simulate(NULL, 8.0, 600, seed=10), "ahead")


@pytest.mark.slow
def test_under_a_least_favourable_mix_any_false_word_stays_at_alpha():
    _keeps_its_promise(error_rate.simulate(MIXED, 3.0, 400, seed=20), "any")


@pytest.mark.slow
def test_at_the_margin_false_equivalence_stays_at_each_looks_level():
    result = error_rate.simulate(EDGES, 2.0, 1000, seed=40)
    _keeps_its_promise(result, "equivalent")
    assert result["equivalent"][0] > 0  # the equivalence half is tested, not empty
    assert result["arms_run"][1] < result["arms_run"][0] / 2  # most decided at look 1


@pytest.mark.slow
def test_with_collapsed_runs_in_every_arm_any_false_ahead_stays_at_alpha():
    # 7.5% of runs, in any arm alike, end near chance: heavy-tailed paired differences
    _keeps_its_promise(error_rate.simulate(NULL, 8.0, 400, seed=30, collapses=0.075),
                       "ahead")
