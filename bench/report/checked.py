"""One check of a sweep's run records, for every reader of them (`report --from`, `plan
--from`, `index`, `sweep --resume-from`): records.read checks the files, the columns and
their types, this module the values. A value a finished run cannot have (an Acc@30 that
is empty, infinite or outside 0-100, a duplicated cell, a label percent of 1e308, a
question's α of 7) is refused with one line naming the file, instead of reaching a
report as '+nan' or as a setting of its own.
"""

from __future__ import annotations

import dataclasses
import math

import pandas as pd

from bench import metrics
from bench.config import RunConfig
from bench.errors import ConfigError
from bench.geometry import SURE_SHARES
from bench.verdicts.rule import check_thresholds

# A measure's range, by its unit; a Metric's name on another split or over its surest
# share has its unit
RANGES = {"%": (0.0, 100.0), "°": (0.0, 180.0)}
REQUIRED = (metrics.ACC30.name, metrics.MEDERR.name)  # every finished run has them
NEVER_INFINITE = ("wall_s", "train_flops", "steps", "lr_cuts", "labelled_models",
                  "val_images")
# column -> the run setting whose range (RunConfig's) its values keep, and what it must be;
# a record's label seed is the resolved one, so it has a seed's range (no -1)
SETTINGS = {"labels": ("labels", "a label percent in [0, 100]"),
            "views": ("views", "a view count (0: every view the dataset has)"),
            "lr": ("lr", "a positive, finite learning rate"),
            "seed": ("seed", "a seed >= 0"),
            "label_seed": ("seed", "a seed >= 0")}
VALID = {f.name: f.metadata["valid"][0] for f in dataclasses.fields(RunConfig)
         if f.metadata["valid"]}


def measured_ranges() -> dict[str, tuple[float, float]]:
    """runs.csv column -> the range of the measure it holds."""
    found = {}
    for value in vars(metrics).values():
        if isinstance(value, metrics.Metric) and value.unit in RANGES:
            for name in (value.name, value.on("val"),
                         *(metrics.surest(value, share) for share in SURE_SHARES)):
                found[name] = RANGES[value.unit]
    return {name: span for name, span in found.items() if name in metrics.COLUMNS}


def _refuse(path, column: str, rows: pd.DataFrame, wanted: str) -> None:
    """The one-line error for ``rows`` of a records table whose ``column`` is not
    ``wanted``, naming the first of them."""
    cell, value = rows.cell.iloc[0], rows[column].iloc[0]
    raise ConfigError(f"{path}: {column} of cell {cell} is {value}, not {wanted} "
                      f"({len(rows)} row(s) like it)")


def check_runs(runs: pd.DataFrame, path) -> None:
    """Measures and settings in range, counts and times finite, unique run ids and cells,
    or a ConfigError naming ``path`` (runs.csv)."""
    def refuse(column: str, rows: pd.DataFrame, wanted: str) -> None:
        _refuse(path, column, rows, wanted)

    for column in REQUIRED:
        empty = runs[runs[column].isna()]
        if len(empty):
            refuse(column, empty, "a number: every finished run has one")
    for column, (low, high) in measured_ranges().items():
        values = runs[column]
        outside = runs[values.notna() & ~values.between(low, high)]
        if len(outside):
            refuse(column, outside, f"in [{low:g}, {high:g}]")
    for column, (setting, wanted) in SETTINGS.items():
        values = pd.to_numeric(runs[column], errors="coerce")
        outside = runs[~values.map(lambda v, ok=VALID[setting]: bool(ok(v)))]
        if len(outside):
            refuse(column, outside, wanted)
    for column in NEVER_INFINITE:  # a decoder's error ratio may be: a zero error over one
        infinite = runs[runs[column].abs() == math.inf]
        if len(infinite):
            refuse(column, infinite, "finite")
    for column in NAME_COLUMNS:
        marked = runs[runs[column].astype(str).map(has_markup)]
        if len(marked):
            refuse(column, marked, f"a name without any of {MARKUP!r}")
    for column in ("run_id", "cell"):
        twice = runs[runs[column].duplicated()]
        if len(twice):
            raise ConfigError(f"{path}: {column} {twice[column].iloc[0]} is on "
                              f"{runs[column].eq(twice[column].iloc[0]).sum()} rows; each "
                              "finished cell is one row")


# Settings and names a report places in tables, file names and commands as they are: a
# character that opens HTML, splits a table row or closes a code span is no part of one.
# (Free text, a stopping rule or a question's text, is escaped where it is shown.)
NAME_COLUMNS = tuple(c for c in metrics.TEXT_COLUMNS if c != "stopping_rule")
MARKUP = "<>|`\n\r"
ROUND_PLAN = ("first", "step", "max_seeds")  # a sweep in rounds: bench/sweep/rounds.py
META_TYPES = {"sweep": str, "preset": str, "commands": list, "figures": dict,
              "questions": list, "reports": dict, "rounds": list, "round_plan": dict,
              "categories": list, "method_order": list}


TYPE_WORDS = {list: "list", dict: "table", str: "string", int: "whole number",
              float: "number"}


def check_meta(meta: dict, path) -> None:
    """meta.json's fields of the types ``write`` gives them, and each question's α, δ and
    margin in range, or a ConfigError naming ``path``."""
    for key, kind in META_TYPES.items():
        if key in meta and not isinstance(meta[key], kind):
            raise ConfigError(f"{path}: {key} is {meta[key]!r}, not a {TYPE_WORDS[kind]}")
    for key in ("commands", "rounds", "categories", "method_order"):
        if not all(isinstance(item, str) for item in meta.get(key, [])):
            raise ConfigError(f"{path}: {key} is a list of strings")
    names = [meta.get("sweep", ""), meta.get("preset", ""), *meta.get("categories", []),
             *meta.get("method_order", []), *meta.get("reports", {})]
    if any(has_markup(name) for name in names):
        raise ConfigError(f"{path}: {next(n for n in names if has_markup(n))!r} is no name: "
                          f"a sweep, report, category or method name has none of {MARKUP!r}")
    if not all(isinstance(shown, dict) for shown in meta.get("figures", {}).values()):
        raise ConfigError(f"{path}: figures maps a report to its {{file: caption}}")
    names = []
    for question in meta.get("questions", []):
        if not isinstance(question, dict) or not isinstance(question.get("name"), str):
            raise ConfigError(f"{path}: a question is a table with a name")
        names.append(question["name"])
        check_thresholds(question, str(path))
        where = question.get("where")
        if not (isinstance(where, list) and all(
                isinstance(pair, list) and len(pair) == 2 and isinstance(pair[0], str)
                and isinstance(pair[1], list) for pair in where)):
            raise ConfigError(f"{path}: question {question['name']!r} has where {where!r}, "
                              f"not a list of [setting, [value, ...]] pairs")
        if not isinstance(question.get("text", ""), str):
            raise ConfigError(f"{path}: question {question['name']!r} has a text that is "
                              f"not a string")
    plan = meta.get("round_plan") or {}
    if plan and not (set(plan) == set(ROUND_PLAN) and all(
            isinstance(plan[k], int) and not isinstance(plan[k], bool) and plan[k] >= 1
            for k in ROUND_PLAN)):
        raise ConfigError(f"{path}: round_plan is {plan!r}, not whole numbers "
                          f"{', '.join(ROUND_PLAN)} of at least 1")
    if len(set(names)) < len(names):
        raise ConfigError(f"{path}: two questions are named "
                          f"{next(n for n in names if names.count(n) > 1)!r}")


def has_markup(text: str) -> bool:
    return any(character in MARKUP for character in str(text))


def check_numbers(table: pd.DataFrame, columns: tuple, path) -> None:
    """``columns`` of a records table (curves.csv, by_model.csv) numbers, finite where
    given, or a ConfigError naming ``path``: a word there once crashed a report half
    written."""
    for column in columns:
        values = pd.to_numeric(table[column], errors="coerce")
        bad = table[(values.isna() & table[column].notna()) | values.abs().eq(math.inf)]
        if len(bad):
            _refuse(path, column, bad, "a finite number")
