"""SIGTERM and Ctrl-C stop runs and sweeps cleanly: the running runs end KILLED, queued
cells never start, one line on stderr, exit 143 (SIGTERM) or 130 (SIGINT)."""

import os
import re
import shutil
import signal
import sqlite3
import subprocess
import sys
import time
from contextlib import closing

import pytest

from tests.helpers import REPO

LONG = ["--profile", "smoke", "--max-steps", "100000", "--patience", "100000"]


def statuses(store_uri: str) -> dict[str, str]:
    """Run name -> status, read straight from the sqlite store."""
    path = store_uri.removeprefix("sqlite:///")
    with closing(sqlite3.connect(f"file:{path}?mode=ro", uri=True)) as db:
        return dict(db.execute("SELECT name, status FROM runs"))


@pytest.fixture()
def started():
    """Starts bench commands; kills any still running when the test ends."""
    processes = []

    def start(argv, env):
        processes.append(subprocess.Popen(
            [sys.executable, "-m", "bench.cli", *argv], cwd=REPO, env=env,
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True))
        return processes[-1]

    yield start
    for process in processes:
        if process.poll() is None:
            os.killpg(process.pid, signal.SIGKILL)
            process.wait()


def wait_for(condition, process, timeout_s=300.0):
    deadline = time.monotonic() + timeout_s
    while not condition():
        assert process.poll() is None, process.communicate()
        assert time.monotonic() < deadline, "timed out"
        time.sleep(0.5)


def test_sigterm_to_bench_run_ends_its_run_killed(new_store, store_env, started):
    process = started(["run", "--method", "regression", "--quiet", *LONG], store_env)
    wait_for(lambda: "RUNNING" in statuses(new_store).values(), process)
    time.sleep(2)  # inside the training loop
    process.send_signal(signal.SIGTERM)
    _, err = process.communicate(timeout=120)
    assert process.returncode == 143, err
    assert err.strip() == "bench: stopped by SIGTERM"
    assert list(statuses(new_store).values()) == ["KILLED"]


@pytest.mark.slow
@pytest.mark.parametrize("signum, code", [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_a_stopped_sweep_starts_no_queued_cell_and_kills_its_running_ones(
        new_store, store_env, started, signum, code):
    process = started(["sweep", "smoke", "--seeds", "2", "--methods", "regression",
                       "--parallel", "2", *LONG], store_env)
    running = lambda: sum(s == "RUNNING" for s in statuses(new_store).values()) >= 3  # noqa: E731
    wait_for(running, process)  # the parent and two cells
    time.sleep(2)
    process.send_signal(signum)  # to the sweep's process only, as `kill` does
    _, err = process.communicate(timeout=180)
    assert process.returncode == code, err
    assert "Traceback" not in err and "leaked" not in err, err
    assert err.strip().splitlines()[-1] in ("bench: interrupted", "bench: stopped by SIGTERM")
    assert sorted(statuses(new_store).values()) == ["KILLED"] * 3  # nothing else started


def test_the_first_signal_stops_held_ones_wait_and_later_ones_never_cut_the_clean_up(
        monkeypatch):
    from bench import signals

    monkeypatch.setattr(signals, "_ASKED", [])
    with pytest.raises(signals.Terminated):
        signals.handle(signal.SIGTERM, None)
    signals.handle(signal.SIGINT, None)  # a second one, 20 ms later: recorded, not raised
    assert signals._ASKED == [signal.SIGTERM, signal.SIGINT]

    monkeypatch.setattr(signals, "_ASKED", [])
    with pytest.raises(KeyboardInterrupt):
        with signals.held():  # e.g. a run being created in the store
            signals.handle(signal.SIGINT, None)
            done = True  # the block goes on to its end
    assert done

    monkeypatch.setattr(signals, "_ASKED", [])
    steps = []
    for step in signals.training_steps(3):
        steps.append(step)
        if step == 3:  # during the last step's evaluation
            signals.handle(signal.SIGTERM, None)
    assert steps == [1, 2, 3] and signals.asked()  # the caller raises it (run_experiment)
    with pytest.raises(signals.Terminated):
        signals.raise_if_asked()


def test_a_signal_while_the_pool_spawns_its_workers_waits_until_each_has_its_job(
        monkeypatch):
    """CI saw a worker report EOFError with a traceback: SIGTERM landed between its start
    and the parent's writing of its start-up data. The pool's submissions, which spawn
    the workers, finish first; then the signal stops the sweep and the workers."""
    import concurrent.futures

    from bench import signals
    from bench.sweep.executors import LocalPool

    submitted, stopped = [], []

    class Pool:  # the executor's surface LocalPool uses; a signal comes with the first job
        def __init__(self, *args, **kwargs):
            self._processes = {}

        def submit(self, function, job, threads):
            if not submitted:
                signals.handle(signal.SIGTERM, None)
            submitted.append(job)
            return concurrent.futures.Future()

        def shutdown(self, wait=True, cancel_futures=False):
            stopped.append(cancel_futures)

    monkeypatch.setattr(signals, "_ASKED", [])
    monkeypatch.setattr(concurrent.futures, "ProcessPoolExecutor", Pool)
    with pytest.raises(signals.Terminated):
        list(LocalPool(2, 1).run(["a", "b", "c"]))
    assert submitted == ["a", "b", "c"] and stopped == [True]


def test_sigterm_to_a_render_with_workers_is_one_line(store_env, started, tmp_path):
    env = {**store_env, "VIEWBENCH_CACHE": str(tmp_path / "cache")}
    process = started(["render", "--dataset", "default", "--workers", "2"], env)
    time.sleep(6)  # the workers have started; three categories take far longer to render
    process.send_signal(signal.SIGTERM)
    _, err = process.communicate(timeout=60)
    assert process.returncode == 143, err
    assert err.strip().splitlines()[-1] == "bench: stopped by SIGTERM"
    assert "Traceback" not in err and "leaked" not in err, err


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM])
@pytest.mark.parametrize("moment", ["creating the run", "just after creating it"])
def test_a_signal_while_a_run_is_created_ends_it_killed(new_store, monkeypatch, signum,
                                                        moment):
    """A signal during run creation (held, so as not to cut a store write short) or at
    the moment after it used to be raised before the clean-up that marks the run KILLED,
    which left the run RUNNING for ever."""
    from bench import signals
    from bench.config import resolve
    from bench.run import experiment, mlflow_run

    monkeypatch.setattr(signals, "_ASKED", [])
    created = mlflow_run.RunTracker.__init__

    def signalled_while_created(self, *args, **kwargs):
        if moment == "creating the run":
            signals.handle(signum, None)  # as the handler would, mid-creation
        created(self, *args, **kwargs)
        if moment == "just after creating it":
            signals.handle(signum, None)

    monkeypatch.setattr(mlflow_run.RunTracker, "__init__", signalled_while_created)
    cfg = resolve({"method": "regression", "profile": "smoke", "tracking_uri": new_store})
    with pytest.raises(KeyboardInterrupt) as stopped:
        experiment.run_experiment(cfg, progress=False)
    assert (stopped.type is signals.Terminated) == (signum == signal.SIGTERM)
    assert list(statuses(new_store).values()) == ["KILLED"]


# Seconds after start: during imports, the in-process render of an empty cache, the
# store's creation, the run's creation, training, the last evaluation. Not before bench's
# own code runs: in the interpreter's first fraction of a second (starting up, importing
# bench.cli) a Ctrl-C gets Python's default, a traceback and death by SIGINT.
RUN_MOMENTS = (1.5, 2.5, 3.5, 5.0, 7.0, 10.0, 14.0, 18.0)
SWEEP_MOMENTS = (2.0, 4.0, 7.0, 11.0, 16.0)


def _stopped_at(moment, signum, argv, started, empty_store_file, folder):
    """Start ``argv`` with its own store and an empty cache, send ``signum`` ``moment``
    seconds later; the exit status and the statuses of the runs that had not finished
    before the signal, or None where the command had already ended (nothing to test)."""
    folder.mkdir()
    shutil.copyfile(empty_store_file, folder / "mlflow.db")
    store = f"sqlite:///{folder / 'mlflow.db'}"
    env = {**os.environ, "MLFLOW_TRACKING_URI": store, "VIEWBENCH_CACHE": str(folder / "c")}
    process = started(argv, env)
    time.sleep(moment)
    if process.poll() is not None:
        return None
    sent_ms = time.time() * 1000
    process.send_signal(signum)
    _, err = process.communicate(timeout=180)
    found = {}
    if (folder / "mlflow.db").exists():
        with closing(sqlite3.connect(f"file:{folder / 'mlflow.db'}?mode=ro", uri=True)) as db:
            found = {name: status for name, status, ended in db.execute(
                "SELECT name, status, end_time FROM runs")  # finished before it: no part
                     if not (status == "FINISHED" and ended is not None and ended < sent_ms)}
    return process.returncode, err, found


@pytest.mark.slow
@pytest.mark.parametrize("command, moments", [
    (["run", "--method", "regression", "--profile", "smoke", "--max-steps", "2000",
      "--quiet"], RUN_MOMENTS),
    (["sweep", "smoke", "--seeds", "1", "--methods", "regression", "--parallel", "2",
      "--max-steps", "600"], SWEEP_MOMENTS)], ids=["run", "sweep"])
def test_a_signal_at_any_moment_ends_with_its_status_and_no_run_left_running(
        command, moments, started, empty_store_file, tmp_path):
    """SIGINT and SIGTERM in turn at a spread of moments from start-up to the end: exit
    130 or 143, one line, and every run the command made KILLED, none RUNNING or FINISHED
    after the signal (fuzz cases 112, 116, 122, 902, 906-912, 924, 927-930)."""
    tested = 0
    for index, moment in enumerate(moments):
        signum, code = [(signal.SIGINT, 130), (signal.SIGTERM, 143)][index % 2]
        outcome = _stopped_at(moment, signum, command, started, empty_store_file,
                              tmp_path / f"m{index}")
        if outcome is None:
            continue
        tested += 1
        returncode, err, found = outcome
        if returncode == 0:  # the signal came as the finished command was exiting
            assert found == {}, (moment, found)
            continue
        assert returncode == code, (moment, err)
        # progress bars, then one line; the interpreter's own "Exception ignored in" (a
        # KeyboardInterrupt raised inside a garbage-collection callback, e.g. JAX's) is
        # Python's report of where the signal landed, not a crash of bench
        ignored = r"Exception ignored in: .*?\n(KeyboardInterrupt|bench\.signals\.Terminated)"
        assert "Traceback" not in re.sub(ignored, "", err, flags=re.S), (moment, err)
        assert err.strip().splitlines()[-1] in ("bench: interrupted",
                                                "bench: stopped by SIGTERM"), (moment, err)
        assert set(found.values()) <= {"KILLED"}, (moment, found)
    assert tested >= 4  # on a fast machine the command may end before the latest moments
