"""Where a sweep's run records come from (the tracking store, with the rows it carries
from committed records, or a folder of records) and the report put back on the sweep's
parent run in the store."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import pandas as pd

from bench import tracking
from bench.errors import ConfigError
from bench.metrics import PRIMARY
from bench.report import records as records_
from bench.verdicts.rule import Question


def read_folder(source: Path, sweep: str) -> records_.Records:
    """The run records in ``source``, which must be those of ``sweep``."""
    records = records_.read(source)
    if records.sweep != sweep:
        raise ConfigError(f"{source} holds the records of sweep {records.sweep!r}, "
                          f"not {sweep!r}")
    return records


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



def experiment_id(store, name: str, uri: str) -> str:
    experiment = store.get_experiment_by_name(name)
    if experiment is None:
        raise ConfigError(f"no experiment {name!r} in {uri}")
    return experiment.experiment_id



def sweep_questions(preset: str) -> list[dict]:
    """The questions the preset (or sweep file) declares, as the records keep them; []
    where it declares none or cannot be found (then one question: every planned
    contrast)."""
    from bench.verdicts.questions import declared_questions

    try:  # a sweep file that has moved since: its records keep no questions
        return [dataclasses.asdict(q) for q in declared_questions(preset)]
    except ConfigError:
        return []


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
