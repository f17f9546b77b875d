"""Batches for the runner: labelled images and pairs of views of one training model."""

from __future__ import annotations

import numpy as np

from bench import augment
from bench.api import Batch
from bench.data.splits import Splits


def as_float(images: np.ndarray) -> np.ndarray:
    return images.astype(np.float32) / 255.0


class BatchSampler:
    """Draws with replacement: labelled (model, view) images, and pairs (I, I') of two
    different views of one model from all training models, labelled or not. Under
    ``augment="light"`` every network input is perturbed (bench/augment.py) from a stream
    of its own, so the draws themselves are the same with and without it."""

    def __init__(self, splits: Splits, batch_size: int, seed: int, draw_pairs: bool = True,
                 augment: str = "none"):
        self.splits, self.batch_size = splits, batch_size
        self.draw_pairs = draw_pairs
        self.rng = np.random.default_rng([seed, 4])
        self.augment_rng = np.random.default_rng([seed, 5]) if augment == "light" else None

    def _input(self, images: np.ndarray) -> np.ndarray:
        return images if self.augment_rng is None else augment.perturb(images,
                                                                       self.augment_rng)

    def next(self, progress: float) -> Batch:
        train, rng, n = self.splits.train, self.rng, self.batch_size
        views = train.images.shape[1]
        if len(self.splits.labelled):
            models = self.splits.labelled[rng.integers(len(self.splits.labelled), size=n)]
            view = rng.integers(views, size=n)
            images = as_float(train.images[models, view])
            positions = train.positions[models, view].astype(np.float32)
        else:  # unsupervised mode
            images = np.zeros((0, *train.images.shape[2:]), np.float32)
            positions = np.zeros((0, 3), np.float32)
        if self.draw_pairs:
            models = rng.integers(train.num_models, size=n)
            first = rng.integers(views, size=n)
            second = (first + rng.integers(1, views, size=n)) % views  # always another view
            source, target = as_float(train.images[models, first]), as_float(
                train.images[models, second])
        else:
            source = target = np.zeros((0, *train.images.shape[2:]), np.float32)
        return Batch(self._input(images), positions, self._input(source), target, progress,
                     self._input(target))
