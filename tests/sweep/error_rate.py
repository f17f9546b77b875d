"""The verdict rule's error rates measured through the engine itself: made-up run records
shaped like Table 2 (its arms, shared by the contrasts of a category; its question, 4
looks and the futility cut) go through the rounds' loop as a sweep runs it
(bench/verdicts/schedule.py take_rounds, with look_at, bench plan's rows, the looks' carrying
and the verdicts), many sequences at once: each sequence is a category of its own, under
a question of its own, so one decide() serves them all."""

from __future__ import annotations

import functools
import itertools
import math

import numpy as np
import pandas as pd

from bench.report import records as records_
from bench.verdicts import schedule
from bench.verdicts.looks import sweep_verdicts
from bench.verdicts.rule import PRIMARY, is_decided
from tests.helpers import REPO

TEMPLATE = REPO / "reports" / "data" / "table2_decided" / "runs.csv"
PLAN = {"first": 5, "step": 5, "max_seeds": 20}
QUESTION = {"alpha": 0.05, "delta": 10.0, "margin": 10.0}
CHANCE = 3.0  # Acc@30 of a collapsed run: about what a constant prediction scores


@functools.cache
def arms_of_table2(category: str = "car") -> pd.DataFrame:
    """One run of each of Table 2's arms in ``category`` (its settings; its numbers are
    replaced), and each arm's key: method[augment]."""
    runs = pd.read_csv(TEMPLATE, keep_default_na=False, na_values=[""])
    first = runs[runs.category == category].sort_values("seed").groupby(
        ["method", "augment"]).head(1)
    return first.assign(arm=first.method + "[" + first.augment + "]").reset_index(drop=True)


NULL = {arm: 0.0 for arm in arms_of_table2().arm}
# Differences of 0 (the t-test's null true), of the margin 10 (the TOST's null true, at
# its boundary) and of 5 (both nulls false, each rejected often, which lets the step-down
# adjust the true nulls least): 4 contrasts of each true null and 5 of neither
MIXED = {"regression[none]": 0.0, "regression[light]": 0.0, "mean_teacher[light]": 0.0,
         "fixmatch[light]": 10.0, "fishermatch[light]": 10.0, "ours[light]": 5.0,
         "ours[none]": 5.0}


# Every contrast either 0 or the margin apart (6 and 7), with a spread small enough that
# each is decided at the first look: the t-test's nulls true at 0, the TOST's at the margin
# with its far side surely rejected, so each of the 7 is a false "equivalent" at nearly its
# own level; no pair of nulls is both false, so the step-down never lowers the count
EDGES = {"regression[none]": 0.0, "regression[light]": 0.0, "mean_teacher[light]": 0.0,
         "fixmatch[light]": 10.0, "fishermatch[light]": 10.0, "ours[light]": 10.0,
         "ours[none]": 10.0}


def made_up_runs(means: dict[str, float], sd: float, sequences: int, seed: int,
                 collapses: float = 0.0) -> pd.DataFrame:
    """Every arm of every sequence at every seed up to the most: Acc@30 = 50 + the arm's
    mean + a seed's effect shared by the arms + noise, the paired differences of SD
    ``sd``; a share ``collapses`` of runs (any arm) collapse to chance instead."""
    arms = arms_of_table2()
    most = PLAN["max_seeds"]
    rng = np.random.default_rng(seed)
    shape = (sequences, len(arms), most)
    acc = (50.0 + np.array([means[a] for a in arms.arm])[None, :, None]
           + rng.normal(0, 5, (sequences, 1, most)) + rng.normal(0, sd / math.sqrt(2), shape))
    acc = np.where(rng.random(shape) < collapses, rng.uniform(0, CHANCE, shape), acc)
    k, arm, s = (a.ravel() for a in np.meshgrid(np.arange(sequences), np.arange(len(arms)),
                                                  np.arange(most), indexing="ij"))
    frame = arms.iloc[arm].reset_index(drop=True)
    cell = [f"{a}|{b}|{c}" for a, b, c in zip(k, frame.arm, s, strict=True)]
    return frame.assign(category=[f"s{x}" for x in k], seed=s, label_seed=s, cell=cell,
                        run_id=cell, test_acc30=acc.ravel(), test_mederr=100 - acc.ravel(),
                        test_acc30_by_model=None, test_azimuth_by_model=None)


def false_words(word: str, row: dict, means: dict[str, float], margin: float
                ) -> tuple[bool, bool]:
    """Whether a contrast's verdict is a false "ahead" (no difference, or the other way)
    and whether it is a false "equivalent" (a true difference at or beyond the margin),
    the equivalence said alone or beside an "ahead" (the row's ``also``)."""
    truth = (means[row["cells_b"][0].split("|")[1]]
             - means[row["cells_a"][0].split("|")[1]])
    ahead = (word == "B ahead" and truth <= 0) or (word == "A ahead" and truth >= 0)
    within = word.startswith("equivalent") or bool(row.get("also"))
    return ahead, within and abs(truth) >= margin


CHUNK = 20  # sequences per pass: each question filters every run, so not all at once


def simulate(means: dict[str, float], sd: float, sequences: int, seed: int,
             collapses: float = 0.0, **question) -> dict:
    """The sequences' looks through the engine. Returns the share of sequences with any
    false "ahead", with any false "equivalent", with either, at any look or in the final
    report, each with its Monte Carlo standard error; the arms each look ran; and how
    often a verdict given at a look was not the one the later looks and the report kept
    (0 while earlier looks carry)."""
    wrong, arms_run, changed = [], [], 0
    for start in range(0, sequences, CHUNK):
        part = _simulate(means, sd, min(CHUNK, sequences - start), seed + start,
                         collapses, question)
        wrong.append(part[0])
        arms_run = [a + b for a, b in itertools.zip_longest(arms_run, part[1], fillvalue=0)]
        changed += part[2]
    wrong = np.concatenate(wrong)
    found = {"ahead": wrong[..., 0], "equivalent": wrong[..., 1], "any": wrong.any(axis=2)}
    result = {name: _share(v.any(axis=1)) for name, v in found.items()}
    result.update({f"{name} by look": [_share(v[:, k]) for k in range(v.shape[1] - 1)]
                   for name, v in found.items()})
    result["report only"] = _share(wrong[:, -1].any(axis=1))  # should be 0: nothing new
    return {**result, "arms_run": arms_run, "changed": changed}


def _share(happened: np.ndarray) -> tuple[float, float]:
    """The share of sequences where it happened, with its Monte Carlo standard error
    (floored, so a share of 0 does not claim an error of 0)."""
    rate = float(happened.mean())
    return rate, math.sqrt(max(rate * (1 - rate), 1e-4) / happened.size)


def _simulate(means, sd, sequences, seed, collapses, question):
    settings = {**QUESTION, **question}
    looks = schedule.planned_looks(PLAN["first"], PLAN["step"], PLAN["max_seeds"])
    every = made_up_runs(means, sd, sequences, seed, collapses)
    records = records_.Records(
        "simulated", every.iloc[:0], pd.DataFrame(columns=["cell", "step", "val_acc30"]),
        [], "simulated", {},
        [{"name": f"s{k}", "where": (("category", (f"s{k}",)),), "family": 13,
          "looks": looks, **settings} for k in range(sequences)],
        looks=looks, round_plan=PLAN)
    ran: set[str] = set()
    seen: list[list[dict]] = []
    arms_run: list[int] = []

    def run_then_look(batch: list[str], seeds: int) -> list[dict]:
        ran.update(batch)
        records.runs = every[every.cell.isin(ran)]
        arms_run.append(len({c.rsplit("|", 1)[0] for c in batch}))
        seen.append(schedule.look_at(records, seeds, PLAN["max_seeds"]))
        return seen[-1]

    records.rounds = schedule.take_rounds(dict(zip(every.cell, every.cell.str.rsplit(
        "|", n=1).str[0], strict=True)), dict(zip(every.cell, every.seed, strict=True)),
        PLAN["first"], PLAN["step"], PLAN["max_seeds"], run_then_look)
    _, final = sweep_verdicts(records, descriptive=False)
    final = [r for r in final if r["planned"]]
    looks_taken = len(seen)
    wrong = np.zeros((sequences, looks + 1, 2), bool)  # per look, and the report at the end
    kept, changed = {}, 0
    for look, rows in enumerate([*seen, [{**r, "verdict": r[PRIMARY]["verdict"],
                                          "look": r[PRIMARY].get("look"),
                                          "also": r[PRIMARY].get("also")} for r in final]]):
        for row in rows:  # bench plan's rows carry the verdict at their top
            key = (row["category"], row["a"], row["b"])
            if key in kept:
                changed += row["verdict"] != kept[key]
            elif is_decided(row["verdict"]):
                kept[key] = row["verdict"]
                # a word new at this look (a carried one names its look)
                at = looks if look == looks_taken else look
                wrong[int(row["category"][1:]), at] |= false_words(
                    row["verdict"], row, means, settings["margin"])
    return wrong, arms_run, changed


BREAKS = ("none", "no-spending", "no-holm", "no-carry", "one-look", "equivalence-level")
CONFIGS = {"null": (NULL, 8.0, "ahead"), "mixed": (MIXED, 3.0, "any"),
           "edges": (EDGES, 2.0, "equivalent"), "collapses": (NULL, 8.0, "ahead")}


def main(argv: list[str]) -> None:
    """python -m tests.sweep.error_rate BREAK CONFIG SEQUENCES [SEED]: the error rates of
    CONFIG with the engine broken as BREAK says (none: as it is), to show that the slow
    tests of tests/sweep/test_error_rate.py fail on each break."""
    import inspect
    import json

    from bench.verdicts import looks, stats
    from bench.verdicts import rule as verdicts
    from tests.sweep import test_error_rate

    broken, config, sequences = argv[0], argv[1], int(argv[2])
    seed = int(argv[3]) if len(argv) > 3 else 50
    question = {}
    if broken == "no-spending":  # every look at α
        verdicts.Question.level = property(lambda self: self.alpha)
    elif broken == "no-holm":  # every p unadjusted
        stats.holm_with_exclusive_pairs = lambda first, second: (
            list(first), list(second))
    elif broken == "no-carry":  # a later look's runs may take a verdict back
        looks.planned_look_seeds = lambda plan, count: []
    elif broken == "one-look":  # the question plans one look; the sweep takes four
        question = {"looks": 1}
    elif broken == "equivalence-level":  # the TOST at α, not the look's α/looks
        source = inspect.getsource(verdicts.verdict).replace("p_eq < question.level",
                                                             "p_eq < question.alpha")
        exec(source, verdicts.__dict__)  # a deliberate break, run by hand only
    elif broken != "none":
        raise SystemExit(f"BREAK is one of {', '.join(BREAKS)}")
    means, sd, kind = CONFIGS[config]
    result = simulate(means, sd, sequences, seed, 0.075 if config == "collapses" else 0.0,
                      **question)
    try:
        test_error_rate._keeps_its_promise(result, kind)
        said = "the promise holds"
    except AssertionError:
        said = "the promise fails"
    print(json.dumps({"break": broken, "config": config, "sequences": sequences,
                      "seed": seed, "outcome": said, kind: result[kind],
                      f"{kind} by look": result[f"{kind} by look"],
                      "changed": result["changed"], "arms_run": result["arms_run"]}))


if __name__ == "__main__":
    import sys

    main(sys.argv[1:])
