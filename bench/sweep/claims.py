"""What the store says about a sweep's cells: its parent run, which cells are finished or
running in a live process, and runs left behind by a dead one."""

from __future__ import annotations

import os
import socket
import time
from pathlib import Path

from bench import tracking
from bench.config import RunConfig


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


BATCH = 100  # params (and metrics) per log_batch request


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
        self.carried: set[str] = set()

    def carry(self, folder: Path, cells: dict[str, str]) -> None:
        """Count ``cells`` (cell id -> code version), finished in the committed records in
        ``folder``, as finished here; the parent run names the folder and the code
        versions, so that this sweep's reports carry those rows (bench/report/records.py)."""
        self.carried = set(cells)
        self.store.set_tag(self.parent, tracking.CARRIED_TAG,
                           tracking.carried_folder_tag(folder))
        self.store.set_tag(self.parent, tracking.CARRIED_CODES_TAG,
                           " ".join(sorted(set(cells.values()))))

    def claimed_cells(self) -> tuple[set[str], set[str]]:
        """The cells with a FINISHED run (or carried from committed records), and those
        another live process of this machine is running now (a second `bench sweep` of the
        same name, side by side)."""
        done, running = claimed_cells(self.store, self.experiment, self.sweep)
        return done | self.carried, running - self.carried

    def reuse(self, code_of: dict[str, str]) -> dict[str, str]:
        """Record, as part of this sweep, each cell of ``code_of`` (cell id -> code
        version) that another sweep of the store has FINISHED at the same code version:
        a child run of this sweep's parent copying the run's params, tags and final
        metrics, which names it (its artefacts and curves stay there). Returns cell id ->
        the run that trained it."""
        found = {}
        for code in sorted(set(code_of.values())):
            query = f"tags.`{tracking.CODE_TAG}` = '{code}' and attributes.status = 'FINISHED'"
            for run in tracking.search_all(self.store, [self.experiment], query):
                cell = run.data.tags.get(tracking.CELL_TAG)
                if code_of.get(cell) == code and run.data.tags.get(tracking.SWEEP_TAG) \
                        != self.sweep and tracking.KIND_TAG not in run.data.tags:
                    found.setdefault(cell, run)
        return {cell: self._copy(run) for cell, run in found.items()}

    def _copy(self, run) -> str:
        from mlflow.entities import Metric, Param

        tags = run.data.tags
        origin = tags.get(tracking.REUSED_TAG, run.info.run_id)
        kept = {k: v for k, v in tags.items() if k not in (tracking.PROCESS_TAG,
                                                            "mlflow.parentRunId")}
        copy = self.store.create_run(self.experiment, run_name=run.info.run_name, tags={
            **kept, tracking.SWEEP_TAG: self.sweep, "mlflow.parentRunId": self.parent,
            tracking.REUSED_TAG: origin,
            tracking.REUSED_SWEEP_TAG: tags.get(tracking.REUSED_SWEEP_TAG,
                                                tags.get(tracking.SWEEP_TAG, "?"))})
        now = int(time.time() * 1000)
        metrics = [Metric(k, v, now, 0) for k, v in run.data.metrics.items()]
        params = [Param(k, v) for k, v in run.data.params.items()]
        for start in range(0, max(len(metrics), len(params)), BATCH):  # MLflow's limit
            self.store.log_batch(copy.info.run_id, metrics=metrics[start:start + BATCH],
                                 params=params[start:start + BATCH])
        self.store.set_terminated(copy.info.run_id, "FINISHED")
        return origin

    def close(self, failed: int, total: int) -> None:
        self.store.set_tag(self.parent, "cells_total", str(total))
        self.store.set_tag(self.parent, "cells_failed", str(failed))
        self.store.set_terminated(self.parent, "FAILED" if failed else "FINISHED")


