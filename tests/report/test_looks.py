"""A sweep in rounds: a contrast keeps the verdict of the first look that decided it, in
the verdicts, in what bench sweep acts on and in the report's tables."""

import dataclasses

from bench.report.contrast_tables import verdict_table
from bench.verdicts import schedule
from bench.verdicts.looks import looks_taken, sweep_verdicts
from bench.verdicts.rule import PRIMARY
from tests.report_data import steady_then_noisy

PLAN = {"first": 5, "step": 3, "max_seeds": 8}


def _after(looks: int):
    """The records of a sweep that has taken ``looks`` looks of PLAN."""
    lines = [f"look {k} of 2, {5 + 3 * (k - 1)} seeds: ..." for k in range(1, looks + 1)]
    return dataclasses.replace(steady_then_noisy(), round_plan=PLAN, rounds=lines)


def test_a_verdict_given_at_a_look_stands_when_later_seeds_would_undo_it():
    records = _after(2)
    assert looks_taken(records) == 2
    _, (row,) = sweep_verdicts(records)
    result = row[PRIMARY]
    assert result["verdict"] == "B ahead" and result["n"] == 5 and result["look"] == 1
    assert row["test_mederr"]["n"] == 5  # the whole row is the look's, not half of it
    assert "| 5 (look 1) |" in verdict_table([row])
    # the second look, as bench sweep takes it, keeps it decided: its arms need no seeds
    (second,) = schedule.look_at(records, 8, 30)
    assert second["verdict"] == "B ahead" and second["look"] == 1
    assert schedule.open_arms([second], {c: c for c in records.runs.cell}) == set()


def test_without_a_look_that_decided_it_a_contrast_gets_the_verdict_of_every_run():
    for records in (steady_then_noisy(), _after(0)):  # not in rounds; no look taken yet
        _, (row,) = sweep_verdicts(records)
        assert row[PRIMARY]["verdict"].startswith("undecided")
        assert row[PRIMARY]["n"] == 8 and "look" not in row[PRIMARY]


def test_a_contrast_decided_at_the_look_that_saw_every_run_names_that_look():
    records = _after(1)
    records = dataclasses.replace(records, runs=records.runs[records.runs.seed < 5])
    _, (row,) = sweep_verdicts(records)
    assert row[PRIMARY]["verdict"] == "B ahead" and row[PRIMARY]["look"] == 1
    assert "| 5 (look 1) |" in verdict_table([row])
