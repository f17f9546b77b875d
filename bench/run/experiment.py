"""One tracked experiment: prepare, train, score, log to MLflow, summarise."""

from __future__ import annotations

import csv
import dataclasses
import json
import shutil
import time
import traceback
from pathlib import Path

from bench import geometry, signals, tracking
from bench.config import RunConfig
from bench.errors import failure
from bench.metrics import VAL_ACC30, VAL_MEDERR
from bench.run import loop, mlflow_run, plots
from bench.run.mlflow_run import run_name
from bench.run.novel_views import novel_view_rows


def summary(result, options, run_id: str, uri: str, experiment_id: str) -> dict:
    cfg = result.cfg
    return {
        "method": cfg.method, "framework": result.method.framework,
        "category": cfg.category, "labels": cfg.labels, "views": cfg.views,
        "options": dataclasses.asdict(options), "seed": cfg.seed, "profile": cfg.profile,
        "val": {"acc30": round(result.val.acc30, 3), "mederr": round(result.val.mederr, 3)},
        "test": {"acc30": round(result.test.acc30, 3), "mederr": round(result.test.mederr, 3),
                 "flip_share": round(result.test.flip_share, 3),
                 "acc30_folded": round(result.test.acc30_folded, 3)},
        "epochs": round(result.epochs, 2), "steps": result.steps, "stopped_by": result.stopped_by,
        "lr_cuts": result.lr_cuts,
        "aligned": result.aligned, "wall_s": round(result.wall_s, 2),
        "train_images_per_s": round(result.train_images_per_s, 1),
        "train_flops": result.train_flops,
        "diagnostics": {k: round(v, 4) for k, v in result.diagnostics.items()},
        "numerics": result.method.numerics(),
        "run_id": run_id, "tracking_uri": uri,
        "address": tracking.run_address(uri, experiment_id, run_id),
    }


def run_experiment(cfg: RunConfig, parent_run_id: str | None = None, progress: bool = True,
                   extra_tags: dict | None = None) -> dict:
    """Run one config; the MLflow run ends FINISHED, or FAILED with the reason, always."""
    # bad input fails before the store is looked at, the store before rendering
    prepared = loop.prepare(cfg, render_quiet=not progress, before_render=lambda: (
        tracking.check_writable_store(tracking.tracking_uri(cfg), cfg.experiment)))
    # as asked (views 0 stays 0 in its params and name), with the label percent resolved
    cfg = dataclasses.replace(cfg, labels=prepared.splits.labelled.percent)
    tags = {"method": cfg.method, "framework": prepared.method_cls.framework,
            "dataset": prepared.spec.name, "dataset_hash": prepared.spec.digest(),
            "profile": cfg.profile, "category": cfg.category, **(extra_tags or {})}
    release = signals.hold()  # a run in the store has its params and, in the end, a status
    try:
        tracker = mlflow_run.RunTracker(cfg, tags, parent_run_id,
                                        run_name=run_name(cfg),
                                        options=dataclasses.asdict(prepared.options),
                                        inputs=[mlflow_run.dataset_input(
                                            prepared.spec, cfg.category, prepared.splits)])
    except BaseException:
        release(raise_now=False)
        raise
    started = time.perf_counter()
    try:
        release()  # a signal that came while the run was created ends it KILLED, below
        result = loop.train(
            prepared, progress=progress,
            on_step=lambda step, losses: tracker.log_metrics(
                {f"train_{k}": v for k, v in losses.items()}, step) if step % 10 == 0 else None,
            on_eval=lambda step, val, learning_rate: tracker.log_metrics(
                {VAL_ACC30: val.acc30, VAL_MEDERR: val.mederr, "lr": learning_rate}, step,
                flush=True))
        signals.raise_if_asked()  # one that came in the last evaluation or after an early stop
        metrics = {**mlflow_run.summary_metrics(result),
                   **mlflow_run.split_metrics(prepared.splits)}
        metrics["total_wall_s"] = time.perf_counter() - started
        tracker.log_metrics(metrics, result.steps)
        tracker.set_tags({"stopped_by": result.stopped_by, "aligned": result.aligned,
                          **{f"numerics.{k}": v for k, v in result.method.numerics().items()}})
        with mlflow_run.artifact_folder() as folder:
            write_artifacts(result, prepared, folder)
            tracker.log_artifacts(str(folder))
        signals.raise_if_asked()  # one that came while the artefacts were written
    except BaseException as err:
        killed = isinstance(err, KeyboardInterrupt)
        with signals.held():
            tracker.end("KILLED" if killed else "FAILED", failure(err),
                        None if killed else traceback.format_exc())
        raise
    with signals.held():
        tracker.end("FINISHED")
    return summary(result, prepared.options, tracker.run_id, tracker.uri,
                   tracker.experiment_id)


def write_artifacts(result, prepared, folder: Path) -> None:
    """Config, predictions, the azimuth scatter, the contact sheet, novel views, state."""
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
    mlflow_run.save_state(result.method.state(), folder / tracking.STATE_FILE)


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
