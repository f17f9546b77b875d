"""The MLflow store: where it is, whether a command may write it, how to read it.

The tag names every writer and reader of the store uses are defined here, once; logging
one run is bench/run/mlflow_run.py.
"""

from __future__ import annotations

import contextlib
import fcntl
import functools
import json
import math
import os
import sqlite3
import subprocess
from pathlib import Path

from bench.config import RunConfig
from bench.errors import ConfigError
from bench.paths import REPO_ROOT, check_writable_folder, default_tracking_uri, is_source_checkout

SWEEP_TAG = "viewbench.sweep"  # the sweep a run (or a sweep's parent run) belongs to
CELL_TAG = "viewbench.cell"  # a cell's identity: hash of its resolved config
PRESET_TAG = "viewbench.preset"  # on a sweep's parent run: the preset it expanded
LOOKS_TAG = "viewbench.looks"  # on a sweep's parent run, if run in rounds: its planned looks
ROUNDS_TAG = "viewbench.rounds"  # ... and a line for each round it has run
FAMILIES_TAG = "viewbench.families"  # ... and each question's planned contrasts (JSON)
ROUND_PLAN_TAG = "viewbench.round_plan"  # ... and its first round, round and most seeds
KIND_TAG = "kind"  # "sweep" on a sweep's parent run
HOST_TAG = "viewbench.host"  # where a sweep cell ran (Ray node id or host name)
PROCESS_TAG = "viewbench.process"  # the process running a sweep cell: machine:pid:start
GROUP_TAG = "viewbench.group"  # a cell without its seed: "Group by" it to average seeds
CODE_TAG = "viewbench.code"  # what a cell's numbers depend on besides its config
REUSED_TAG = "viewbench.reused_from"  # on a reused cell's run: the run that trained it
REUSED_SWEEP_TAG = "viewbench.reused_from_sweep"  # ... and that run's sweep
# On a sweep's parent run resumed from committed records: their folder, and the code
# versions of the cells it took from them (bench/report/records.py, carry).
CARRIED_TAG, CARRIED_CODES_TAG = "viewbench.carried_from", "viewbench.carried_codes"
# Marks the experiment as model training, with the value MLflow 3's own experiment-kind
# selector writes. (MLflow 3.18 still opens a bare experiment address on the GenAI overview
# in a browser that remembers, or defaults to, GenAI; ?workflowType=machine_learning opens
# the runs table.)
EXPERIMENT_KIND_TAG, MODEL_TRAINING = "mlflow.experimentKind", "custom_model_development"
TRAINING_VIEW = "?workflowType=machine_learning"  # a UI address's query: not the GenAI view
PAGE = 1000  # runs per search request; searches page through all of them
COMMAND_TAG = "command"  # on a sweep's parent run: every command that ran it
COMMANDS_SEPARATOR = " ; "  # between the commands of an extended sweep, in its tag
STATE_FILE = "state.npz"  # model arrays for `bench synth --run`; never a pickle
TRACEBACK_FILE = "traceback.txt"  # a FAILED run's traceback


def carried_folder_tag(folder: Path) -> str:
    """The CARRIED_TAG value of ``folder``: its path inside this source checkout where it
    lies in one, so that another checkout of the repository (main, once the worktree a
    sweep ran from is removed) reads its own copy of the committed records; else absolute."""
    resolved = Path(folder).resolve()
    if is_source_checkout() and resolved.is_relative_to(REPO_ROOT):
        return resolved.relative_to(REPO_ROOT).as_posix()
    return str(resolved)


def carried_folder(tag: str) -> Path:
    """The folder a CARRIED_TAG value names, in this checkout where it is relative."""
    return Path(tag) if Path(tag).is_absolute() else REPO_ROOT / tag


def mlflow_module():
    os.environ.setdefault("MLFLOW_ENABLE_ASYNC_LOGGING", "false")
    # `bench report` and `bench synth` download artifacts: no progress bar per file.
    os.environ.setdefault("MLFLOW_ENABLE_ARTIFACTS_PROGRESS_BAR", "false")
    import mlflow

    return mlflow


def tracking_uri(cfg: RunConfig | None = None) -> str:
    return (cfg.tracking_uri if cfg and cfg.tracking_uri else "") or default_tracking_uri()


def run_address(uri: str, experiment: str, run_id: str) -> str | None:
    """Where a browser shows a run: on a tracking server, its run page; None for a local
    store (`bench ui` serves one)."""
    if is_local_store(uri):
        return None
    return f"{uri.rstrip('/')}/#/experiments/{experiment}/runs/{run_id}{TRAINING_VIEW}"


# Tables every MLflow sqlite store has (the schema's own version among them).
MLFLOW_TABLES = {"experiments", "runs", "alembic_version"}


def existing_store(uri: str) -> str:
    """``uri``, unless it names a sqlite file that does not exist or is not an MLflow
    store: a command that only reads a store must not create, migrate or lock one (the
    file is opened read-only to look)."""
    if not uri.startswith("sqlite:///"):
        return uri
    path = Path(uri.removeprefix("sqlite:///"))
    if not uri.removeprefix("sqlite:///") or not path.is_file():
        raise ConfigError(f"no tracking store at {uri}")
    try:
        with _read_only(path) as db:
            tables = {row[0] for row in
                      db.execute("SELECT name FROM sqlite_master WHERE type = 'table'")}
            found = (db.execute("SELECT version_num FROM alembic_version").fetchone()
                     if "alembic_version" in tables else None)
    except sqlite3.DatabaseError as err:
        if "locked" in str(err):
            raise _locked(path, err) from None
        raise ConfigError(f"{path} is not an MLflow store ({err})") from None
    if not MLFLOW_TABLES <= tables:
        raise ConfigError(f"{path} is not an MLflow store (it has no "
                          f"{', '.join(sorted(MLFLOW_TABLES - tables))} table)")
    wanted = _schema_head()
    if wanted is not None and (found or [None])[0] != wanted:
        raise ConfigError(f"{path} has MLflow schema revision {(found or ['none'])[0]}, and "
                          f"this MLflow reads {wanted}: back the file up, then run `mlflow db "
                          f"upgrade {uri}` (or use the MLflow that wrote it)")
    return uri


def _read_only(path: Path):
    """A connection to the sqlite file ``path`` that can neither write nor create it. A
    file in WAL mode (its header's version bytes are 2) is read as it lies: opened
    read-only, sqlite would still create its -wal and -shm files beside another
    application's database before bench has seen whether it is a store at all."""
    with open(path, "rb") as file:
        wal = file.read(20)[18:20] == b"\x02\x02"
    flags = "mode=ro&immutable=1" if wal else "mode=ro"
    return contextlib.closing(sqlite3.connect(f"{path.resolve().as_uri()}?{flags}", uri=True))


@functools.cache
def _schema_head() -> str | None:
    """The store schema revision this MLflow reads (None where MLflow no longer says)."""
    try:
        from mlflow.store.db.utils import _get_latest_schema_revision

        return _get_latest_schema_revision()
    except Exception:  # a private helper: an MLflow without it skips the check
        return None


SERVER_SCHEMES = ("http://", "https://")
DATABASE_SCHEMES = ("postgresql", "mysql", "mssql")  # MLflow's SQLAlchemy stores


def check_writable_store(uri: str, experiment: str) -> None:
    """Refuse, before anything is rendered or written, a store a run could not log to: a
    sqlite path that is a folder, not a store, of another MLflow schema revision, locked by
    another process, read-only or whose experiment is deleted;
    another program's sqlite file (MLflow would add its tables to it); a server that does
    not answer; a database whose driver is not installed; Databricks without credentials;
    any other kind of URI (a file: store among them). It writes nothing."""
    server_timeout()
    if uri.startswith(SERVER_SCHEMES):
        answering(uri)
        return
    scheme = uri.split(":", 1)[0].split("+", 1)[0]
    if scheme in DATABASE_SCHEMES:
        _check_driver(uri)
        return
    if scheme == "databricks":
        if not (os.environ.get("DATABRICKS_HOST") or (Path.home() / ".databrickscfg").is_file()):
            raise ConfigError(f"the tracking store {uri!r} needs Databricks credentials "
                              "($DATABRICKS_HOST and $DATABRICKS_TOKEN, or ~/.databrickscfg)")
        return
    if not uri.startswith("sqlite:///"):
        raise ConfigError(f"the tracking store {uri!r} is not one bench logs to: give a sqlite "
                          "file (sqlite:///PATH), an MLflow server (http://HOST:PORT) or a "
                          "database URI (postgresql://...)")
    text = uri.removeprefix("sqlite:///")
    path = Path(text)
    if not text or path.is_dir():
        raise ConfigError(f"the tracking store {uri!r} names no file: give sqlite:///PATH/FILE.db")
    if not path.exists():
        check_writable_folder(path.parent, "the tracking store's folder")
        return
    if not path.is_file():
        raise ConfigError(f"the tracking store {path} is not a regular file")
    if path.stat().st_size:  # an empty file is a new store
        existing_store(uri)
        with _read_only(path) as db:
            stage = db.execute("SELECT lifecycle_stage FROM experiments WHERE name = ?",
                               (experiment,)).fetchone()
        if stage and stage[0] == "deleted":
            raise ConfigError(f"experiment {experiment!r} in {path} is deleted; restore it "
                              "(mlflow experiments restore) or name another with --experiment")
        _check_unlocked(path)
    if not os.access(path, os.W_OK) or not os.access(path.parent, os.W_OK | os.X_OK):
        raise ConfigError(f"the tracking store {path} is not writable")


LOCK_WAIT_S = 10.0  # a sweep's own workers hold the store for milliseconds at a time


def _check_unlocked(path: Path) -> None:
    """Refuse a sqlite store that another process keeps locked for writing: ask for the
    write lock and give it back at once (nothing is written)."""
    with contextlib.closing(sqlite3.connect(path, timeout=LOCK_WAIT_S,
                                            isolation_level=None)) as db:
        try:
            db.execute("BEGIN IMMEDIATE")
            db.execute("ROLLBACK")
        except sqlite3.OperationalError as err:
            raise _locked(path, err) from None


def _locked(path: Path, err: Exception) -> ConfigError:
    return ConfigError(f"the tracking store {path} is locked by another process ({err}); "
                       "wait for it, or use another store")


def _check_driver(uri: str) -> None:
    from sqlalchemy.engine import make_url

    try:
        make_url(uri).get_dialect().import_dbapi()
    except Exception as err:  # no such dialect, or its driver is not installed
        raise ConfigError(f"the tracking store {uri.split('@')[-1]!r} cannot be opened: "
                          f"{type(err).__name__}: {err}".splitlines()[0]) from None


def reading_client(uri: str):
    """An MlflowClient for a command that only reads ``uri`` (see existing_store)."""
    return mlflow_module().MlflowClient(tracking_uri=answering(existing_store(uri)))


SERVER_TIMEOUT_VARIABLE = "VIEWBENCH_SERVER_TIMEOUT"  # seconds a server has to answer
SERVER_TIMEOUT_S = 5.0


def server_timeout() -> float:
    """$VIEWBENCH_SERVER_TIMEOUT, checked wherever a store is (a bad value is bad input even
    where the store is a local file and no server is asked)."""
    raw = os.environ.get(SERVER_TIMEOUT_VARIABLE, str(SERVER_TIMEOUT_S))
    try:
        timeout = float(raw)
    except ValueError:
        timeout = -1.0
    if not 0 < timeout < float("inf"):
        raise ConfigError(f"${SERVER_TIMEOUT_VARIABLE} must be a positive number of seconds, "
                          f"got {raw!r}")
    return timeout


def answering(uri: str) -> str:
    """``uri``, once a tracking server there has answered its health check and one call of
    its API with JSON, each within the timeout from the first byte asked to the last byte
    read (MLflow's own client would retry a server that does not answer for minutes,
    silently, and a per-read timeout never trips on a server that drips a byte at a time)."""
    if not uri.startswith(SERVER_SCHEMES):
        return uri
    timeout = server_timeout()
    base = uri.rstrip("/")
    _fetch(f"{base}/health", timeout, uri)
    body = _fetch(f"{base}/api/2.0/mlflow/experiments/search?max_results=1", timeout, uri)
    try:
        json.loads(body)
    except ValueError:
        raise ConfigError(f"{uri} answers, but not as an MLflow tracking server (its API "
                          "sent something that is not JSON)") from None
    # every later call of MLflow's client to the server gets the same deadline, and one
    # retry: its own defaults wait 120 s a request and retry 7 times, backing off
    os.environ.setdefault("MLFLOW_HTTP_REQUEST_TIMEOUT", str(max(1, math.ceil(timeout))))
    os.environ.setdefault("MLFLOW_HTTP_REQUEST_MAX_RETRIES", "1")
    return uri


def _fetch(url: str, timeout: float, uri: str) -> bytes:
    """The body of ``url``, read whole within ``timeout`` seconds (in a thread, so that
    the deadline holds however slowly the bytes come), else a ConfigError."""
    import threading
    import urllib.error
    import urllib.request

    outcome: dict = {}

    def read():
        try:
            with urllib.request.urlopen(url, timeout=timeout) as answer:
                outcome["body"] = answer.read()
        except Exception as err:  # refused, an HTTP error, bytes that are not HTTP
            outcome["error"] = err

    reader = threading.Thread(target=read, daemon=True)
    reader.start()
    reader.join(timeout)
    if "body" in outcome:
        return outcome["body"]
    err = outcome.get("error")
    if err is None:
        reason = "timed out"
    elif isinstance(err, urllib.error.HTTPError):
        reason = f"HTTP {err.code}"
    elif isinstance(err, urllib.error.URLError | OSError):
        reason = str(getattr(err, "reason", err))
    else:  # e.g. http.client.BadStatusLine: not an HTTP server; its bytes are not shown
        reason = f"not HTTP ({type(err).__name__})"
    raise ConfigError(f"the tracking server at {uri} does not answer within {timeout:g} s "
                      f"({reason}); start it, or raise ${SERVER_TIMEOUT_VARIABLE}")


# How MLflow's client says that a server stopped answering within its deadline, or at all.
_UNANSWERED = ("Max retries exceeded", "Read timed out", "Connection refused")


def stopped_answering(err: Exception) -> str | None:
    """One line for a store call that failed because the tracking server stopped
    answering (after it passed the checks of :func:`answering`), else None."""
    text = str(err)
    if type(err).__name__ != "MlflowException" or not any(m in text for m in _UNANSWERED):
        return None
    address = text.split(" failed with exception")[0].removeprefix("API request to ")
    return (f"the tracking server stopped answering within "
            f"{os.environ.get('MLFLOW_HTTP_REQUEST_TIMEOUT', '?')} s ({address})")


def is_local_store(uri: str) -> bool:
    """A store only this machine can open (a sqlite file or a folder), not a server."""
    return not uri.startswith(("http://", "https://", "databricks"))


def client(uri: str):
    """An MlflowClient on ``uri``; a new sqlite store is created under a file lock first,
    because several processes creating one at once corrupt it."""
    mlflow = mlflow_module()
    if uri.startswith("sqlite:///"):
        db = Path(uri.removeprefix("sqlite:///"))
        db.parent.mkdir(parents=True, exist_ok=True)
        with open(str(db) + ".lock", "w") as lock:
            fcntl.flock(lock, fcntl.LOCK_EX)
            store = mlflow.MlflowClient(tracking_uri=uri)
            store.search_experiments(max_results=1)  # creates and migrates the schema
            fcntl.flock(lock, fcntl.LOCK_UN)
        return store
    return mlflow.MlflowClient(tracking_uri=answering(uri))


def experiment_id(store, name: str, uri: str) -> str:
    """The experiment's id, created (as a model-training experiment) if need be."""
    found = store.get_experiment_by_name(name)
    if found is None:
        location = None
        if uri.startswith("sqlite:///"):
            location = (Path(uri.removeprefix("sqlite:///")).resolve().parent
                        / "artifacts").as_uri()
        try:
            return store.create_experiment(name, artifact_location=location,
                                           tags={EXPERIMENT_KIND_TAG: MODEL_TRAINING})
        except Exception:  # another process created it in between
            found = store.get_experiment_by_name(name)
    if EXPERIMENT_KIND_TAG not in found.tags:  # made before the tag was set
        store.set_experiment_tag(found.experiment_id, EXPERIMENT_KIND_TAG, MODEL_TRAINING)
    return found.experiment_id


def search_all(store, experiment_ids: list[str], filter_string: str = "") -> list:
    """Every run that matches, page after page (a single search stops at max_results)."""
    runs, token = [], None
    while True:
        page = store.search_runs(experiment_ids, filter_string, max_results=PAGE,
                                 page_token=token)
        runs += list(page)
        token = page.token
        if not token:
            return runs


def sweep_parent(store, experiment: str, sweep: str):
    """The parent run of a sweep, or None."""
    found = store.search_runs([experiment], f"tags.`{SWEEP_TAG}` = '{sweep}' and "
                              f"tags.{KIND_TAG} = 'sweep'")
    return found[0] if found else None


@functools.cache  # one lookup per process: every run of a sweep worker asks
def git_commit(short: bool = True) -> str:
    try:
        out = subprocess.run(["git", "rev-parse", *(["--short"] if short else []), "HEAD"],
                             cwd=REPO_ROOT,
                             capture_output=True, text=True, timeout=5)
        return out.stdout.strip() or "unknown"
    except (OSError, subprocess.TimeoutExpired):
        return "unknown"


