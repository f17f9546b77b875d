"""`bench plan SWEEP`: how many seeds would decide each declared contrast, and at what cost.

For every planned contrast of the sweep's questions (the verdict engine's families), from
the spread its paired differences show so far: the pairs that would find a true difference
of δ at 80% power, and the pairs that would show equivalence within ±margin at 80% power if
the true difference were 0, both at the family's Bonferroni level α/K (Holm's first step,
so these plan for the hardest contrast of the family). The cost is the extra cells times
each arm's median wall time on one core, as a sweep runs its cells (one thread each); an
arm shared by several contrasts is counted once, at the most seeds any of them needs.
"""

from __future__ import annotations

import math

import pandas as pd

from bench.metrics import PRIMARY
from bench.verdicts import stats
from bench.verdicts.arms import labels_label
from bench.verdicts.looks import looks_taken, planned_look_seeds, sweep_verdicts
from bench.verdicts.rule import POWER, is_decided, pairs_to_decide


def plan_rows(records, max_seeds: int, seeds: int | None = None,
              decided: tuple | None = None) -> list[dict]:
    """One row per planned contrast: the verdict so far, the observed paired SD and the
    pairs each verdict would need (None: no spread yet, under stats.T_MIN_N pairs).
    ``seeds``: as the look after that many seeds saw them (bench/verdicts/looks.py);
    ``decided``: sweep_verdicts' answer for every run, where the caller has it already."""
    questions, verdicts = decided or sweep_verdicts(records, seeds, descriptive=False)
    rows = []
    for row in verdicts:
        if not row["planned"]:
            continue
        question = next(q for q in questions if q.name == row["question"])
        result = row[PRIMARY]
        level = question.level / max(row["family"], 1)
        rows.append({
            "question": row["question"], "category": row["category"],
            "labels": row["labels"], "labelled_models": row.get("labelled_models"),
            "views": row["views"], "a": row["a"], "b": row["b"],
            "cells_a": row["cells_a"], "cells_b": row["cells_b"], "n": result["n"],
            "mean": result["mean"], "sd": result["sd"], "verdict": result["verdict"],
            "also": result.get("also"),
            "look": result.get("look"),
            "delta": question.delta, "margin": question.margin,
            "ahead_pairs": pairs_to_decide(stats.seeds_needed(result["sd"], question.delta,
                                                              level, POWER)),
            "equivalent_pairs": pairs_to_decide(stats.pairs_for_equivalence(
                result["sd"], question.margin, level, POWER))})
    for row in rows:  # what to aim for: the cheaper verdict, if reachable within max_seeds
        needs = [n for n in (row["ahead_pairs"], row["equivalent_pairs"]) if n is not None]
        row["target"] = (row["n"] if is_decided(row["verdict"]) else
                         None if not needs else min(needs))
        row["reachable"] = row["target"] is not None and row["target"] <= max_seeds
    return rows


def cost(rows: list[dict], runs: pd.DataFrame) -> dict:
    """The extra cells and core-hours to bring every arm to the pairs its undecided,
    reachable contrasts need (each arm once, at its largest target)."""
    wall = runs.groupby("cell").wall_s.median()
    arms: dict[tuple, dict] = {}
    for row in rows:
        if not row["reachable"] or is_decided(row["verdict"]):
            continue
        for cells in (row["cells_a"], row["cells_b"]):
            arm = arms.setdefault(tuple(cells), {"target": 0, "n": row["n"]})
            arm["target"] = max(arm["target"], row["target"])
    extra = {cells: max(0, arm["target"] - arm["n"]) for cells, arm in arms.items()}
    seconds = sum(count * float(wall[list(cells)].median()) for cells, count in extra.items())
    return {"cells": sum(extra.values()), "core_hours": seconds / 3600}


def _labels(row: dict) -> str:
    return labels_label(row["labels"], row.get("labelled_models"))


def plan_table(rows: list[dict], max_seeds: int) -> str:
    def pairs(value):
        return "?" if value is None else (f"> {max_seeds}" if value > max_seeds else str(value))

    lines = ["| Question | Category | Labels | B − A | n | Mean (Acc@30) | Paired SD | "
             "Verdict now | Pairs for δ | Pairs for ±margin |",
             "|---|---|---:|---|---:|---:|---:|---|---:|---:|"]
    for row in rows:
        sd = "?" if row["sd"] is None else f"{row['sd']:.1f}"
        mean = "?" if row["mean"] is None else f"{row['mean']:+.1f}"
        lines.append(f"| {row['question']} | {row['category']} | {_labels(row)} | "
                     f"{row['b']} − {row['a']} | {row['n']} | {mean} | {sd} | "
                     f"{row['verdict'].split(' (')[0]} | "
                     + ("– | – |" if is_decided(row["verdict"]) else
                        f"{pairs(row['ahead_pairs'])} (δ = {row['delta']:g}) | "
                        f"{pairs(row['equivalent_pairs'])} (±{row['margin']:g}) |"))
    return "\n".join(lines) + "\n"


def rounds_table(records) -> str:
    """A sweep run in rounds: each planned contrast's pairs, the rounds they took and why
    it took no more (its round plan: the first round's seeds, the seeds a round adds, the
    most seeds)."""
    plan = records.round_plan
    first, step, most = plan["first"], plan["step"], plan["max_seeds"]
    lines = ["| Question | Category | Labels | B − A | Pairs | Rounds | Verdict | "
             "Why no more seeds |", "|---|---|---:|---|---:|---:|---|---|"]
    for row in plan_rows(records, most):
        n = row["n"]
        rounds = 1 + math.ceil((n - first) / step) if n >= first else 0
        if is_decided(row["verdict"]):
            why = f"decided at look {row['look']}" if row["look"] else "decided"
        elif n >= most:
            why = f"the most seeds ({most}) ran"
        elif row["target"] is None:
            why = "no spread to plan from yet" if n < first else "going on"
        elif not row["reachable"]:
            why = f"needs ≈{row['target']} pairs, more than {most}: not worth more"
        else:
            why = f"going on: needs ≈{row['target']} pairs"
        lines.append(f"| {row['question']} | {row['category']} | {_labels(row)} | "
                     f"{row['b']} − {row['a']} | {n} | "
                     f"{rounds if rounds else 'first round not done'} | "
                     f"{row['verdict'].split(' (')[0]} | {why} |")
    return "\n".join(lines) + "\n"


def plan_text(records, max_seeds: int) -> tuple[str, dict]:
    rows = plan_rows(records, max_seeds)
    total = cost(rows, records.runs)
    open_rows = [r for r in rows if not is_decided(r["verdict"])]
    unknown = sum(r["sd"] is None for r in open_rows)
    beyond = sum(r["target"] is not None and not r["reachable"] for r in open_rows)
    seen_smaller = sum(r["reachable"] and r["n"] >= r["target"] for r in open_rows)
    text = (f"# Plan for sweep `{records.sweep}`\n\n{len(rows)} planned contrasts, "
            f"{len(rows) - len(open_rows)} decided. The pairs each verdict would need (never under "
            f"{stats.VERDICT_MIN_N}, the fewest a verdict takes) at "
            f"{POWER:.0%} power, at level α/K (K: the question's family), from the paired "
            "SD seen so far:\n\n" + plan_table(rows, max_seeds) +
            (f"\n{seen_smaller} undecided contrasts already have the pairs that would find δ: "
             "the difference they show is smaller." if seen_smaller else "") +
            f"\nTo decide the {len(open_rows) - unknown - beyond - seen_smaller} undecided "
            f"contrasts that {max_seeds} seeds can decide: {total['cells']} more cells, about "
            f"{total['core_hours']:.1f} core-hours (each arm's median wall time per cell, "
            "one thread each)." +
            (f" {beyond} would need more than {max_seeds} seeds." if beyond else "") +
            (f" {unknown} have no spread yet (under {stats.T_MIN_N} pairs)." if unknown
             else "") + "\n")
    summary = {"contrasts": [{k: v for k, v in r.items() if not k.startswith("cells")}
                             for r in rows],
               "extra_cells": total["cells"],
               "core_hours": None if math.isnan(total["core_hours"]) else total["core_hours"]}
    return text, summary


def round_in_progress(records) -> list[str]:
    """A line for a report written between two looks: its verdicts are of the runs so far,
    not of a look the sweep planned, so they may still change at the next look."""
    taken = looks_taken(records)
    if not records.round_plan or not taken:
        return []
    looked = planned_look_seeds(records.round_plan, taken)[-1]
    beyond = int((records.runs.seed >= looked).sum())
    if not beyond:
        return []
    return [f"A round is in progress: {beyond} runs have seeds beyond look "
            f"{taken}'s {looked}. The verdicts in this report are of the runs "
            "so far, between two planned looks; the next look's are the ones the sweep "
            "acts on.\n"]
