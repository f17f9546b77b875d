"""Markdown tables of a runs frame: pure functions, golden-file tested.

Tables follow the paper's layout: one row per (method, setting), two columns (Acc@30 ↑,
MedErr ↓) per category, each cell ``mean ± std [95% CI] (n)`` over seeds. A cell is bold
only when its method is best in that column and setting *and* a paired t-test over the
shared seeds puts it ahead of every other method there at p < 0.05. A runs frame has one
row per finished run (bench.report.COLUMNS).
"""

from __future__ import annotations

import math

import numpy as np
import pandas as pd

from bench import stats
from bench.augment import AUGMENTATIONS
from bench.config import RunConfig

# What a table row varies besides the method (those that vary in the frame are shown).
SETTING_AXES = ("labels", "views", "lam", "lr", "augment", "precision", "val_labels",
                "select", "options")
GROUP_AXES = ("labels", "views")  # rows compared with each other share these
METRICS = (("test_acc30", "Acc@30", True), ("test_mederr", "MedErr", False))


def split_metrics(split: str) -> tuple:
    """METRICS for the test split or ("val") for the restored best state on validation."""
    return tuple((column.replace("test_", f"{split}_"), name, higher)
                 for column, name, higher in METRICS)


def stopping_rule(params: dict) -> str:
    """How a run was told to end, in words (runs from before min_delta and lr_drops existed
    stopped at the first plateau and counted any gain)."""
    if params.get("select") == "last":
        return (f"fixed length: {params['max_steps']} steps, no learning-rate cut, no "
                "stopping, the last state tested (--select last)")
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


def value_label(value) -> str:
    """A setting as reports print it: 10.0 as "10", anything else as its text."""
    return f"{value:g}" if isinstance(value, float) else str(value)


def difference_interval(interval) -> str:
    """A paired difference's interval as reports print it: "[-1.2, +3.4]"."""
    return f"[{interval[0]:+.1f}, {interval[1]:+.1f}]"


def varies(frame: pd.DataFrame, axis: str) -> bool:
    """Whether ``axis`` takes more than one value among the runs that have it ("" is a
    method without that setting, as regression has no λ)."""
    return axis in frame and frame.loc[frame[axis] != "", axis].nunique() > 1


def setting_axes(frame: pd.DataFrame) -> list[str]:
    return [a for a in SETTING_AXES if varies(frame, a)] or ["labels"]


def _value_key(axis: str, value) -> tuple:
    """Where a setting's value sorts: label percents and views largest first (100% on
    top, as the paper); otherwise a method's plain arm first (no setting, no perturbation,
    fp32), then λ as plain numbers and then as multiples of auto, each by size."""
    if axis in ("labels", "views"):
        return (0, -float(value), "")
    if value == "":
        return (0, 0.0, "")
    if axis == "augment" and value in AUGMENTATIONS:
        return (1, float(AUGMENTATIONS.index(value)), "")
    if axis == "lr":  # the default first, then by size
        return (0 if value == PLAIN_VALUES[axis] else 1, float(value), "")
    if axis in PLAIN_VALUES and axis != "lam":  # the plain value first, then by name
        return (0 if value == PLAIN_VALUES[axis] else 1, 0.0, str(value))
    if axis == "lam":
        factor = str(value).removesuffix("auto").removesuffix("*")
        try:
            return (2, float(factor or 1), "") if str(value).endswith("auto") \
                else (1, float(value), "")
        except ValueError:
            pass
    return (3, 0.0, str(value))


def sorted_values(frame: pd.DataFrame, axis: str) -> list:
    """The values ``axis`` takes among the runs that have it, in report order."""
    return sorted({v for v in frame[axis] if v != ""}, key=lambda v: _value_key(axis, v))


def _fmt(values: pd.Series, digits: int = 1, interval: bool = False) -> str:
    if len(values) == 0:
        return "–"
    if len(values) == 1:  # one seed has no spread: a "± 0.0" would claim one
        return f"{values.iloc[0]:.{digits}f} (1)"
    std = values.std(ddof=1)
    low, high = stats.t_interval(values)
    ci = f" [{low:.{digits}f}, {high:.{digits}f}]" if interval and not math.isnan(low) else ""
    return f"{values.mean():.{digits}f} ± {std:.{digits}f}{ci} ({len(values)})"


def _settings(frame: pd.DataFrame, axes) -> pd.DataFrame:
    """The distinct values of ``axes`` in ``frame``, in report order (100% labels on top,
    each arm's plain setting first)."""
    distinct = frame[list(axes)].drop_duplicates()
    order = sorted(range(len(distinct)), key=lambda i: tuple(
        _value_key(a, distinct.iloc[i][a]) for a in axes))
    return distinct.iloc[order]


def _where(frame: pd.DataFrame, setting: pd.Series, axes) -> pd.DataFrame:
    """The rows of ``frame`` whose ``axes`` all equal those of ``setting``."""
    return frame[np.logical_and.reduce([frame[a] == setting[a] for a in axes])]


def replicates(rows: pd.DataFrame) -> list[str]:
    """What pairs two runs: the seed, and the label seed where a frame has one (a sweep
    may cross them: then a pair shares both the labelled set and the initialisation)."""
    return [c for c in ("label_seed", "seed") if c in rows]


def replicate_name(key) -> str:
    """"seed 3", or "labels 2, seed 3" where the label seed is not the seed."""
    if not isinstance(key, tuple):
        return f"seed {key}"
    label, seed = key
    return f"seed {seed}" if label == seed else f"labels {label}, seed {seed}"


def _by_replicate(rows: pd.DataFrame):
    keys = replicates(rows)
    return rows.groupby(keys if len(keys) > 1 else keys[0])


def _by_seed(rows: pd.DataFrame, column: str) -> pd.Series:
    return _by_replicate(rows)[column].mean()


def significantly_best(rows: pd.DataFrame, frame: pd.DataFrame, column: str,
                       higher_is_better: bool, contrasts: dict):
    """The method with the best mean among ``rows`` (one setting of one category) if its
    planned contrast with every other method there puts it ahead at the Holm-adjusted
    p < 0.05 (``contrasts``: paired_rows by category, labels, views and arms); else None."""
    by_method = dict(list(rows.groupby("method")))
    if len(by_method) < 2:
        return None
    sign = 1 if higher_is_better else -1
    best = max(by_method, key=lambda m: sign * by_method[m][column].mean())
    first = rows.iloc[0]
    key = (first.category, float(first.labels), int(first.views))
    group = frame[(frame.category == key[0]) & (frame.labels == key[1])
                  & (frame.views == key[2])]
    names = arm_labels(group)
    arm = {method: names[sub.index[0]] for method, sub in by_method.items()}
    tested = "test_" + column.split("_", 1)[1]  # contrasts of a split's columns are stored
    for method in by_method:                    # under the test names (markdown_table)
        if method == best:
            continue
        ahead = contrasts.get((*key, arm[method], arm[best]), {}).get(tested, {})
        behind = contrasts.get((*key, arm[best], arm[method]), {}).get(tested, {})
        if ahead.get("verdict") != "B ahead" and behind.get("verdict") != "A ahead":
            return None
    return best


def markdown_table(frame: pd.DataFrame, categories=None, split: str = "test") -> str:
    """The paper-layout table for the runs in ``frame`` (pure: golden-file tested), of the
    test split or, for a tuning sweep, of the validation split."""
    metrics = split_metrics(split)
    axes = setting_axes(frame)
    categories = category_order(frame, categories)
    methods = method_order(frame["method"].unique())
    header = ["Method", *[a.capitalize() for a in axes]]
    header += [f"{c} {m}" for c in categories for m in ("Acc@30 ↑", "MedErr ↓")]
    lines = ["| " + " | ".join(header) + " |",
             "|" + "|".join(["---"] * (1 + len(axes)) + ["---:"] * 2 * len(categories)) + "|"]
    contrasts = {(row["category"], float(row["labels"]), int(row["views"]), row["a"],
                  row["b"]): row for row in paired_rows(frame.assign(
                      test_acc30=frame[metrics[0][0]], test_mederr=frame[metrics[1][0]]))}
    for _, setting in _settings(frame, axes).iterrows():
        group = _where(frame, setting, axes)
        best = {(c, column): significantly_best(group[group.category == c], frame, column,
                                                higher, contrasts)
                if (group.category == c).any() else None
                for c in categories for column, _, higher in metrics}
        for method in methods:
            rows = group[group.method == method]
            if rows.empty:
                continue
            cells = [method, *[value_label(setting[a]) for a in axes]]
            for c in categories:
                sub = rows[rows.category == c]
                for column, _, _ in metrics:
                    text = _fmt(sub[column], interval=True)
                    cells.append(f"**{text}**" if best[(c, column)] == method else text)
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
            record[f"{column}_ci95"] = list(stats.t_interval(values)) if len(values) > 1 \
                else None
        record["n"] = len(group)
        record["seeds"] = sorted(int(s) for s in group.seed)
        if "label_seed" in group:
            record["label_seeds"] = sorted(int(s) for s in group.label_seed)
        rows.append(record)
    order = {m: i for i, m in enumerate(method_order(frame["method"].unique()))}
    return sorted(rows, key=lambda r: (order[r["method"]], r["category"]))


def compute_table(frame: pd.DataFrame) -> str:
    """Wall time, steps and stopping reasons per arm (a method and the arm settings that
    vary, such as λ: a larger λ can train longer)."""
    lines = ["| Method | Runs | Median wall time (s) | Total wall time (min) | Median steps | "
             "Median training GFLOPs | Early-stopped | Hit step cap | Cut the learning rate |",
             "|---|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for arm, rows in _arms(frame, arm_axes(frame)):
        stopped = int((rows.stopped_by == "early_stopping").sum())
        capped = int((rows.stopped_by == "step_cap").sum())
        cut = int((rows.lr_cuts > 0).sum())
        lines.append(f"| {arm} | {len(rows)} | {rows.wall_s.median():.0f} | "
                     f"{rows.wall_s.sum() / 60:.0f} | {rows.steps.median():.0f} | "
                     f"{rows.train_flops.median() / 1e9:.0f} | {stopped} | {capped} | {cut} |")
    return "\n".join(lines) + "\n"


DIAGNOSTICS = ("identity_ratio", "pose_ratio")


def _per_cell_table(rows: pd.DataFrame, categories, columns: dict[str, str],
                    digits: int = 1) -> str:
    """One line per method, category and setting (the axes that vary); ``columns`` maps a
    frame column to its header, each shown as mean ± std (n) over seeds."""
    axes = list(dict.fromkeys(["labels", *setting_axes(rows)]))
    lines = ["| Method | Category | " + " | ".join(a.capitalize() for a in axes) + " | "
             + " | ".join(columns.values()) + " |",
             "|---|---|" + "---|" * len(axes) + "---:|" * len(columns)]
    settings = _settings(rows, axes)
    for method in method_order(rows["method"].unique()):
        for category in category_order(rows, categories):
            sub = rows[(rows.method == method) & (rows.category == category)]
            for _, setting in settings.iterrows():
                cell = _where(sub, setting, axes)
                if cell.empty:
                    continue
                values = " | ".join(_fmt(cell[c], digits) for c in columns)
                keys = " | ".join(value_label(setting[a]) for a in axes)
                lines.append(f"| {method} | {category} | {keys} | {values} |")
    return "\n".join(lines) + "\n"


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
    if "test_azimuth_by_model" not in frame:
        return None
    rows = frame[(frame.labels == 100) & frame.test_azimuth_by_model.notna()]
    if rows.empty:
        return None
    lines = ["| Method | Category | Test model | Mean azimuth error (°) | Runs |",
             "|---|---|---|---:|---:|"]
    for category in category_order(rows, categories):
        for method, group in rows[rows.category == category].groupby("method", sort=False):
            per_model = pd.DataFrame(list(group.test_azimuth_by_model)).mean()
            for model, error in per_model.sort_values(ascending=False).items():
                flag = " **turned round?**" if error > turned else ""
                lines.append(f"| {method} | {category} | {model}{flag} | {error:.1f} | "
                             f"{len(group)} |")
    return "\n".join(lines) + "\n"


def flips_table(frame: pd.DataFrame, categories=None) -> str | None:
    """Front/back symmetry per method, category and label percent: the share of test
    errors above 150°, Acc@30 with those flips forgiven, and the Acc@30 points that the
    flips cost (folded minus plain)."""
    if "test_flip_share" not in frame:
        return None
    rows = frame[frame.test_flip_share.notna()]
    if rows.empty:
        return None
    rows = rows.assign(flip_cost=rows.test_acc30_folded - rows.test_acc30)
    return _per_cell_table(rows, categories, {
        "test_flip_share": "Errors > 150° (%)", "test_acc30_folded": "Acc@30, flips forgiven",
        "flip_cost": "Acc@30 points lost to flips"})


def angles_table(frame: pd.DataFrame, categories=None) -> str | None:
    """Per method, category and setting: which angle carries the error (the columns of
    bench.report.ANGLE_COLUMNS)."""
    if "test_azimuth_mederr" not in frame:
        return None
    rows = frame[frame.test_azimuth_mederr.notna()]
    if rows.empty:
        return None
    return _per_cell_table(rows, categories, {
        "test_azimuth_mederr": "Azimuth MedErr (°)",
        "test_elevation_mederr": "Elevation MedErr (°)",
        "test_quarter_share": "Azimuth off by 60-120° (%)"})


def mirrors_table(frame: pd.DataFrame, categories=None) -> str | None:
    """Per method, category and setting: the Acc@30 points that forgiving each mirror
    fold of geometry.MIRRORS adds (forgiven minus plain)."""
    if "test_acc30_mirror_y" not in frame:
        return None
    rows = frame[frame.test_acc30_mirror_y.notna()]
    if rows.empty:
        return None
    rows = rows.assign(mirror_y_gain=rows.test_acc30_mirror_y - rows.test_acc30,
                       mirror_x_gain=rows.test_acc30_mirror_x - rows.test_acc30)
    return _per_cell_table(rows, categories, {
        "test_acc30": "Acc@30",
        "mirror_y_gain": "+ points, a → 180° − a forgiven",
        "mirror_x_gain": "+ points, a → −a forgiven"})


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


# What makes two rows of one group different arms.
ARM_AXES = ("lam", "lr", "augment", "precision", "val_labels", "select", "options")
# Each arm axis's value that a method runs at unless told otherwise: the arm the others of
# its method are compared with when a group has too many arms for every pair.
PLAIN_VALUES = {"lam": "auto", "lr": RunConfig.lr, "augment": "none", "precision": "fp32",
                "val_labels": RunConfig.val_labels, "select": RunConfig.select}
MAX_ALL_PAIRS = 6  # above this many arms in a group: the first and the plain arm only


def _arm_sort_key(values: tuple, axes: list[str]) -> tuple:
    # Unperturbed first, so that a group's first arm is its plain baseline.
    return tuple(_value_key(a, v) for a, v in zip(axes, values, strict=True))


def arm_axes(frame: pd.DataFrame) -> list[str]:
    """The arm settings (λ, augment, ...) that take more than one value in ``frame``. The
    learning rate counts only where one method has several: methods differ in it by
    design, each training at its own (Method.learning_rate)."""
    return [a for a in ARM_AXES if (
        any(varies(runs, a) for _, runs in frame.groupby("method")) if a == "lr"
        else varies(frame, a))]


def arm_labels(frame: pd.DataFrame) -> pd.Series:
    """Each run's arm: its method plus the arm settings that vary in ``frame``, as in
    "ours [augment=light]" (the method alone when nothing varies)."""
    axes = arm_axes(frame)

    def label(row) -> str:
        settings = ", ".join(value_label(row[a]) if a == "options" else f"{a}={value_label(row[a])}"
                             for a in axes if row[a] != "")
        return f"{row['method']} [{settings}]" if settings else row["method"]

    if frame.empty:
        return pd.Series([], dtype=str)
    return frame.apply(label, axis=1)


def _arms(group: pd.DataFrame, axes: list[str]) -> list[tuple[str, pd.DataFrame]]:
    labelled = group.assign(arm=arm_labels(group))
    arms = []
    for method in method_order(group["method"].unique()):
        rows = labelled[labelled.method == method]
        parts = [(values if isinstance(values, tuple) else (values,), sub)
                 for values, sub in rows.groupby(axes, sort=False)] if axes else [((), rows)]
        for _, sub in sorted(parts, key=lambda p: _arm_sort_key(p[0], axes)):
            arms.append((sub.arm.iloc[0], sub))
    return arms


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


def verdict(record: dict, higher_is_better: bool) -> str:
    """A planned contrast's reading: which arm is ahead, or neither. Ahead needs the
    Holm-adjusted p < ALPHA and, where the test models' interval is known, that interval
    to exclude 0 (a gap inside the test split's own sampling noise is not resolved)."""
    p, wider = record.get("p_t_holm"), record.get("ci_test")
    if not record.get("planned"):
        return "exploratory"
    if p is None or p >= stats.ALPHA or (wider and wider[0] <= 0 <= wider[1]):
        return "not resolved"
    return "B ahead" if (record["mean"] > 0) == higher_is_better else "A ahead"


def _is_plain(arm: pd.DataFrame, axes: list[str]) -> bool:
    return all(arm[a].iloc[0] in ("", PLAIN_VALUES.get(a)) for a in axes)


def model_differences(a: pd.DataFrame, b: pd.DataFrame) -> list[list[float]]:
    """Per shared seed, arm b's Acc@30 minus arm a's on each test model (the column
    test_acc30_by_model: model id -> Acc@30); empty where a run lacks it."""
    if "test_acc30_by_model" not in a or "test_acc30_by_model" not in b:
        return []
    by_a, by_b = (_by_replicate(rows)["test_acc30_by_model"].first() for rows in (a, b))
    table = []
    for seed in by_a.index.intersection(by_b.index):
        model_a, model_b = by_a[seed], by_b[seed]
        if not isinstance(model_a, dict) or not isinstance(model_b, dict) \
                or set(model_a) != set(model_b):
            return []
        table.append([model_b[m] - model_a[m] for m in sorted(model_a)])
    return table if len({len(row) for row in table}) == 1 else []


def paired_rows(frame: pd.DataFrame, categories=None) -> list[dict]:
    """Seed-by-seed differences ``b - a`` between the arms of each (category, labels,
    views) group: every later arm against every earlier one in report order; when a group
    has more than MAX_ALL_PAIRS arms, every arm against the first (the baseline), each
    against its own method's plain arm (λ against λ = auto), and every two methods under
    the same settings. The planned contrasts of a
    group (``planned``: the pairs that differ in one thing) are one family, whose p-values
    Holm adjusts; the other pairs are exploratory, unadjusted and never a verdict."""
    axes = arm_axes(frame)
    rows = []
    for category in category_order(frame, categories):
        in_category = frame[frame.category == category]
        for _, key in _settings(in_category, GROUP_AXES).iterrows():
            group = _where(in_category, key, GROUP_AXES)
            arms = _arms(group, axes)
            pairs = [(arms[i], arms[j]) for j in range(len(arms)) for i in range(j)]
            if len(arms) > MAX_ALL_PAIRS:
                pairs = [(arms[0], arm) for arm in arms[1:]]
                pairs += [(plain, arm) for plain in arms[1:] if _is_plain(plain[1], axes)
                          for arm in arms[1:] if arm is not plain
                          and arm[1].method.iloc[0] == plain[1].method.iloc[0]]
                # and every pair of methods under the same settings, the contrasts a
                # report is made for
                chosen = {(a[0], b[0]) for a, b in pairs}
                pairs += [(arms[i], arms[j]) for j in range(len(arms)) for i in range(1, j)
                          if arms[i][1].method.iloc[0] != arms[j][1].method.iloc[0]
                          and planned(arms[i][1], arms[j][1], axes)
                          and (arms[i][0], arms[j][0]) not in chosen]
            family = []
            for (name_a, a), (name_b, b) in pairs:
                record = {"category": category,
                          **{k: group[k].iloc[0].item() for k in GROUP_AXES},
                          "a": name_a, "b": name_b, "planned": planned(a, b, axes)}
                for column, _, _ in METRICS:
                    values_a, values_b = _by_seed(a, column), _by_seed(b, column)
                    seeds = values_a.index.intersection(values_b.index)
                    record[column] = {**stats.paired(values_a[seeds], values_b[seeds]),
                                      "planned": record["planned"]}
                record["test_acc30"]["ci_test"] = stats.with_test_models(
                    model_differences(a, b))
                family.append(record)
            for column, _, higher in METRICS:  # a group's planned contrasts: one family
                adjusted = stats.holm([record[column]["p_t"] if record["planned"] else None
                                       for record in family])
                for record, p in zip(family, adjusted, strict=True):
                    record[column]["p_t_holm"] = p
                    record[column]["verdict"] = verdict(record[column], higher)
            rows += family
    return rows


def paired_table(frame: pd.DataFrame, categories=None, rows=None) -> str | None:
    """Every pair of paired_rows (``rows``, when computed already)."""
    rows = paired_rows(frame, categories) if rows is None else rows
    if not rows:
        return None
    with_views = len({row["views"] for row in rows}) > 1
    lines = ["| B − A | Category | Labels | " + ("Views | " if with_views else "") +
             "Pairs | ΔAcc@30 [95% CI] | p (t) | p (t, Holm) | Verdict | p (Wilcoxon) | "
             "ΔMedErr [95% CI] | p (t) | p (t, Holm) | Verdict | p (Wilcoxon) |",
             "|---|---|---|" + ("---|" if with_views else "") + "---:|" * 11]
    for row in rows:
        cells = [f"{row['b']} − {row['a']}", row["category"], value_label(row["labels"]),
                 *([str(row["views"])] if with_views else []), str(row["test_acc30"]["n"])]
        for column, _, _ in METRICS:
            result = row[column]
            if result["n"] == 0:
                cells += ["–"] * 5
                continue
            holm = (stats.fmt_p(result["p_t_holm"], result["n"]) if result["planned"]
                    else "–")
            cells += [_difference_cell(result), stats.fmt_p(result["p_t"], result["n"]),
                      holm, result["verdict"],
                      stats.fmt_p(result["p_wilcoxon"], result["n"], stats.WILCOXON_MIN_N)]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"



def per_seed_table(frame: pd.DataFrame, categories=None) -> str | None:
    """Every run's test Acc@30 / MedErr, an arm a row and a seed a column: what each mean,
    interval and paired difference of a report is computed from, so a reader can redo it."""
    if frame.empty:
        return None
    axes, with_views = arm_axes(frame), frame["views"].nunique() > 1
    seeds = sorted(_by_replicate(frame).groups)
    lines = ["| Arm | Category | Labels | " + ("Views | " if with_views else "")
             + " | ".join(replicate_name(s) for s in seeds) + " |",
             "|---|---|---|" + ("---|" if with_views else "") + "---:|" * len(seeds)]
    for category in category_order(frame, categories):
        in_category = frame[frame.category == category]
        for _, key in _settings(in_category, GROUP_AXES).iterrows():
            group = _where(in_category, key, GROUP_AXES)
            for name, rows in _arms(group, axes):
                acc, err = _by_seed(rows, "test_acc30"), _by_seed(rows, "test_mederr")
                cells = [f"{acc[s]:.1f} / {err[s]:.1f}" if s in acc.index else "–"
                         for s in seeds]
                views = [value_label(key["views"].item())] if with_views else []
                lines.append("| " + " | ".join([name, category, value_label(key["labels"].item()),
                                                *views, *cells]) + " |")
    return "\n".join(lines) + "\n"


def verdict_table(frame: pd.DataFrame, categories=None, rows=None) -> str | None:
    """The planned contrasts alone, with their Holm-adjusted verdict on Acc@30: the table
    a summary of the report quotes (``rows``: paired_rows, when computed already)."""
    rows = [row for row in (paired_rows(frame, categories) if rows is None else rows)
            if row["planned"]]
    if not rows:
        return None
    with_test = any(row["test_acc30"].get("ci_test") for row in rows)
    lines = ["| B − A | Category | Labels | Pairs | ΔAcc@30 [95% CI] | "
             + ("95% CI with the test models | " if with_test else "")
             + "p (t, Holm) | Verdict |",
             "|---|---|---|---:|---:|" + ("---:|" if with_test else "") + "---:|---|"]
    for row in rows:
        result = row["test_acc30"]
        mean = _difference_cell(result)
        wider = result.get("ci_test")
        test = ([difference_interval(wider) if wider else "–"] if with_test else [])
        lines.append(" | ".join([f"| {row['b']} − {row['a']}", row["category"],
                                 value_label(row["labels"]), str(result["n"]), mean, *test,
                                 stats.fmt_p(result["p_t_holm"], result["n"]),
                                 f"{result['verdict']} |"]))
    return "\n".join(lines) + "\n"


def transfer_table(rows: list[dict]) -> str | None:
    """For a category under two or more datasets (``car@real``, ``car@procedural``): each
    planned contrast beside itself on every other dataset, and whether its verdict
    carries over. The datasets' seeds see different models, so the difference between
    two datasets' differences is unpaired (Welch). ``rows``: paired_rows."""
    planned_rows = [r for r in rows if r["planned"] and "@" in r["category"]]
    by_key: dict[tuple, dict[str, dict]] = {}
    for row in planned_rows:
        category, dataset = row["category"].split("@", 1)
        by_key.setdefault((category, row["b"], row["a"], row["labels"], row["views"]),
                          {})[dataset] = row["test_acc30"]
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
            gap = stats.welch(one, two)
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
    paired). Descriptive: no Holm family, no verdict."""
    rows = frame[frame.category.str.contains("@", regex=False)]
    if rows.category.nunique() < 2:
        return None
    parts = rows.category.str.split("@", n=1, expand=True)
    rows = rows.assign(base=parts[0], on=parts[1])
    axes = arm_axes(rows)
    lines = ["| Arm | Category | Labels | Datasets (1, 2) | "
             + " | ".join(f"{name} 1 | {name} 2 | 2 − 1 [95% Welch CI] | p"
                          for _, name, _ in METRICS) + " |",
             "|---|---|---|---|" + "---:|---:|---:|---:|" * len(METRICS)]
    for base in dict.fromkeys(c.split("@")[0] for c in category_order(rows, categories)):
        in_base = rows[rows.base == base]
        for _, key in _settings(in_base, GROUP_AXES).iterrows():
            group = _where(in_base, key, GROUP_AXES)
            for arm, runs in _arms(group, axes):  # each arm on every dataset
                first, *others = sorted(runs.on.unique())
                for second in others:
                    cells = [arm, base, value_label(key["labels"]), f"{first}, {second}"]
                    for column, _, _ in METRICS:
                        one, two = (runs[runs.on == d][column] for d in (first, second))
                        gap = stats.welch(stats.sample(one), stats.sample(two))
                        cells += [_fmt(one), _fmt(two),
                                  *_welch_cells(gap, min(len(one), len(two)))]
                    lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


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
    resolved = {v for v in (verdict_1, verdict_2) if v.endswith("ahead")}
    if verdict_1 == verdict_2:
        return f"yes ({verdict_1})" if resolved else "neither resolved"
    if len(resolved) == 2:
        return "reversed"
    return f"only on {first if verdict_1 in resolved else second}"


def spread_rows(frame: pd.DataFrame, categories=None, column: str = "test_acc30") -> list:
    """For each arm run on two or more label seeds, each with two or more seeds: how much
    of the spread of ``column`` comes from which models are labelled and how much from the
    initialisation and draw order (the two variance components of a one-way random-effects
    model, label seed as the factor; the labelled-set one clipped at 0)."""
    if "label_seed" not in frame:
        return []
    out = []
    for category in category_order(frame, categories):
        in_category = frame[frame.category == category]
        for _, key in _settings(in_category, GROUP_AXES).iterrows():
            for name, rows in _arms(_where(in_category, key, GROUP_AXES), arm_axes(frame)):
                per_label = rows.groupby("label_seed")[column]
                if per_label.ngroups < 2 or per_label.count().min() < 2:
                    continue
                within = float(per_label.var(ddof=1).mean())
                between = max(0.0, float(per_label.mean().var(ddof=1))
                              - within / float(per_label.count().mean()))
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
    lines = ["| Arm | Category | Labels | Label seeds × seeds | SD from the labelled set | "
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
    columns = [column for column, _, _ in METRICS]
    both = frame.merge(other[["cell", *columns]], on="cell", suffixes=("", "_other"))
    rows = []
    for category in category_order(both):
        in_category = both[both.category == category]
        for _, key in _settings(in_category, GROUP_AXES).iterrows():
            group = _where(in_category, key, GROUP_AXES)
            for name, arm in _arms(group, arm_axes(frame)):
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
                 str(row["test_acc30"]["n"])]
        for column, _, _ in METRICS:
            result = row[column]
            cells += [_difference_cell(result), stats.fmt_p(result["p_t"], result["n"]),
                      stats.fmt_p(result["p_t_holm"], result["n"])]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"
