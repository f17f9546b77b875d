"""`bench report`: where the runs come from (the store, or a folder of run records), the
records written beside the report, and the report built from what a reader gets back."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import pandas as pd

from bench import tracking
from bench.errors import ConfigError, check_name
from bench.metrics import PRIMARY
from bench.paths import check_output_folder
from bench.report import records as records_
from bench.report.build import DATA_FOLDER, build_report
from bench.report.questions import paper_labels
from bench.report.verdicts import Question


def report_command(args) -> dict:
    where = records_.parse_where(getattr(args, "where", None))
    check_name("the sweep name", args.sweep)
    name = getattr(args, "as_name", None)
    if name is not None:
        check_name("--as", name)
    out = Path(args.out)
    check_output_folder(out, "--out")
    source = getattr(args, "from_records", None)
    if source:
        if getattr(args, "against", None):
            raise ConfigError("--against reads the tracking store; it cannot be used with "
                              "--from")
        records = read_folder(Path(source), args.sweep)
        paper_labels(records.preset)  # a bad sweep-file setting stops before any writing
        result = build_report(records, out, where, name)
        records_.write(records, Path(source))  # the figures it showed, if new
        return result
    store, experiment, uri = open_store(args)
    other = None
    if getattr(args, "against", None):
        check_name("--against", args.against)
        other_uri = args.against_tracking_uri or uri
        other_store = tracking.reading_client(other_uri)
        other = records_.from_store(other_store, _experiment(other_store, args.experiment,
                                                             other_uri), args.against)
    folder = out / DATA_FOLDER / args.sweep
    fresh = store_records(store, experiment, args.sweep)
    paper_labels(fresh.preset)
    old = records_.read(folder) if (folder / "meta.json").is_file() else None
    if old is not None:  # what the sweep's other reports showed
        fresh.figures, fresh.reports = old.figures, old.reports
    records_.write(fresh, folder)
    records = records_.read(folder)  # the report is made from what a reader gets back
    result = build_report(records, out, where, name, store, other)
    records_.write(records, folder)
    attach_to_sweep(store, experiment, args.sweep, result)
    return result


def attach_to_sweep(store, experiment: str, sweep: str, result: dict) -> None:
    """The report and its verdict table on the sweep's parent run in the store (under
    reports/), so that the MLflow UI shows them beside the sweep's runs."""
    parent = tracking.sweep_parent(store, experiment, sweep)
    if parent is None:
        return
    report = Path(result["written"][0])
    store.log_artifact(parent.info.run_id, str(report), "reports")
    rows = [{"question": r["question"], "category": r["category"], "labels": r["labels"],
             "b": r["b"], "a": r["a"], **{k: r[PRIMARY].get(k) for k in (
                 "n", "mean", "p_t_holm", "p_tost_holm", "verdict")}}
            for r in result["tables"]["verdicts"] if r["planned"]]
    if rows:  # a table as MLflow's log_table writes one, but replaced, never appended to
        table = pd.DataFrame(rows)
        store.log_dict(parent.info.run_id, {"columns": list(table.columns),
                                            "data": table.values.tolist()},
                       f"reports/{report.stem}_verdicts.json")



def read_folder(source: Path, sweep: str) -> records_.Records:
    """The run records in ``source``, which must be those of ``sweep``."""
    records = records_.read(source)
    if records.sweep != sweep:
        raise ConfigError(f"{source} holds the records of sweep {records.sweep!r}, "
                          f"not {sweep!r}")
    return records



def open_store(args) -> tuple:
    """The store of --tracking-uri (or the default) for reading, the id of --experiment in
    it, and the URI."""
    check_name("--experiment", args.experiment)
    uri = args.tracking_uri or tracking.tracking_uri()
    store = tracking.reading_client(uri)
    return store, _experiment(store, args.experiment, uri), uri



def store_records(store, experiment: str, sweep: str) -> records_.Records:
    """A sweep's run records read from the store (with those it carries from committed
    records, where it was resumed from them), with the questions its preset declares
    (one, every planned contrast, where it declares none), each with the looks the sweep
    planned if it ran in rounds and the planned contrasts of the whole sweep file."""
    parent = tracking.sweep_parent(store, experiment, sweep)
    tags = parent.data.tags if parent else {}
    folder = tags.get(tracking.CARRIED_TAG)
    records = records_.from_store(store, experiment, sweep, none_ok=folder is not None)
    if folder is not None:  # resumed from committed records: the cells it took from them
        records = records_.carry(records, read_folder(tracking.carried_folder(folder), sweep),
                                 set(tags.get(tracking.CARRIED_CODES_TAG, "").split()))
    declared = sweep_questions(records.preset) or [dataclasses.asdict(Question())]
    records.questions = [{**q, "looks": records.looks,
                          "family": records.families.get(q["name"], 0)} for q in declared]
    return records



def _experiment(store, name: str, uri: str) -> str:
    experiment = store.get_experiment_by_name(name)
    if experiment is None:
        raise ConfigError(f"no experiment {name!r} in {uri}")
    return experiment.experiment_id



def sweep_questions(preset: str) -> list[dict]:
    """The questions the preset (or sweep file) declares, as the records keep them; []
    where it declares none or cannot be found (then one question: every planned
    contrast)."""
    from bench.report.questions import declared_questions

    try:  # a sweep file that has moved since: its records keep no questions
        return [dataclasses.asdict(q) for q in declared_questions(preset)]
    except ConfigError:
        return []
