"""`bench plan`: the pairs each planned contrast needs, against statsmodels and against a
simulation of the tests themselves, and the cost of the seeds still to run."""

import json
import math

import numpy as np
import pandas as pd
import pytest
from scipy import stats as scipy_stats
from statsmodels.stats.power import TTestPower

from bench.report import records
from bench.verdicts import stats
from tests.report_data import report_records


def _tost_power(sd, margin, alpha, n, sims=20_000, seed=0):
    """The share of simulated paired samples (true difference 0) on which both one-sided
    tests reject at ``alpha``: the TOST's power, by Monte Carlo, vectorised."""
    draws = np.random.default_rng(seed).normal(0.0, sd, size=(sims, n))
    mean, error = draws.mean(axis=1), draws.std(axis=1, ddof=1) / math.sqrt(n)
    critical = scipy_stats.t.ppf(1 - alpha, n - 1)
    return float(np.mean(((mean + margin) / error > critical)
                         & ((mean - margin) / error < -critical)))


@pytest.mark.parametrize("sd,margin,alpha", [(6.0, 3.0, 0.05), (10.0, 3.0, 0.05 / 6)])
def test_the_pairs_for_equivalence_give_the_power_they_promise(sd, margin, alpha):
    n = stats.pairs_for_equivalence(sd, margin, alpha)
    # Monte Carlo error of a share near 0.8 from 20000 draws: about 0.003
    assert _tost_power(sd, margin, alpha, n) >= 0.8 - 0.01
    # the bound is close: one pair fewer is near or under the promise
    assert _tost_power(sd, margin, alpha, n - 1) < 0.8 + 0.03
    assert stats.pairs_for_equivalence(None, margin, alpha) is None


def _sweep(gains, wall_s):
    rows = []
    for seed, gain in enumerate(gains):
        for method, acc in (("regression", 60.0), ("ours", 60.0 + gain)):
            rows.append(dict(method=method, seed=seed, category="car", labels=1.0, views=10,
                             test_acc30=acc, test_mederr=100 - acc, cell=f"{method}{seed}",
                             run_id=f"{method}{seed}", profile="smoke", dataset_hash="ab",
                             git_commit="x", wall_s=wall_s[method], steps=10.0, lr_cuts=0.0,
                             stopped_by="step_cap", stopping_rule="r", start_time=seed))
    return report_records(pd.DataFrame(rows))


def test_plan_from_records_matches_statsmodels_and_prices_the_missing_seeds(tmp_path, capsys):
    from bench.cli import main

    gains = [12.0, -9.0, 4.0, -3.0, 8.0, -6.0]
    folder = tmp_path / "data" / "ci"
    records.write(_sweep(gains, {"regression": 600.0, "ours": 1200.0}), folder)
    assert main(["plan", "ci", "--from", str(folder), "--max-seeds", "200", "--json"]) == 0
    plan = json.loads(capsys.readouterr().out)
    (row,) = plan["contrasts"]
    sd = float(np.std(gains, ddof=1))
    assert row["n"] == 6 and row["sd"] == pytest.approx(sd)
    expected = math.ceil(TTestPower().solve_power(3.0 / sd, power=0.8, alpha=0.05,
                                                  alternative="two-sided"))
    assert row["ahead_pairs"] == expected
    # the cheaper verdict is aimed for; each arm runs the missing seeds once
    target = min(expected, row["equivalent_pairs"])
    assert plan["extra_cells"] == 2 * (target - 6)
    assert plan["core_hours"] == pytest.approx((target - 6) * (600 + 1200) / 3600)


def test_plan_counts_apart_what_the_most_seeds_cannot_decide(tmp_path, capsys):
    from bench.cli import main

    folder = tmp_path / "data" / "ci"
    records.write(_sweep([12.0, -9.0, 4.0, -3.0, 8.0, -6.0], {"regression": 60.0,
                                                                  "ours": 60.0}), folder)
    assert main(["plan", "ci", "--from", str(folder), "--max-seeds", "10"]) == 0
    text = capsys.readouterr().out
    assert "0 more cells" in text and "1 would need more than 10 seeds" in text
    assert "| > 10 (δ = 3) |" in text
    assert main(["plan", "ci", "--from", str(folder), "--max-seeds", "2"]) == 2
    assert "--max-seeds must be at least 5" in capsys.readouterr().err
