"""The verdict engine: a sweep's declared questions, their planned contrasts and one rule.

A question names the runs it covers (settings, as ``--where`` does) and its level α, the
smallest difference that matters δ and the equivalence margin. Its family is every planned
contrast among those runs (the pairs of arms that differ in one thing), fixed by the sweep,
whatever part of it a report shows. Each contrast of Acc@30 (the primary metric) gets one
of three words:

- "B ahead" / "A ahead": adjusted paired t-test p < α over the family, and the 95%
  interval that also covers the test models' sampling excludes 0;
- "equivalent within ±m": adjusted two one-sided tests (TOST) p < α, and the (1 - 2α')
  interval with the test models inside ±m, α' the look's level α/looks (90% for a sweep
  that looks once at α = 0.05; 97.5% for four looks);
- "undecided": neither, with the pairs that would detect a δ difference at 80% power at
  level α/K, given the observed spread of the paired differences (the exact power of
  bench/verdicts/power.py), or, where the pairs it has would already, the difference seen.

Where both tests pass, the word is "ahead" and the result's ``also`` keeps "within ±m".

One family covers both words: the t-test's and the TOST's null hypotheses of every
planned contrast are adjusted together (stats.holm_with_exclusive_pairs, Shaffer's
method: a contrast's two nulls cannot both be true), so the chance of any false word,
"ahead" or "equivalent", over the whole family stays at α.

A sweep run in rounds (bench sweep --until-decided) looks at its runs after every round:
its questions then test each look at α/looks, the α of the question spent equally over
the looks it may take, which keeps the chance of any false verdict over all looks at α;
a contrast keeps the verdict of the first look that gave one (bench/verdicts/looks.py).
tests/sweep/test_error_rate.py checks that bound by simulation through this engine.

No contrast of fewer than VERDICT_MIN_N pairs gets a verdict. MedErr is secondary and
descriptive: its differences and unadjusted p are shown, never a verdict word.
"""

from __future__ import annotations

import dataclasses
import math

import pandas as pd

from bench.errors import ConfigError
from bench.metrics import ACC30_BY_MODEL, PRIMARY, RESULT
from bench.verdicts import stats
from bench.verdicts.arms import (
    GROUP_AXES,
    PLAIN_VALUES,
    arm_axes,
    arm_groups,
    by_replicate,
    by_seed,
    category_order,
    labelled_count,
    rows_at,
    settings_in,
    value_label,
    with_arm_names,
)

POWER = 0.8  # the power that "pairs needed" plans for
MAX_ALL_PAIRS = 6  # above this many arms in a group: the first and the plain arm only


@dataclasses.dataclass(frozen=True)
class Question:
    """One question a sweep is run to answer: its runs, its family and its thresholds."""

    name: str = dataclasses.field(default="planned", metadata={
        "help": "a short name, shown beside every verdict of the question"})
    text: str = dataclasses.field(default="every planned contrast of the sweep", metadata={
        "help": "the question in words, as the report and the index state it"})
    where: tuple = dataclasses.field(default=(), metadata={
        "help": "the runs it covers: (setting, (value, ...)) pairs, as --where takes them; "
                "() is every run of the sweep"})
    alpha: float = dataclasses.field(default=stats.ALPHA, metadata={
        "help": "the family-wise level of its tests (Holm over the family)"})
    delta: float = dataclasses.field(default=3.0, metadata={
        "help": "the smallest Acc@30 difference that matters, in points: what the pairs "
                "needed are planned for"})
    margin: float = dataclasses.field(default=3.0, metadata={
        "help": "the equivalence margin in Acc@30 points: 'equivalent' means inside ±margin"})
    family: int = dataclasses.field(default=0, metadata={
        "help": "the planned contrasts of the whole sweep as its file declares it (every "
                "arm and setting, counted when the sweep ran, bench/sweep/files.py); the "
                "Holm family is never smaller, whatever has run so far: a contrast not run "
                "yet counts as p = 1. 0: the planned contrasts among the runs"})
    looks: int = dataclasses.field(default=1, metadata={
        "help": "how many times the sweep may look at its runs before it stops (a sweep run "
                "in rounds, bench sweep --until-decided, looks after each): every look tests "
                "at α/looks (Bonferroni α-spending), so that looking after every round keeps "
                "the family-wise error at α"})

    @property
    def level(self) -> float:
        """The level of each look's tests: α spent equally over the planned looks."""
        return self.alpha / self.looks

    @classmethod
    def from_dict(cls, entry: dict, source: str) -> Question:
        """A question as a sweep file declares it (a [[question]] table)."""
        fields = {f.name for f in dataclasses.fields(cls)}
        unknown = set(entry) - fields
        if unknown:
            raise ConfigError(f"{source}: a question has no setting(s) "
                              f"{', '.join(sorted(unknown))}; known: {', '.join(sorted(fields))}")
        where = entry.get("where", {})
        if not isinstance(where, dict):
            raise ConfigError(f"{source}: a question's where is a table of setting = [values]")
        values = {**entry, "where": tuple(
            (key, tuple(value_label(v) for v in (value if isinstance(value, list) else [value])))
            for key, value in where.items())}
        for key in ("name", "text"):
            if key in values and not isinstance(values[key], str):
                raise ConfigError(f"{source}: a question's {key} is a string, got "
                                  f"{values[key]!r}")
        check_thresholds(values, source)
        return cls(**values)

    def runs(self, frame: pd.DataFrame) -> pd.DataFrame:
        """The runs of ``frame`` this question covers."""
        for key, allowed in self.where:
            if key not in frame:
                raise ConfigError(f"question {self.name!r}: no run setting {key!r}")
            frame = frame[frame[key].map(value_label).isin(allowed)]
        return frame


# A question's numbers and what each must be; written so that NaN fails too (every
# comparison with NaN is false)
THRESHOLDS = {"alpha": (lambda v: 0 < v < 1, "in (0, 1)"),
              "delta": (lambda v: 0 < v < math.inf, "a finite number > 0"),
              "margin": (lambda v: 0 < v < math.inf, "a finite number > 0"),
              "looks": (lambda v: v >= 1 and v == int(v), "a whole number >= 1")}


def check_thresholds(entry: dict, source: str) -> None:
    """A question's α, δ, margin and looks (those ``entry`` sets), each a number in its
    range, or a ConfigError naming ``source``: for a sweep file's [[question]] tables and
    for the questions run records keep."""
    name = entry.get("name", Question.name)
    for key, (ok, wanted) in THRESHOLDS.items():
        if key not in entry:
            continue
        value = entry[key]
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ConfigError(f"{source}: a question's {key} is a number, got {value!r}")
        if not ok(value):
            raise ConfigError(f"{source}: question {name!r} has {key} {value!r}, not "
                              f"{wanted}; a question needs 0 < alpha < 1, finite delta > 0 "
                              "and margin > 0, and a whole number of looks >= 1")


def planned(a: pd.DataFrame, b: pd.DataFrame, axes: list[str]) -> bool:
    """Whether arms ``a`` and ``b`` differ in exactly one thing (the method, or one arm
    setting such as the augmentation), the contrasts a report is run to make. A setting a
    method does not have ("" in its rows, e.g. λ of regression) matches any value, and two
    methods' learning rates do not count: each trains at its own (Method.learning_rate)."""
    first_a, first_b = a.iloc[0], b.iloc[0]
    differ = int(first_a.method != first_b.method)
    for axis in axes:
        if axis == "lr" and differ:
            continue
        value_a, value_b = first_a[axis], first_b[axis]
        if axis == "options":
            value_a, value_b = value_label(value_a), value_label(value_b)
        differ += "" not in (value_a, value_b) and value_a != value_b
    return differ == 1


def _is_plain(arm: pd.DataFrame, axes: list[str]) -> bool:
    return all(arm[a].iloc[0] in ("", PLAIN_VALUES.get(a)) for a in axes)


def model_differences(a: pd.DataFrame, b: pd.DataFrame) -> list[list[float]]:
    """Per shared seed, arm b's Acc@30 minus arm a's on each test model (the column
    test_acc30_by_model: model id -> Acc@30); empty where a run lacks it."""
    if ACC30_BY_MODEL not in a or ACC30_BY_MODEL not in b \
            or a[ACC30_BY_MODEL].isna().all():
        return []
    by_a, by_b = (by_replicate(rows)[ACC30_BY_MODEL].first() for rows in (a, b))
    table = []
    for seed in by_a.index.intersection(by_b.index):
        model_a, model_b = by_a[seed], by_b[seed]
        if not isinstance(model_a, dict) or not isinstance(model_b, dict) \
                or set(model_a) != set(model_b):
            return []
        table.append([model_b[m] - model_a[m] for m in sorted(model_a)])
    return table if len({len(row) for row in table}) == 1 else []


def _pairs(arms: list) -> list[tuple]:
    """Which pairs of a group's arms are compared: every later arm against every earlier
    one in report order; when a group has more than MAX_ALL_PAIRS arms, every arm against
    the first (the baseline), each against its own method's plain arm (λ against
    λ = auto), and every two methods under the same settings."""
    pairs = [(arms[i], arms[j]) for j in range(len(arms)) for i in range(j)]
    if len(arms) <= MAX_ALL_PAIRS:
        return pairs
    axes = [a for a in arm_axes(pd.concat([rows for _, rows in arms]))]
    chosen = [(arms[0], arm) for arm in arms[1:]]
    chosen += [(plain, arm) for plain in arms[1:] if _is_plain(plain[1], axes)
               for arm in arms[1:] if arm is not plain
               and arm[1].method.iloc[0] == plain[1].method.iloc[0]]
    names = {(a[0], b[0]) for a, b in chosen}
    chosen += [(arms[i], arms[j]) for j in range(len(arms)) for i in range(1, j)
               if arms[i][1].method.iloc[0] != arms[j][1].method.iloc[0]
               and planned(arms[i][1], arms[j][1], axes) and (arms[i][0], arms[j][0]) not in names]
    return chosen


def arm_pairs(frame: pd.DataFrame, categories=None):
    """Each pair of arms ``_pairs`` compares, in every (category, labels, views) group:
    (category, group, (name, runs) of a, (name, runs) of b, whether it is planned)."""
    axes = arm_axes(frame)
    for category in category_order(frame, categories):
        in_category = frame[frame.category == category]
        for _, key in settings_in(in_category, GROUP_AXES).iterrows():
            group = rows_at(in_category, key, GROUP_AXES)
            for (name_a, a), (name_b, b) in _pairs(arm_groups(group, axes)):
                yield category, group, (name_a, a), (name_b, b), planned(a, b, axes)


def planned_families(frame: pd.DataFrame, questions: list[Question]) -> dict[str, int]:
    """Each question's planned contrasts among the arms of ``frame`` (runs or cells still
    to run: only their settings are read)."""
    return {q.name: sum(row[-1] for row in arm_pairs(q.runs(_with_cells(frame))))
            for q in questions}


def paired_rows(frame: pd.DataFrame, categories=None, descriptive: bool = True
                ) -> list[dict]:
    """Seed-by-seed differences ``b - a`` between the arms of each (category, labels,
    views) group (the pairs of ``_pairs``), each with its tests but no verdict yet
    (``decide`` gives those). ``planned``: the pair differs in one thing; the others are
    exploratory, unadjusted and never a verdict. Each row names the cells of its two arms,
    so a report that shows part of the runs can find the contrasts it shows. Without
    ``descriptive``, Acc@30 alone and no Wilcoxon: what a look's decisions read."""
    rows = []
    for category, group, (name_a, a), (name_b, b), is_planned in arm_pairs(frame, categories):
        record = {"category": category,
                  **{k: group[k].iloc[0].item() for k in GROUP_AXES},
                  "labelled_models": labelled_count(group),
                  "a": name_a, "b": name_b, "planned": is_planned,
                  "cells_a": sorted(a.cell), "cells_b": sorted(b.cell)}
        for column in [m.name for m in RESULT] if descriptive else [PRIMARY]:
            values_a, values_b = by_seed(a, column), by_seed(b, column)
            seeds = values_a.index.intersection(values_b.index)
            record[column] = {**stats.paired(values_a[seeds], values_b[seeds], descriptive),
                              "planned": record["planned"], "verdict": "",
                              "p_t_holm": None}
            if column == PRIMARY:  # the seed pairs the equivalence test is about
                pairs = (values_a[seeds].to_numpy(), values_b[seeds].to_numpy())
        primary = record[PRIMARY]
        differences = model_differences(a, b)
        primary["ci_test"] = stats.with_test_models(differences)
        primary["_differences"] = differences
        primary["_pairs"] = pairs
        rows.append(record)
    return rows


def verdict(result: dict, question: Question, family: int, higher_is_better: bool = True
            ) -> str:
    """One contrast's word under the rule of this module's docstring. Where both tests pass,
    the word is "ahead" and ``result["also"]`` says the equivalence too."""
    if not result.get("planned"):
        return "exploratory"
    n = result["n"]
    needed = pairs_to_decide(stats.seeds_needed(result.get("sd"), question.delta,
                                                question.level / max(family, 1), POWER))
    if needed is None:
        plan = ""
    elif needed <= n:  # power enough for δ already: what is seen is a smaller difference
        plan = (f" ({n} pairs would find δ = {question.delta:g}; the difference seen is "
                f"{result['mean']:+.1f})")
    else:
        plan = f" (needs ≈{needed} pairs for δ = {question.delta:g})"
    if n < stats.VERDICT_MIN_N:
        return f"undecided: n < {stats.VERDICT_MIN_N}" + plan
    p_eq, narrow = result.get("p_tost_holm"), result.get("ci_test_eq")
    within = p_eq is not None and p_eq < question.level and not (
        narrow and (narrow[0] <= -question.margin or narrow[1] >= question.margin))
    p, wide = result.get("p_t_holm"), result.get("ci_test")
    if p is not None and p < question.level and not (wide and wide[0] <= 0 <= wide[1]):
        if within:
            result["also"] = f"within ±{question.margin:g}"
        return "B ahead" if (result["mean"] > 0) == higher_is_better else "A ahead"
    if within:
        return f"equivalent within ±{question.margin:g}"
    return "undecided" + plan


def pairs_to_decide(needed: int | None) -> int | None:
    """The pairs a test needs, but never under the VERDICT_MIN_N a verdict takes."""
    return None if needed is None else max(needed, stats.VERDICT_MIN_N)


def _with_cells(frame: pd.DataFrame) -> pd.DataFrame:
    """Runs name their cell; a frame made up by hand may not (then its row labels do)."""
    if "cell" in frame:
        return frame.reset_index(drop=True)
    return frame.reset_index(drop=True).assign(cell=[f"row {i}" for i in range(len(frame))])


def decide(frame: pd.DataFrame, questions: list[Question], categories=None,
           descriptive: bool = True) -> list[dict]:
    """Every question's contrasts with their verdicts: its planned contrasts' t-tests and
    TOSTs are one family; the exploratory pairs come along unadjusted. ``descriptive``:
    as paired_rows."""
    frame = _with_cells(frame)
    rows = []
    for question in questions:
        runs = question.runs(frame)
        if runs.empty:
            continue
        contrasts = paired_rows(runs, categories, descriptive)
        family = [row for row in contrasts if row["planned"]]
        size = max(len(family), question.family)
        for row in contrasts:
            row["question"], row["family"] = question.name, size
            result = row[PRIMARY]
            pairs = result.pop("_pairs")
            differences = result.pop("_differences")
            result["p_tost"] = stats.tost_paired(*pairs, question.margin) \
                if row["planned"] else None
            result["ci_test_eq"] = stats.with_test_models(differences,
                                                          1 - 2 * question.level)
            # the difference as an estimate that covers the test models too, for
            # comparing it with the same contrast on another dataset
            result["estimate"] = stats.sample_with_models(differences) or {
                "n": result["n"], "mean": result["mean"], "sem": result["sem"]}
        # every planned contrast is in the family, tested or not (p = 1 until it is); its
        # t-test and TOST hypotheses are one family, so any false word is at the level
        found = {key: [row[PRIMARY][key] for row in family] for key in ("p_t", "p_tost")}
        padded = [[1.0 if p is None else p for p in found[key]] + [1.0] * (size - len(family))
                  for key in ("p_t", "p_tost")]
        adjusted = dict(zip(("p_t", "p_tost"),
                            stats.holm_with_exclusive_pairs(*padded),
                            strict=True))
        for key in ("p_t", "p_tost"):
            for row, p, raw in zip(family, adjusted[key], found[key], strict=False):
                row[PRIMARY][f"{key}_holm"] = None if raw is None else p
        for row in contrasts:
            row[PRIMARY]["verdict"] = verdict(row[PRIMARY], question, size)
        rows += contrasts
    return rows


def shown(rows: list[dict], frame: pd.DataFrame) -> list[dict]:
    """The contrasts whose two arms both have runs in ``frame`` (the runs a report shows),
    each renamed as that report names its arms; their verdicts are the question's."""
    frame = _with_cells(frame)
    names = dict(zip(frame.cell, with_arm_names(frame).arm, strict=True))
    out = []
    for row in rows:
        a = sorted({names[c] for c in row["cells_a"] if c in names})
        b = sorted({names[c] for c in row["cells_b"] if c in names})
        if a and b:
            out.append({**row, "a": a[0], "b": b[0]})
    return out


def best_arm(rows: pd.DataFrame, column: str, higher_is_better: bool, contrasts: dict):
    """The method with the best mean among ``rows`` (one setting of one category) if the
    engine puts it ahead of every other method there; else None. ``contrasts``: the
    verdict rows keyed by (category, labels, views, arm a, arm b)."""
    by_method = dict(list(rows.groupby("method")))
    if len(by_method) < 2 or column != PRIMARY:
        return None
    sign = 1 if higher_is_better else -1
    best = max(by_method, key=lambda m: sign * by_method[m][column].mean())
    first = rows.iloc[0]
    key = (first.category, float(first.labels), int(first.views))
    arm = {method: sub.arm.iloc[0] for method, sub in by_method.items()}
    for method in by_method:
        if method == best:
            continue
        ahead = contrasts.get((*key, arm[method], arm[best]), {}).get(column, {})
        behind = contrasts.get((*key, arm[best], arm[method]), {}).get(column, {})
        if ahead.get("verdict") != "B ahead" and behind.get("verdict") != "A ahead":
            return None
    return best


def is_decided(word: str) -> bool:
    return word.endswith("ahead") or word.startswith("equivalent")



def verdict_rows(frame: pd.DataFrame, categories=None, questions=None) -> list[dict]:
    """The verdicts of ``questions`` (default: one, every planned contrast) on ``frame``,
    named as ``frame`` names its arms: what a report of all of ``frame`` shows."""
    return shown(decide(frame, questions or [Question()], categories), frame)
