"""Batches for the runner: labelled images, unlabelled images and pairs of views."""

from __future__ import annotations

import numpy as np

from bench import augment
from bench.api import NEEDS, Batch, Labelled, Pairs, Unlabelled, stream
from bench.data.splits import Splits


def as_float(images: np.ndarray) -> np.ndarray:
    return images.astype(np.float32) / 255.0


class BatchSampler:
    """Draws with replacement, from the stream "sampler" of bench.api.STREAMS: labelled
    (model, view) images; then, for a method that needs unlabelled images or pairs, views
    of any training model (labelled or not) without their labels, and for each another
    view of the same model. Only the parts in ``needs`` are built; the draws are the same
    whether a method needs unlabelled images, pairs or both (at one unlabelled count), so
    such methods with one seed see the same images step by step. A method that needs
    neither draws the labelled images alone, as regression always has. Under
    ``augment="light"`` every network input is perturbed from the stream "augment", in a
    fixed order (labelled, unlabelled, pair target), so the draws themselves are the same
    with and without it."""

    def __init__(self, splits: Splits, batch_size: int, seed: int, needs=(),
                 augment: str = "none", unlabelled_per_step: int | None = None):
        unknown = set(needs) - set(NEEDS)
        if unknown:
            raise ValueError(f"unknown batch parts {sorted(unknown)}; known: {NEEDS}")
        self.splits, self.batch_size, self.needs = splits, batch_size, frozenset(needs)
        self.unlabelled_count = unlabelled_per_step or batch_size
        self.rng = stream(seed, "sampler")
        self.augment_rng = stream(seed, "augment") if augment == "light" else None

    def _input(self, images: np.ndarray) -> np.ndarray:
        return images if self.augment_rng is None else augment.perturb(images,
                                                                       self.augment_rng)

    def next(self, progress: float) -> Batch:
        train, rng, n = self.splits.train, self.rng, self.batch_size
        views = train.images.shape[1]
        labelled = self.splits.labelled.indices
        if len(labelled):
            models = labelled[rng.integers(len(labelled), size=n)]
            view = rng.integers(views, size=n)
            images = as_float(train.images[models, view])
            positions = train.positions[models, view].astype(np.float32)
        else:  # unsupervised mode
            images = np.zeros((0, *train.images.shape[2:]), np.float32)
            positions = np.zeros((0, 3), np.float32)
        labelled = Labelled(self._input(images), images, positions)
        if not self.needs:
            return Batch(labelled, progress)
        count = self.unlabelled_count
        models = rng.integers(train.num_models, size=count)
        first = rng.integers(views, size=count)
        second = (first + rng.integers(1, views, size=count)) % views  # always another view
        clean = as_float(train.images[models, first])
        unlabelled = Unlabelled(self._input(clean), clean)
        pairs = None
        if "pairs" in self.needs:
            target = as_float(train.images[models, second])
            pairs = Pairs(unlabelled.images, clean, self._input(target), target)
        return Batch(labelled, progress,
                     unlabelled if "unlabelled" in self.needs else None, pairs)
