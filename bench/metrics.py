"""Every metric a run logs and every column of a run record, declared once.

A metric's name is its MLflow metric name and its runs.csv column; the run logs it
(bench/run/mlflow_run.py), the records read it (bench/report/records.py), the verdict
engine decides on the verdict metric (PRIMARY) and the tables and figures label and format
it from here. No other module spells a metric's name: tests/core/test_metrics.py greps.
"""

from __future__ import annotations

import dataclasses

from bench.geometry import SURE_SHARES


@dataclasses.dataclass(frozen=True)
class Metric:
    """One number a run measures."""

    name: str = dataclasses.field(metadata={"help": "MLflow metric name and runs.csv column"})
    label: str = dataclasses.field(metadata={"help": "how a table or an axis names it"})
    unit: str = dataclasses.field(default="", metadata={"help": "'%', '°' or ''"})
    higher_is_better: bool | None = dataclasses.field(default=None, metadata={
        "help": "its direction; None where neither way is better"})
    digits: int = dataclasses.field(default=1, metadata={"help": "decimals shown"})
    verdict: bool = dataclasses.field(default=False, metadata={
        "help": "verdicts are decided on it (the others are descriptive)"})

    def on(self, split: str) -> str:
        """The same measure on another split: test_acc30 -> val_acc30."""
        return self.name.replace("test_", f"{split}_", 1)


ACC30 = Metric("test_acc30", "Acc@30", "%", True, verdict=True)
MEDERR = Metric("test_mederr", "MedErr", "°", False)
FLIP_SHARE = Metric("test_flip_share", "Errors > 150° (%)", "%", False)
ACC30_FOLDED = Metric("test_acc30_folded", "Acc@30, flips forgiven", "%", True)
AZIMUTH_MEDERR = Metric("test_azimuth_mederr", "Azimuth MedErr (°)", "°", False)
ELEVATION_MEDERR = Metric("test_elevation_mederr", "Elevation MedErr (°)", "°", False)
QUARTER_SHARE = Metric("test_quarter_share", "Azimuth off by 60-120° (%)", "%", False)
ACC30_MIRROR_Y = Metric("test_acc30_mirror_y", "Acc@30, left/right mirror", "%", True)
ACC30_MIRROR_X = Metric("test_acc30_mirror_x", "Acc@30, front/back mirror", "%", True)
UNCERTAINTY_AUROC = Metric("test_uncertainty_auroc", "AUROC", "", True, 3)

RESULT = (ACC30, MEDERR)  # what every result table shows; ACC30 is the verdict metric
PRIMARY = ACC30.name

# The validation curve (every evaluation) and the restored best state's validation numbers:
# logged as val_* at the last step, the best state would add a point to the curve.
VAL_ACC30, VAL_MEDERR = ACC30.on("val"), MEDERR.on("val")
BEST_VAL_ACC30, BEST_VAL_MEDERR = f"best_{VAL_ACC30}", f"best_{VAL_MEDERR}"

# Per test model, from predictions.csv: runs.csv column -> by_model.csv column.
ACC30_BY_MODEL, AZIMUTH_BY_MODEL = f"{ACC30.name}_by_model", "test_azimuth_by_model"
BY_MODEL = {ACC30_BY_MODEL: "acc30", AZIMUTH_BY_MODEL: "azimuth_error"}

# Filled from each run's predictions.csv, not from its metrics.
ANGLE_COLUMNS = tuple(m.name for m in (AZIMUTH_MEDERR, ELEVATION_MEDERR, QUARTER_SHARE,
                                       ACC30_MIRROR_Y, ACC30_MIRROR_X))


def surest(metric: Metric, share: int) -> str:
    """The metric over the share of test images a method is surest of (100: all)."""
    return metric.name if share >= 100 else f"{metric.name}_surest{share}"


# Only runs of a method with an uncertainty have them (bench.geometry.selective_summary).
SURE_COLUMNS = (*(surest(metric, share) for share in SURE_SHARES for metric in RESULT),
                UNCERTAINTY_AUROC.name)
TEXT_COLUMNS = ("run_id", "cell", "reused_from", "method", "category", "lam", "augment",
                "precision", "val_labels", "select", "schedule", "options", "profile", "dataset",
                "dataset_hash", "git_commit", "code", "stopped_by", "stopping_rule")
INTEGER_COLUMNS = ("views", "label_seed", "seed", "start_time")
# Logged by the run and copied into its record as they are.
RUN_NUMBERS = ("wall_s", "train_flops", "identity_ratio", "pose_ratio", FLIP_SHARE.name,
               ACC30_FOLDED.name, "steps", "labelled_models", "val_images")
COLUMNS = ["run_id", "cell", "reused_from", "method", "category", "labels", "views", "lam",
           "lr", "augment", "precision", "val_labels", "select", "schedule", "options",
           "label_seed", "seed",
           "profile", "dataset", "dataset_hash", "git_commit", "code", ACC30.name, MEDERR.name,
           VAL_ACC30, VAL_MEDERR, "wall_s",
           "train_flops", "identity_ratio", "pose_ratio", FLIP_SHARE.name,
           ACC30_FOLDED.name, *ANGLE_COLUMNS, "steps", "lr_cuts", "stopped_by",
           "stopping_rule", "start_time", "labelled_models", "val_images", *SURE_COLUMNS]
