"""The one training loop: every method gets the same budget and stopping rule.

An *epoch* is one pass over the training images (labelled and unlabelled together) at the
profile's batch size, so a method that only uses labels sees as many steps as the rest.
Validation runs every ``eval_every`` steps and the stopping rule (bench/run/stopping.py)
is told each result: it keeps the best state (validation Acc@30, ties broken by MedErr),
cuts the learning rate on plateaus and ends training. Then the best state is restored and
the test split is scored exactly once. Method code never sees the test split.

How much validation data steers that is a setting (``--val-labels``: every validation
model, or only as many labelled images as the training set has, as a practitioner would);
``--select last`` removes the steering altogether: max_steps steps at the given learning
rate, and the last state is tested, so the effect of selection itself can be measured.
"""

from __future__ import annotations

import math
import random
import time
from dataclasses import dataclass, field

import numpy as np

from bench.api import DataInfo
from bench.config import RunConfig, method_options, validate
from bench.data import cache
from bench.data import spec as specs
from bench.data import splits as splitting
from bench.data.prepare import prepare_data
from bench.errors import ConfigError
from bench.metrics import VAL_ACC30, VAL_MEDERR
from bench.registry import METHODS
from bench.run.diagnostics import decoder_ratios
from bench.run.evaluation import Evaluation, evaluate, fit_alignment
from bench.run.learning_rate import lr_factor, scheduled
from bench.run.sampling import BatchSampler
from bench.run.stopping import CUT, STOP, StoppingRule
from bench.signals import training_steps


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
class RunResult:
    cfg: RunConfig
    method: object  # the trained method, in the state that was tested
    val: Evaluation
    test: Evaluation
    steps: int
    epochs: float
    stopped_by: str  # "early_stopping" or "step_cap"
    wall_s: float
    train_images_per_s: float
    flops_per_step: float
    aligned: bool  # unsupervised: predictions rotated onto the truth (fitted on val)
    lr_cuts: int = 0
    history: list = field(default_factory=list)
    diagnostics: dict = field(default_factory=dict)  # decoder ratios (bench/run/diagnostics.py)

    @property
    def train_flops(self) -> float:
        return self.flops_per_step * self.steps


def prepare(cfg: RunConfig, render_quiet: bool = False, before_render=None) -> Prepared:
    """Validate everything (once: here) and load the data; raises ConfigError before any
    training. ``before_render``: as prepare_data's."""
    validate(cfg)
    method_cls = METHODS.load(cfg.method)
    options = method_options(method_cls.Options, cfg)
    if cfg.device == "cuda" and not sees_a_gpu(method_cls.framework):
        raise ConfigError(f"--device cuda: {method_cls.framework} sees no CUDA device on this "
                          f"machine (use --device cpu, or auto)")
    check_unsupervised(method_cls, cfg)
    data = prepare_data(cfg, quiet=render_quiet, before_render=before_render)
    return Prepared(data.cfg, method_cls, options, data.spec, data.rendered, data.splits)


def check_unsupervised(method_cls, cfg: RunConfig) -> None:
    """A ConfigError for --labels 0 with a method that needs labels."""
    if cfg.labels == 0 and not method_cls.supports_unsupervised:
        raise ConfigError(f"--labels 0 (unsupervised) is not supported by {cfg.method}; "
                          f"use a percentage in (0, 100]")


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


def data_info(splits: splitting.Splits, seed: int) -> DataInfo:
    views, size = splits.train.images.shape[1:3]
    return DataInfo(labelled_images=splits.labelled.count * views,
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


def check_losses(losses: dict, step: int) -> None:
    bad = {k: v for k, v in losses.items() if not math.isfinite(v)}
    if bad:
        raise NonFiniteLoss(f"non-finite loss at step {step}: {bad}")


def train(prepared: Prepared, on_eval=None, on_step=None, progress: bool = True) -> RunResult:
    """Train ``prepared``'s method until the stopping rule ends it, then test it once."""
    from tqdm.auto import tqdm

    cfg, splits = prepared.cfg, prepared.splits
    random.seed(cfg.seed)  # torch and JAX are seeded by the method from the same seed
    np.random.seed(cfg.seed)
    method = prepared.build_method()
    sampler = sampler_for(method, splits, cfg)
    example = sampler.next(0.0)  # for counting FLOPs and images per step
    flops = method.flops_per_step(example)
    steps_per_epoch = math.ceil(splits.train.num_images / cfg.batch_size)
    rule, best_state, history = StoppingRule(cfg), None, []
    stopped_by, step, train_seconds = "step_cap", 0, 0.0
    started = time.perf_counter()
    bar = tqdm(total=cfg.max_steps, desc=f"{cfg.method} {cfg.category} {cfg.labels:g}%",
               unit="step", disable=not progress, mininterval=1.0)
    for step in training_steps(cfg.max_steps):
        if scheduled(cfg):
            method.set_learning_rate(rule.learning_rate * lr_factor(cfg, step))
        batch = sampler.next((step - 1) / cfg.max_steps)
        tick = time.perf_counter()
        losses = method.train_step(batch)
        train_seconds += time.perf_counter() - tick
        check_losses(losses, step)
        if on_step:
            on_step(step, losses)
        bar.update(1)
        if step % cfg.eval_every == 0 or step == cfg.max_steps:
            val = evaluate(method, splits.val, alignment_of(method, splits, cfg))
            history.append({"step": step, "epoch": step / steps_per_epoch, VAL_ACC30: val.acc30,
                            VAL_MEDERR: val.mederr, "lr": rule.learning_rate, **losses})
            if on_eval:
                on_eval(step, val, rule.learning_rate)
            bar.set_postfix(epoch=f"{step / steps_per_epoch:.1f}", loss=f"{losses['loss']:.4f}",
                            val_acc=f"{val.acc30:.1f}", val_err=f"{val.mederr:.1f}")
            decision = rule.observe(val)
            if decision.keep:
                best_state = method.state()
            if decision.action == CUT:
                method.set_learning_rate(rule.learning_rate)
            elif decision.action == STOP:
                stopped_by = "early_stopping"
                break
    bar.close()
    if cfg.select == "best":
        method.load_state(best_state)
    val, test, diagnostics = final_scores(method, splits, cfg)
    return RunResult(
        cfg=cfg, method=method, val=val, test=test, steps=step, epochs=step / steps_per_epoch,
        stopped_by=stopped_by, wall_s=time.perf_counter() - started,
        train_images_per_s=method.images_per_step(example) * step / max(train_seconds, 1e-9),
        flops_per_step=flops, aligned=cfg.labels == 0, lr_cuts=rule.cuts, history=history,
        diagnostics=diagnostics)


def alignment_of(method, splits: splitting.Splits, cfg: RunConfig) -> np.ndarray | None:
    """Unsupervised runs only: the rotation onto the truth, fitted on validation."""
    return fit_alignment(method, splits.val) if cfg.labels == 0 else None


def final_scores(method, splits: splitting.Splits, cfg: RunConfig):
    """The tested state's validation and test numbers (the only time test is touched),
    and its decoder's diagnostics."""
    alignment = alignment_of(method, splits, cfg)
    val = evaluate(method, splits.val, alignment)
    test = evaluate(method, splits.test, alignment, flips=True)
    diagnostics = decoder_ratios(method, splits.val, cfg.seed) if method.has_decoder else {}
    return val, test, diagnostics
