"""`bench score FILE.csv`: the harness metric for predictions made anywhere."""

from __future__ import annotations

import csv
import math

import numpy as np

from bench import geometry
from bench.errors import ConfigError

ANGLE_COLUMNS = ("pred_azimuth", "pred_elevation")
VECTOR_COLUMNS = ("pred_x", "pred_y", "pred_z")


def _column(rows, name, header_row=1) -> np.ndarray:
    values = []
    for line, row in enumerate(rows, start=header_row + 1):
        raw = row.get(name)
        try:
            value = float(raw)
        except (TypeError, ValueError):
            raise ConfigError(f"row {line}: column {name!r} is not a number: {raw!r}") from None
        if not math.isfinite(value):
            raise ConfigError(f"row {line}: column {name!r} is not finite: {raw!r}")
        values.append(value)
    return np.array(values)


def _elevations(rows, name) -> np.ndarray:
    values = _column(rows, name)
    outside = np.flatnonzero(np.abs(values) > 90)
    if outside.size:
        raise ConfigError(f"row {outside[0] + 2}: column {name!r} must be in [-90, 90], got "
                          f"{values[outside[0]]:g}")
    return values


def score_file(path: str) -> dict:
    try:
        with open(path, newline="") as handle:
            reader = csv.DictReader(handle)
            columns = set(reader.fieldnames or [])
            rows = list(reader)
    except OSError as err:
        raise ConfigError(f"cannot read {path}: {err.strerror}") from None
    except (csv.Error, UnicodeDecodeError) as err:
        raise ConfigError(f"{path} is not a readable CSV file: {err}") from None
    for required in ("gt_azimuth", "gt_elevation"):
        if required not in columns:
            raise ConfigError(f"{path}: missing column {required!r}")
    if not rows:
        raise ConfigError(f"{path}: no prediction rows")
    gt = geometry.camera_position(_column(rows, "gt_azimuth"), _elevations(rows, "gt_elevation"))
    gt_inplane = _column(rows, "gt_inplane") if "gt_inplane" in columns else None
    if all(c in columns for c in VECTOR_COLUMNS):
        pred = np.stack([_column(rows, c) for c in VECTOR_COLUMNS], axis=-1)
        zero = np.flatnonzero(np.linalg.norm(pred, axis=-1) == 0)
        if zero.size:
            raise ConfigError(f"row {zero[0] + 2}: predicted camera position is the zero vector")
    elif all(c in columns for c in ANGLE_COLUMNS):
        pred = geometry.camera_position(_column(rows, "pred_azimuth"),
                                        _elevations(rows, "pred_elevation"))
    else:
        raise ConfigError(f"{path}: needs columns {', '.join(ANGLE_COLUMNS)} or "
                          f"{', '.join(VECTOR_COLUMNS)}")
    pred_inplane = _column(rows, "pred_inplane") if "pred_inplane" in columns else None
    if gt_inplane is not None and pred_inplane is None:
        pred_inplane = np.zeros_like(gt_inplane)
    errors = geometry.viewpoint_error_deg(gt, pred, gt_inplane, pred_inplane)
    return geometry.summarize(errors)
