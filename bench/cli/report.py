"""`bench report` and `bench plan`: the runs from the store or a folder of run records,
the records written beside the report, and the report built from what a reader gets back;
the plan of a sweep, which writes nothing."""

from __future__ import annotations

import os
from pathlib import Path

from bench import tracking
from bench.errors import ConfigError, check_name
from bench.paths import check_output_folder
from bench.report import records as records_
from bench.report.build import DATA_FOLDER, build_report
from bench.report.stored import attach_to_sweep, experiment_id, read_folder, store_records
from bench.verdicts import stats
from bench.verdicts.plan import plan_text
from bench.verdicts.questions import paper_labels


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
        # the figures it showed, if new, go back with the records; records read from a
        # folder that cannot be written (a read-only checkout) are left as they are
        if os.access(source, os.W_OK):
            records_.write(records, Path(source))
        return result
    store, experiment, uri = open_store(args)
    other = None
    if getattr(args, "against", None):
        check_name("--against", args.against)
        other_uri = args.against_tracking_uri or uri
        other_store = tracking.reading_client(other_uri)
        other = records_.from_store(other_store, experiment_id(other_store, args.experiment,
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


def open_store(args) -> tuple:
    """The store of --tracking-uri (or the default) for reading, the id of --experiment in
    it, and the URI."""
    check_name("--experiment", args.experiment)
    uri = args.tracking_uri or tracking.tracking_uri()
    store = tracking.reading_client(uri)
    return store, experiment_id(store, args.experiment, uri), uri


def plan_command(args) -> dict:
    """`bench plan`: the plan of one sweep, from the store or from run records (--from);
    it writes nothing."""
    check_name("the sweep name", args.sweep)
    if args.max_seeds < stats.VERDICT_MIN_N:
        raise ConfigError(f"--max-seeds must be at least {stats.VERDICT_MIN_N}, the fewest "
                          f"pairs a verdict takes; got {args.max_seeds}")
    if args.from_records:
        records = read_folder(Path(args.from_records), args.sweep)
    else:
        store, experiment, _ = open_store(args)
        records = store_records(store, experiment, args.sweep)
    text, summary = plan_text(records, args.max_seeds)
    return {"text": text, **summary}
