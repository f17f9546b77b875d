"""`bench sweep`: grids of runs as child MLflow runs of one parent, resumable.

A cell's identity is a hash of its fully resolved config (without settings that do not
change results, such as the tracking URI or thread count). Rerunning a sweep skips cells
that already have a FINISHED run, or a RUNNING one whose process lives (checked at the
start and again just before each cell runs), marks runs left RUNNING by a killed sweep as
KILLED and runs those cells again; a finished cell is never run twice.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
import socket
import sys
import time
from itertools import product
from pathlib import Path

from bench import tracking
from bench.config import RunConfig, method_option, method_options, resolve, validate
from bench.errors import ConfigError, failure, missing_extra
from bench.registry import METHODS

NOT_IN_IDENTITY = ("tracking_uri", "threads", "compile", "workers", "device", "cache_dir",
                   "experiment")
EVERY_CATEGORY = "*"  # a preset's category axis: every category of the cells' dataset


def preset_grid(preset: str) -> dict:
    """Axes of a preset; every combination is one cell (before --seeds)."""
    every = [EVERY_CATEGORY]
    grids = {
        "table1": dict(method=["regression", "ours"], labels=[100, 25, 10, 5, 1],
                       category=every),
        # The supervised baseline runs too, so every method has a paired reference, and
        # each method both with and without the shared perturbations (bench/augment.py).
        "table2": dict(method=["regression", "mean_teacher", "ours"], labels=[10, 1],
                       augment=["none", "light"], category=every,
                       seeds={10: 5, 1: 10}),  # the 1% cells hang on the labelled set
        # Mean Teacher's consistency weight and EMA, chosen on the validation split.
        "mt_tuning": dict(method=["mean_teacher"], labels=[10], category=["car"],
                          method_options=[(("consistency", c), ("ema", e))
                                          for c in (1.0, 10.0, 30.0) for e in (0.99, 0.999)],
                          seeds={10: 2}),
        # FixMatch's agreement threshold tau, chosen on the validation split.
        "fixmatch_tuning": dict(method=["fixmatch"], labels=[10, 1], category=["car"],
                                augment=["light"], seeds={10: 1, 1: 1},
                                method_options=[(("tau", t),) for t in (10.0, 20.0, 40.0)]),
        # FixMatch against the supervised baseline with the same shared perturbation.
        "fixmatch": dict(method=["regression", "fixmatch"], labels=[10, 1], category=["car"],
                         augment=["light"], seeds={10: 3, 1: 3}),
        # The protocol itself: full validation labels, a labelled validation set the size
        # of the labelled training set, and no validation at all (fixed length, last state).
        "protocol": dict(method=["regression", "mean_teacher", "ours", "fixmatch"],
                         labels=[1], category=["car"], augment=["light"], seeds={1: 10},
                         settings=[{}, {"val_labels": "budget"}, {"select": "last"}]),
        # Views per model at one training-set size (that of 2 views), with the baseline.
        "table3": dict(method=["regression", "ours"], labels=[10], views=[2, 5, 10],
                       truncate_to_views=[2], category=every),
        # λ = 0 trains f_v on the labels alone: regression beside it says whether it
        # matches the supervised baseline, seed by seed.
        "lambda": dict(method=["regression", "ours"], labels=[10, 1], category=every,
                       lam=["0", "0.1*auto", "0.3*auto", "auto", "3*auto", "10*auto"]),
        # The octahedron by default; `--dataset default --category car` gives the paper's
        # cars without labels, into the same sweep.
        "unsupervised": dict(method=["ours"], labels=[0], category=every,
                             defaults=dict(dataset="octahedron")),
        "smoke": dict(method=["regression", "mean_teacher", "ours", "ours_jax"],
                      labels=[50, 10], category=["car"], profile=["smoke"]),
    }
    if preset not in grids:
        raise ConfigError(f"unknown sweep preset {preset!r}; known: {', '.join(grids)}")
    return grids[preset]


DEFAULT_SEEDS = 3
SETTINGS_AXIS = "settings"  # an axis whose values are dicts of run settings, set together


def expand(preset: str, seeds: int | None, base: dict, keep: dict,
           label_seeds: int | None = None) -> list[RunConfig]:
    """All cells of a preset, narrowed by ``keep`` (axis -> allowed values). ``seeds``
    None: the preset's seed count per label percent, else DEFAULT_SEEDS. ``label_seeds``
    K crosses K label seeds (which models are labelled) with the seeds (initialisation
    and draw order); None: one seed sets both."""
    if seeds is not None and seeds < 1:
        raise ConfigError(f"--seeds must be >= 1, got {seeds}")
    if label_seeds is not None and label_seeds < 1:
        raise ConfigError(f"--label-seeds must be >= 1, got {label_seeds}")
    grid = dict(preset_grid(preset))
    seeds_by_labels = grid.pop("seeds", {})
    # a preset's defaults are settings, not axes: a run flag replaces them
    base = {**grid.pop("defaults", {}), **{k: v for k, v in base.items() if v is not None}}
    if grid["category"] == [EVERY_CATEGORY]:
        from bench.data.spec import load_spec

        # the dataset the cells resolve to (a --profile or --dataset flag can change it)
        narrowed = {axis: values[0] for axis, values in keep.items()
                    if axis in ("profile", "dataset") and len(values) == 1}
        grid["category"] = list(load_spec(resolve({**base, **narrowed}).dataset).categories)
    for axis, allowed in keep.items():
        if axis not in grid or axis == "method":  # --methods may also swap in ours_jax
            grid[axis] = allowed
            continue
        grid[axis] = [v for v in grid[axis] if any(_same(v, a) for a in allowed)]
        if not grid[axis]:
            raise ConfigError(f"--{axis} leaves no cells in preset {preset}")
    axes = list(grid)
    cells = []
    for values in product(*(grid[a] for a in axes)):
        overrides = {**{k: v for k, v in base.items() if v is not None},
                     **dict(zip(axes, values, strict=True))}
        overrides.update(overrides.pop(SETTINGS_AXIS, None) or {})
        count = seeds or seeds_by_labels.get(overrides.get("labels"), DEFAULT_SEEDS)
        crossed = [{}] if label_seeds is None else [{"label_seed": label} for label in
                                                    range(label_seeds)]
        cells += [resolve({**overrides, "seed": seed, **label}) for seed in range(count)
                  for label in crossed]
    # Seed-major: a sweep stopped part-way leaves every arm with the same seeds, which is
    # what the paired comparisons of its report need.
    return sorted(cells, key=lambda cell: (cell.seed, cell.label_seed))


def _same(a, b) -> bool:
    try:
        return float(a) == float(b)
    except (TypeError, ValueError):
        return str(a) == str(b)


# Settings added after sweeps were first stored: at these defaults they are left out of a
# cell's identity, so a store written before them still resumes instead of rerunning.
ADDED_WITH_DEFAULT = {"augment": "none", "precision": "fp32", "label_seed": -1,
                      "val_labels": "full", "select": "best"}


def cell_id(cfg: RunConfig, without: tuple = ()) -> str:
    if cfg.label_seed == cfg.seed:  # the same run as one seed setting both
        cfg = dataclasses.replace(cfg, label_seed=ADDED_WITH_DEFAULT["label_seed"])
    identity = {k: v for k, v in cfg.to_dict().items()
                if k not in NOT_IN_IDENTITY and k not in without
                and not (k in ADDED_WITH_DEFAULT and v == ADDED_WITH_DEFAULT[k])}
    return hashlib.sha256(json.dumps(identity, sort_keys=True).encode()).hexdigest()[:16]


def group_id(cfg: RunConfig) -> str:
    """The cell without its seed: the runs that a table averages."""
    return cell_id(cfg, without=("seed", "label_seed"))


def describe_cell(cfg: RunConfig) -> str:
    options = ",".join(f"{k}={v}" for k, v in cfg.method_options) or "-"
    protocol = [f"{k}={getattr(cfg, k)}" for k in ("label_seed", "val_labels", "select")
                if getattr(cfg, k) != ADDED_WITH_DEFAULT[k]]
    return " ".join(map(str, (cell_id(cfg), cfg.method, cfg.category, cfg.labels, cfg.views,
                              options, cfg.augment, cfg.seed, cfg.profile, *protocol)))


def _run_cell(cfg_dict: dict, parent_id: str, sweep: str, cell: str, threads: int) -> dict:
    """Run one cell in this process; returns a small status record (never raises)."""
    from bench.experiment import run_experiment

    cfg = RunConfig.from_dict(cfg_dict)
    # An explicit --threads wins; else the executor's share of the cores.
    cfg = dataclasses.replace(cfg, threads=cfg.threads or threads)
    tags = {tracking.SWEEP_TAG: sweep, tracking.CELL_TAG: cell, tracking.HOST_TAG: host(),
            tracking.GROUP_TAG: group_id(cfg), tracking.PROCESS_TAG: this_process()}
    # On Ray these lines reach the driver's terminal; locally the progress bar says it all.
    remote = tags[tracking.HOST_TAG].startswith("ray-node")
    say = (lambda text: print(f"[{cell}] {text}", file=sys.stderr, flush=True)) if remote \
        else (lambda text: None)
    # Claims were made when the command started; another command of this sweep may have
    # finished or started this cell since. Checked again here, the window for running a
    # cell twice shrinks from the whole sweep to the seconds before the run is created.
    taken = claim(cfg, sweep, cell)
    if taken:
        return {"cell": cell, "status": taken, "skipped": True}
    say(f"{describe_cell(cfg)}: started on {tags[tracking.HOST_TAG]}")
    try:
        result = run_experiment(cfg, parent_run_id=parent_id, progress=False, extra_tags=tags)
        say(f"test Acc@30 {result['test']['acc30']:.1f}%")
        return {"cell": cell, "status": "FINISHED", "test": result["test"],
                "wall_s": result["wall_s"]}
    except Exception as err:  # recorded as FAILED in MLflow by run_experiment
        return {"cell": cell, "status": "FAILED", "reason": failure(err)}


def host() -> str:
    """Where a cell runs: the Ray node id inside a Ray task, else the host name."""
    try:
        import ray

        if ray.is_initialized():
            return f"ray-node-{ray.get_runtime_context().get_node_id()[:12]}"
    except ImportError:
        pass
    return socket.gethostname()


def this_process() -> str:
    """This process, as "machine:pid:start" (the start time tells a reused pid apart)."""
    return f"{socket.gethostname()}:{os.getpid()}:{_start_time(os.getpid())}"


def _start_time(pid: int) -> str:
    try:  # field 22 of /proc/PID/stat, after the parenthesised command name
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[19]
    except (OSError, IndexError):
        return "?"


def is_alive(process: str) -> bool:
    """Whether the process a run's tag names still runs. Only a process of this machine can
    be checked; one elsewhere (a Ray node, another host) counts as gone."""
    machine, _, rest = process.partition(":")
    pid, _, start = rest.partition(":")
    if machine != socket.gethostname() or not pid.isdigit():
        return False
    return start != "?" and _start_time(int(pid)) == start


def claimed_cells(store, experiment: str, sweep: str,
                  cell: str | None = None) -> tuple[set[str], set[str]]:
    """The sweep's cells (or the one ``cell``) with a FINISHED run, and those a live
    process of this machine is running. Runs left RUNNING by a dead process are marked
    KILLED on the way: their cells run again."""
    query = f"tags.`{tracking.SWEEP_TAG}` = '{sweep}'"
    if cell is not None:
        query += f" and tags.`{tracking.CELL_TAG}` = '{cell}'"
    done, running, stale = set(), set(), []
    for run in tracking.search_all(store, [experiment], query):
        found = run.data.tags.get(tracking.CELL_TAG)
        if found is None:
            continue
        if run.info.status == "FINISHED":
            done.add(found)
        elif run.info.status == "RUNNING":
            if is_alive(run.data.tags.get(tracking.PROCESS_TAG, "")):
                running.add(found)
            else:
                stale.append(run.info.run_id)
    for run_id in stale:
        store.set_tag(run_id, "failure_reason", "sweep interrupted")
        store.set_terminated(run_id, "KILLED")
    return done, running - done


def claim(cfg: RunConfig, sweep: str, cell: str) -> str | None:
    """Just before a cell runs: "FINISHED" or "RUNNING" where another process of the
    sweep has finished it or is running it now, else None (this process may run it)."""
    store = tracking.client(cfg.tracking_uri)
    experiment = tracking.experiment_id(store, cfg.experiment, cfg.tracking_uri)
    done, running = claimed_cells(store, experiment, sweep, cell)
    return "FINISHED" if done else "RUNNING" if running else None


class SweepStore:
    """The sweep's parent run and its children in MLflow."""

    def __init__(self, uri: str, experiment: str, sweep: str, preset: str, command: str):
        self.store = tracking.client(uri)
        self.experiment = tracking.experiment_id(self.store, experiment, uri)
        self.sweep = sweep
        found = tracking.sweep_parent(self.store, self.experiment, sweep)
        if found:  # a resumed or extended sweep: same parent, every command recorded
            self.parent = found.info.run_id
            self.store.update_run(self.parent, "RUNNING")
            previous = found.data.tags.get(tracking.COMMAND_TAG, "")
            if command not in previous.split(tracking.COMMANDS_SEPARATOR):
                self.store.set_tag(self.parent, tracking.COMMAND_TAG,
                                   f"{previous}{tracking.COMMANDS_SEPARATOR}{command}")
            if tracking.PRESET_TAG not in found.data.tags:
                self.store.set_tag(self.parent, tracking.PRESET_TAG, preset)
        else:
            run = self.store.create_run(self.experiment, run_name=f"sweep-{sweep}",
                                        tags={tracking.SWEEP_TAG: sweep,
                                              tracking.KIND_TAG: "sweep",
                                              tracking.PRESET_TAG: preset,
                                              tracking.COMMAND_TAG: command,
                                              "git_commit": tracking.git_commit()})
            self.parent = run.info.run_id

    def claimed_cells(self) -> tuple[set[str], set[str]]:
        """The cells with a FINISHED run, and those another live process of this machine
        is running now (a second `bench sweep` of the same name, side by side)."""
        return claimed_cells(self.store, self.experiment, self.sweep)

    def close(self, failed: int, total: int) -> None:
        self.store.set_tag(self.parent, "cells_total", str(total))
        self.store.set_tag(self.parent, "cells_failed", str(failed))
        self.store.set_terminated(self.parent, "FAILED" if failed else "FINISHED")


class Progress:
    """A tqdm bar over the cells to run: done/total, failed, and an ETA from the wall
    times of the finished cells of each method (methods differ by up to 5x)."""

    def __init__(self, todo: list[RunConfig], workers: int, label: str):
        from tqdm.auto import tqdm

        self.remaining = [c.method for c in todo]
        self.status: dict[str, str] = {}  # cell id -> FINISHED or FAILED
        self.seconds: dict[str, list[float]] = {}
        self.workers, self.failed, self.skipped = workers, 0, 0
        self.started = time.perf_counter()
        self.bar = tqdm(total=len(todo), desc=f"sweep {label}", unit="cell", file=sys.stderr,
                        disable=not todo, dynamic_ncols=True)

    def finished(self, method: str, result: dict) -> None:
        self.remaining.remove(method)
        self.status[result["cell"]] = result["status"]
        if result.get("skipped"):  # another process of the sweep took it first
            self.skipped += 1
        elif result["status"] == "FINISHED":
            self.seconds.setdefault(method, []).append(result.get("wall_s", 0.0))
        else:
            self.failed += 1
            self.bar.write(f"sweep: cell {result['cell']} FAILED: {result['reason']}",
                           file=sys.stderr)
        self.bar.update(1)
        self.bar.set_postfix(failed=self.failed, eta=f"{self.eta() / 60:.0f} min")

    def eta(self) -> float:
        every = [s for values in self.seconds.values() for s in values]
        if not every:
            return float("nan")
        mean = {m: sum(v) / len(v) for m, v in self.seconds.items()}
        fallback = sum(every) / len(every)
        return sum(mean.get(m, fallback) for m in self.remaining) / self.workers

    def close(self) -> float:
        self.bar.close()
        return time.perf_counter() - self.started


CELL_MEMORY_GB = 2.0  # peak resident memory of one default-profile cell, with headroom


def local_workers(parallel: str, cells: int) -> int:
    """--parallel: a number of worker processes, or "auto": one per core (one thread
    each, since a second thread speeds a cell up far less than a second cell does),
    no more than the free memory holds and no more than there are cells."""
    if parallel != "auto":
        try:
            workers = int(parallel)
        except ValueError:
            workers = 0
        if workers < 1:
            raise ConfigError(f"--parallel must be auto or a number >= 1, got {parallel!r}")
        return workers
    cores = len(os.sched_getaffinity(0))
    free_gb = os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE") / 2**30
    return max(1, min(cores, int(free_gb // CELL_MEMORY_GB), cells))


def other_bench_commands() -> list[int]:
    """Pids of the other `bench run` and `bench sweep` commands on this machine (Linux;
    elsewhere none are seen)."""
    found = []
    for entry in Path("/proc").glob("[0-9]*"):
        try:
            argv = (entry / "cmdline").read_bytes().decode(errors="replace").split("\0")
        except OSError:
            continue
        starts = [i for i, arg in enumerate(argv[:-1]) if Path(arg).name == "bench"]
        if any(argv[i + 1] in ("run", "sweep") for i in starts) \
                and int(entry.name) != os.getpid():
            found.append(int(entry.name))
    return sorted(found)


def _die_with_parent() -> None:
    """In a local worker: if the sweep's process is killed, stop too (Linux), so no cell
    finishes behind a resumed sweep's back."""
    if sys.platform.startswith("linux"):
        import ctypes
        import signal

        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG


def execute(cells: list[RunConfig], store: SweepStore, executor: str, parallel: str,
            address: str | None, cpus_per_cell: int = 1) -> tuple[int, dict[str, str]]:
    """Run the cells not finished yet; returns how many ran and every cell's status."""
    done, running = store.claimed_cells()
    todo = [c for c in cells if cell_id(c) not in done | running]
    parallel = local_workers(parallel, len(todo)) if executor == "local" else 1
    threads = max(1, len(os.sched_getaffinity(0)) // parallel)  # a local cell's share
    if executor == "local" and todo and not todo[0].threads and threads > 1:
        others = other_bench_commands()
        if others:
            print(f"sweep {store.sweep}: another bench command runs here (pid "
                  f"{', '.join(map(str, others))}), yet each cell takes {threads} threads as "
                  f"if the cores were free; pass --threads to share them", file=sys.stderr)
    busy = len({cell_id(c) for c in cells} & running)
    print(f"sweep {store.sweep}: {len(cells)} cells, {len(cells) - len(todo) - busy} already "
          f"finished, {f'{busy} running in another process, ' if busy else ''}"
          f"{len(todo)} to run (parent run {store.parent}"
          f"{f', {parallel} at a time' if parallel > 1 else ''})", file=sys.stderr)
    jobs = [(c.to_dict(), store.parent, store.sweep, cell_id(c)) for c in todo]
    method_of = {cell_id(c): c.method for c in todo}
    progress = Progress(todo, parallel, store.sweep)

    def record(result):
        progress.finished(method_of[result["cell"]], result)

    if executor == "ray":
        from bench.ray_executor import run_on_ray

        for result in run_on_ray(jobs, address, _run_cell, cpus_per_cell,
                                 use_gpu=any(c.device != "cpu" for c in todo)):
            record(result)
    elif parallel > 1:
        import multiprocessing
        from concurrent.futures import ProcessPoolExecutor, as_completed

        context = multiprocessing.get_context("spawn")
        with ProcessPoolExecutor(parallel, mp_context=context,
                                 initializer=_die_with_parent) as pool:
            futures = [pool.submit(_run_cell, *job, threads) for job in jobs]
            for future in as_completed(futures):
                record(future.result())
    else:
        for job in jobs:
            record(_run_cell(*job, 0))
    seconds = progress.close()
    ran = len(todo) - progress.skipped
    if progress.skipped:
        print(f"sweep {store.sweep}: {progress.skipped} cells taken by another process of "
              f"this sweep after this one started", file=sys.stderr)
    if ran:
        print(f"sweep {store.sweep}: {ran} cells in {seconds / 60:.1f} min, "
              f"{ran * 3600 / seconds:.1f} cells per hour", file=sys.stderr)
    return ran, {**dict.fromkeys(done, "FINISHED"), **dict.fromkeys(running, "RUNNING"),
                 **progress.status}


def own_options_only(cells: list[RunConfig]) -> list[RunConfig]:
    """A sweep's --set options go to the cells whose method has them (--set points=128
    changes ours, not regression); an option no method of the sweep has is an error.
    Cells that become one (regression on every λ of the lambda preset) are kept once."""
    fields = {}
    for method in {c.method for c in cells}:
        fields[method] = {f.name for f in dataclasses.fields(METHODS.load(method).Options)}
    given = {name for c in cells for name, _ in c.method_options}
    unknown = given - set().union(*fields.values())
    if unknown:
        raise ConfigError(f"no method of this sweep has the option(s) {', '.join(sorted(unknown))}")
    own = [dataclasses.replace(c, method_options=tuple(
        (k, v) for k, v in c.method_options if k in fields[c.method])) for c in cells]
    return list({cell_id(c): c for c in own}.values())


def render_needed(cells: list[RunConfig]) -> None:
    """Render every category the cells need once, here, before any cell is dispatched
    (cells of one category would otherwise wait on each other's render lock)."""
    from bench.config import cache_dir
    from bench.data import cache
    from bench.data.spec import load_spec

    for dataset, category, root in sorted({(c.dataset, c.category, str(cache_dir(c)))
                                           for c in cells}):
        cache.render_category(load_spec(dataset), Path(root), category, cells[0].workers)


def sweep_command(args, overrides: dict) -> tuple[int, dict]:
    """Expand, check and run a sweep; returns the exit code and its summary (with the
    human text under "text")."""
    if args.executor not in ("local", "ray"):
        raise ConfigError(f"--executor must be local or ray, got {args.executor!r}")
    base = {k: v for k, v in overrides.items() if k not in ("method", "seed", "label_seed")}
    keep = {}
    if args.methods:
        keep["method"] = args.methods.split(",")
    if args.labels_list:
        keep["labels"] = args.labels_list.split(",")
    for axis in ("category", "labels", "lam", "views", "profile", "dataset", "augment"):
        if base.get(axis) is not None:  # a run flag narrows that axis to one value
            keep[axis] = [base.pop(axis)]
    cells = own_options_only(expand(args.preset, args.seeds, base, keep,
                                    getattr(args, "label_seeds", None)))
    local_workers(args.parallel, len(cells))  # a bad --parallel fails before anything runs
    for cfg in cells:  # every cell must parse, method options included, before any runs
        validate(cfg)
        method_options(METHODS.load(cfg.method).Options, cfg)
    name = args.name or args.preset
    listed = [{"cell": cell_id(c), "method": c.method, "category": c.category,
               "labels": c.labels, "views": c.views, "lam": method_option(c, "lam"),
               "seed": c.seed, "profile": c.profile} for c in cells]
    if args.dry_run:
        return 0, {"text": "\n".join(describe_cell(c) for c in cells), "sweep": name,
                   "cells": listed, "counts": {"total": len(cells)}}
    from bench.config import cache_dir
    from bench.ray_executor import LOCAL_ADDRESSES

    uri = tracking.tracking_uri(cells[0])
    if args.executor == "ray" and args.address not in LOCAL_ADDRESSES \
            and tracking.is_local_store(uri):
        raise ConfigError(f"a Ray cluster needs a tracking server every node reaches: pass "
                          f"--tracking-uri http://HOST:PORT (the store is {uri}, which only "
                          f"this machine can open)")
    if args.executor == "ray":
        import importlib.util

        if importlib.util.find_spec("ray") is None:
            raise missing_extra(ModuleNotFoundError(name="ray"), "--executor ray")
    if args.cpus_per_cell < 1:
        raise ConfigError(f"--cpus-per-cell must be >= 1, got {args.cpus_per_cell}")
    # Resolved once, here: a worker must not fall back to its own node's defaults.
    cells = [dataclasses.replace(c, tracking_uri=uri, cache_dir=str(cache_dir(c)))
             for c in cells]
    render_needed(cells)
    store = SweepStore(uri, cells[0].experiment, name, args.preset,
                       " ".join(["bench", *sys.argv[1:]]))
    try:
        ran, status = execute(cells, store, args.executor, args.parallel, args.address,
                              args.cpus_per_cell)
    except KeyboardInterrupt:
        store.store.set_terminated(store.parent, "KILLED")
        raise
    # a cell another process is still running has not failed
    failed = sum(value not in ("FINISHED", "RUNNING") for value in status.values())
    store.close(failed, len(cells))
    for cell in listed:
        cell["status"] = status[cell["cell"]]
    elsewhere = sum(cell["status"] == "RUNNING" for cell in listed)
    return (1 if failed else 0), {
        "text": f"sweep {name}: {len(cells)} cells, ran {ran}, {failed} failed"
                f"{f', {elsewhere} still running in another process' if elsewhere else ''}; "
                f"report with: bench report {name}",
        "sweep": name, "parent_run_id": store.parent, "cells": listed,
        "counts": {"total": len(cells), "already_finished": len(cells) - ran - elsewhere,
                   "ran": ran, "failed": failed, "running_elsewhere": elsewhere}}
