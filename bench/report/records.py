"""A sweep's run records: read once from the MLflow store, written under reports/data/,
and read back by every report, so that a report regenerates without the store.

One folder per sweep (``reports/data/SWEEP/``):

- ``runs.csv``: one row per finished cell (settings, seeds, code version, metrics, steps,
  seconds); the latest run of a cell wins;
- ``by_model.csv``: each run's Acc@30 and mean azimuth error on each test model;
- ``curves.csv``: each run's validation Acc@30 at every evaluation;
- ``meta.json``: the commands that ran the sweep, its preset, and the per-run figures
  (store artefacts) each report of it showed.

A store does not outlive every machine; committed records do. A sweep resumed in a fresh
store from its records (``bench sweep NAME --resume-from reports/data/NAME``) carries the
rows of the cells it did not train again (``carry``), so its reports and its rounds see
every finished cell.

Every back-fill for runs logged by older code is in ``migrate``, the one place that knows
the older formats.
"""

from __future__ import annotations

import dataclasses
import json
import math
import tempfile
from pathlib import Path

import pandas as pd

from bench import geometry, tracking
from bench.config import RunConfig
from bench.errors import ConfigError
from bench.metrics import (
    ACC30,
    ACC30_BY_MODEL,
    ANGLE_COLUMNS,
    AZIMUTH_BY_MODEL,
    BEST_VAL_ACC30,
    BEST_VAL_MEDERR,
    BY_MODEL,
    COLUMNS,
    INTEGER_COLUMNS,
    MEDERR,
    RUN_NUMBERS,
    SURE_COLUMNS,
    TEXT_COLUMNS,
    VAL_ACC30,
    VAL_MEDERR,
)
from bench.paths import write_atomically
from bench.registry import METHODS
from bench.report import checked
from bench.run.learning_rate import schedule_name
from bench.verdicts.arms import METHOD_RANK, value_label

SCHEMA = 3  # meta.json's "schema": bump when a file's columns change meaning
# schema -> the runs.csv columns it lacked, and what they read as: a run from before the
# learning-rate schedule had a constant one
OLDER_SCHEMAS = {1: {"code": "", "schedule": "constant"}, 2: {"schedule": "constant"}}
DATA = "data"  # records go to OUT/data/SWEEP/
RECORD_FILES = ("meta.json", "runs.csv", "by_model.csv", "curves.csv")



@dataclasses.dataclass
class Records:
    """What every report of one sweep is made from."""

    sweep: str
    runs: pd.DataFrame  # COLUMNS, plus the per-model dicts of BY_MODEL
    curves: pd.DataFrame  # cell, step, val_acc30
    commands: list[str]
    preset: str
    figures: dict  # report name -> {file: caption} of the per-run figures it showed
    questions: list = dataclasses.field(default_factory=list)  # the declared, as dicts
    reports: dict = dataclasses.field(default_factory=dict)  # report name -> its --where
    looks: int = 1  # a sweep run in rounds: the looks it planned (its parent run's tag)
    rounds: list = dataclasses.field(default_factory=list)  # ... and a line per round run
    families: dict = dataclasses.field(default_factory=dict)  # question -> planned contrasts
    round_plan: dict = dataclasses.field(default_factory=dict)  # first, step, max_seeds
    # What a report needs of the checkout, written when the records are made, so that a
    # report from records reads nothing else: the categories in their dataset specs' order
    # and the methods in report order (the registry's report_order).
    categories: list = dataclasses.field(default_factory=list)
    method_order: list = dataclasses.field(default_factory=list)

    def __post_init__(self):
        if self.method_order:  # records made before they carried it: the registry's order
            rank = {name: i for i, name in enumerate(self.method_order)}
            self.runs = self.runs.assign(**{METHOD_RANK: [
                rank.get(name, len(rank)) for name in self.runs["method"]]})


def migrate(run) -> dict:
    """One finished MLflow run as a row of runs.csv, older formats back-filled."""
    tags, params, metrics = run.data.tags, run.data.params, run.data.metrics
    return {
        # a reused cell's artefacts and curves are those of the run that trained it
        "run_id": tags.get(tracking.REUSED_TAG, run.info.run_id),
        "cell": tags.get(tracking.CELL_TAG, run.info.run_id),
        "reused_from": tags.get(tracking.REUSED_SWEEP_TAG, ""),
        "method": params["method"], "category": params["category"],
        "labels": float(params["labels"]), "views": int(params["views"]),
        # the paper's λ: a method option now, a run setting before; "" without one
        "lam": params.get("method_options.lam", params.get("lam", "")),
        "lr": float(params.get("lr", RunConfig.lr)),
        "augment": params.get("augment", "none"),
        "precision": params.get("precision", "fp32"),
        "val_labels": params.get("val_labels", "full"),
        "select": params.get("select", "best"),
        "schedule": schedule_name(params),
        "options": {k.split(".", 1)[1]: v for k, v in params.items()
                    if k.startswith("method_options.") and k != "method_options.lam"},
        "seed": int(params["seed"]), "profile": params["profile"],
        # which models were labelled: --label-seed where it was set, else the seed
        "label_seed": (int(params["label_seed"]) if int(params.get("label_seed", -1)) >= 0
                       else int(params["seed"])),
        "dataset": tags.get("dataset", "?"), "dataset_hash": tags.get("dataset_hash", "?"),
        "git_commit": tags.get("git_commit", "?"), "code": tags.get(tracking.CODE_TAG, ""),
        ACC30.name: metrics[ACC30.name], MEDERR.name: metrics[MEDERR.name],
        VAL_ACC30: metrics.get(BEST_VAL_ACC30, math.nan),
        VAL_MEDERR: metrics.get(BEST_VAL_MEDERR, math.nan),
        **{key: metrics.get(key, math.nan) for key in (*RUN_NUMBERS, *SURE_COLUMNS)},
        **dict.fromkeys(ANGLE_COLUMNS, math.nan),  # from predictions.csv
        "lr_cuts": metrics.get("lr_cuts", 0.0),
        "stopped_by": tags.get("stopped_by", "?"), "stopping_rule": stopping_rule(params),
        "start_time": run.info.start_time}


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


def varying_options(frame: pd.DataFrame) -> list[str]:
    """Each run's method options that differ between the runs of its method, as
    "name=value ..." ("" when nothing varies): what a tuning sweep's rows differ by. Runs
    log every option their method resolved; a run from before an option existed shows it
    as "default"."""
    varying = {}
    for method, rows in frame.groupby("method"):
        keys = {k for options in rows.options for k in options}
        varying[method] = sorted(k for k in keys
                                 if len({o.get(k) for o in rows.options}) > 1)
    return [" ".join(f"{k}={options.get(k, 'default')}" for k in varying[method])
            for method, options in zip(frame.method, frame.options, strict=True)]


def from_store(store, experiment_id: str, sweep: str, none_ok: bool = False) -> Records:
    """The records of one sweep, read from the tracking store (its runs, each run's
    predictions and validation curve, the sweep's parent run); with ``none_ok``, a sweep
    that has no finished run yet gives records without runs."""
    runs = tracking.search_all(store, [experiment_id], f"tags.`{tracking.SWEEP_TAG}` = "
                               f"'{sweep}' and attributes.status = 'FINISHED'")
    rows = [migrate(run) for run in runs if run.data.tags.get(tracking.KIND_TAG) != "sweep"
            and ACC30.name in run.data.metrics]
    if not rows and not none_ok:
        raise ConfigError(f"no finished runs of sweep {sweep!r} in the tracking store")
    frame = pd.DataFrame(rows, columns=COLUMNS)
    frame = frame.sort_values("start_time").drop_duplicates("cell", keep="last")
    frame = with_angle_errors(store, frame.assign(options=varying_options(frame)))
    parent = tracking.sweep_parent(store, experiment_id, sweep)
    tags = parent.data.tags if parent else {}
    command = tags.get(tracking.COMMAND_TAG, "?")
    return Records(sweep, frame.reset_index(drop=True), curves_from_store(store, frame),
                   [c.strip() for c in command.split(tracking.COMMANDS_SEPARATOR)],
                   tags.get(tracking.PRESET_TAG) or legacy_preset(command, sweep), {},
                   looks=int(tags.get(tracking.LOOKS_TAG, 1)),
                   families=json.loads(tags.get(tracking.FAMILIES_TAG, "{}")),
                   round_plan=json.loads(tags.get(tracking.ROUND_PLAN_TAG, "{}")),
                   rounds=[line for line in tags.get(tracking.ROUNDS_TAG, "").split("\n")
                           if line],
                   categories=dataset_categories(frame),
                   method_order=METHODS.ordered(set(frame.method)))


def with_angle_errors(store, frame: pd.DataFrame) -> pd.DataFrame:
    """Fill ANGLE_COLUMNS and the per-model values from each run's predictions.csv;
    NaN and None where it cannot be read."""
    frame = frame.copy()
    for column in BY_MODEL:
        frame[column] = None
    for index, run_id in frame.run_id.items():
        with tempfile.TemporaryDirectory() as folder:
            try:
                table = pd.read_csv(store.download_artifacts(run_id, "predictions.csv",
                                                             folder))
            except Exception:  # noqa: BLE001 - an old or partial run: leave it NaN
                continue
        angles = (table.gt_azimuth, table.gt_elevation, table.pred_azimuth,
                  table.pred_elevation)
        found = {**geometry.angle_summary(*angles), **geometry.mirror_summary(*angles)}
        for column in ANGLE_COLUMNS:
            frame.loc[index, column] = found[column.removeprefix("test_")]
        if "model_id" not in table:
            continue
        models = table.model_id.astype(str)
        # Acc@30 of each test model: the test split's own sampling error
        if "error_deg" in table:
            frame.at[index, ACC30_BY_MODEL] = (
                (table.error_deg <= geometry.ACC_THRESHOLD_DEG).groupby(models).mean()
                * 100.0).to_dict()
        # each test model's mean azimuth error: a model turned round shows ~180°
        azimuth = pd.Series(geometry.azimuth_error(table.gt_azimuth, table.pred_azimuth))
        frame.at[index, AZIMUTH_BY_MODEL] = azimuth.groupby(models).mean().to_dict()
    return frame


def curves_from_store(store, frame: pd.DataFrame) -> pd.DataFrame:
    """Validation Acc@30 at every evaluation of every run (the last step is logged twice,
    during training and after the best state is restored: the first is kept)."""
    rows = []
    for run in frame.itertuples():
        seen = set()
        for metric in sorted(store.get_metric_history(run.run_id, VAL_ACC30),
                             key=lambda m: m.timestamp):
            if metric.step not in seen:
                seen.add(metric.step)
                rows.append({"cell": run.cell, "step": int(metric.step),
                             VAL_ACC30: float(metric.value)})
    return pd.DataFrame(rows, columns=["cell", "step", VAL_ACC30])


def legacy_preset(command: str, sweep: str) -> str:
    """Sweeps made before the preset tag existed: the first positional word of the
    command after `bench sweep` (flags and their values skipped)."""
    words = command.split(tracking.COMMANDS_SEPARATOR)[0].split()[2:]
    positional = [w for i, w in enumerate(words) if not w.startswith("-")
                  and (i == 0 or not words[i - 1].startswith("--"))]
    return positional[0] if positional else sweep


def write(records: Records, folder: Path) -> None:
    """The records as CSV and JSON files, sorted so that a rerun diffs cleanly."""
    folder.mkdir(parents=True, exist_ok=True)
    runs = records.runs.sort_values(["cell"])
    write_atomically(folder / "runs.csv",
                     lambda path: runs[COLUMNS].to_csv(path, index=False, na_rep=""))
    long = [{"cell": cell, "model": model, **{BY_MODEL[c]: by_model.get(model, math.nan)
                                               if isinstance(by_model, dict) else math.nan
                                               for c, by_model in zip(BY_MODEL, values,
                                                                      strict=True)}}
            for cell, *values in runs[["cell", *BY_MODEL]].itertuples(index=False)
            for model in sorted(next((v for v in values if isinstance(v, dict)), {}))]
    by_model = pd.DataFrame(long, columns=["cell", "model", *BY_MODEL.values()])
    write_atomically(folder / "by_model.csv",
                     lambda path: by_model.to_csv(path, index=False, na_rep=""))
    curves = records.curves.sort_values(["cell", "step"])
    write_atomically(folder / "curves.csv", lambda path: curves.to_csv(path, index=False))
    meta = {"schema": SCHEMA, "sweep": records.sweep, "preset": records.preset,
            "commands": records.commands, "figures": records.figures,
            "questions": records.questions, "reports": records.reports,
            **({"rounds": records.rounds} if records.rounds else {}),
            **({"round_plan": records.round_plan} if records.round_plan else {}),
            "categories": records.categories, "method_order": records.method_order}
    # in the order written: a report lists its figures in the order it made them
    write_atomically(folder / "meta.json",
                     lambda path: path.write_text(json.dumps(meta, indent=1) + "\n"))


def read(folder: Path) -> Records:
    """Records written by ``write``; a clear error where the folder holds none."""
    folder = Path(folder)
    for name in RECORD_FILES:  # a FIFO or a device would block the read below for ever
        if (folder / name).exists() and not (folder / name).is_file():
            raise ConfigError(f"{folder / name}: not a regular file, so not run records")
    try:
        meta = json.loads((folder / "meta.json").read_text())
        floats = [c for c in COLUMNS if c not in TEXT_COLUMNS + INTEGER_COLUMNS]
        runs = pd.read_csv(folder / "runs.csv", keep_default_na=False,
                           na_values={c: [""] for c in floats},
                           dtype={**dict.fromkeys(TEXT_COLUMNS, str),
                                  **dict.fromkeys(INTEGER_COLUMNS, "int64"),
                                  **dict.fromkeys(floats, "float64")})
        long = pd.read_csv(folder / "by_model.csv", dtype={"cell": str, "model": str})
        curves = pd.read_csv(folder / "curves.csv", dtype={"cell": str})
    except (OSError, ValueError, KeyError, AttributeError) as error:
        raise ConfigError(f"{folder}: not a sweep's run records ({error.__class__.__name__}: "
                          f"{str(error).splitlines()[0] if str(error) else ''})") from None
    lacked = OLDER_SCHEMAS.get(meta.get("schema"), {})
    if lacked and list(runs.columns) == [c for c in COLUMNS if c not in lacked]:
        for column in COLUMNS:
            if column in lacked:
                runs.insert(COLUMNS.index(column), column, lacked[column])
    elif meta.get("schema") != SCHEMA or list(runs.columns) != COLUMNS:
        raise ConfigError(f"{folder}: run records of another schema "
                          f"({meta.get('schema')!r}; this code reads {SCHEMA})")
    checked.check_meta(meta, folder / "meta.json")
    checked.check_runs(runs, folder / "runs.csv")
    checked.check_numbers(curves, tuple(c for c in curves.columns if c != "cell"),
                          folder / "curves.csv")
    checked.check_numbers(long, tuple(c for c in long.columns if c not in ("cell", "model")),
                          folder / "by_model.csv")
    for column, name in BY_MODEL.items():
        values = {cell: dict(zip(rows.model, rows[name], strict=True))
                  for cell, rows in long.dropna(subset=[name]).groupby("cell")}
        runs[column] = [values.get(cell) for cell in runs.cell]
    questions = [{**q, "where": tuple((key, tuple(values)) for key, values in q["where"])}
                 for q in meta.get("questions", [])]
    return Records(meta["sweep"], runs, curves, meta["commands"], meta["preset"],
                   meta.get("figures", {}), questions, meta.get("reports", {}),
                   rounds=meta.get("rounds", []), round_plan=meta.get("round_plan", {}),
                   categories=meta.get("categories", []),
                   method_order=meta.get("method_order", []))


def carry(fresh: Records, older: Records, codes: set[str]) -> Records:
    """``fresh`` (read from a store) with the rows of ``older`` (the same sweep's committed
    records) whose cells ``fresh`` lacks and whose code version is one of ``codes``: the
    cells a sweep resumed from those records did not train again. A fresh row wins."""
    kept = older.runs[~older.runs.cell.isin(fresh.runs.cell) & older.runs.code.isin(codes)]
    runs = pd.concat([fresh.runs, kept], ignore_index=True) if len(fresh.runs) else kept
    curves = pd.concat([fresh.curves, older.curves[older.curves.cell.isin(kept.cell)]],
                       ignore_index=True)

    def union(first, then):
        return first + [item for item in then if item not in first]

    return dataclasses.replace(fresh, runs=runs.reset_index(drop=True), curves=curves,
                               commands=union(older.commands, fresh.commands),
                               rounds=union(older.rounds, fresh.rounds),
                               round_plan=fresh.round_plan or older.round_plan,
                               categories=union(fresh.categories, older.categories),
                               method_order=union(fresh.method_order, older.method_order))


# The run settings `bench report --where` can select on.
WHERE_COLUMNS = ("method", "category", "labels", "views", "augment", "precision",
                 "val_labels", "select", "seed", "label_seed", "dataset")


def parse_where(pairs: list[str]) -> dict[str, set[str]]:
    """``["select=best", "labels=10", "labels=1"]`` -> {"select": {"best"}, "labels":
    {"10", "1"}}: a setting named twice keeps the runs with either value."""
    where: dict[str, set[str]] = {}
    for pair in pairs or []:
        key, _, value = pair.partition("=")
        if key not in WHERE_COLUMNS or not value:
            raise ConfigError(f"--where takes SETTING=VALUE with SETTING one of "
                              f"{', '.join(WHERE_COLUMNS)}; got {pair!r}")
        where.setdefault(key, set()).add(value_label(_number(value)))
    return where


def _number(value: str):
    """A number where the text is one, so "10" and "10.0" select the same runs."""
    try:
        return float(value)
    except ValueError:
        return value


def select_runs(frame: pd.DataFrame, where: dict[str, set[str]]) -> pd.DataFrame:
    """The runs whose settings take one of the allowed values of every key of ``where``."""
    for key, allowed in where.items():
        frame = frame[frame[key].map(value_label).isin(allowed)]
    return frame


def dataset_categories(frame: pd.DataFrame) -> list[str]:
    """Categories in the order of the runs' dataset specs (where those can be read)."""
    from bench.data.spec import load_spec

    categories = []
    for name in frame["dataset"].unique():
        try:
            categories += [c for c in load_spec(name).categories if c not in categories]
        except (ConfigError, OSError):
            continue
    return categories
