"""The one training loop: every method gets the same budget and stopping rule.

An *epoch* is one pass over the training images (labelled and unlabelled together) at the
profile's batch size, so a method that only uses labels sees as many steps as the rest.
Validation runs every ``eval_every`` steps and the best state (validation Acc@30, ties
broken by MedErr) is kept. A *plateau* is ``patience`` evaluations in a row in which
validation Acc@30 has not risen more than ``min_delta`` points above its level at the last
reset; gains of a fraction of a point are noise on a validation split of a few hundred
images, and counting them as progress kept slowly creeping runs going to the step cap. A
plateau multiplies the learning rate by ``lr_drop_factor``; the plateau after the
``lr_drops``-th cut ends training (early stopping). Then the best state is restored and the
test split is scored exactly once. Method code never sees the test split.

How much validation data steers that is a setting (``--val-labels``: every validation
model, or only as many labelled images as the training set has, as a practitioner would);
``--select last`` removes the steering altogether: max_steps steps at the given learning
rate, and the last state is tested, so the effect of selection itself can be measured.
"""

from __future__ import annotations

import dataclasses
import math
import random
import time
from dataclasses import dataclass, field

import numpy as np

from bench import geometry
from bench.api import DataInfo
from bench.config import RunConfig, cache_dir, method_options, validate
from bench.data import cache
from bench.data import spec as specs
from bench.data import splits as splitting
from bench.errors import ConfigError
from bench.paths import check_writable_folder
from bench.registry import METHODS
from bench.run.diagnostics import decoder_ratios
from bench.run.sampling import BatchSampler, as_float
from bench.signals import training_steps

EVAL_BATCH = 256


class NonFiniteLoss(RuntimeError):
    pass


@dataclass
class Prepared:
    cfg: RunConfig
    method_cls: type
    options: object
    spec: specs.DatasetSpec
    rendered: cache.RenderedCategory
    splits: splitting.Splits

    def build_method(self):
        return self.method_cls(self.cfg, self.options, data_info(self.splits, self.cfg.seed))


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


@dataclass
class RunResult:
    cfg: RunConfig
    val: Evaluation
    test: Evaluation
    steps: int
    epochs: float
    stopped_by: str  # "early_stopping" or "step_cap"
    wall_s: float
    train_images_per_s: float
    flops_per_step: float
    aligned: bool
    lr_cuts: int = 0
    history: list = field(default_factory=list)
    diagnostics: dict = field(default_factory=dict)  # decoder ratios (bench/run/diagnostics.py)

    @property
    def train_flops(self) -> float:
        return self.flops_per_step * self.steps


def prepare(cfg: RunConfig, render_quiet: bool = False) -> Prepared:
    """Validate everything and load the data; raises ConfigError before any training."""
    validate(cfg)
    method_cls = METHODS.load(cfg.method)
    options = method_options(method_cls.Options, cfg)
    if cfg.device == "cuda" and not sees_a_gpu(method_cls.framework):
        raise ConfigError(f"--device cuda: {method_cls.framework} sees no CUDA device on this "
                          f"machine (use --device cpu, or auto)")
    if cfg.labels == 0 and not method_cls.supports_unsupervised:
        raise ConfigError(f"--labels 0 (unsupervised) is not supported by {cfg.method}; "
                          f"use a percentage in (0, 100]")
    spec = specs.load_spec(cfg.dataset)
    if cfg.category not in spec.categories:
        raise ConfigError(f"dataset {spec.name} has no category {cfg.category!r}; it has "
                          f"{', '.join(spec.categories)}")
    if cfg.views > spec.views:
        raise ConfigError(f"--views {cfg.views} exceeds the {spec.views} views per model of "
                          f"dataset {spec.name}")
    if cfg.views == 0:
        cfg = dataclasses.replace(cfg, views=spec.views)
    most = splitting.most_training_images(spec, cfg.category, cfg.views, cfg.truncate_to_views)
    if cfg.batch_size > most:  # checked again below, once unreadable models are dropped
        raise ConfigError(f"--batch-size {cfg.batch_size} exceeds the {most} training images "
                          "of this run")
    root = cache_dir(cfg)
    check_writable_folder(root, "the cache")
    cache.render_category(spec, root, cfg.category, cfg.workers, quiet=render_quiet)
    rendered = cache.load_category(spec, root, cfg.category)
    splits = splitting.make_splits(spec, rendered, cfg.labels, label_seed(cfg), cfg.views,
                                   cfg.truncate_to_views, cfg.val_labels, cfg.labelled_models)
    if cfg.batch_size > splits.train.num_images:  # a batch drawn many times over: no use
        raise ConfigError(f"--batch-size {cfg.batch_size} exceeds the "
                          f"{splits.train.num_images} training images of this run")
    return Prepared(cfg, method_cls, options, spec, rendered, splits)


def sees_a_gpu(framework: str) -> bool:
    """Whether a method's framework sees a GPU; a framework this file does not know is
    left to say so itself when the method is built."""
    if framework == "torch":
        import torch

        return torch.cuda.is_available()
    if framework == "jax":
        import jax

        return jax.default_backend() == "gpu"
    return True


def label_seed(cfg: RunConfig) -> int:
    """The seed that picks the labelled models: --label-seed, else --seed."""
    return cfg.seed if cfg.label_seed < 0 else cfg.label_seed


def data_info(splits: splitting.Splits, seed: int) -> DataInfo:
    views, size = splits.train.images.shape[1:3]
    return DataInfo(labelled_images=len(splits.labelled) * views,
                    unlabelled_images=len(splits.unlabelled) * views, image_size=size, seed=seed)


def build_method(cfg: RunConfig, splits: splitting.Splits, cls: type | None = None):
    """The method of ``cfg`` (or the class ``cls``, registered or not) with its options
    resolved, built for these splits."""
    cls = cls or METHODS.load(cfg.method)
    return cls(cfg, method_options(cls.Options, cfg), data_info(splits, cfg.seed))


def sampler_for(method, splits: splitting.Splits, cfg: RunConfig) -> BatchSampler:
    """The batches ``method`` asked for (its ``needs``), at this run's batch size."""
    return BatchSampler(splits, cfg.batch_size, cfg.seed, needs=method.needs,
                        augment=cfg.augment,
                        unlabelled_per_step=method.unlabelled_per_step(cfg.batch_size))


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


def train(prepared: Prepared, on_eval=None, on_step=None, progress: bool = True) -> RunResult:
    from tqdm.auto import tqdm

    cfg, splits = prepared.cfg, prepared.splits
    unsupervised = cfg.labels == 0
    random.seed(cfg.seed)  # torch and JAX are seeded by the method from the same seed
    np.random.seed(cfg.seed)
    method = prepared.build_method()
    sampler = sampler_for(method, splits, cfg)
    example = sampler.next(0.0)  # for counting FLOPs and images per step
    flops = method.flops_per_step(example)
    steps_per_epoch = math.ceil(splits.train.num_images / cfg.batch_size)
    best, best_state, bad, history = None, None, 0, []
    learning_rate, cuts, reference = cfg.lr, 0, -math.inf
    stopped_by, step, train_seconds = "step_cap", 0, 0.0
    started = time.perf_counter()
    bar = tqdm(total=cfg.max_steps, desc=f"{cfg.method} {cfg.category} {cfg.labels:g}%",
               unit="step", disable=not progress, mininterval=1.0)
    for step in training_steps(cfg.max_steps):
        batch = sampler.next((step - 1) / cfg.max_steps)
        tick = time.perf_counter()
        losses = method.train_step(batch)
        train_seconds += time.perf_counter() - tick
        bad_losses = {k: v for k, v in losses.items() if not math.isfinite(v)}
        if bad_losses:
            raise NonFiniteLoss(f"non-finite loss at step {step}: {bad_losses}")
        if on_step:
            on_step(step, losses)
        bar.update(1)
        if step % cfg.eval_every == 0 or step == cfg.max_steps:
            alignment = fit_alignment(method, splits.val) if unsupervised else None
            val = evaluate(method, splits.val, alignment)
            history.append({"step": step, "epoch": step / steps_per_epoch, "val_acc30": val.acc30,
                            "val_mederr": val.mederr, "lr": learning_rate, **losses})
            if on_eval:
                on_eval(step, val, learning_rate)
            bar.set_postfix(epoch=f"{step / steps_per_epoch:.1f}", loss=f"{losses['loss']:.4f}",
                            val_acc=f"{val.acc30:.1f}", val_err=f"{val.mederr:.1f}")
            if cfg.select == "last":
                continue  # a fixed-length run: validation is watched, never acted on
            if val.better_than(best):
                best, best_state = val, method.state()
            if val.acc30 > reference + cfg.min_delta:
                reference, bad = val.acc30, 0
            else:
                bad += 1
            if bad >= cfg.patience and cuts < cfg.lr_drops:
                cuts, bad = cuts + 1, 0
                learning_rate *= cfg.lr_drop_factor
                method.set_learning_rate(learning_rate)
            elif bad >= cfg.patience:
                stopped_by = "early_stopping"
                break
    bar.close()
    if cfg.select == "best":
        method.load_state(best_state)
    alignment = fit_alignment(method, splits.val) if unsupervised else None
    val = evaluate(method, splits.val, alignment)
    # the only time test is touched
    test = evaluate(method, splits.test, alignment, flips=True)
    diagnostics = decoder_ratios(method, splits.val, cfg.seed) if method.has_decoder else {}
    wall = time.perf_counter() - started
    images_per_step = method.images_per_step(example)
    result = RunResult(cfg, val, test, step, step / steps_per_epoch, stopped_by, wall,
                       images_per_step * step / max(train_seconds, 1e-9), flops,
                       unsupervised, cuts, history, diagnostics)
    result.method = method
    return result
