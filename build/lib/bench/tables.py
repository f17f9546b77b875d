"""Markdown tables of a runs frame: pure functions, golden-file tested.

Tables follow the paper's layout: one row per (method, setting), two columns (Acc@30 ↑,
MedErr ↓) per category, each cell ``mean ± std (n)`` over seeds, the best per column and
setting in bold. A runs frame has one row per finished run (bench.report.COLUMNS).
"""

from __future__ import annotations

import numpy as np
import pandas as pd

SETTING_AXES = ("labels", "views", "lam")  # what a table row varies besides the method


def stopping_rule(params: dict) -> str:
    """How a run was told to end, in words (runs from before min_delta and lr_drops existed
    stopped at the first plateau and counted any gain)."""
    cuts = int(params.get("lr_drops", 0))
    rule = (f"cap {params['max_steps']} steps; plateau = {params['patience']} evaluations "
            f"(every {params['eval_every']} steps) without a val Acc@30 gain over "
            f"{float(params.get('min_delta', 0)):g} points; ")
    return rule + (f"{cuts} learning-rate cut(s) x{float(params['lr_drop_factor']):g}, then "
                   "stop" if cuts else "stop at the first plateau")


def method_order(methods) -> list[str]:
    """Baselines first, as the paper: each method's report_order in the registry."""
    from bench.registry import METHODS

    return METHODS.ordered(set(methods))


def category_order(frame: pd.DataFrame, categories=None) -> list[str]:
    """The categories present, in the dataset spec's order when it is given."""
    present = set(frame["category"].unique())
    listed = [c for c in categories or () if c in present]
    return listed + sorted(present - set(listed))


def _label(value) -> str:
    return f"{value:g}" if isinstance(value, float) else str(value)


def setting_axes(frame: pd.DataFrame) -> list[str]:
    varying = [a for a in SETTING_AXES if frame[a].nunique() > 1]
    return varying or ["labels"]


def _fmt(values: pd.Series, digits: int = 1) -> str:
    if len(values) == 0:
        return "–"
    std = values.std(ddof=1) if len(values) > 1 else 0.0
    return f"{values.mean():.{digits}f} ± {std:.{digits}f} ({len(values)})"


def markdown_table(frame: pd.DataFrame, categories=None) -> str:
    """The paper-layout table for the runs in ``frame`` (pure: golden-file tested)."""
    axes = setting_axes(frame)
    categories = category_order(frame, categories)
    methods = method_order(frame["method"].unique())
    header = ["Method", *[a.capitalize() for a in axes]]
    header += [f"{c} {m}" for c in categories for m in ("Acc@30 ↑", "MedErr ↓")]
    lines = ["| " + " | ".join(header) + " |",
             "|" + "|".join(["---"] * (1 + len(axes)) + ["---:"] * 2 * len(categories)) + "|"]
    settings = frame[axes].drop_duplicates().sort_values(axes, ascending=False)
    for _, setting in settings.iterrows():
        mask = np.logical_and.reduce([frame[a] == setting[a] for a in axes])
        group = frame[mask]
        best = {}
        for c in categories:
            means = group[group.category == c].groupby("method")[["test_acc30", "test_mederr"]]\
                .mean()
            if len(means) > 1:
                best[(c, "acc")] = means["test_acc30"].idxmax()
                best[(c, "err")] = means["test_mederr"].idxmin()
        for method in methods:
            rows = group[group.method == method]
            if rows.empty:
                continue
            cells = [method, *[_label(setting[a]) for a in axes]]
            for c in categories:
                sub = rows[rows.category == c]
                for key, column in (("acc", "test_acc30"), ("err", "test_mederr")):
                    text = _fmt(sub[column])
                    cells.append(f"**{text}**" if best.get((c, key)) == method and len(sub)
                                 else text)
            lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def summary_rows(frame: pd.DataFrame) -> list[dict]:
    """The results table as data: one record per method, category and setting."""
    axes = setting_axes(frame)
    rows = []
    for keys, group in frame.groupby(["method", "category", *axes], sort=False):
        record = dict(zip(["method", "category", *axes], keys, strict=True))
        for column in ("test_acc30", "test_mederr"):
            values = group[column]
            record[f"{column}_mean"] = float(values.mean())
            record[f"{column}_std"] = float(values.std(ddof=1)) if len(values) > 1 else 0.0
        record["n"], record["seeds"] = len(group), sorted(int(s) for s in group.seed)
        rows.append(record)
    order = {m: i for i, m in enumerate(method_order(frame["method"].unique()))}
    return sorted(rows, key=lambda r: (order[r["method"]], r["category"]))


def compute_table(frame: pd.DataFrame) -> str:
    lines = ["| Method | Runs | Median wall time (s) | Total wall time (min) | Median steps | "
             "Median training GFLOPs | Early-stopped | Hit step cap | Cut the learning rate |",
             "|---|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for method in method_order(frame["method"].unique()):
        rows = frame[frame.method == method]
        stopped = int((rows.stopped_by == "early_stopping").sum())
        capped = int((rows.stopped_by == "step_cap").sum())
        cut = int((rows.lr_cuts > 0).sum())
        lines.append(f"| {method} | {len(rows)} | {rows.wall_s.median():.0f} | "
                     f"{rows.wall_s.sum() / 60:.0f} | {rows.steps.median():.0f} | "
                     f"{rows.train_flops.median() / 1e9:.0f} | {stopped} | {capped} | {cut} |")
    return "\n".join(lines) + "\n"


DIAGNOSTICS = ("identity_ratio", "pose_ratio")


def diagnostics_table(frame: pd.DataFrame, categories=None) -> str | None:
    """Decoder ratios per method, category and label percent, over seeds (lower is
    better; about 1 means the decoder ignores the embedding or the pose)."""
    if not set(DIAGNOSTICS) <= set(frame.columns):
        return None
    rows = frame[frame.identity_ratio.notna()]
    if rows.empty:
        return None
    lines = ["| Method | Category | Labels | Identity ratio ↓ | Pose ratio ↓ |",
             "|---|---|---|---:|---:|"]
    for method in method_order(rows["method"].unique()):
        for category in category_order(rows, categories):
            sub = rows[(rows.method == method) & (rows.category == category)]
            for labels in sorted(sub["labels"].unique(), reverse=True):
                cell = sub[sub.labels == labels]
                lines.append(f"| {method} | {category} | {labels:g} | "
                             f"{_fmt(cell.identity_ratio, 2)} | {_fmt(cell.pose_ratio, 2)} |")
    return "\n".join(lines) + "\n"


def published_table(preset: str) -> str | None:
    from bench.paper_numbers import PUBLISHED

    if preset not in PUBLISHED:
        return None
    table, axis = PUBLISHED[preset]
    categories = list(next(iter(table.values())))
    lines = [f"| Method | {axis.capitalize()} | " +
             " | ".join(f"{c} Acc@30 | {c} MedErr" for c in categories) + " |",
             "|---|---|" + "---:|" * 6]
    for (method, setting), values in table.items():
        cells = " | ".join(f"{values[c][0]:.1f} | {values[c][1]:.1f}" for c in categories)
        lines.append(f"| {method} | {setting} | {cells} |")
    return "\n".join(lines) + "\n"
