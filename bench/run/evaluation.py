"""Scoring a method on a split: its camera positions for every image, Acc@30 and MedErr,
and for the test split the flip and selective-prediction numbers."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from bench import geometry
from bench.data import splits as splitting
from bench.run.sampling import as_float

EVAL_BATCH = 256


@dataclass
class Evaluation:
    acc30: float
    mederr: float
    errors: np.ndarray
    predicted: np.ndarray  # (N, 3) unit camera positions, aligned if unsupervised
    flip_share: float = math.nan  # % of errors above 150° (front/back flips); test only
    acc30_folded: float = math.nan  # Acc@30 with azimuth flips of 180° forgiven; test only
    selective: dict = field(default_factory=dict)  # geometry.selective_summary; test only

    def better_than(self, other: Evaluation | None) -> bool:
        return other is None or (self.acc30, -self.mederr) > (other.acc30, -other.mederr)


def predict_all(method, images: np.ndarray, uncertainty: bool = False):
    """Camera positions for every image; with ``uncertainty``, (positions, uncertainty)
    from the method's predict_with_uncertainty."""
    flat = images.reshape(-1, *images.shape[-3:])
    predict = method.predict_with_uncertainty if uncertainty else method.predict
    out = [predict(as_float(flat[i:i + EVAL_BATCH])) for i in range(0, len(flat), EVAL_BATCH)]
    if uncertainty:
        return (np.concatenate([o[0] for o in out]).astype(np.float64),
                np.concatenate([o[1] for o in out]).astype(np.float64))
    return np.concatenate(out).astype(np.float64)


def check_predictions(method, predicted: np.ndarray) -> None:
    """A camera position that is not finite, or the zero vector, has no direction to
    score: the method diverged or wrote no output. Its run fails, saying so, rather than
    finish with a NaN or a made-up error."""
    bad = ~np.isfinite(predicted).all(axis=-1) | np.all(predicted == 0, axis=-1)
    if bad.any():
        raise FloatingPointError(
            f"{method.name} predicted {int(bad.sum())} of {len(bad)} camera positions that "
            f"are not finite or are zero (the first for image {int(np.flatnonzero(bad)[0])})")


def evaluate(method, viewset: splitting.ViewSet, alignment: np.ndarray | None = None,
             flips: bool = False):
    """Acc@30 and MedErr of ``method`` on ``viewset``; with ``flips``, also the front/back
    flip numbers and, for a method with an uncertainty, the selective-prediction ones
    (only the final test evaluation needs them, not every validation one)."""
    sure = flips and method.has_uncertainty
    predicted = predict_all(method, viewset.images, uncertainty=sure)
    predicted, uncertainty = predicted if sure else (predicted, None)
    check_predictions(method, predicted)
    predicted /= np.maximum(np.linalg.norm(predicted, axis=-1, keepdims=True), geometry.EPS)
    if alignment is not None:
        predicted = predicted @ alignment.T
    truth = viewset.positions.reshape(-1, 3)
    errors = geometry.viewpoint_error_deg(truth, predicted)
    summary = geometry.summarize(errors)
    evaluation = Evaluation(summary["acc30"], summary["mederr"], errors, predicted)
    if flips:
        found = geometry.flip_summary(truth, predicted, errors)
        evaluation.flip_share, evaluation.acc30_folded = (found["flip_share"],
                                                          found["acc30_folded"])
    if sure:
        evaluation.selective = geometry.selective_summary(errors, uncertainty)
    return evaluation


def fit_alignment(method, viewset: splitting.ViewSet) -> np.ndarray:
    """Unsupervised mode only: the rotation that best maps predictions onto truth on the
    validation split (the learned frame is arbitrary)."""
    return geometry.align_rotation(predict_all(method, viewset.images),
                                   viewset.positions.reshape(-1, 3))
