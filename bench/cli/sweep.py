"""`bench sweep`: a preset's grid of runs as child MLflow runs of one parent, resumable.

A cell's identity is a hash of its fully resolved config (bench/sweep/cells.py; without settings
that do not change results, such as the tracking URI or thread count). Rerunning a sweep
skips cells that already have a FINISHED run, or a RUNNING one whose process lives
(bench/sweep/claims.py; checked at the start and again just before each cell runs), marks runs
left RUNNING by a killed sweep as KILLED and runs those cells again; a finished cell is
never run twice. A cell that another sweep of the store finished, at the same code
version, is reused rather than trained again unless the request says not to.
"""

from __future__ import annotations

import dataclasses
import json
import sys
from pathlib import Path

from bench import signals, tracking
from bench.config import RunConfig, method_option, method_options, validate
from bench.data.prepare import checked_against
from bench.data.spec import load_spec
from bench.errors import ConfigError, check_name, missing_extra
from bench.paths import check_writable_folder, sweep_name
from bench.registry import METHODS
from bench.run.loop import check_unsupervised
from bench.sweep.cells import cell_id, describe_cell
from bench.sweep.claims import SweepStore
from bench.sweep.executors import execute, local_workers
from bench.sweep.files import declared_families, expand, own_options_only
from bench.sweep.rounds import check_rounds, run_in_rounds
from bench.verdicts.questions import declared_questions

EXECUTORS = ("local", "ray")


@dataclasses.dataclass(frozen=True)
class SweepRequest:
    """What `bench sweep` was asked for (the run flags come separately, as overrides)."""

    preset: str
    name: str | None = None  # the sweep's name in the store; None: the preset's
    seeds: int | None = None  # per cell; None: the preset's count per label percent
    label_seeds: int | None = None  # crossed with the seeds; None: one seed sets both
    methods: tuple[str, ...] = ()  # instead of the preset's methods
    labels: tuple[str, ...] = ()  # the label percents to keep; empty: all
    executor: str = "local"
    parallel: str = "auto"  # local worker processes: a number, or auto
    address: str | None = None  # a Ray cluster's; None: start a local one
    cpus_per_cell: int = 1  # per Ray task
    reuse: bool = True  # reuse cells other sweeps finished at the same code version
    dry_run: bool = False
    command: str = ""  # the command line, recorded on the sweep's parent run
    until_decided: bool = False  # add seeds in rounds (bench/sweep/rounds.py); seeds: the first
    max_seeds: int | None = None  # with until_decided: the most seeds an arm gets (20)
    round_seeds: int | None = None  # with until_decided: the seeds each round adds (5)
    resume_from: str | None = None  # the sweep's committed run records: cells to carry


def render_needed(cells: list[RunConfig]) -> None:
    """Render every category the cells need once, here, before any cell is dispatched
    (cells of one category would otherwise wait on each other's render lock)."""
    from bench.config import cache_dir
    from bench.data import cache
    from bench.data.spec import load_spec

    for dataset, category, root in sorted({(c.dataset, c.category, str(cache_dir(c)))
                                           for c in cells}):
        cache.render_category(load_spec(dataset), Path(root), category, cells[0].workers)


def sweep_command(request: SweepRequest, overrides: dict) -> tuple[int, dict]:
    """Expand, check and run a sweep; returns the exit code and its summary (with the
    human text under "text")."""
    request = with_round_defaults(request)
    first, cells = checked_cells(request, overrides)
    # its questions' families, over the whole file: a question's bad `where` fails here
    families = declared_families(request.preset)
    name = request.name or sweep_name(request.preset)
    carried = carried_cells(request.resume_from, name, cells)
    listed = [{"cell": cell_id(c), "method": c.method, "category": c.category,
               "labels": c.labels, "views": c.views, "lam": method_option(c, "lam"),
               "seed": c.seed, "profile": c.profile} for c in cells]
    if request.dry_run:
        return 0, {"text": "\n".join(describe_cell(c) for c in cells), "sweep": name,
                   "cells": listed, "counts": {"total": len(cells)}}
    from bench.config import cache_dir

    uri = tracking.tracking_uri(cells[0])
    tracking.check_writable_store(uri, cells[0].experiment)
    check_writable_folder(cache_dir(cells[0]), "the cache")
    executor = _executor(request, uri, cells)
    # Resolved once, here: a worker must not fall back to its own node's defaults.
    cells = [dataclasses.replace(c, tracking_uri=uri, cache_dir=str(cache_dir(c)))
             for c in cells]
    render_needed(cells)
    # one whose KeyboardInterrupt a library's `except BaseException` swallowed on the way
    # (trimesh wraps its optional imports so)
    signals.raise_if_asked()
    store = SweepStore(uri, cells[0].experiment, name, request.preset, request.command)
    store.store.set_tag(store.parent, tracking.FAMILIES_TAG,
                        json.dumps(families, sort_keys=True))
    if carried is not None:
        store.carry(*carried)
    log = []
    try:
        if request.until_decided:
            ran, status, log = run_in_rounds(cells, store, executor, request.parallel,
                                             request.reuse, first, request.round_seeds,
                                             request.max_seeds)
        else:
            ran, status = execute(cells, store, executor, request.parallel, request.reuse)
    except KeyboardInterrupt:
        store.store.set_terminated(store.parent, "KILLED")
        raise
    # a cell another process is still running has not failed
    failed = sum(value == "FAILED" for value in status.values())
    store.close(failed, len(cells))
    for cell in listed:  # in rounds, the seeds a decided arm never needed are not run
        cell["status"] = status.get(cell["cell"], "NOT_NEEDED")
    address = tracking.run_address(uri, store.experiment, store.parent)
    return (1 if failed else 0), summary(request, name, listed, ran, failed, log, address,
                                         store.parent)


ROUND_DEFAULTS = {"max_seeds": 20, "round_seeds": 5}
SEED_FLAGS = {"seeds": "--seeds", "label_seeds": "--label-seeds", "max_seeds": "--max-seeds",
              "round_seeds": "--round"}


def with_round_defaults(request: SweepRequest) -> SweepRequest:
    """``request`` with its seed flags checked (whole counts in [1, MOST_SEEDS]; --round
    and --max-seeds only with --until-decided, where they mean something) and the rounds'
    defaults filled in."""
    from bench.sweep.files import MOST_SEEDS

    for field_name, flag in SEED_FLAGS.items():
        value = getattr(request, field_name)
        if value is not None and not 1 <= value <= MOST_SEEDS:
            raise ConfigError(f"{flag} must be in [1, {MOST_SEEDS}], got {value}")
    given = [SEED_FLAGS[f] for f in ROUND_DEFAULTS if getattr(request, f) is not None]
    if given and not request.until_decided:
        raise ConfigError(f"{' and '.join(given)} {'is' if len(given) == 1 else 'are'} for "
                          f"--until-decided's rounds; without it a sweep runs --seeds per cell")
    return dataclasses.replace(request, **{f: default for f, default in ROUND_DEFAULTS.items()
                                           if getattr(request, f) is None})


def checked_cells(request: SweepRequest, overrides: dict) -> tuple:
    """The first round (with --until-decided) and the sweep's cells, every flag and cell
    checked (method options included) before anything runs."""
    if request.name is not None:
        check_name("--name", request.name)
    else:  # the store names the sweep by its file's stem: checked before the store sees it
        check_name("a sweep's name (its file's stem, unless --name gives one)",
                   sweep_name(request.preset))
    for flag, values in (("--methods", request.methods), ("--labels-list", request.labels)):
        if any(not value for value in values):
            raise ConfigError(f"{flag} takes a comma-separated list with no empty entry, "
                              f"got {','.join(values)!r}")
    if request.executor not in EXECUTORS:
        raise ConfigError(f"--executor must be local or ray, got {request.executor!r}")
    declared_questions(request.preset)  # a sweep file's questions are checked up front too
    base = {k: v for k, v in overrides.items() if k not in ("method", "seed", "label_seed")}
    keep = {}
    if request.methods:
        keep["method"] = list(request.methods)
    if request.labels:
        keep["labels"] = list(request.labels)
    for axis in ("category", "labels", "labelled_models", "lam", "views", "profile", "dataset",
                 "augment"):
        if base.get(axis) is not None:  # a run flag narrows that axis to one value
            keep[axis] = [base.pop(axis)]
    first = (check_rounds(request.seeds, request.round_seeds, request.max_seeds)
             if request.until_decided else None)
    cells = own_options_only(expand(
        request.preset, request.max_seeds if request.until_decided else request.seeds, base,
        keep, request.label_seeds))
    local_workers(request.parallel, len(cells))  # a bad --parallel fails before anything
    specs = {}
    for cfg in cells:
        validate(cfg)
        method = METHODS.load(cfg.method)
        method_options(method.Options, cfg)
        check_unsupervised(method, cfg)
        if cfg.dataset not in specs:
            specs[cfg.dataset] = load_spec(cfg.dataset)
        checked_against(specs[cfg.dataset], cfg)  # what needs the dataset, from its spec
    return first, cells


def carried_cells(folder: str | None, name: str, cells: list[RunConfig]):
    """From ``folder``, the committed run records of this sweep: the folder and each of
    ``cells`` they hold a finished run of at the cell's code version (None: no folder)."""
    if folder is None:
        return None
    from bench.report.stored import read_folder
    from bench.sweep.cells import code_version

    records = read_folder(Path(folder), name)
    code_of = {cell_id(c): code_version(c) for c in cells}
    found = {cell: code for cell, code in zip(records.runs.cell, records.runs.code,
                                               strict=True) if code_of.get(cell) == code}
    print(f"sweep {name}: {len(found)} of the {len(records.runs)} runs in {folder} are "
          f"cells of this sweep at this code version; they count as finished",
          file=sys.stderr)
    return Path(folder).resolve(), found


def summary(request: SweepRequest, name: str, listed: list[dict], ran: int, failed: int,
            log: list[str], address: str | None, parent: str) -> dict:
    """A finished sweep command's summary: its counts, and its text for people."""
    elsewhere = sum(cell["status"] == "RUNNING" for cell in listed)
    reused = sum(cell["status"] == "REUSED" for cell in listed)
    skipped = sum(cell["status"] == "NOT_NEEDED" for cell in listed)
    return {
        "text": "".join(f"{line}\n" for line in log)
                + f"sweep {name}: {len(listed)} cells, ran {ran}, "
                + (f"{skipped} not needed (their arms were decided), " if skipped else "")
                + f"{f'reused {reused}, ' if reused else ''}{failed} failed"
                f"{f', {elsewhere} still running in another process' if elsewhere else ''}; "
                f"report with: bench report {name}" + (f"\n  {address}" if address else ""),
        "address": address,
        "sweep": name, "parent_run_id": parent, "cells": listed,
        "counts": {"total": len(listed),
                   "already_finished": len(listed) - ran - elsewhere - reused - skipped,
                   **({"not_needed": skipped} if request.until_decided else {}),
                   "ran": ran, "reused": reused, "failed": failed,
                   "running_elsewhere": elsewhere}}


def _executor(request: SweepRequest, uri: str, cells: list[RunConfig]):
    """The executor the request names, checked before anything is written (None: the
    local one, sized once the cells left to run are known)."""
    if request.executor == "local":
        return None
    import importlib.util

    from bench.sweep.ray_executor import LOCAL_ADDRESSES, OnRay

    if request.address not in LOCAL_ADDRESSES and tracking.is_local_store(uri):
        raise ConfigError(f"a Ray cluster needs a tracking server every node reaches: pass "
                          f"--tracking-uri http://HOST:PORT (the store is {uri}, which only "
                          f"this machine can open)")
    if importlib.util.find_spec("ray") is None:
        raise missing_extra(ModuleNotFoundError(name="ray"), "--executor ray")
    if request.cpus_per_cell < 1:
        raise ConfigError(f"--cpus-per-cell must be >= 1, got {request.cpus_per_cell}")
    return OnRay(request.address, request.cpus_per_cell,
                 use_gpu=any(c.device != "cpu" for c in cells))
