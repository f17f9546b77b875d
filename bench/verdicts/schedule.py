"""The rule of a sweep in rounds, on records alone: how many looks a round plan takes,
which arms go on after a look, and the loop of rounds itself (``take_rounds``), which
bench sweep --until-decided runs on the store (bench/sweep/rounds.py), the error-rate
simulation on made-up runs (tests/sweep/test_error_rate.py), and ``replay`` on a sweep's
committed records, to see the rounds the rule as it is now would have run."""

from __future__ import annotations

import dataclasses
import math


def planned_looks(first: int, step: int, max_seeds: int) -> int:
    """How many times a sweep in rounds may look: after the first round and after each
    round of ``step`` more seeds up to ``max_seeds``."""
    return 1 + math.ceil((max_seeds - first) / step)


def open_arms(rows: list[dict], arms: dict[str, str]) -> set[str]:
    """The arms (``arms``: cell id -> arm) of every contrast in ``rows`` (bench plan's) that
    is undecided and could still be decided within the most seeds."""
    from bench.verdicts.rule import is_decided

    found = set()
    for row in rows:
        if not is_decided(row["verdict"]) and row["reachable"]:
            found |= {arms[c] for c in row["cells_a"] + row["cells_b"] if c in arms}
    return found


def look_at(records, seeds: int, max_seeds: int) -> list[dict]:
    """bench plan's rows at the look after ``seeds`` seeds, of those seeds' runs alone (a
    sweep resumed from a round stopped midway holds some later seeds already, and they
    must not change what an earlier look decides), each contrast an earlier look decided
    keeping that verdict (bench/verdicts/looks.py)."""
    from bench.verdicts.plan import plan_rows

    return plan_rows(records, max_seeds, seeds)


def take_rounds(arms: dict[str, str], seed_of: dict[str, int], first: int, step: int,
                max_seeds: int, run_then_look, record=lambda log: None) -> list[str]:
    """The rounds' loop over cells named by id (``arms``: cell id -> arm, ``seed_of``: cell
    id -> seed): each round hands the cells of the arms still going, at the round's
    seeds, to ``run_then_look(batch, seeds)``, which runs them and returns bench plan's
    rows at that look (look_at); ``record`` gets the line per round after each. Returns
    those lines. The sweep runs it on the store (run_in_rounds); the error-rate simulation
    (tests/sweep/test_error_rate.py) on made-up runs."""
    from bench.verdicts.rule import is_decided

    looks = planned_looks(first, step, max_seeds)
    going, seeds, log = set(arms.values()), first, []
    for look in range(1, looks + 1):
        batch = [c for c, arm in arms.items() if arm in going and seed_of[c] < seeds]
        rows = run_then_look(batch, seeds)
        going = open_arms(rows, arms)
        decided = sum(is_decided(r["verdict"]) for r in rows)
        log.append(f"look {look} of {looks}, {seeds} seeds: {decided} of {len(rows)} "
                   f"contrasts decided; {len(going)} arms go on")
        record(log)
        if not going or seeds >= max_seeds:
            break
        seeds = min(seeds + step, max_seeds)
    return log


# What makes a run's arm in run records: its settings but the seeds (as arm_of for configs)
ARM_COLUMNS = ("dataset", "category", "labels", "views", "method", "lam", "lr", "augment",
               "precision", "val_labels", "select", "options")


def replay(records) -> dict:
    """The rounds of a sweep in rounds taken again on its run records, under the rule as
    the code has it now (take_rounds on the runs the records hold): the cells that rule
    would have run, the runs it would not have asked for, and the arms it would have run
    further than the records go. A rule that changed since the sweep ran (bench plan's
    pairs, the family) may have stopped arms sooner or later than the sweep did."""
    plan = records.round_plan
    runs = records.runs
    arm = runs[list(ARM_COLUMNS)].astype(str).agg("|".join, axis=1)
    arms = dict(zip(runs.cell, arm, strict=True))
    asked: set[str] = set()
    replayed = dataclasses.replace(records, runs=runs.iloc[:0])
    short: set[str] = set()

    def run_then_look(batch: list[str], seeds: int) -> list[dict]:
        asked.update(batch)
        replayed.runs = runs[runs.cell.isin(asked)]
        going = {arms[c] for c in batch}
        held = replayed.runs.groupby(arm[replayed.runs.index]).seed.nunique()
        short.update(a for a in going if held.get(a, 0) < seeds)
        return look_at(replayed, seeds, plan["max_seeds"])

    replayed.rounds = take_rounds(arms, dict(zip(runs.cell, runs.seed, strict=True)),
                                  plan["first"], plan["step"], plan["max_seeds"],
                                  run_then_look)
    return {"records": replayed, "unasked": set(runs.cell) - asked, "short": short}
