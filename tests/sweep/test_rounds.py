"""Seeds in rounds (bench sweep --until-decided): the looks keep the family-wise error at α
(by simulation), only undecided arms go on, and a sweep in rounds runs, resumes and
reports its rounds."""

import numpy as np
import pytest
from scipy import stats as scipy_stats

from bench.errors import ConfigError
from bench.report import stats
from bench.sweep import rounds
from tests.helpers import bench

ALPHA, FIRST, STEP, MOST, FAMILY = 0.05, 5, 3, 14, 3
SEQUENCES = 4000  # Monte Carlo error of a share near 0.05: about 0.0034


def _holm(p: np.ndarray) -> np.ndarray:
    """Holm-adjusted p-values of each row (a family), vectorised over the rows (checked
    against the engine's own, statsmodels', in the test below)."""
    order = np.argsort(p, axis=1)
    ranked = np.take_along_axis(p, order, axis=1) * (p.shape[1] - np.arange(p.shape[1]))
    ranked = np.minimum(np.maximum.accumulate(ranked, axis=1), 1.0)
    adjusted = np.empty_like(ranked)
    np.put_along_axis(adjusted, order, ranked, axis=1)
    return adjusted


def _sequential_claims(true_difference: float, margin: float, seed: int) -> np.ndarray:
    """FAMILY paired contrasts looked at after every round as run_in_rounds does (Holm over
    the whole family at α/looks, no verdict under 5 pairs; a decided contrast gets no more
    seeds): per sequence, whether any "ahead" and whether any "equivalent" was claimed."""
    looks = rounds.planned_looks(FIRST, STEP, MOST)
    level = ALPHA / looks
    rng = np.random.default_rng(seed)
    differences = rng.normal(true_difference, 1.0, (SEQUENCES, FAMILY, MOST))
    ahead = np.zeros(SEQUENCES, bool)
    equivalent = np.zeros(SEQUENCES, bool)
    decided = np.zeros((SEQUENCES, FAMILY), bool)
    pairs = np.zeros((SEQUENCES, FAMILY), int)
    for look in range(looks):
        pairs = np.where(decided, pairs, min(FIRST + look * STEP, MOST))
        mask = np.arange(MOST)[None, None, :] < pairs[..., None]
        count = pairs.astype(float)
        mean = np.where(mask, differences, 0).sum(-1) / count
        sd = np.sqrt(np.where(mask, (differences - mean[..., None]) ** 2, 0).sum(-1)
                     / (count - 1))
        error = sd / np.sqrt(count)
        p_t = 2 * scipy_stats.t.sf(np.abs(mean) / error, count - 1)
        p_tost = np.maximum(scipy_stats.t.sf((mean + margin) / error, count - 1),
                            scipy_stats.t.sf((margin - mean) / error, count - 1))
        said_ahead, said_equivalent = _holm(p_t) < level, _holm(p_tost) < level
        ahead |= said_ahead.any(axis=1)
        equivalent |= said_equivalent.any(axis=1)
        decided |= said_ahead | said_equivalent
    return ahead, equivalent


@pytest.mark.parametrize("seed", [0])
def test_looking_after_every_round_keeps_the_family_wise_error_at_alpha(seed):
    p = np.array([[0.01, 0.04, 0.03], [0.5, 0.001, 0.02]])
    for row in range(len(p)):  # the vectorised Holm is the engine's
        np.testing.assert_allclose(_holm(p)[row], stats.holm(list(p[row])))
    # no difference at all: any "ahead" is false
    ahead, _ = _sequential_claims(0.0, margin=0.5, seed=seed)
    monte_carlo = np.sqrt(ALPHA * (1 - ALPHA) / SEQUENCES)
    assert ahead.mean() <= ALPHA + 2 * monte_carlo
    # a difference exactly at the margin: any "equivalent" is false
    _, equivalent = _sequential_claims(0.5, margin=0.5, seed=seed + 1)
    assert equivalent.mean() <= ALPHA + 2 * monte_carlo


def test_the_power_at_delta_is_what_the_plan_promised():
    looks = rounds.planned_looks(FIRST, STEP, MOST)
    sd, delta = 1.0, 1.2
    planned = stats.seeds_needed(sd, delta, ALPHA / looks / FAMILY)
    assert FIRST <= planned <= MOST
    rng = np.random.default_rng(2)
    differences = rng.normal(delta, sd, (SEQUENCES, planned))
    p = scipy_stats.ttest_1samp(differences, 0.0, axis=1).pvalue
    # at the planned pairs, one contrast tested at the plan's level finds δ 80% of the time
    assert (p < ALPHA / looks / FAMILY).mean() >= 0.8 - 2 * np.sqrt(0.16 / SEQUENCES)


def test_only_arms_with_a_contrast_still_open_get_more_seeds():
    arms = {"a0": "A", "a1": "A", "b0": "B", "c0": "C", "d0": "D"}
    rows = [{"verdict": "B ahead", "reachable": True, "cells_a": ["a0", "a1"],
             "cells_b": ["b0"]},
            {"verdict": "undecided", "reachable": True, "cells_a": ["a0"], "cells_b": ["c0"]},
            {"verdict": "undecided", "reachable": False, "cells_a": ["a0"], "cells_b": ["d0"]}]
    assert rounds.open_arms(rows, arms) == {"A", "C"}
    assert rounds.planned_looks(5, 5, 20) == 4 and rounds.planned_looks(5, 3, 14) == 4
    with pytest.raises(ConfigError, match="--until-decided needs 5 <= --seeds"):
        rounds.check_rounds(3, 5, 20)
    with pytest.raises(ConfigError, match="--round must be >= 1"):
        rounds.check_rounds(5, 0, 20)


def test_a_look_decides_on_its_own_rounds_seeds_not_on_later_ones_a_resume_finds():
    from bench.report.plan import plan_rows
    from tests.report_data import steady_then_noisy

    # the three later seeds stand for a round stopped midway, then resumed: the first look
    # must not see them
    records = steady_then_noisy()
    arms = {cell: cell.rstrip("0123456789") for cell in records.runs.cell}
    (at_first_look,) = rounds.look_at(records, 5, 30)
    assert at_first_look["n"] == 5 and at_first_look["verdict"] == "B ahead"
    assert rounds.open_arms([at_first_look], arms) == set()
    (on_every_run,) = plan_rows(records, 30)
    assert on_every_run["n"] == 8 and on_every_run["verdict"].startswith("undecided")
    assert rounds.open_arms([on_every_run], arms) == {"regression", "ours"}


SWEEP = """
about = "regression with and without the shared perturbation, in rounds"

[[grid]]
method = ["regression"]
labels = [50]
category = ["car"]
profile = ["smoke"]
augment = ["none", "light"]

[[question]]
name = "perturbation"
text = "Is regression at smoke scale the same within ±100 with and without it?"
delta = 100.0
margin = 100.0
"""


@pytest.mark.slow
def test_a_sweep_in_rounds_stops_decided_arms_resumes_and_reports_its_rounds(tmp_path,
                                                                            store_env):
    path = tmp_path / "rounds.toml"
    path.write_text(SWEEP)
    args = ("sweep", str(path), "--until-decided", "--max-seeds", "7", "--round", "1",
            "--parallel", "1", "--threads", "1")
    first = bench(*args, env=store_env)
    assert first.returncode == 0, first.stderr[-2000:]
    assert "look 1 of 3, 5 seeds: 1 of 1 contrasts decided; 0 arms go on" in first.stdout
    assert "ran 10, 4 not needed (their arms were decided)" in first.stdout
    again = bench(*args, env=store_env)
    assert again.returncode == 0 and "ran 0" in again.stdout, again.stdout[-2000:]
    out = tmp_path / "reports"
    assert bench("report", "rounds", "--out", out, env=store_env).returncode == 0
    made = (out / "rounds.md").read_text()
    assert "| 0.05 over 3 looks |" in made
    assert "## Rounds" in made and "equivalent within ±100" in made
    # each contrast: its pairs, the rounds they took, and why it got no more
    assert "| 5 | 1 | equivalent within ±100 | decided at look 1 |" in made


def test_a_report_between_two_looks_says_its_verdicts_are_not_a_looks():
    import dataclasses

    from bench.report.plan import round_in_progress
    from tests.report_data import report_frame, report_records

    frame = report_frame()  # seeds 0-2
    plan = {"first": 2, "step": 2, "max_seeds": 6}
    looked = dataclasses.replace(report_records(frame), round_plan=plan,
                                 rounds=["look 1 of 3, 2 seeds: ..."])
    (line,) = round_in_progress(looked)
    assert line.startswith(f"A round is in progress: {(frame.seed >= 2).sum()} runs have "
                           "seeds beyond look 1's 2.")
    # at a look (or before the first), nothing to say
    at_look = dataclasses.replace(looked, runs=looked.runs[looked.runs.seed < 2])
    assert round_in_progress(at_look) == []
    assert round_in_progress(dataclasses.replace(looked, rounds=[])) == []
