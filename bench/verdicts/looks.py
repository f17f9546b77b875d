"""A sweep's verdicts look by look: a contrast keeps the verdict of the first planned look
that decided it.

A sweep in rounds (bench sweep --until-decided) looks after every round at α/looks. The
bound that keeps the family-wise error at α (a false verdict at any look, summed over the
looks) covers the rule "a verdict given at a look stands", the rule that
tests/sweep/test_error_rate.py checks through the engine. An arm shared with contrasts
still open goes on getting seeds; those later pairs must not take back a verdict already
given, or a contrast could be decided at one look and undecided at the next on the same
question. So the rows of every planned look taken so far are computed on the seeds that
look had, and the first decided row of each contrast replaces the row the later runs give
(with ``look``, the look that decided it, in its Acc@30 result, and the estimate of all
the pairs beside it); contrasts no look has decided get the verdict of all the runs so far.
"""

from __future__ import annotations

import copy
import hashlib
import pickle
import re

import pandas as pd

from bench.metrics import PRIMARY, RESULT
from bench.verdicts.arms import by_dataset
from bench.verdicts.rule import Question, decide, is_decided

LOOK_LINE = re.compile(r"look (\d+) of \d+")  # bench/sweep/rounds.py's line per look


def planned_look_seeds(plan: dict, count: int) -> list[int]:
    """The seeds the first ``count`` looks of a round plan (first, step, max_seeds) had."""
    if not plan:
        return []
    return [min(plan["first"] + k * plan["step"], plan["max_seeds"]) for k in range(count)]


def looks_taken(records) -> int:
    """How many looks the sweep has taken (its lines per round name each look)."""
    found = [int(m.group(1)) for line in records.rounds if (m := LOOK_LINE.match(line))]
    return max(found, default=0)


def sweep_verdicts(records, seeds: int | None = None,
                   descriptive: bool = True) -> tuple[list[Question], list[dict]]:
    """The questions of ``records`` (a sweep's bench.report.records.Records) and every
    contrast's row (bench/verdicts/rule.py decide), each decided contrast with the verdict
    of the first look that decided it. ``seeds``: the verdicts of the look after that many
    seeds, of those seeds' runs and the looks before it (what bench sweep acts on); None:
    of every run and every look taken. ``descriptive``: as rule.paired_rows (False:
    Acc@30's decisions alone)."""
    questions = [Question(**q) for q in records.questions] or [Question()]
    runs = records.runs if seeds is None else records.runs[records.runs.seed < seeds]
    earlier = (planned_look_seeds(records.round_plan, looks_taken(records)) if seeds is None
               else [s for s in planned_look_seeds(records.round_plan, seeds) if s < seeds])
    rows = _decide_once(runs, questions, records.categories, descriptive)
    first = {}  # contrast -> its row at the first look that decided it, and that look
    for look, look_seeds in enumerate(earlier, 1):
        seen = runs[runs.seed < look_seeds]
        saw_all = len(seen) == len(runs)  # then the rows above are this look's, named by it
        for row in rows if saw_all else _decide_once(seen, questions, records.categories,
                                                          descriptive):
            if is_decided(row[PRIMARY]["verdict"]):
                first.setdefault(_contrast(row), (row, look))
        if saw_all:
            break
    for row in rows:
        if _contrast(row) in first:
            then, look = first[_contrast(row)]
            every = row[PRIMARY]  # all the pairs in the records, beside the deciding look's
            row.update({m.name: then[m.name] for m in RESULT if m.name in then})
            row[PRIMARY]["look"] = look
            if every["n"] != row[PRIMARY]["n"]:
                row[PRIMARY]["all_pairs"] = {k: every[k] for k in ("n", "mean", "ci", "p_t")}
    if seeds is None and earlier and bool((runs.seed >= earlier[-1]).any()):
        for row in rows:  # a round in progress: words of no planned look, which may change
            if is_decided(row[PRIMARY]["verdict"]) and not row[PRIMARY].get("look"):
                row[PRIMARY]["provisional"] = True
    return questions, rows


_DECIDED: dict[str, list[dict]] = {}  # a look's rows, by what that look saw
_DECIDED_KEPT = 16


def _decide_once(seen: pd.DataFrame, questions: list[Question], categories: list[str],
                 descriptive: bool) -> list[dict]:
    """A look's rows, computed once: a sweep in rounds asks for every earlier look again
    at each look (the rows depend on nothing but the runs the look saw, fingerprinted
    whole, and the questions)."""
    key = hashlib.sha1(pickle.dumps((seen.reset_index(drop=True), questions, categories,
                                       descriptive))
                       ).hexdigest()
    if key not in _DECIDED:
        if len(_DECIDED) >= _DECIDED_KEPT:
            del _DECIDED[next(iter(_DECIDED))]
        _DECIDED[key] = _decide(seen, questions, categories, descriptive)
    return copy.deepcopy(_DECIDED[key])


def _decide(runs: pd.DataFrame, questions: list[Question], categories: list[str],
            descriptive: bool) -> list[dict]:
    return decide(by_dataset(runs), questions, categories, descriptive)


def _contrast(row: dict) -> tuple:
    return (row["question"], row["category"], row["labels"], row["views"], row["a"], row["b"])
