"""Markdown tables of a runs frame: pure functions, golden-file tested.

Tables follow the paper's layout: one row per (method, setting), two columns (Acc@30 ↑,
MedErr ↓) per category, each cell ``mean ± std [95% CI] (n)`` over seeds. An Acc@30 cell
is bold only when the verdict engine (bench/verdicts/rule.py) puts its method ahead of
every other method in that setting. A runs frame has one row per finished run
(bench.metrics.COLUMNS). Formatting only: every test and verdict comes in.
"""

from __future__ import annotations

import math

import pandas as pd

from bench import geometry
from bench.metrics import (
    ACC30,
    ACC30_FOLDED,
    ACC30_MIRROR_X,
    ACC30_MIRROR_Y,
    AZIMUTH_BY_MODEL,
    AZIMUTH_MEDERR,
    ELEVATION_MEDERR,
    FLIP_SHARE,
    MEDERR,
    QUARTER_SHARE,
    RESULT,
    UNCERTAINTY_AUROC,
    surest,
)
from bench.verdicts import stats
from bench.verdicts.arms import (
    GROUP_AXES,
    arm_axes,
    arm_groups,
    axis_header,
    by_replicate,
    by_seed,
    category_order,
    labelled_count,
    labels_label,
    method_order,
    replicate_name,
    rows_at,
    setting_axes,
    settings_in,
    table_axes,
    value_label,
    with_arm_names,
)
from bench.verdicts.rule import best_arm


def difference_interval(interval) -> str:
    """A paired difference's interval as reports print it: "[-1.2, +3.4]"."""
    return f"[{interval[0]:+.1f}, {interval[1]:+.1f}]"


def fmt_values(values: pd.Series, digits: int = 1, interval: bool = False) -> str:
    if len(values) == 0:
        return "–"
    if len(values) == 1:  # one seed has no spread: a "± 0.0" would claim one
        return f"{values.iloc[0]:.{digits}f} (1)"
    std = values.std(ddof=1)
    low, high = stats.t_interval(values)
    ci = f" [{low:.{digits}f}, {high:.{digits}f}]" if interval and not math.isnan(low) else ""
    return f"{values.mean():.{digits}f} ± {std:.{digits}f}{ci} ({len(values)})"


def markdown_table(frame: pd.DataFrame, categories=None, split: str = "test",
                   contrasts: list[dict] | None = None) -> str:
    """The paper-layout table for the runs in ``frame`` (pure: golden-file tested), of the
    test split or, for a tuning sweep, of the validation split. ``contrasts``: the verdict
    rows (verdicts.shown) that decide the bold; none given, nothing is bold."""
    metrics = [(m.on(split), m.higher_is_better) for m in RESULT]
    axes = table_axes(frame)
    categories = category_order(frame, categories)
    methods = method_order(frame)
    header = ["Method", *[axis_header(a) for a in axes]]
    header += [f"{c} {m.label} {'↑' if m.higher_is_better else '↓'}" for c in categories
               for m in RESULT]
    lines = ["| " + " | ".join(header) + " |",
             "|" + "|".join(["---"] * (1 + len(axes)) + ["---:"] * 2 * len(categories)) + "|"]
    keyed = {(row["category"], float(row["labels"]), int(row["views"]), row["a"], row["b"]):
             row for row in contrasts or []}
    named = with_arm_names(frame)
    for _, setting in settings_in(named, axes).iterrows():
        group = rows_at(named, setting, axes)
        best = {(c, column): best_arm(group[group.category == c], column, higher, keyed)
                if split == "test" and (group.category == c).any() else None
                for c in categories for column, higher in metrics}
        for method in methods:
            rows = group[group.method == method]
            if rows.empty:
                continue
            cells = [method, *[value_label(setting[a]) for a in axes]]
            for c in categories:
                sub = rows[rows.category == c]
                for column, _ in metrics:
                    text = fmt_values(sub[column], interval=True)
                    cells.append(f"**{text}**" if best[(c, column)] == method else text)
            lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def summary_rows(frame: pd.DataFrame) -> list[dict]:
    """The results table as data: one record per method, category and setting."""
    axes = setting_axes(frame)
    rows = []
    for keys, group in frame.groupby(["method", "category", *axes], sort=False):
        record = dict(zip(["method", "category", *axes], keys, strict=True))
        for column in (m.name for m in RESULT):
            values = group[column]
            record[f"{column}_mean"] = float(values.mean())
            record[f"{column}_std"] = float(values.std(ddof=1)) if len(values) > 1 else 0.0
            record[f"{column}_ci95"] = list(stats.t_interval(values)) if len(values) > 1 \
                else None
        record["n"] = len(group)
        record["seeds"] = sorted(int(s) for s in group.seed)
        if "label_seed" in group:
            record["label_seeds"] = sorted(int(s) for s in group.label_seed)
        rows.append(record)
    order = {m: i for i, m in enumerate(method_order(frame))}
    return sorted(rows, key=lambda r: (order[r["method"]], r["category"]))


def budget_table(frame: pd.DataFrame) -> str:
    """What each method's tuning cost: its trials (distinct arms), the label seeds and
    seeds each ran on, its runs, and the labelled validation images a run chose on."""
    lines = ["| Method | Trials | Label seeds | Seeds | Runs | Labelled validation images "
             "per run |", "|---|---:|---|---|---:|---:|"]
    named = with_arm_names(frame)
    for method in method_order(frame):
        rows = named[named.method == method]
        images = rows.val_images.dropna()
        lines.append(f"| {method} | {rows.arm.nunique()} | "
                     f"{', '.join(str(s) for s in sorted(rows.label_seed.unique()))} | "
                     f"{', '.join(str(s) for s in sorted(rows.seed.unique()))} | {len(rows)} | "
                     f"{f'{images.median():.0f}' if len(images) else '?'} |")
    return "\n".join(lines) + "\n"


def compute_table(frame: pd.DataFrame) -> str:
    """Wall time, steps and stopping reasons per arm (a method and the arm settings that
    vary, such as λ: a larger λ can train longer)."""
    lines = ["| Method | Runs | Median wall time (s) | Total wall time (min) | Median steps | "
             "Median training GFLOPs | Early-stopped | Hit step cap | Cut the learning rate |",
             "|---|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for arm, rows in arm_groups(frame, arm_axes(frame)):
        stopped = int((rows.stopped_by == "early_stopping").sum())
        capped = int((rows.stopped_by == "step_cap").sum())
        cut = int((rows.lr_cuts > 0).sum())
        lines.append(f"| {arm} | {len(rows)} | {rows.wall_s.median():.0f} | "
                     f"{rows.wall_s.sum() / 60:.0f} | {rows.steps.median():.0f} | "
                     f"{rows.train_flops.median() / 1e9:.0f} | {stopped} | {capped} | {cut} |")
    return "\n".join(lines) + "\n"


DIAGNOSTICS = ("identity_ratio", "pose_ratio")


def _per_cell_table(rows: pd.DataFrame, categories, columns: dict[str, str],
                    digits: int = 1, cell_text=None) -> str:
    """One line per method, category and setting (the axes that vary); ``columns`` maps a
    frame column to its header, each shown as mean ± std (n) over seeds, or as
    ``cell_text(runs, column)`` gives it."""
    axes = table_axes(rows)  # a grid of labelled-model counts reads as counts alone
    axes = axes if "labelled_models" in axes else list(dict.fromkeys(["labels", *axes]))
    lines = ["| Method | Category | " + " | ".join(axis_header(a) for a in axes) + " | "
             + " | ".join(columns.values()) + " |",
             "|---|---|" + "---|" * len(axes) + "---:|" * len(columns)]
    settings = settings_in(rows, axes)
    for method in method_order(rows):
        for category in category_order(rows, categories):
            sub = rows[(rows.method == method) & (rows.category == category)]
            for _, setting in settings.iterrows():
                cell = rows_at(sub, setting, axes)
                if cell.empty:
                    continue
                values = " | ".join(fmt_values(cell[c], digits) if cell_text is None
                                    else cell_text(cell, c) for c in columns)
                keys = " | ".join(value_label(setting[a]) for a in axes)
                lines.append(f"| {method} | {category} | {keys} | {values} |")
    return "\n".join(lines) + "\n"


# Acc@30 (%) under which a run has collapsed: the most a constant prediction can score
# when the test azimuths spread round the circle (within 30° of one azimuth: 60° of 360°)
COLLAPSE_BELOW = 100 / 6


def collapses(values) -> tuple[int, int]:
    """How many of the runs' test Acc@30 ``values`` are collapses, of how many."""
    values = pd.Series(values).dropna()
    return int((values < COLLAPSE_BELOW).sum()), int(len(values))


def collapses_table(frame: pd.DataFrame, categories=None) -> str | None:
    """Per arm, the runs that collapsed (test Acc@30 under COLLAPSE_BELOW) of all, with
    the 95% Clopper-Pearson interval of its collapse rate."""
    from statsmodels.stats.proportion import proportion_confint

    def text(runs: pd.DataFrame, column: str) -> str:
        count, total = collapses(runs[column])
        low, high = proportion_confint(count, total, alpha=0.05, method="beta")
        return f"{count} of {total} [{100 * low:.0f}, {100 * high:.0f}]"

    rows = frame[frame[ACC30.name].notna()]
    if rows.empty:
        return None
    return _per_cell_table(rows, categories, {ACC30.name: "Collapsed runs [95% interval, %]"},
                           cell_text=text)


def diagnostics_table(frame: pd.DataFrame, categories=None) -> str | None:
    """Decoder ratios per method, category and label percent, over seeds (lower is
    better; about 1 means the decoder ignores the embedding or the pose)."""
    if not set(DIAGNOSTICS) <= set(frame.columns):
        return None
    rows = frame[frame.identity_ratio.notna()]
    if rows.empty:
        return None
    return _per_cell_table(rows, categories, {"identity_ratio": "Identity ratio ↓",
                                              "pose_ratio": "Pose ratio ↓"}, digits=2)


def labelled_table(frame: pd.DataFrame, categories=None) -> str | None:
    """What a label percent means in models: per category, label percent and validation
    setting, the labelled training models and the labelled validation images."""
    if "labelled_models" not in frame or frame.labelled_models.isna().all():
        return None

    def span(values):
        low, high = int(values.min()), int(values.max())
        return f"{low}" if low == high else f"{low}-{high}"

    lines = ["| Category | Labels (%) | Validation | Labelled training models | "
             "Labelled validation images |", "|---|---:|---|---:|---:|"]
    rows = frame[frame.labelled_models.notna()]
    for category in category_order(rows, categories):
        sub = rows[rows.category == category]
        for (labels, val_labels), group in sub.groupby(["labels", "val_labels"]):
            lines.append(f"| {category} | {labels:g} | {val_labels} | "
                         f"{span(group.labelled_models)} | {span(group.val_images)} |")
    unsized = len(frame) - len(rows)
    note = (f"\n{unsized} of the {len(frame)} runs were logged before runs recorded these "
            "sizes, so they are not counted here.\n") if unsized else ""
    return "\n".join(lines) + "\n" + note


def facing_table(frame: pd.DataFrame, categories=None, turned: float = 150.0) -> str | None:
    """Under full supervision, each test model's mean azimuth error per method and
    category, worst first; a model above ``turned`` degrees is flagged as turned round."""
    if AZIMUTH_BY_MODEL not in frame:
        return None
    rows = frame[(frame.labels == 100) & frame[AZIMUTH_BY_MODEL].notna()]
    if rows.empty:
        return None
    lines = ["| Method | Category | Test model | Mean azimuth error (°) | Runs |",
             "|---|---|---|---:|---:|"]
    for category in category_order(rows, categories):
        for method, group in rows[rows.category == category].groupby("method", sort=False):
            per_model = pd.DataFrame(list(group[AZIMUTH_BY_MODEL])).mean()
            for model, error in per_model.sort_values(ascending=False).items():
                flag = " **turned round?**" if error > turned else ""
                lines.append(f"| {method} | {category} | {model}{flag} | {error:.1f} | "
                             f"{len(group)} |")
    return "\n".join(lines) + "\n"


def flips_table(frame: pd.DataFrame, categories=None) -> str | None:
    """Front/back symmetry per method, category and label percent: the share of test
    errors above 150°, Acc@30 with those flips forgiven, and the Acc@30 points that the
    flips cost (folded minus plain)."""
    if FLIP_SHARE.name not in frame:
        return None
    rows = frame[frame[FLIP_SHARE.name].notna()]
    if rows.empty:
        return None
    rows = rows.assign(flip_cost=rows[ACC30_FOLDED.name] - rows[ACC30.name])
    return _per_cell_table(rows, categories, {
        FLIP_SHARE.name: FLIP_SHARE.label, ACC30_FOLDED.name: ACC30_FOLDED.label,
        "flip_cost": "Acc@30 points lost to flips"})


def selective_table(frame: pd.DataFrame, categories=None) -> str | None:
    """For methods that rank their own test images by an uncertainty: Acc@30 and MedErr of
    the surest 25/50/75/100% of images, and the uncertainty's AUROC for errors above
    30° (bench.geometry.selective_summary)."""
    auroc = UNCERTAINTY_AUROC.name
    if frame.get(auroc, pd.Series(dtype=float)).notna().sum() == 0:
        return None
    rows = frame[frame[auroc].notna()]
    columns = {}
    for metric in RESULT:
        columns.update({surest(metric, share): f"{metric.label}, surest {share}%"
                        for share in geometry.SURE_SHARES})
        columns[metric.name] = f"{metric.label}, all"
    table = _per_cell_table(rows, categories, columns)
    auroc = _per_cell_table(rows, categories, {auroc: UNCERTAINTY_AUROC.label},
                            digits=UNCERTAINTY_AUROC.digits)
    return table + "\n" + auroc


def angles_table(frame: pd.DataFrame, categories=None) -> str | None:
    """Per method, category and setting: which angle carries the error (the columns of
    bench.metrics.ANGLE_COLUMNS)."""
    if AZIMUTH_MEDERR.name not in frame:
        return None
    rows = frame[frame[AZIMUTH_MEDERR.name].notna()]
    if rows.empty:
        return None
    return _per_cell_table(rows, categories, {
        m.name: m.label for m in (AZIMUTH_MEDERR, ELEVATION_MEDERR, QUARTER_SHARE)})


def mirrors_table(frame: pd.DataFrame, categories=None) -> str | None:
    """Per method, category and setting: the Acc@30 points that forgiving each mirror
    fold of geometry.MIRRORS adds (forgiven minus plain)."""
    if ACC30_MIRROR_Y.name not in frame:
        return None
    rows = frame[frame[ACC30_MIRROR_Y.name].notna()]
    if rows.empty:
        return None
    rows = rows.assign(mirror_y_gain=rows[ACC30_MIRROR_Y.name] - rows[ACC30.name],
                       mirror_x_gain=rows[ACC30_MIRROR_X.name] - rows[ACC30.name])
    return _per_cell_table(rows, categories, {
        ACC30.name: ACC30.label,
        "mirror_y_gain": "+ points, a → 180° − a forgiven",
        "mirror_x_gain": "+ points, a → −a forgiven"})


def published_table(preset: str) -> str | None:
    from bench.verdicts.paper_numbers import PUBLISHED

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


def per_seed_table(frame: pd.DataFrame, categories=None) -> str | None:
    """Every run's test Acc@30 / MedErr, an arm a row and a seed a column: what each mean,
    interval and paired difference of a report is computed from, so a reader can redo it."""
    if frame.empty:
        return None
    axes, with_views = arm_axes(frame), frame["views"].nunique() > 1
    seeds = sorted(by_replicate(frame).groups)
    lines = ["| Arm | Category | Labels | " + ("Views | " if with_views else "")
             + " | ".join(replicate_name(s) for s in seeds) + " |",
             "|---|---|---|" + ("---|" if with_views else "") + "---:|" * len(seeds)]
    for category in category_order(frame, categories):
        in_category = frame[frame.category == category]
        for _, key in settings_in(in_category, GROUP_AXES).iterrows():
            group = rows_at(in_category, key, GROUP_AXES)
            for name, rows in arm_groups(group, axes):
                acc, err = by_seed(rows, ACC30.name), by_seed(rows, MEDERR.name)
                cells = [f"{acc[s]:.1f} / {err[s]:.1f}" if s in acc.index else "–"
                         for s in seeds]
                views = [value_label(key["views"].item())] if with_views else []
                labels = labels_label(key["labels"].item(), labelled_count(rows))
                lines.append("| " + " | ".join([name, category, labels, *views, *cells])
                             + " |")
    return "\n".join(lines) + "\n"


