"""Seeds in rounds (bench sweep --until-decided): the plan's power at δ, only undecided arms
go on, and a sweep in rounds runs, resumes and reports its rounds (the error rates of the
rule, through the engine: tests/sweep/test_error_rate.py)."""

import numpy as np
import pytest
from scipy import stats as scipy_stats

from bench.errors import ConfigError
from bench.sweep import rounds
from bench.verdicts import schedule, stats
from tests.helpers import bench

ALPHA, FIRST, STEP, MOST, FAMILY = 0.05, 5, 3, 14, 3
SEQUENCES = 4000  # Monte Carlo error of a share near 0.05: about 0.0034


def test_the_power_at_delta_is_what_the_plan_promised():
    looks = schedule.planned_looks(FIRST, STEP, MOST)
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
    assert schedule.open_arms(rows, arms) == {"A", "C"}
    assert schedule.planned_looks(5, 5, 20) == 4 and schedule.planned_looks(5, 3, 14) == 4
    with pytest.raises(ConfigError, match="--until-decided needs 5 <= --seeds"):
        rounds.check_rounds(3, 5, 20)
    with pytest.raises(ConfigError, match="--round must be >= 1"):
        rounds.check_rounds(5, 0, 20)


def test_a_look_decides_on_its_own_rounds_seeds_not_on_later_ones_a_resume_finds():
    from bench.verdicts.plan import plan_rows
    from tests.report_data import steady_then_noisy

    # the three later seeds stand for a round stopped midway, then resumed: the first look
    # must not see them
    records = steady_then_noisy()
    arms = {cell: cell.rstrip("0123456789") for cell in records.runs.cell}
    (at_first_look,) = schedule.look_at(records, 5, 30)
    assert at_first_look["n"] == 5 and at_first_look["verdict"] == "B ahead"
    assert schedule.open_arms([at_first_look], arms) == set()
    (on_every_run,) = plan_rows(records, 30)
    assert on_every_run["n"] == 8 and on_every_run["verdict"].startswith("undecided")
    assert schedule.open_arms([on_every_run], arms) == {"regression", "ours"}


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

    from bench.verdicts.plan import round_in_progress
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
