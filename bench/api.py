"""The method contract: what the runner gives a method and what it asks of it.

A method owns its networks, its losses and its optimiser; the runner (bench/run/loop.py)
owns the loop, evaluation, early stopping and tracking. Methods import this module (and
bench.augment for the perturbations, bench.config for settings); the core never imports a
method, it only loads one by name through bench.registry.

A training step is handed a :class:`Batch` of up to three parts, named for their role:

- ``labelled``: labelled images with their camera positions (always given; empty in
  unsupervised mode);
- ``unlabelled``: images of training models drawn *without* their labels, from every
  training model, the labelled ones included (a method asks for it in ``needs``);
- ``pairs``: for each unlabelled image, another view of the same model (``needs``).

Under ``--augment light`` every network input (``images``, ``source``, ``target_input``)
is perturbed by the shared, viewpoint-preserving perturbation (bench/augment.py), and
each part also carries its clean copy (``clean``, ``source_clean``, ``target``), so a
method that perturbs images itself starts from the clean ones and never perturbs twice.
Without augmentation a clean field is the very same array as its input field.
"""

from __future__ import annotations

import contextlib
from dataclasses import dataclass

import numpy as np

from bench import augment

# Every random stream of a run is numpy's default_rng([seed, STREAM]), one id per user, so
# no two of them ever share draws. Datasets and splits draw from [seed, category, 1-4]
# (bench/data/): seed lists of another length, so other streams again.
STREAMS = {
    "sampler": 4,  # which labelled and unlabelled images each step draws
    "augment": 5,  # the shared --augment perturbation of network inputs
    "method_perturb": 6,  # Method.perturb: a method's own perturbations
    "diagnostics": 14,  # the decoder diagnostics' pairs (bench/run/diagnostics.py)
    "method": 15,  # Method.rng: any other random draw a method makes
}
NEEDS = ("unlabelled", "pairs")  # the optional parts of a Batch


def stream(seed: int, name: str) -> np.random.Generator:
    """The random stream ``name`` of STREAMS for a run seeded with ``seed``."""
    return np.random.default_rng([seed, STREAMS[name]])


@dataclass(frozen=True)
class Labelled:
    images: np.ndarray  # (B, H, W, 3) float32 in [0, 1]; perturbed under --augment light
    clean: np.ndarray  # the same images, unperturbed
    positions: np.ndarray  # (B, 3) their camera positions on the unit sphere


@dataclass(frozen=True)
class Unlabelled:
    images: np.ndarray  # (U, H, W, 3) views of training models, labels withheld; perturbed
    clean: np.ndarray  # the same images, unperturbed


@dataclass(frozen=True)
class Pairs:
    source: np.ndarray  # (U, H, W, 3) I: the unlabelled images, as network inputs
    source_clean: np.ndarray  # I unperturbed
    target_input: np.ndarray  # I': another view of the same model, as a network input
    target: np.ndarray  # I' unperturbed: what a reconstruction is compared with


@dataclass(frozen=True)
class Batch:
    """One training step's data. A part a method did not ask for (``needs``) is None."""

    labelled: Labelled
    progress: float  # share of the step budget done, in [0, 1]
    unlabelled: Unlabelled | None = None
    pairs: Pairs | None = None


@dataclass(frozen=True)
class DataInfo:
    """What a method is told about its training data when it is built."""

    labelled_images: int  # |T|: labelled training images
    unlabelled_images: int  # |U|: unlabelled training images
    image_size: int  # images are image_size x image_size x 3
    seed: int  # seeds the method's own random numbers (weights, perturbations)


def check_ranges(options, ranges: dict) -> None:
    """For a method's Options.__post_init__: each named option in its range, else a
    ConfigError naming it (which the user gets as one line and exit 2 before a run
    starts). ``ranges``: option name -> (predicate, what it must be), as bench.config's
    RANGES; NaN fails every comparison, so it is refused too."""
    from bench.errors import ConfigError

    for name, (ok, wanted) in ranges.items():
        value = getattr(options, name)
        if not ok(value):
            raise ConfigError(f"{name} must be {wanted}, got {value!r}")


@dataclass(frozen=True)
class NoOptions:
    """This method has no hyperparameters of its own."""


class Method:
    """Subclass this (or bench.sdk.torch_base.TorchMethod, bench.sdk.jax_base.JaxMethod;
    a method imports all of these from bench.sdk) and declare an entry point.

    ``run`` is the resolved bench.config.RunConfig (shared settings: width, lr, device,
    threads, cache_dir); ``options`` an instance of ``Options``, the method's own
    hyperparameters (``--set name=value``); ``data`` the DataInfo of this run.

    What the base gives every method:

    - ``self.rng``: a random stream of its own (STREAMS["method"]);
    - ``self.perturb(images, how)``: the shared viewpoint-preserving perturbations,
      ``"weak"`` or ``"strong"`` (bench.augment) or any ``augment.Perturbation``, from a
      stream of their own;
    - ``self.step``: optimiser steps taken so far (the framework bases count them: it is
      the index of the step being computed inside ``losses`` and one more in
      ``after_step``).

    ``losses`` (in the framework bases) may be called more than once for one batch: the
    runner and the tests also call it to count FLOPs and gradient norms. The bases save and
    restore the method's random streams around those calls, so a draw inside ``losses`` is
    fine; any other state it changes (a counter, a cache) would be changed twice.
    """

    name = "base"
    framework = "numpy"
    needs: tuple[str, ...] = ()  # the optional parts of a Batch it uses (NEEDS)
    supports_unsupervised = False  # whether --labels 0 makes sense
    report_order = 50  # where reports put it: baselines lowest, as the paper orders them
    # Adam's learning rate where neither --lr nor a config file sets one; None: RunConfig's
    # default. A method tuned to another one cites the report that chose it.
    learning_rate: float | None = None
    Options: type = NoOptions

    def __init__(self, run, options, data: DataInfo):
        self.run, self.options, self.data = run, options, data
        self.rng = stream(data.seed, "method")
        self.perturb_rng = stream(data.seed, "method_perturb")
        self.step = 0

    def perturb(self, images: np.ndarray, how: str | augment.Perturbation = "weak"
                ) -> np.ndarray:
        """Independently perturbed copies of float32 NHWC images in [0, 1]."""
        return augment.perturb(images, self.perturb_rng, augment.named(how))

    def unlabelled_per_step(self, batch_size: int) -> int:
        """How many unlabelled images (and pairs) a step draws, given the labelled count."""
        return batch_size

    @contextlib.contextmanager
    def streams_kept(self):
        """Run ``losses`` outside training: its random draws and the step count are put
        back afterwards, so counting FLOPs or gradients does not change training."""
        saved = (self.rng.bit_generator.state, self.perturb_rng.bit_generator.state,
                 self.step)
        try:
            yield
        finally:
            self.rng.bit_generator.state, self.perturb_rng.bit_generator.state = saved[:2]
            self.step = saved[2]

    def train_step(self, batch: Batch) -> dict[str, float]:
        """One optimiser step; returns the loss terms, "loss" being the one minimised.
        Other entries are logged as they are (e.g. "mask_rate"); all must be floats."""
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
        """Input images one step consumes (for training images/s): every part it asked
        for, a pair counting its target once more."""
        count = len(batch.labelled.images)
        if batch.unlabelled is not None:
            count += len(batch.unlabelled.images)
        if batch.pairs is not None:
            count += len(batch.pairs.target) + (0 if batch.unlabelled is not None
                                                else len(batch.pairs.source))
        return count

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

    has_uncertainty = False  # True: predict_with_uncertainty() says how sure it is

    def predict_with_uncertainty(self, images: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``predict``'s camera positions (N, 3) and, from the same forward pass, an
        uncertainty (N,) for each image, lower meaning surer (an entropy, say): the runner
        scores how well it ranks the method's own errors. Only methods with
        ``has_uncertainty`` implement it."""
        raise NotImplementedError

    has_decoder = False  # True: decode() renders an image's embedding from a camera

    def decode(self, images: np.ndarray, positions: np.ndarray) -> np.ndarray:
        """Image i's embedding decoded as seen from camera position i: (N, H, W, 3) in
        [0, 1], in evaluation mode. Only methods with ``has_decoder`` implement it."""
        raise NotImplementedError
