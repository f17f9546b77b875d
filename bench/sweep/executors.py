"""Running a sweep's cells: one job per cell, in this process, in local worker processes
or on Ray, with a progress bar over them."""

from __future__ import annotations

import dataclasses
import os
import sys
import time
from collections.abc import Iterator
from pathlib import Path

from bench import signals, tracking
from bench.config import RunConfig
from bench.errors import ConfigError, failure
from bench.sweep.cells import cell_id, code_version, describe_cell, group_id
from bench.sweep.claims import SweepStore, claim, host, this_process


@dataclasses.dataclass(frozen=True)
class Job:
    """One cell to run, as plain data (it travels to spawned workers and Ray tasks)."""

    config: dict  # the cell's resolved RunConfig, as RunConfig.to_dict()
    parent: str  # the sweep's parent run
    sweep: str
    cell: str  # cells.cell_id of the config
    code: str  # cells.code_version of the config


def run_cell(job: Job, threads: int) -> dict:
    """Run one cell in this process; returns a small status record (never raises)."""
    from bench.run.experiment import run_experiment

    cfg = RunConfig.from_dict(job.config)
    # An explicit --threads wins; else the executor's share of the cores.
    cfg = dataclasses.replace(cfg, threads=cfg.threads or threads)
    tags = {tracking.SWEEP_TAG: job.sweep, tracking.CELL_TAG: job.cell,
            tracking.HOST_TAG: host(), tracking.GROUP_TAG: group_id(cfg),
            tracking.PROCESS_TAG: this_process(), tracking.CODE_TAG: job.code}
    # On Ray these lines reach the driver's terminal; locally the progress bar says it all.
    remote = tags[tracking.HOST_TAG].startswith("ray-node")
    say = (lambda text: print(f"[{job.cell}] {text}", file=sys.stderr, flush=True)) \
        if remote else (lambda text: None)
    # Claims were made when the command started; another command of this sweep may have
    # finished or started this cell since. Checked again here, the window for running a
    # cell twice shrinks from the whole sweep to the seconds before the run is created.
    taken = claim(cfg, job.sweep, job.cell)
    if taken:
        return {"cell": job.cell, "status": taken, "skipped": True}
    say(f"{describe_cell(cfg)}: started on {tags[tracking.HOST_TAG]}")
    try:
        result = run_experiment(cfg, parent_run_id=job.parent, progress=False,
                                extra_tags=tags)
        say(f"test Acc@30 {result['test']['acc30']:.1f}%")
        return {"cell": job.cell, "status": "FINISHED", "test": result["test"],
                "wall_s": result["wall_s"]}
    except Exception as err:  # recorded as FAILED in MLflow by run_experiment
        return {"cell": job.cell, "status": "FAILED", "reason": failure(err)}


class Progress:
    """A tqdm bar over the cells to run: done/total, failed, and an ETA from the wall
    times of the finished cells of each method (methods differ several-fold)."""

    def __init__(self, todo: list[RunConfig], workers: int, label: str):
        from tqdm.auto import tqdm

        self.remaining = [c.method for c in todo]
        self.status: dict[str, str] = {}  # cell id -> FINISHED or FAILED
        self.seconds: dict[str, list[float]] = {}
        self.workers, self.failed, self.skipped = workers, 0, 0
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

    def close(self) -> None:
        self.bar.close()


CELL_MEMORY_GB = 2.0  # memory set aside for one default-profile cell


def local_workers(parallel: str, cells: int) -> int:
    """--parallel: a number of worker processes, or "auto": one per core, one thread each
    (`make perf` measures threads against cells on a machine), no more than the free
    memory holds and no more than there are cells."""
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


def _init_worker() -> None:
    """In a local worker: if the sweep's process is killed, stop too (Linux), so no cell
    finishes behind a resumed sweep's back. Ctrl-C reaches the sweep, which stops its
    workers with SIGTERM: a running cell then ends KILLED."""
    import signal

    if sys.platform.startswith("linux"):
        import ctypes

        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, _stop_worker)


_BUSY: list[str] = []  # in a local worker: the cell it runs, if any


def _stop_worker(signum, frame) -> None:
    # waiting for work, there is nothing to stop: the pool's shutdown ends the process
    signals.handle(signum, frame, wait=not _BUSY)


def _run_in_worker(job: Job, threads: int) -> dict:
    if signals.asked():  # stopped: a cell the pool had already queued here never starts
        return {"cell": job.cell, "status": "CANCELLED", "skipped": True}
    _BUSY.append(job.cell)
    try:
        return run_cell(job, threads)
    finally:
        _BUSY.clear()


class InProcess:
    """The cells one after another, in this process."""

    workers, threads = 1, 0  # 0: the run's own default, every core

    def run(self, jobs: list[Job]) -> Iterator[dict]:
        for job in jobs:
            yield run_cell(job, self.threads)


class LocalPool:
    """The cells in ``workers`` spawned processes of this machine, ``threads`` each."""

    def __init__(self, workers: int, threads: int):
        self.workers, self.threads = workers, threads

    def run(self, jobs: list[Job]) -> Iterator[dict]:
        import multiprocessing
        from concurrent.futures import ProcessPoolExecutor, as_completed

        context = multiprocessing.get_context("spawn")
        pool = ProcessPoolExecutor(self.workers, mp_context=context, initializer=_init_worker)
        futures = []
        try:
            # Workers are spawned by submit: a signal raised between a worker's start and
            # the parent's writing of its start-up data leaves the worker reading a closed
            # pipe, which it reports with a traceback. So the signal waits for the spawns.
            with signals.held():
                futures = [pool.submit(_run_in_worker, job, self.threads) for job in jobs]
            for future in as_completed(futures):
                yield future.result()
        except BaseException:
            # Interrupted: no queued cell starts, and the running ones end KILLED. The
            # executor has no public way to signal its workers, hence _processes.
            for future in futures:
                future.cancel()
            for process in list(getattr(pool, "_processes", {}).values()):
                if process.is_alive():
                    process.terminate()
            pool.shutdown(wait=True, cancel_futures=True)
            raise
        pool.shutdown(wait=True)


def local_executor(parallel: str, cells: int) -> InProcess | LocalPool:
    workers = local_workers(parallel, cells)
    if workers == 1:
        return InProcess()
    return LocalPool(workers, max(1, len(os.sched_getaffinity(0)) // workers))


def execute(cells: list[RunConfig], store: SweepStore, executor=None, parallel: str = "auto",
            reuse: bool = True) -> tuple[int, dict[str, str]]:
    """Run the cells not finished yet, on ``executor`` (None: on this machine, as
    ``parallel`` says); a cell another sweep of the store finished at the same code
    version is reused instead where ``reuse``. Returns how many ran and every cell's
    status (REUSED for a reused cell)."""
    started = time.perf_counter()
    done, running = store.claimed_cells()
    todo = [c for c in cells if cell_id(c) not in done | running]
    code_of = {cell_id(c): code_version(c) for c in todo}
    reused = store.reuse(code_of) if reuse and todo else {}
    todo = [c for c in todo if cell_id(c) not in reused]
    executor = executor or local_executor(parallel, len(todo))
    local = isinstance(executor, (InProcess, LocalPool))
    threads = (executor.threads or len(os.sched_getaffinity(0))) if local else 1
    if local and todo and not todo[0].threads and threads > 1:
        others = other_bench_commands()
        if others:
            print(f"sweep {store.sweep}: another bench command runs here (pid "
                  f"{', '.join(map(str, others))}), yet each cell takes {threads} threads as "
                  f"if the cores were free; pass --threads to share them", file=sys.stderr)
    busy = len({cell_id(c) for c in cells} & running)
    workers = executor.workers
    print(f"sweep {store.sweep}: {len(cells)} cells, "
          f"{len(cells) - len(todo) - busy - len(reused)} already finished, "
          f"{f'{len(reused)} reused from other sweeps, ' if reused else ''}"
          f"{f'{busy} running in another process, ' if busy else ''}"
          f"{len(todo)} to run (parent run {store.parent}"
          f"{f', {workers} at a time' if workers > 1 else ''})", file=sys.stderr)
    jobs = [Job(c.to_dict(), store.parent, store.sweep, cell_id(c), code_of[cell_id(c)])
            for c in todo]
    method_of = {cell_id(c): c.method for c in todo}
    progress = Progress(todo, workers, store.sweep)
    try:
        for result in executor.run(jobs):
            progress.finished(method_of[result["cell"]], result)
    finally:  # the bar ends before any message about why it stopped
        progress.close()
    seconds = time.perf_counter() - started
    ran = len(todo) - progress.skipped
    if progress.skipped:
        print(f"sweep {store.sweep}: {progress.skipped} cells taken by another process of "
              f"this sweep after this one started", file=sys.stderr)
    if ran or reused:
        print(f"sweep {store.sweep}: {ran + len(reused)} cells ({ran} trained, "
              f"{len(reused)} reused) in {seconds / 60:.1f} min, "
              f"{(ran + len(reused)) * 3600 / seconds:.1f} cells per hour",
              file=sys.stderr)
    return ran, {**dict.fromkeys(done, "FINISHED"), **dict.fromkeys(running, "RUNNING"),
                 **dict.fromkeys(reused, "REUSED"), **progress.status}
