"""`bench score FILE.csv`: the harness metric for predictions made anywhere."""

from __future__ import annotations

import csv
import io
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
            if "_" in str(raw):  # float() reads "1_0" as 10, which no CSV writer means
                raise ValueError(raw)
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


# Far more rows than any test split here (a row is a few dozen bytes); the bound keeps a
# device such as /dev/zero or a runaway file from being read without end.
MAX_BYTES = 64 << 20


def score_file(path: str) -> dict:
    try:
        with open(path, newline="") as handle:
            text = handle.read(MAX_BYTES + 1)
    except OSError as err:
        raise ConfigError(f"cannot read {path}: {err.strerror}") from None
    except UnicodeDecodeError as err:
        raise ConfigError(f"{path} is not a readable CSV file: {err}") from None
    if len(text) > MAX_BYTES:
        raise ConfigError(f"{path} is larger than {MAX_BYTES >> 20} MiB; split it and score "
                          "each part")
    try:
        reader = csv.DictReader(io.StringIO(text, newline=""))
        header = reader.fieldnames or []
        rows = list(reader)
    except csv.Error as err:
        raise ConfigError(f"{path} is not a readable CSV file: {err}") from None
    repeated = sorted({name for name in header if header.count(name) > 1})
    if repeated:  # csv.DictReader would keep the last of them, silently
        raise ConfigError(f"{path}: column {repeated[0]!r} appears more than once in the header")
    columns = set(header)
    for required in ("gt_azimuth", "gt_elevation"):
        if required not in columns:
            raise ConfigError(f"{path}: missing column {required!r}")
    if not rows:
        raise ConfigError(f"{path}: no prediction rows")
    gt = geometry.camera_position(_column(rows, "gt_azimuth"), _elevations(rows, "gt_elevation"))
    gt_inplane = _column(rows, "gt_inplane") if "gt_inplane" in columns else None
    if all(c in columns for c in VECTOR_COLUMNS):
        pred = np.stack([_column(rows, c) for c in VECTOR_COLUMNS], axis=-1)
        zero = np.flatnonzero(np.all(pred == 0, axis=-1))
        if zero.size:
            raise ConfigError(f"row {zero[0] + 2}: predicted camera position is the zero vector")
        # only the direction counts: scaled by its largest entry first, so that squaring
        # in the norm cannot overflow (1e308 in each coordinate is a valid direction)
        pred = pred / np.abs(pred).max(axis=-1, keepdims=True)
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
