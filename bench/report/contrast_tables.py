"""Markdown tables of contrasts: paired differences, verdicts, transfer between datasets,
dataset gaps, paired spread and a comparison against another store. Formatting only:
every test and verdict comes in from bench/verdicts/rule.py and stats.py."""

from __future__ import annotations

import math

import pandas as pd

from bench.metrics import ACC30_BY_MODEL, MEDERR, PRIMARY, RESULT
from bench.report.markdown import plain
from bench.report.tables import difference_interval, fmt_values
from bench.verdicts import stats
from bench.verdicts.arms import (
    GROUP_AXES,
    arm_axes,
    arm_groups,
    category_order,
    labels_label,
    rows_at,
    settings_in,
    value_label,
)
from bench.verdicts.rule import is_decided


def paired_table(rows: list[dict]) -> str | None:
    """Every pair of the verdict rows, planned and exploratory: Acc@30 with its Holm and
    TOST p-values and verdict (planned pairs), MedErr with its unadjusted tests only."""
    if not rows:
        return None
    with_views = len({row["views"] for row in rows}) > 1
    lines = ["| B − A | Category | Labels | " + ("Views | " if with_views else "") +
             "Pairs | ΔAcc@30 [95% CI] | p (t) | p (t, Holm) | p (TOST, Holm) | Verdict | "
             "p (Wilcoxon) | ΔMedErr [95% CI] | p (t) | p (Wilcoxon) |",
             "|---|---|---|" + ("---|" if with_views else "") + "---:|" * 10]
    for row in rows:
        result, error = row[PRIMARY], row[MEDERR.name]
        cells = [f"{row['b']} − {row['a']}", row["category"],
                 labels_label(row["labels"], row.get("labelled_models")),
                 *([str(row["views"])] if with_views else []), pairs_cell(result)]
        if result["n"] == 0:
            lines.append("| " + " | ".join(cells + ["–"] * 9) + " |")
            continue
        adjusted = [stats.fmt_p(result[key], result["n"], alpha=stats.ALPHA)
                    if result["planned"] else "–" for key in ("p_t_holm", "p_tost_holm")]
        cells += [_difference_cell(result), stats.fmt_p(result["p_t"], result["n"]),
                  *adjusted, result["verdict"],
                  stats.fmt_p(result["p_wilcoxon"], result["n"], stats.WILCOXON_MIN_N),
                  _difference_cell(error), stats.fmt_p(error["p_t"], error["n"]),
                  stats.fmt_p(error["p_wilcoxon"], error["n"], stats.WILCOXON_MIN_N)]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def pairs_cell(result: dict) -> str:
    """The pairs a verdict is of, and the look that gave it where a later look's runs
    could not take it back (bench/verdicts/looks.py)."""
    return f"{result['n']} (look {result['look']})" if result.get("look") else str(result["n"])


def verdict_words(result: dict) -> str:
    """A contrast's verdict as a report prints it: both words where both tests passed, and
    "provisional" on a word given between two planned looks (bench/verdicts/plan.py)."""
    word = result["verdict"] + (f", and {result['also']}" if result.get("also") else "")
    return (word + (" (provisional: between two looks)" if result.get("provisional") else "")
            + (" †" if result.get("unasked") else ""))


def _all_pairs(result: dict) -> str:
    """Beside a deciding look's difference: that of every pair the records hold."""
    every = result.get("all_pairs")
    if not every:
        return ""
    ci = f" {difference_interval(every['ci'])}" if every["ci"] else ""
    return f"; all {every['n']} pairs: {every['mean']:+.1f}{ci}"


def verdict_table(rows: list[dict]) -> str | None:
    """The planned contrasts alone, each with its question's verdict on Acc@30: the table
    a summary of the report quotes (``rows``: the verdict rows)."""
    rows = [row for row in rows if row["planned"]]
    if not rows:
        return None
    with_test = any(row[PRIMARY].get("ci_test") for row in rows)
    several = len({row["question"] for row in rows}) > 1
    lines = ["| " + ("Question | " if several else "") + "B − A | Category | Labels | "
             "Pairs | ΔAcc@30 [95% CI] | " + ("95% CI with the test models | " if with_test
                                              else "")
             + "p (t, Holm) | p (TOST, Holm) | Verdict |",
             "|" + ("---|" if several else "") + "---|---|---|---:|---:|"
             + ("---:|" if with_test else "") + "---:|---:|---|"]
    for row in rows:
        result = row[PRIMARY]
        wider = result.get("ci_test")
        test = ([difference_interval(wider) if wider else "–"] if with_test else [])
        cells = [*([plain(row["question"])] if several else []), f"{row['b']} − {row['a']}",
                 row["category"], labels_label(row["labels"], row.get("labelled_models")),
                 pairs_cell(result),
                 _difference_cell(result) + _all_pairs(result), *test,
                 stats.fmt_p(result["p_t_holm"], result["n"], alpha=stats.ALPHA),
                 stats.fmt_p(result["p_tost_holm"], result["n"], alpha=stats.ALPHA),
                 verdict_words(result)]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"



def transfer_table(rows: list[dict]) -> str | None:
    """For a category under two or more datasets (``car@real``, ``car@procedural``): each
    planned contrast beside itself on every other dataset, and whether its verdict
    carries over. The datasets' runs see different models, so the difference between two
    datasets' differences is unpaired: Welch's t on the two estimates, each with the
    standard error that also covers its test models. ``rows``: the verdict rows."""
    planned_rows = [r for r in rows if r["planned"] and "@" in r["category"]]
    by_key: dict[tuple, dict[str, dict]] = {}
    for row in planned_rows:
        category, dataset = row["category"].split("@", 1)
        by_key.setdefault((category, row["b"], row["a"], row["labels"], row["views"]),
                          {})[dataset] = row[PRIMARY]
    pairs = [(key, results) for key, results in by_key.items() if len(results) > 1]
    if not pairs:
        return None
    lines = ["| B − A | Category | Labels | Dataset 1: ΔAcc@30 [95% CI], verdict | "
             "Dataset 2: ΔAcc@30 [95% CI], verdict | 2 − 1 [95% Welch CI] | p (Welch) | "
             "Transfers? |", "|---|---|---|---|---|---:|---:|---|"]
    for (category, b, a, labels, _), results in pairs:
        first, *others = sorted(results)
        for second in others:
            one, two = results[first], results[second]
            gap = stats.welch(one["estimate"], two["estimate"]) \
                if one["estimate"]["sem"] is not None and two["estimate"]["sem"] is not None \
                else None
            cells = [f"{b} − {a}", category, value_label(labels),
                     _contrast_cell(first, one), _contrast_cell(second, two),
                     *_welch_cells(gap, min(one["n"], two["n"])),
                     _transfers(first, one["verdict"], second, two["verdict"])]
            lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"



def dataset_gap_table(frame: pd.DataFrame, categories=None) -> str | None:
    """Each arm of a category run on two or more datasets (``aeroplane@real``,
    ``aeroplane@procedural``): its mean on the first dataset and on each other one, and
    the gap, with Welch's interval and p (the datasets' runs see different models: not
    paired). Acc@30's standard errors cover each dataset's test models where the runs'
    per-model values are known; MedErr's cover the seeds only. Unadjusted: no family."""
    rows = frame[frame.category.str.contains("@", regex=False)]
    if rows.category.nunique() < 2:
        return None
    parts = rows.category.str.split("@", n=1, expand=True)
    rows = rows.assign(base=parts[0], on=parts[1])
    axes = arm_axes(rows)
    lines = ["| Arm | Category | Labels | Datasets (1, 2) | "
             + " | ".join(f"{name} 1 | {name} 2 | 2 − 1 [95% Welch CI] | p"
                          for name in (m.label for m in RESULT)) + " |",
             "|---|---|---|---|" + "---:|---:|---:|---:|" * len(RESULT)]
    for base in dict.fromkeys(c.split("@")[0] for c in category_order(rows, categories)):
        in_base = rows[rows.base == base]
        for _, key in settings_in(in_base, GROUP_AXES).iterrows():
            group = rows_at(in_base, key, GROUP_AXES)
            for arm, runs in arm_groups(group, axes):  # each arm on every dataset
                first, *others = sorted(runs.on.unique())
                for second in others:
                    cells = [arm, base, value_label(key["labels"]), f"{first}, {second}"]
                    for column in (m.name for m in RESULT):
                        one, two = (runs[runs.on == d] for d in (first, second))
                        gap = stats.welch(*(_arm_estimate(r, column) for r in (one, two)))
                        cells += [fmt_values(one[column]), fmt_values(two[column]),
                                  *_welch_cells(gap, min(len(one), len(two)))]
                    lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"



def _arm_estimate(runs: pd.DataFrame, column: str) -> dict:
    """An arm's mean on one dataset as stats.welch takes it: over seeds and test models
    for Acc@30 where every run has its per-model values, over seeds otherwise."""
    if column == PRIMARY and ACC30_BY_MODEL in runs:
        by_model = list(runs[ACC30_BY_MODEL])
        if all(isinstance(m, dict) for m in by_model) and len({tuple(sorted(m)) for m
                                                                in by_model}) == 1:
            estimate = stats.sample_with_models([[m[k] for k in sorted(m)] for m in by_model])
            if estimate is not None:
                return estimate
    return stats.sample(runs[column])



def _welch_cells(gap: dict | None, n: int) -> list[str]:
    """A Welch gap (stats.welch) as its ``+1.2 [-0.3, +2.7]`` and p cells."""
    if gap is None:
        return ["–", "–"]
    return [f"{gap['mean']:+.1f} {difference_interval(gap['ci'])}", stats.fmt_p(gap["p"], n)]



def _difference_cell(result: dict) -> str:
    """A paired difference as ``+1.2 [-0.3, +2.7]`` (no interval under T_MIN_N pairs)."""
    ci = f" {difference_interval(result['ci'])}" if result["ci"] else ""
    return f"{result['mean']:+.1f}{ci}" if result["n"] else "–"



def _contrast_cell(dataset: str, result: dict) -> str:
    return f"{dataset}: {_difference_cell(result)}, {result['verdict']}"



def _transfers(first: str, verdict_1: str, second: str, verdict_2: str) -> str:
    """Whether a contrast's verdict on one dataset is the verdict on the other."""
    resolved = {v for v in (verdict_1, verdict_2) if is_decided(v)}
    if verdict_1 == verdict_2 and resolved:
        return f"yes ({verdict_1})"
    if not resolved:
        return "neither decided"
    if len(resolved) == 2:
        return "reversed" if {verdict_1, verdict_2} == {"A ahead", "B ahead"} else "differs"
    return f"only on {first if verdict_1 in resolved else second}"



def spread_rows(frame: pd.DataFrame, categories=None, column: str = PRIMARY) -> list:
    """For each arm run on two or more label seeds, each with two or more seeds: how much
    of the spread of ``column`` comes from which models are labelled and how much from the
    initialisation and draw order (stats.variance_components, label seed as the factor).
    The label seed picks the labelled validation models too, so its share holds both."""
    if "label_seed" not in frame:
        return []
    out = []
    for category in category_order(frame, categories):
        in_category = frame[frame.category == category]
        for _, key in settings_in(in_category, GROUP_AXES).iterrows():
            for name, rows in arm_groups(rows_at(in_category, key, GROUP_AXES), arm_axes(frame)):
                per_label = rows.groupby("label_seed")[column]
                if per_label.ngroups < 2 or per_label.count().min() < 2:
                    continue
                between, within = stats.variance_components(
                    [group.to_numpy() for _, group in per_label])
                out.append({"arm": name, "category": category,
                            "labels": key["labels"].item(), "label_seeds": per_label.ngroups,
                            "seeds": int(rows.seed.nunique()),
                            "sd_labelled_set": math.sqrt(between),
                            "sd_initialisation": math.sqrt(within),
                            "labelled_set_share": between / (between + within)
                            if between + within > 0 else math.nan})
    return out



def spread_table(frame: pd.DataFrame, categories=None) -> str | None:
    rows = spread_rows(frame, categories)
    if not rows:
        return None
    lines = ["| Arm | Category | Labels | Label seeds × seeds | SD from the labelled models "
             "(training and validation) | "
             "SD from the initialisation | Labelled set's share of the variance |",
             "|---|---|---|---:|---:|---:|---:|"]
    lines += [f"| {r['arm']} | {r['category']} | {value_label(r['labels'])} | "
              f"{r['label_seeds']} × {r['seeds']} | {r['sd_labelled_set']:.1f} | "
              f"{r['sd_initialisation']:.1f} | {100 * r['labelled_set_share']:.0f}% |"
              for r in rows]
    return "\n".join(lines) + "\n"



def against_rows(frame: pd.DataFrame, other: pd.DataFrame) -> list[dict]:
    """The same cells (equal identity, so equal seed too) in two sweeps, e.g. before and
    after a change to a method: per arm, this sweep's runs minus the other's, paired by
    cell; Holm's adjustment runs over the arms of each metric."""
    columns = [m.name for m in RESULT]
    both = frame.merge(other[["cell", *columns]], on="cell", suffixes=("", "_other"))
    rows = []
    for category in category_order(both):
        in_category = both[both.category == category]
        for _, key in settings_in(in_category, GROUP_AXES).iterrows():
            group = rows_at(in_category, key, GROUP_AXES)
            for name, arm in arm_groups(group, arm_axes(frame)):
                record = {"arm": name, "category": category,
                          **{k: group[k].iloc[0].item() for k in GROUP_AXES}}
                for column in columns:
                    record[column] = stats.paired(arm[f"{column}_other"], arm[column])
                rows.append(record)
    for column in columns:
        adjusted = stats.holm([row[column]["p_t"] for row in rows])
        for row, p in zip(rows, adjusted, strict=True):
            row[column]["p_t_holm"] = p
    return rows



def against_table(rows: list[dict], name: str, other: str) -> str | None:
    if not rows:
        return None
    lines = [f"| Arm | Category | Labels | Pairs | ΔAcc@30 ({name} − {other}) [95% CI] | "
             "p (t) | p (t, Holm) | ΔMedErr [95% CI] | p (t) | p (t, Holm) |",
             "|---|---|---|---:|---:|---:|---:|---:|---:|---:|"]
    for row in rows:
        cells = [row["arm"], row["category"], value_label(row["labels"]),
                 str(row[PRIMARY]["n"])]
        for column in (m.name for m in RESULT):
            result = row[column]
            cells += [_difference_cell(result), stats.fmt_p(result["p_t"], result["n"]),
                      stats.fmt_p(result["p_t_holm"], result["n"])]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"
