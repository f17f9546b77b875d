"""`bench report SWEEP`: read a sweep's runs from MLflow, write its tables and figures.

The tables are bench/tables.py (pure functions of the runs frame built here), the
figures bench/figures.py.
"""

from __future__ import annotations

import math
import tempfile
from pathlib import Path

import pandas as pd

from bench import geometry, tracking
from bench.config import RunConfig
from bench.errors import ConfigError, RegistryError, check_name
from bench.figures import write_figures
from bench.registry import METHODS
from bench.tables import (
    against_rows,
    against_table,
    angles_table,
    compute_table,
    dataset_gap_table,
    diagnostics_table,
    facing_table,
    flips_table,
    labelled_table,
    markdown_table,
    mirrors_table,
    paired_rows,
    paired_table,
    per_seed_table,
    published_table,
    spread_table,
    stopping_rule,
    summary_rows,
    transfer_table,
    value_label,
    verdict_table,
)

# Filled from each run's predictions.csv by with_angle_errors, not from its metrics.
ANGLE_COLUMNS = ("test_azimuth_mederr", "test_elevation_mederr", "test_quarter_share",
                 "test_acc30_mirror_y", "test_acc30_mirror_x")

COLUMNS = ["run_id", "cell", "reused_from", "method", "category", "labels", "views", "lam",
           "lr", "augment", "precision", "val_labels", "select", "options", "label_seed", "seed",
           "profile", "dataset", "dataset_hash", "git_commit", "test_acc30", "test_mederr",
           "val_acc30", "val_mederr", "wall_s",
           "train_flops", "identity_ratio", "pose_ratio", "test_flip_share",
           "test_acc30_folded", *ANGLE_COLUMNS, "steps", "lr_cuts", "stopped_by",
           "stopping_rule", "start_time", "labelled_models", "val_images"]


def runs_frame(store, experiment_id: str, sweep: str) -> pd.DataFrame:
    """One row per finished cell (the latest run of a cell wins)."""
    runs = tracking.search_all(store, [experiment_id], f"tags.`{tracking.SWEEP_TAG}` = "
                               f"'{sweep}' and attributes.status = 'FINISHED'")
    rows, defaults = [], {}
    for run in runs:
        tags, params, metrics = run.data.tags, run.data.params, run.data.metrics
        if tags.get(tracking.KIND_TAG) == "sweep" or "test_acc30" not in metrics:
            continue
        rows.append({
            # a reused cell's artefacts and curves are those of the run that trained it
            "run_id": tags.get(tracking.REUSED_TAG, run.info.run_id),
            "cell": tags.get(tracking.CELL_TAG, run.info.run_id),
            "reused_from": tags.get(tracking.REUSED_SWEEP_TAG, ""),
            "method": params["method"], "category": params["category"],
            "labels": float(params["labels"]), "views": int(params["views"]),
            # the paper's λ: a method option now, a run setting in runs before that;
            # "" for a method without one
            "lam": params.get("method_options.lam", params.get("lam", _default_lam(
                params["method"], defaults))),
            "lr": float(params.get("lr", RunConfig.lr)),
            "augment": params.get("augment", "none"),
            "precision": params.get("precision", "fp32"),
            "val_labels": params.get("val_labels", "full"),
            "select": params.get("select", "best"),
            "options": {k.split(".", 1)[1]: v for k, v in params.items()
                        if k.startswith("method_options.") and k != "method_options.lam"},
            "seed": int(params["seed"]), "profile": params["profile"],
            # which models were labelled: --label-seed where it was set, else the seed
            "label_seed": (int(params["label_seed"]) if int(params.get("label_seed", -1)) >= 0
                           else int(params["seed"])),
            "dataset": tags.get("dataset", "?"), "dataset_hash": tags.get("dataset_hash", "?"),
            "git_commit": tags.get("git_commit", "?"),
            "test_acc30": metrics["test_acc30"], "test_mederr": metrics["test_mederr"],
            "val_acc30": metrics.get("best_val_acc30", math.nan),
            "val_mederr": metrics.get("best_val_mederr", math.nan),
            "wall_s": metrics.get("wall_s", math.nan),
            "train_flops": metrics.get("train_flops", math.nan),
            "identity_ratio": metrics.get("identity_ratio", math.nan),
            "pose_ratio": metrics.get("pose_ratio", math.nan),
            "test_flip_share": metrics.get("test_flip_share", math.nan),
            "test_acc30_folded": metrics.get("test_acc30_folded", math.nan),
            **dict.fromkeys(ANGLE_COLUMNS, math.nan),  # from predictions.csv, below
            "steps": metrics.get("steps", math.nan), "lr_cuts": metrics.get("lr_cuts", 0.0),
            "stopped_by": tags.get("stopped_by", "?"), "stopping_rule": stopping_rule(params),
            "start_time": run.info.start_time,
            # logged since the split metrics were (tracking.split_metrics); NaN before
            "labelled_models": metrics.get("labelled_models", math.nan),
            "val_images": metrics.get("val_images", math.nan)})
    frame = pd.DataFrame(rows, columns=COLUMNS)
    frame = frame.sort_values("start_time").drop_duplicates("cell", keep="last")
    return frame.assign(options=varying_options(frame))


def with_angle_errors(store, frame: pd.DataFrame) -> pd.DataFrame:
    """Fill ANGLE_COLUMNS from each run's predictions.csv (every run has one, including
    runs from before these columns existed); NaN where it cannot be read."""
    frame = frame.copy()
    frame["test_acc30_by_model"] = None
    frame["test_azimuth_by_model"] = None
    for index, run_id in frame.run_id.items():
        with tempfile.TemporaryDirectory() as folder:
            try:
                table = pd.read_csv(store.download_artifacts(run_id, "predictions.csv",
                                                             folder))
                angles = (table.gt_azimuth, table.gt_elevation, table.pred_azimuth,
                          table.pred_elevation)
                found = {**geometry.angle_summary(*angles),
                         **geometry.mirror_summary(*angles)}
                # Acc@30 of each test model: the test split's own sampling error
                by_model = ((table.error_deg <= geometry.ACC_THRESHOLD_DEG).groupby(
                    table.model_id).mean() * 100.0).to_dict() \
                    if {"model_id", "error_deg"} <= set(table) else None
                # each test model's mean azimuth error: a model turned round shows ~180°
                azimuth = pd.Series(geometry.azimuth_error(table.gt_azimuth,
                                                           table.pred_azimuth))
                by_model_azimuth = azimuth.groupby(table.model_id).mean().to_dict() \
                    if "model_id" in table else None
            except Exception:  # noqa: BLE001 - an old or partial run: leave it NaN
                continue
        for column in ANGLE_COLUMNS:
            frame.loc[index, column] = found[column.removeprefix("test_")]
        frame.at[index, "test_acc30_by_model"] = by_model
        frame.at[index, "test_azimuth_by_model"] = by_model_azimuth
    return frame


def _default_lam(method: str, defaults: dict) -> str:
    """λ of a run that did not log one: its method's default, "" if it has no λ (a method
    that cannot be loaded here counts as having the paper's auto)."""
    if method not in defaults:
        try:
            METHODS.load(method)
            defaults[method] = current_defaults(method).get("lam", "")
        except RegistryError:
            defaults[method] = "auto"
    return defaults[method]


def varying_options(frame: pd.DataFrame) -> list[str]:
    """Each run's method options that differ between the runs of its method, as
    "name=value ..." ("" when nothing varies): what a tuning sweep's rows differ by. A run
    from before an option existed ran as its default does now, so it is read as that
    (as "default" where the method cannot be loaded)."""
    defaults = {method: current_defaults(method) for method in frame.method.unique()}
    frame = frame.assign(options=[{**defaults[method], **options} for options, method
                                  in zip(frame.options, frame.method, strict=True)])
    varying = {}
    for method, rows in frame.groupby("method"):
        keys = {k for options in rows.options for k in options}
        varying[method] = sorted(k for k in keys
                                 if len({o.get(k) for o in rows.options}) > 1)
    return [" ".join(f"{k}={options.get(k, 'default')}" for k in varying[method])
            for method, options in zip(frame.method, frame.options, strict=True)]


def current_defaults(method: str) -> dict[str, str]:
    """A method's option defaults as MLflow stores params (strings), or {} if unknown."""
    from bench.listing import method_options

    try:
        return {o["name"]: str(o["default"]) for o in method_options(method)}
    except (RegistryError, ConfigError):  # not installed here: its runs keep what they logged
        return {}


def by_dataset(frame: pd.DataFrame) -> pd.DataFrame:
    """Runs of several datasets in one report: each category is named with its dataset
    (``aeroplane@real-aeroplane``), so that every table, contrast and figure keeps them
    apart as it keeps categories apart."""
    if frame["dataset"].nunique() < 2:
        return frame
    return frame.assign(category=frame["category"] + "@" + frame["dataset"])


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


def build_report(store, experiment_id: str, sweep: str, out: Path, where=None,
                 name: str | None = None, against: tuple | None = None) -> dict:
    """Write reports/NAME.md (NAME: the sweep's, unless given) and its figures from the
    sweep's runs, or from those that ``where`` selects; returns the files and tables.
    ``against``: (store, experiment id, sweep) of another sweep of the same cells, paired
    cell by cell in a section of its own."""
    frame = runs_frame(store, experiment_id, sweep)
    if frame.empty:
        raise ConfigError(f"no finished runs of sweep {sweep!r} in the tracking store")
    frame = by_dataset(select_runs(frame, where or {}))
    if frame.empty:
        raise ConfigError(f"no finished run of sweep {sweep!r} matches --where")
    compared = []
    if against is not None:
        other_store, other_experiment, other = against
        other_frame = by_dataset(select_runs(runs_frame(other_store, other_experiment, other),
                                             where or {}))
        compared = against_rows(frame, other_frame)
        if not compared:
            raise ConfigError(f"sweeps {sweep!r} and {other!r} share no finished cell")
    name = name or sweep
    frame = with_angle_errors(store, frame)
    categories = dataset_categories(frame)
    parent = tracking.sweep_parent(store, experiment_id, sweep)
    tags = parent.data.tags if parent else {}
    command = tags.get(tracking.COMMAND_TAG, "?")
    commands = command.split(tracking.COMMANDS_SEPARATOR)
    out.mkdir(parents=True, exist_ok=True)
    figures = write_figures(frame, store, out, name)
    preset = tags.get(tracking.PRESET_TAG) or legacy_preset(command, sweep)
    selection = "".join(f" --where {key}={value}" for key, values in (where or {}).items()
                        for value in sorted(values))
    invocation = f"bench report {sweep}{selection}" + (f" --as {name}" if name != sweep
                                                        else "")
    parts = [
        f"# Sweep `{sweep}`" + (f": `{name}`" if name != sweep else "") + "\n",
        f"Generated by `{invocation}` from the MLflow store"
        + (" (the runs that match its --where)" if selection else "") + "; the runs came from "
        + (f"`{commands[0].strip()}`.\n" if len(commands) == 1 else
           f"these {len(commands)} commands, in order (a sweep skips the cells an earlier "
           "one finished):\n\n" + "\n".join(f"  1. `{c.strip()}`" for c in commands) + "\n"),
        f"- profile: {', '.join(sorted(frame.profile.unique()))}; dataset spec hash: "
        f"{', '.join(h[:12] for h in sorted(frame.dataset_hash.unique()))}",
        *[f"- stopping: {rule}" for rule in sorted(frame.stopping_rule.unique())],
        protocol_line(frame),
        f"- code commit(s): {', '.join(sorted(frame.git_commit.unique()))}; "
        f"{len(frame)} finished runs" + reused_note(frame),
        "- cells: test-split `mean ± std [95% t interval] (n)` over seeds; Acc@30 in %, "
        "MedErr in degrees (geodesic error of the look-at rotation)",
        "- **bold** = best mean in its column and setting *and* ahead of every other method "
        "there in the paired t-test over shared seeds, at p < 0.05 after Holm's adjustment "
        "over the planned contrasts (below) and outside the test split's own noise "
        "(Verdicts); no bold = not resolved at this n\n",
        *tuning_section(preset, frame, categories),
        "## Results (test split)\n", markdown_table(frame, categories),
    ]
    labelled = labelled_table(frame, categories)
    if labelled:
        parts += ["## What the label percents mean\n",
                  "A label percent is of the training models (every view of a labelled "
                  "model is labelled). The labelled training models and the labelled "
                  "validation images each setting gave, over its runs:\n", labelled]
    contrasts = paired_rows(frame, categories)
    verdicts = verdict_table(frame, categories, contrasts)
    if verdicts:
        parts += ["## Verdicts\n",
                  "The planned contrasts: the pairs of arms of one category and label percent "
                  "that differ in one thing (the method, or one setting such as the "
                  "augmentation). They are the family of Holm's adjustment; a verdict needs "
                  "the adjusted p < 0.05 (B ahead: the first-named arm; A ahead: the "
                  "second). The 95% CI is a t interval over seeds: it covers the spread "
                  "over seeds, not the sampling of the fixed test split. Where each run's "
                  "predictions are at hand, the next column widens it by that too (the "
                  "variance over test models of each model's seed-mean difference, over "
                  "the number of models, added to the squared standard error over seeds; "
                  "`bench/stats.py`), and a verdict also needs that interval to exclude "
                  "0.\n", verdicts]
    transfer = transfer_table(contrasts)
    if transfer:
        parts += ["## Does the ordering transfer between datasets?\n",
                  "Each planned contrast (Verdicts) of a category on one dataset beside the "
                  "same contrast on another: its difference, interval and verdict on each, "
                  "and how far the two differences are apart (Welch's t on the two means, "
                  "since the datasets' runs see different models and are not paired). "
                  "\"yes\": the same resolved verdict on both; \"only on\": resolved on one, "
                  "not on the other; \"reversed\": resolved both ways.\n", transfer]
    gaps = dataset_gap_table(frame, categories)
    if gaps:
        parts += ["## The same arm on each dataset\n",
                  "Each arm's test numbers on one dataset and on another, and the gap "
                  "between them: Welch's t over the seeds of each (the datasets' runs see "
                  "different models, so they are not paired; the interval covers the "
                  "spread over seeds, not the sampling of each test split). Descriptive: "
                  "unadjusted, no verdict. At 100% labels it says how much harder one "
                  "dataset is than the other.\n", gaps]
    paired = paired_table(frame, categories, contrasts)
    if paired:
        parts += ["## Paired differences\n",
                  "B − A over the seeds both have (a seed fixes the labelled subset, so a "
                  "pair saw the same labels): mean difference, its 95% t interval and the "
                  "paired t-test (neither reported under 3 pairs), the same p-value after "
                  "Holm's adjustment over the planned contrasts of the setting (see "
                  "Verdicts; the other pairs are exploratory: unadjusted, no verdict), and "
                  "the Wilcoxon signed-rank test (not reported under 5 pairs; it needs 6 to "
                  "reach p < 0.05). Positive ΔAcc@30 and negative ΔMedErr favour B.\n",
                  paired]
    spread = spread_table(frame, categories)
    if spread:
        parts += ["## Where the spread comes from\n",
                  "Arms run on crossed label seeds (which models are labelled) and seeds "
                  "(initialisation and draw order): the standard deviation of test Acc@30 "
                  "(points) that each explains, from the two variance components of a "
                  "one-way random-effects model with the label seed as the factor.\n",
                  spread]
    per_seed = per_seed_table(frame, categories)
    if per_seed:
        parts += ["## Per-seed values\n",
                  "Test Acc@30 (%) / MedErr (°) of every run, by seed: the numbers every "
                  "table above is computed from.\n", per_seed]
    flips = flips_table(frame, categories)
    if flips:
        parts += ["## Front/back flips\n",
                  "Test split: the share of errors above 150°, and Acc@30 if a prediction "
                  "could also match the true camera turned 180° in azimuth. The last column "
                  "is how much of the Acc@30 shortfall the paper's §4.4 symmetric solution "
                  "explains.\n", flips]
    angles = angles_table(frame, categories)
    if angles:
        parts += ["## Azimuth or elevation?\n",
                  "Test split, from each run's predictions: the median absolute error of "
                  "each angle (azimuth the short way round), and the share of azimuth "
                  "errors of 60-120°, a side view taken for a front or back one or the "
                  "other way round.\n", angles]
    mirrors = mirrors_table(frame, categories)
    if mirrors:
        parts += ["## Mirror folds\n",
                  "Test split, from each run's predictions: the Acc@30 points gained if a "
                  "prediction could also match the true camera mirrored in a vertical plane "
                  "through the object: the plane of the 90° and 270° cameras (azimuth a "
                  "taken for 180° − a, the fold in the 1% azimuth scatters) or the plane of "
                  "the 0° and 180° cameras (a taken for −a). In the procedural families, "
                  "whose front faces the 0° camera, the first takes a view from the front "
                  "for one from the back on the same side, the second a left view for a "
                  "right one. The flips above are both mirrors at once.\n", mirrors]
    facing = facing_table(frame, categories)
    if facing:
        parts += ["## Test models under full supervision\n",
                  "Each test model's mean absolute azimuth error (the short way round) over "
                  "its views and the runs at 100% labels, worst first: a model whose "
                  "error is near 180° is likely turned round against the others in the "
                  "dataset (flagged above 150°).\n", facing]
    against_text = against_table(compared, sweep, against[2]) if compared else None
    if against_text:
        parts += [f"## Against `{against[2]}`\n",
                  f"The cells this sweep shares with sweep `{against[2]}` (equal identity: "
                  "the same config and seed, e.g. before and after a change to a method), "
                  "paired cell by cell: this sweep's number minus the other's, the 95% t "
                  "interval over the pairs, the paired t-test and Holm's adjustment over "
                  "the arms.\n", against_text]
    parts += ["## Compute\n", compute_table(frame)]
    diagnostics = diagnostics_table(frame, categories)
    if diagnostics:
        parts += ["## Does the decoder generate conditionally?\n",
                  "On the validation split, at the best state: the reconstruction error of "
                  "I' decoded from f_e(I) at the predicted camera, divided by the error with "
                  "the embedding of another model's view (identity ratio) or at another "
                  "view's camera (pose ratio). About 1: that input is ignored.\n",
                  diagnostics]
    published = published_table(preset)
    if published:
        parts += ["## Published ShapeNet numbers (for reference only)\n",
                  "From Mariotti & Bilen (2020). Different data (ShapeNet renders) and scale: "
                  "not comparable in absolute terms with these procedural datasets.\n",
                  published]
    if figures:
        parts.append("## Figures\n")
        parts += [f"![{f}]({f})\n" + (f"\n{caption}\n" if caption else "")
                  for f, caption in figures.items()]
    path = out / f"{name}.md"
    path.write_text("\n".join(parts))
    return {"written": [str(path), *(str(out / f) for f in figures)],
            "tables": {"results": summary_rows(frame), "paired": contrasts,
                       "against": compared},
            "summary": short_summary(frame, categories, verdicts, name, invocation, path,
                                     against_text, transfer)}


def short_summary(frame: pd.DataFrame, categories, verdicts: str | None, name: str,
                  invocation: str, path: Path, against: str | None = None,
                  transfer: str | None = None) -> str:
    """The report in brief, GitHub-flavoured Markdown for a CI job's summary page or a
    pull-request comment: results, verdicts (and whether they transfer between
    datasets), one line of compute, where the rest is."""
    minutes = frame.wall_s.sum() / 60
    spent = f"{minutes / 60:.1f} h" if minutes >= 60 else f"{minutes:.1f} min"
    parts = [f"### viewbench: `{name}`\n",
             f"{len(frame)} finished runs ({', '.join(sorted(frame.profile.unique()))} "
             f"profile), {spent} of run wall time; test split, mean ± std [95% t "
             f"interval] (n) over seeds.\n", markdown_table(frame, categories)]
    if verdicts:
        parts += ["Planned contrasts (Holm-adjusted):\n", verdicts]
    if transfer:
        parts += ["The same contrasts on each dataset:\n", transfer]
    if against:
        parts += ["The same cells against the other sweep:\n", against]
    parts.append(f"Full report: `{path}` (from `{invocation}`).\n")
    return "\n".join(parts)


VALIDATION_WORDS = {"full": "the whole validation split",
                    "budget": "as many labelled validation images as labelled training "
                              "images (`--val-labels budget`)"}
SELECTION_WORDS = {"best": "the checkpoint with the best validation Acc@30 is tested",
                   "last": "no early stopping; the last state is tested (`--select last`)"}


def protocol_line(frame: pd.DataFrame) -> str:
    """The validation set and the checkpoint selection of the runs, each value named."""
    def words(values, known, number):
        return "; ".join(known.get(v) or number.format(v) for v in sorted(values))

    return ("- validation: " + words(frame["val_labels"].unique(), VALIDATION_WORDS,
                                     "{0} labelled validation images (`--val-labels {0}`)")
            + "; selection: " + words(frame["select"].unique(), SELECTION_WORDS, "{}"))


def reused_note(frame: pd.DataFrame) -> str:
    """Which of the runs this sweep reused from other sweeps rather than trained."""
    reused = frame.reused_from[frame.reused_from != ""].value_counts()
    if reused.empty:
        return ""
    return (f", {reused.sum()} of them reused from the same cells (identity and code "
            "version) of other sweeps: " + ", ".join(f"`{sweep}` ({count})" for sweep, count
                                                  in sorted(reused.items())))


TUNING_PRESETS = ("mt_tuning", "fixmatch_tuning", "tuning")


def tuning_section(preset: str, frame: pd.DataFrame, categories) -> list[str]:
    """A tuning sweep chooses on validation: that table comes first and decides; the test
    table below it is for reference only."""
    if preset not in TUNING_PRESETS:
        return []
    return ["## Validation split (this decides the tuning)\n",
            "The restored best state's validation numbers. Choose the setting from this "
            "table only; the test table below is not used for the choice.\n",
            markdown_table(frame, categories, split="val")]


def legacy_preset(command: str, sweep: str) -> str:
    """Sweeps made before the preset tag existed: the first positional word of the
    command after `bench sweep` (flags and their values skipped)."""
    words = command.split(tracking.COMMANDS_SEPARATOR)[0].split()[2:]
    positional = [w for i, w in enumerate(words) if not w.startswith("-")
                  and (i == 0 or not words[i - 1].startswith("--"))]
    return positional[0] if positional else sweep


def report_command(args) -> dict:
    where = parse_where(getattr(args, "where", None))
    check_name("the sweep name", args.sweep)
    check_name("--experiment", args.experiment)
    name = getattr(args, "as_name", None)
    if name is not None:
        check_name("--as", name)
    uri = args.tracking_uri or tracking.tracking_uri()
    store = tracking.reading_client(uri)
    experiment = store.get_experiment_by_name(args.experiment)
    if experiment is None:
        raise ConfigError(f"no experiment {args.experiment!r} in {uri}")
    against = None
    if getattr(args, "against", None):
        check_name("--against", args.against)
        other_uri = args.against_tracking_uri or uri
        other_store = tracking.reading_client(other_uri)
        other_experiment = other_store.get_experiment_by_name(args.experiment)
        if other_experiment is None:
            raise ConfigError(f"no experiment {args.experiment!r} in {other_uri}")
        against = (other_store, other_experiment.experiment_id, args.against)
    return build_report(store, experiment.experiment_id, args.sweep, Path(args.out), where,
                        name, against)
