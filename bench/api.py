"""The method contract: what the runner gives a method and what it asks of it.

A method owns its networks, its losses and its optimiser; the runner (bench/runner.py)
owns the loop, evaluation, early stopping and tracking. Methods import this module; the
core never imports a method, it only loads one by name through bench.registry.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Batch:
    """One training step's data, as numpy arrays. Images are float32 NHWC in [0, 1]."""

    images: np.ndarray  # (B, H, W, 3) labelled images (B = 0 in unsupervised mode)
    positions: np.ndarray  # (B, 3) their camera positions on the unit sphere
    pair_source: np.ndarray  # (P, H, W, 3) I: a view of a training model, labelled or not
    pair_target: np.ndarray  # (P, H, W, 3) I': another view of the same model, clean
    progress: float  # share of the step budget done, in [0, 1]
    # I' as a network's input: perturbed under --augment light, else pair_target itself.
    # A reconstruction target is always the clean pair_target.
    pair_target_input: np.ndarray | None = None

    def __post_init__(self):
        if self.pair_target_input is None:
            object.__setattr__(self, "pair_target_input", self.pair_target)


@dataclass(frozen=True)
class DataInfo:
    """What a method is told about its training data when it is built."""

    labelled_images: int  # |T|: labelled training images
    unlabelled_images: int  # |U|: unlabelled training images
    image_size: int  # images are image_size x image_size x 3
    seed: int  # seeds the method's own random numbers (weights, perturbations)


@dataclass(frozen=True)
class NoOptions:
    """This method has no hyperparameters of its own."""


class Method:
    """Subclass this (or methods.torch_base.TorchMethod) and declare an entry point.

    ``run`` is the resolved bench.config.RunConfig (shared settings: width, lr, device,
    threads, cache_dir); ``options`` an instance of ``Options``, the method's own
    hyperparameters (``--set name=value``); ``data`` the DataInfo of this run.
    """

    name = "base"
    framework = "numpy"
    uses_pairs = True  # whether the runner should draw pair batches for it
    supports_unsupervised = False  # whether --labels 0 makes sense
    report_order = 50  # where reports put it (baselines lowest, as the paper orders them)
    Options: type = NoOptions

    def __init__(self, run, options, data: DataInfo):
        self.run, self.options, self.data = run, options, data

    def train_step(self, batch: Batch) -> dict[str, float]:
        """One optimiser step; returns the loss terms, "loss" being the one minimised."""
        raise NotImplementedError

    def set_learning_rate(self, learning_rate: float) -> None:
        """Use this learning rate from the next step on (the runner cuts it on plateaus)."""
        raise NotImplementedError

    def predict(self, images: np.ndarray) -> np.ndarray:
        """Camera positions (N, 3) for images (N, H, W, 3); need not be unit length."""
        raise NotImplementedError

    def state(self) -> dict[str, np.ndarray]:
        """Every array needed to restore the model, by name (saved without pickle)."""
        raise NotImplementedError

    def load_state(self, state: dict[str, np.ndarray]) -> None:
        raise NotImplementedError

    def trainable_arrays(self) -> list[np.ndarray]:
        """Copies of the arrays the optimiser updates, in a fixed order."""
        raise NotImplementedError

    def gradient_norms(self, batch: Batch) -> dict[str, float]:
        """Norm of the loss gradient for every trainable parameter (no update is made)."""
        raise NotImplementedError

    def images_per_step(self, batch: Batch) -> int:
        """Input images one step consumes (for training images/s)."""
        return len(batch.images) + len(batch.pair_source) + len(batch.pair_target)

    def flops_per_step(self, batch: Batch) -> float:
        """Training FLOPs of one step on a batch like this one (forward and backward)."""
        return float("nan")

    def run_metrics(self) -> dict[str, float]:
        """Constants of this run worth logging once (e.g. a loss weight it derived)."""
        return {}

    def numerics(self) -> dict[str, str]:
        """What changes this run's numbers beyond its config: threads actually used,
        compile mode, precision, the CPU kernels the framework chose (logged as tags)."""
        return {}

    has_decoder = False  # True: decode() renders an image's embedding from a camera

    def decode(self, images: np.ndarray, positions: np.ndarray) -> np.ndarray:
        """Image i's embedding decoded as seen from camera position i: (N, H, W, 3) in
        [0, 1], in evaluation mode. Only methods with ``has_decoder`` implement it."""
        raise NotImplementedError
