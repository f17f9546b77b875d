"""One run in the MLflow store: its name, params, inputs, metrics, artifacts and end.

Where the store is and which tags mark what are bench/tracking.py.
"""

from __future__ import annotations

import contextlib
import json
import tempfile
import time
import zipfile
from pathlib import Path

import numpy as np

from bench.config import RunConfig
from bench.metrics import ACC30, ACC30_FOLDED, BEST_VAL_ACC30, BEST_VAL_MEDERR, FLIP_SHARE, MEDERR
from bench.tracking import (
    TRACEBACK_FILE,
    client,
    experiment_id,
    git_commit,
    mlflow_module,
    tracking_uri,
)


def run_name(cfg: RunConfig) -> str:
    """A run's name in the MLflow UI: method, category, labels, then whatever sets its arm
    apart from the defaults (perturbation, validation protocol, method options, dataset,
    a label seed of its own), then its seed, so that no two cells share a name."""
    parts = [cfg.method, cfg.category, f"{cfg.labelled_models}models" if cfg.labelled_models
             else f"{cfg.labels:g}pct"]
    parts += [f"{k}={getattr(cfg, k)}" for k in ("augment", "val_labels", "select")
              if getattr(cfg, k) != RunConfig.__dataclass_fields__[k].default]
    parts += [f"{k}={v}" for k, v in cfg.method_options]
    if cfg.dataset != RunConfig.dataset:
        parts.append(cfg.dataset)
    if cfg.label_seed not in (-1, cfg.seed):
        parts.append(f"label_seed={cfg.label_seed}")
    return "-".join([*parts, f"s{cfg.seed}"])


def source_tags(entry_point: str) -> dict[str, str]:
    """MLflow's standard source tags, so its UI shows who ran what from which commit."""
    import getpass

    return {"mlflow.source.name": entry_point, "mlflow.source.type": "LOCAL",
            "mlflow.source.git.commit": git_commit(short=False),
            "mlflow.user": getpass.getuser()}


def dataset_input(spec, category: str, splits):
    """The rendered dataset as an MLflow run input: name, spec hash, test images. MLflow
    keeps one record per name and digest, shared by every run, so it holds nothing that
    differs between runs (split_metrics does)."""
    entities = mlflow_module().entities
    dataset = entities.Dataset(name=f"{spec.name}/{category}", digest=spec.digest()[:36],
                               source_type="local", source=json.dumps({"spec": spec.name}),
                               profile=json.dumps({"test": int(splits.test.num_images)}))
    return entities.DatasetInput(dataset, [entities.InputTag("mlflow.data.context", "training")])


def log_inputs(store, run_id: str, inputs: list, tries: int = 3) -> None:
    """Log the run's dataset inputs. MLflow inserts a dataset it has not seen with a
    check-then-insert, so two processes logging the same new dataset at once can both miss
    it and one fails on the UNIQUE constraint; its transaction is rolled back, and logging
    again finds the row the other process wrote."""
    from mlflow.exceptions import MlflowException

    for attempt in range(tries):
        try:
            store.log_inputs(run_id, datasets=inputs)
            return
        except MlflowException as error:
            if "UNIQUE constraint failed" not in str(error) or attempt == tries - 1:
                raise
            time.sleep(0.1 * (attempt + 1))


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
                 run_name: str | None = None, options: dict | None = None, inputs=()):
        self.uri = tracking_uri(cfg)
        self.store = client(self.uri)
        exp = experiment_id(self.store, cfg.experiment, self.uri)
        tags = {**source_tags("bench"), **tags, "git_commit": git_commit()}
        if parent_run_id:
            tags["mlflow.parentRunId"] = parent_run_id
        run = self.store.create_run(exp, tags=tags, run_name=run_name)
        self.run_id, self.experiment_id = run.info.run_id, exp
        self._pending: list = []
        # the method's resolved options, not only those set on the command line
        params = flatten({**cfg.to_dict(), "method_options": options or {}})
        mlflow = mlflow_module()
        self.store.log_batch(self.run_id, params=[mlflow.entities.Param(k, v)
                                                  for k, v in params.items()])
        if inputs:
            log_inputs(self.store, self.run_id, list(inputs))

    def log_metrics(self, metrics: dict[str, float], step: int, flush: bool = False) -> None:
        mlflow = mlflow_module()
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

    def end(self, status: str = "FINISHED", reason: str | None = None,
            traceback_text: str | None = None) -> None:
        self.flush()
        if reason:
            self.store.set_tag(self.run_id, "failure_reason", reason[:5000])
        if traceback_text:  # a failed run's whole traceback, for `bench --debug`'s reader
            self.store.log_text(self.run_id, traceback_text, TRACEBACK_FILE)
        self.store.set_terminated(self.run_id, status)


def save_state(state: dict, path: Path) -> None:
    np.savez(path, **state)


def load_state(path) -> dict:
    """Arrays only: a file that would need pickle to load is refused, never executed."""
    try:
        with np.load(path, allow_pickle=False) as arrays:
            return {name: arrays[name] for name in arrays.files}
    except (zipfile.BadZipFile, EOFError, OSError) as err:  # truncated or not an .npz
        raise ValueError(f"unreadable ({type(err).__name__}: {err})") from None


def split_metrics(splits) -> dict[str, float]:
    """What this run's label percent and validation setting meant: labelled training
    models, training images and labelled validation images."""
    return {"labelled_models": splits.labelled.count, "train_images": splits.train.num_images,
            "val_images": splits.val.num_images}


def summary_metrics(result) -> dict[str, float]:
    # The restored best state's validation numbers get their own names: logged as val_*
    # they would add a second point at the last step of the validation curve.
    return {
        BEST_VAL_ACC30: result.val.acc30, BEST_VAL_MEDERR: result.val.mederr,
        ACC30.name: result.test.acc30, MEDERR.name: result.test.mederr,
        FLIP_SHARE.name: result.test.flip_share, ACC30_FOLDED.name: result.test.acc30_folded,
        **{f"test_{name}": value for name, value in result.test.selective.items()},
        "wall_s": result.wall_s, "train_images_per_s": result.train_images_per_s,
        "flops_per_step": result.flops_per_step, "train_flops": result.train_flops,
        "epochs": result.epochs, "steps": result.steps, "lr_cuts": result.lr_cuts,
        **result.method.run_metrics(), **result.diagnostics,
    }


@contextlib.contextmanager
def artifact_folder():
    with tempfile.TemporaryDirectory(prefix="viewbench-") as tmp:
        yield Path(tmp)

