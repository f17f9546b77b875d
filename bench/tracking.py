"""Everything MLflow: the local store, one run per `bench run`, its params and artifacts."""

from __future__ import annotations

import contextlib
import csv
import fcntl
import json
import os
import pickle
import subprocess
import tempfile
import time
from pathlib import Path

from bench import geometry
from bench.config import REPO_ROOT, RunConfig, default_tracking_uri


def _mlflow():
    os.environ.setdefault("MLFLOW_ENABLE_ASYNC_LOGGING", "false")
    import mlflow

    return mlflow


def tracking_uri(cfg: RunConfig | None = None) -> str:
    return (cfg.tracking_uri if cfg and cfg.tracking_uri else "") or default_tracking_uri()


def client(uri: str):
    """An MlflowClient on ``uri``; a new sqlite store is created under a file lock first,
    because several processes creating one at once corrupt it."""
    mlflow = _mlflow()
    if uri.startswith("sqlite:///"):
        db = Path(uri.removeprefix("sqlite:///"))
        db.parent.mkdir(parents=True, exist_ok=True)
        with open(str(db) + ".lock", "w") as lock:
            fcntl.flock(lock, fcntl.LOCK_EX)
            store = mlflow.MlflowClient(tracking_uri=uri)
            store.search_experiments(max_results=1)  # creates and migrates the schema
            fcntl.flock(lock, fcntl.LOCK_UN)
        return store
    return mlflow.MlflowClient(tracking_uri=uri)


def experiment_id(store, name: str, uri: str) -> str:
    found = store.get_experiment_by_name(name)
    if found is not None:
        return found.experiment_id
    location = None
    if uri.startswith("sqlite:///"):
        location = (Path(uri.removeprefix("sqlite:///")).parent / "artifacts").as_uri()
    try:
        return store.create_experiment(name, artifact_location=location)
    except Exception:  # another process created it in between
        return store.get_experiment_by_name(name).experiment_id


def git_commit() -> str:
    try:
        out = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=REPO_ROOT,
                             capture_output=True, text=True, timeout=5)
        return out.stdout.strip() or "unknown"
    except (OSError, subprocess.TimeoutExpired):
        return "unknown"


def flatten(d: dict, prefix: str = "") -> dict[str, str]:
    out = {}
    for key, value in d.items():
        if isinstance(value, dict):
            out.update(flatten(value, f"{prefix}{key}."))
        else:
            out[f"{prefix}{key}"] = str(value)
    return out


class RunTracker:
    """One MLflow run; metrics are batched to keep the sqlite store fast."""

    def __init__(self, cfg: RunConfig, tags: dict, parent_run_id: str | None = None,
                 run_name: str | None = None):
        self.uri = tracking_uri(cfg)
        self.store = client(self.uri)
        exp = experiment_id(self.store, cfg.experiment, self.uri)
        tags = {**tags, "git_commit": git_commit()}
        if parent_run_id:
            tags["mlflow.parentRunId"] = parent_run_id
        run = self.store.create_run(exp, tags=tags, run_name=run_name)
        self.run_id = run.info.run_id
        self._pending: list = []
        params = flatten(cfg.to_dict())
        mlflow = _mlflow()
        self.store.log_batch(self.run_id, params=[mlflow.entities.Param(k, v)
                                                  for k, v in params.items()])

    def log_metrics(self, metrics: dict[str, float], step: int, flush: bool = False) -> None:
        mlflow = _mlflow()
        stamp = int(1000 * time.time())
        self._pending += [mlflow.entities.Metric(k, float(v), stamp, step)
                          for k, v in metrics.items()]
        if flush or len(self._pending) >= 200:
            self.flush()

    def flush(self) -> None:
        for start in range(0, len(self._pending), 900):
            self.store.log_batch(self.run_id, metrics=self._pending[start:start + 900])
        self._pending = []

    def set_tags(self, tags: dict) -> None:
        for key, value in tags.items():
            self.store.set_tag(self.run_id, key, str(value))

    def log_artifacts(self, folder: str) -> None:
        self.store.log_artifacts(self.run_id, folder)

    def end(self, status: str = "FINISHED", reason: str | None = None) -> None:
        self.flush()
        if reason:
            self.store.set_tag(self.run_id, "failure_reason", reason[:5000])
        self.store.set_terminated(self.run_id, status)


def write_predictions(path, viewset, evaluation) -> None:
    truth_az, truth_el = viewset.azimuth.ravel(), viewset.elevation.ravel()
    pred_az, pred_el = geometry.angles_from_position(evaluation.predicted)
    views = viewset.images.shape[1]
    with open(path, "w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(["model_id", "view", "gt_azimuth", "gt_elevation", "pred_azimuth",
                         "pred_elevation", "pred_x", "pred_y", "pred_z", "error_deg"])
        for i, error in enumerate(evaluation.errors):
            writer.writerow([viewset.model_names[i // views], i % views,
                             f"{truth_az[i]:.4f}", f"{truth_el[i]:.4f}", f"{pred_az[i]:.4f}",
                             f"{pred_el[i]:.4f}", *(f"{x:.6f}" for x in evaluation.predicted[i]),
                             f"{error:.4f}"])


def run_artifacts(result, prepared, folder: Path) -> None:
    """Config, predictions, the azimuth scatter, the contact sheet and novel views."""
    import shutil

    from bench import plots
    from bench.synth import novel_view_rows

    cfg, test = result.cfg, result.test
    (folder / "config.json").write_text(cfg.to_json())
    write_predictions(folder / "predictions.csv", prepared.splits.test, test)
    pred_az, _ = geometry.angles_from_position(test.predicted)
    plots.azimuth_scatter(prepared.splits.test.azimuth.ravel(), pred_az,
                          prepared.splits.test.elevation.ravel(),
                          f"{cfg.method}, {cfg.category}, {cfg.labels:g}% labels",
                          folder / "azimuth_scatter.png")
    shutil.copy(prepared.rendered.folder / "contact_sheet.png", folder / "contact_sheet.png")
    rows = novel_view_rows(result.method, prepared.splits.test)
    if rows is not None:
        plots.image_grid(rows, folder / "novel_views.png")
    (folder / "history.json").write_text(json.dumps(result.history, indent=1))
    with open(folder / "state.pkl", "wb") as handle:  # for `bench synth --run`
        pickle.dump(result.method.state(), handle)


def summary_metrics(result) -> dict[str, float]:
    return {
        "val_acc30": result.val.acc30, "val_mederr": result.val.mederr,
        "test_acc30": result.test.acc30, "test_mederr": result.test.mederr,
        "wall_s": result.wall_s, "train_images_per_s": result.train_images_per_s,
        "flops_per_step": result.flops_per_step, "train_flops": result.train_flops,
        "epochs": result.epochs, "steps": result.steps, "recon_weight": result.recon_weight,
        "lr_cuts": result.lr_cuts,
    }


@contextlib.contextmanager
def artifact_folder():
    with tempfile.TemporaryDirectory(prefix="viewbench-") as tmp:
        yield Path(tmp)

