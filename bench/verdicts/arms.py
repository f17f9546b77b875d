"""The arms of a runs frame: which settings make a row, which runs are one arm, and in
what order reports show them (pure functions of bench.report.records' frame)."""

from __future__ import annotations

import numpy as np
import pandas as pd

from bench.augment import AUGMENTATIONS
from bench.config import RunConfig

# What a table row varies besides the method (those that vary in the frame are shown).
SETTING_AXES = ("labels", "views", "lam", "lr", "augment", "precision", "val_labels",
                "select", "schedule", "options")

GROUP_AXES = ("labels", "views")  # rows compared with each other share these


def labelled_count(rows: pd.DataFrame) -> float | None:
    """The labelled-model count of ``rows`` (runs of one setting), None where the records
    have none or the rows hold several."""
    models = rows["labelled_models"].dropna().unique() if "labelled_models" in rows else []
    return float(models[0]) if len(models) == 1 else None


def labels_label(labels: float, labelled_models=None) -> str:
    """A label setting as a reader names it: "5 labelled models" for a grid of
    labelled-model counts (its percent is whatever that count is of the split, never a
    round number), else the label percent as the tables show it ("1")."""
    if labelled_models is not None and labelled_models == labelled_models \
            and round(labels, 1) != labels:
        return f"{int(labelled_models)} labelled models"
    return value_label(labels)


def label_column(frame: pd.DataFrame) -> tuple[str, str]:
    """The column that lines the categories' runs up, and its name: the labelled-model
    count where the categories do not share their label percents (a sweep over
    --labelled-models), else the label percent."""
    def per_category(column):
        return {tuple(sorted(v)) for v in frame.groupby("category")[column].unique()}

    if ("labelled_models" in frame and frame.labelled_models.notna().all()
            and len(per_category("labels")) > 1):
        return "labelled_models", "Labelled models"
    return "labels", "Labels (%)"


def table_axes(frame: pd.DataFrame) -> list[str]:
    """setting_axes, with the label percent read as the labelled-model count where
    label_column says the categories line up by count: one row per count, not one
    per category's own percent."""
    column, _ = label_column(frame)
    return list(dict.fromkeys(column if a == "labels" else a for a in setting_axes(frame)))


def axis_header(axis: str) -> str:
    return "Labelled models" if axis == "labelled_models" else axis.capitalize()


METHOD_RANK = "method_rank"  # a runs frame's column: its method's place in report order


def method_order(frame: pd.DataFrame) -> list[str]:
    """The methods of ``frame``, baselines first as in the paper: in the report order its
    records carry (METHOD_RANK, from meta.json), else each method's report_order in the
    registry (a frame made by hand)."""
    methods = set(frame["method"])
    if METHOD_RANK in frame:
        rank = dict(zip(frame["method"], frame[METHOD_RANK], strict=True))
        return sorted(methods, key=lambda name: (rank[name], name))
    from bench.registry import METHODS

    return METHODS.ordered(methods)

def by_dataset(frame: pd.DataFrame) -> pd.DataFrame:
    """Runs of several datasets in one report: each category is named with its dataset
    (``aeroplane@real-aeroplane``), so that every table, contrast and figure keeps them
    apart as it keeps categories apart."""
    if frame["dataset"].nunique() < 2:
        return frame
    return frame.assign(category=frame["category"] + "@" + frame["dataset"])


def category_order(frame: pd.DataFrame, categories=None) -> list[str]:
    """The categories present, in the dataset spec's order when it is given."""
    present = set(frame["category"].unique())
    listed = [c for c in categories or () if c in present]
    return listed + sorted(present - set(listed))

def value_label(value) -> str:
    """A setting as reports print it: 10.0 as "10", anything else as its text."""
    return f"{value:g}" if isinstance(value, float) else str(value)

def varies(frame: pd.DataFrame, axis: str) -> bool:
    """Whether ``axis`` takes more than one value among the runs that have it ("" is a
    method without that setting, as regression has no λ)."""
    return axis in frame and frame.loc[frame[axis] != "", axis].nunique() > 1

def setting_axes(frame: pd.DataFrame) -> list[str]:
    """The settings that split a table's rows. The learning rate splits only where one
    method has several (a tuning sweep): methods differ in it by design, each training at
    its own (Method.learning_rate), and are compared at their own."""
    return [a for a in SETTING_AXES if (_lr_varies_within_a_method(frame) if a == "lr"
                                        else varies(frame, a))] or ["labels"]


def _lr_varies_within_a_method(frame: pd.DataFrame) -> bool:
    return any(varies(runs, "lr") for _, runs in frame.groupby("method"))


def _value_key(axis: str, value) -> tuple:
    """Where a setting's value sorts: label percents and views largest first (100% on
    top, as the paper); otherwise a method's plain arm first (no setting, no perturbation,
    fp32), then λ as plain numbers and then as multiples of auto, each by size."""
    if axis in ("labels", "labelled_models", "views"):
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

def settings_in(frame: pd.DataFrame, axes) -> pd.DataFrame:
    """The distinct values of ``axes`` in ``frame``, in report order (100% labels on top,
    each arm's plain setting first)."""
    distinct = frame[list(axes)].drop_duplicates()
    order = sorted(range(len(distinct)), key=lambda i: tuple(
        _value_key(a, distinct.iloc[i][a]) for a in axes))
    return distinct.iloc[order]

def rows_at(frame: pd.DataFrame, setting: pd.Series, axes) -> pd.DataFrame:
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

def by_replicate(rows: pd.DataFrame):
    keys = replicates(rows)
    return rows.groupby(keys if len(keys) > 1 else keys[0])

def by_seed(rows: pd.DataFrame, column: str) -> pd.Series:
    return by_replicate(rows)[column].mean()

# What makes two rows of one group different arms.
ARM_AXES = ("lam", "lr", "augment", "precision", "val_labels", "select", "schedule",
            "options")

# Each arm axis's value that a method runs at unless told otherwise: the arm the others of
# its method are compared with when a group has too many arms for every pair.
PLAIN_VALUES = {"lam": "auto", "lr": RunConfig.lr, "augment": "none", "precision": "fp32",
                "val_labels": RunConfig.val_labels, "select": RunConfig.select,
                "schedule": RunConfig.lr_schedule}

def _arm_sort_key(values: tuple, axes: list[str]) -> tuple:
    # Unperturbed first, so that a group's first arm is its plain baseline.
    return tuple(_value_key(a, v) for a, v in zip(axes, values, strict=True))

def arm_axes(frame: pd.DataFrame) -> list[str]:
    """The arm settings (λ, augment, ...) that take more than one value in ``frame``. The
    learning rate counts only where one method has several: methods differ in it by
    design, each training at its own (Method.learning_rate)."""
    return [a for a in ARM_AXES if (_lr_varies_within_a_method(frame) if a == "lr"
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

def arm_groups(group: pd.DataFrame, axes: list[str]) -> list[tuple[str, pd.DataFrame]]:
    labelled = group.assign(arm=arm_labels(group))
    arms = []
    for method in method_order(group):
        rows = labelled[labelled.method == method]
        parts = [(values if isinstance(values, tuple) else (values,), sub)
                 for values, sub in rows.groupby(axes, sort=False)] if axes else [((), rows)]
        for _, sub in sorted(parts, key=lambda p: _arm_sort_key(p[0], axes)):
            arms.append((sub.arm.iloc[0], sub))
    return arms


def with_arm_names(frame: pd.DataFrame) -> pd.DataFrame:
    """``frame`` with an ``arm`` column named as the contrasts name it: within each
    (category, labels, views) group, by the arm settings that vary there."""
    frame = frame.reset_index(drop=True)
    names = pd.Series("", index=frame.index, dtype=object)
    for category in frame.category.unique():
        in_category = frame[frame.category == category]
        for _, key in settings_in(in_category, GROUP_AXES).iterrows():
            group = rows_at(in_category, key, GROUP_AXES)
            names[group.index] = arm_labels(group)
    return frame.assign(arm=names)
