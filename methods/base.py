"""The method contract: a method owns its networks, optimiser and one training step.

The runner owns everything else (the loop, evaluation, early stopping, tracking). Batches
arrive as numpy arrays; a method converts them to its framework once per step.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np


@dataclass(frozen=True)
class Batch:
    """One training step's data. Images are float32 NHWC in [0, 1]."""

    images: np.ndarray  # (B, H, W, 3) labelled images (B = 0 in unsupervised mode)
    positions: np.ndarray  # (B, 3) their camera positions
    pair_source: np.ndarray  # (P, H, W, 3) I: a view of a training model, labelled or not
    pair_target: np.ndarray  # (P, H, W, 3) I': another view of the same model
    recon_weight: float  # weight of the per-batch mean reconstruction loss (see config)
    progress: float  # share of the step budget done, in [0, 1], for ramp-ups


@dataclass(frozen=True)
class NoOptions:
    """This method has no hyperparameters of its own."""


class Method:
    name = "base"
    framework = "numpy"
    uses_pairs = True  # whether the runner should draw pair batches for it
    supports_unsupervised = False  # whether --labels 0 makes sense
    Config = NoOptions

    def __init__(self, run, options):
        self.run = run  # the resolved bench.config.RunConfig
        self.options = options

    def init(self, example: Batch, seed: int) -> None:
        raise NotImplementedError

    def train_step(self, batch: Batch) -> dict[str, float]:
        raise NotImplementedError

    def set_learning_rate(self, learning_rate: float) -> None:
        """Use this learning rate from the next step on (the runner cuts it on plateaus)."""
        raise NotImplementedError

    def predict(self, images: np.ndarray) -> np.ndarray:
        """Camera positions (N, 3) for images (N, H, W, 3); need not be unit length."""
        raise NotImplementedError

    def state(self) -> Any:
        raise NotImplementedError

    def load_state(self, state: Any) -> None:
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

    def synthesize(self, images: np.ndarray, positions: np.ndarray) -> np.ndarray | None:
        """Decode each image's embedding at each camera position: (N, K, H, W, 3).

        Only methods with a decoder implement it; others return None.
        """
        return None
