"""Every registered method, checked the same way (one step, gradients, learning)."""

import dataclasses

import numpy as np
import pytest

from bench.registry import METHODS
from tests.helpers import make_method


@pytest.mark.parametrize("name", METHODS.names())
def test_one_step_gives_a_finite_loss(name, smoke_splits):
    method, batch = make_method(name, smoke_splits)
    losses = method.train_step(batch)
    assert np.isfinite(losses["loss"]) and losses["loss"] > 0
    predicted = method.predict(batch.images)
    assert predicted.shape == (len(batch.images), 3) and np.isfinite(predicted).all()


@pytest.mark.parametrize("name", METHODS.names())
def test_every_parameter_gets_a_gradient(name, smoke_splits):
    method, batch = make_method(name, smoke_splits)
    norms = method.gradient_norms(batch)
    assert norms, "no parameters reported"
    dead = [k for k, v in norms.items() if not (np.isfinite(v) and v > 0)]
    assert not dead, f"parameters without gradient: {dead[:5]}"


@pytest.mark.parametrize("name", METHODS.names())
def test_a_few_steps_lower_the_loss_on_a_fixed_batch(name, smoke_splits):
    method, batch = make_method(name, smoke_splits, width=8, lr=3e-3)
    batch = dataclasses.replace(batch, progress=1.0)  # ramp-ups finished: a fixed objective
    losses = [method.train_step(batch)["loss"] for _ in range(25)]
    assert np.mean(losses[-5:]) < 0.7 * np.mean(losses[:3]), losses


@pytest.mark.parametrize("name", METHODS.names())
def test_set_learning_rate_takes_effect_on_the_next_step(name, smoke_splits):
    method, batch = make_method(name, smoke_splits)
    method.train_step(batch)
    method.set_learning_rate(0.0)
    before = method.trainable_arrays()
    assert before and all(isinstance(a, np.ndarray) for a in before)
    method.train_step(batch)
    after = method.trainable_arrays()
    assert all(np.array_equal(a, b) for a, b in zip(before, after, strict=True))
    method.set_learning_rate(1e-3)
    method.train_step(batch)
    moved = method.trainable_arrays()
    assert not all(np.array_equal(a, b) for a, b in zip(after, moved, strict=True))


@pytest.mark.parametrize("name", METHODS.names())
def test_state_round_trip_restores_predictions(name, smoke_splits):
    method, batch = make_method(name, smoke_splits)
    saved = method.state()
    assert saved and all(isinstance(v, np.ndarray) for v in saved.values())
    before = method.predict(batch.images)
    for _ in range(3):
        method.train_step(batch)
    assert not np.allclose(method.predict(batch.images), before)
    method.load_state(saved)
    np.testing.assert_allclose(method.predict(batch.images), before, rtol=1e-5, atol=1e-6)


@pytest.mark.parametrize("name", METHODS.names())
def test_flops_are_counted(name, smoke_splits):
    method, batch = make_method(name, smoke_splits)
    assert method.flops_per_step(batch) > 1e6


# --- Mean Teacher specifics -------------------------------------------------------------

def test_mean_teacher_consistency_is_nonzero_and_teacher_follows_the_ema(smoke_splits):
    import torch

    method, batch = make_method("mean_teacher", smoke_splits)
    teacher_before = [p.detach().clone() for p in method.networks.teacher.parameters()]
    losses = method.train_step(batch)
    assert losses["consistency"] > 0
    assert losses["loss"] > losses["supervised"]
    # step 1: alpha_eff = min(1 - 1/2, 0.99) = 0.5
    student = [p.detach() for p in method.networks.student.parameters()]
    teacher = method.networks.teacher.parameters()
    for before, s, t in zip(teacher_before, student, teacher, strict=True):
        torch.testing.assert_close(t, 0.5 * before + 0.5 * s)
    for _ in range(4):
        method.train_step(batch)
    assert method.ema_alpha() == pytest.approx(min(1 - 1 / 6, 0.99))
    differs = [not torch.allclose(s, t) for s, t in
               zip(method.networks.student.parameters(), method.networks.teacher.parameters(),
                   strict=True)]
    assert all(differs)


def test_mean_teacher_alpha_after_rampup(smoke_splits):
    method, batch = make_method("mean_teacher", smoke_splits)
    method.steps, method.last_progress = 10_000, 0.9
    assert method.ema_alpha() == pytest.approx(0.999)
    method.last_progress = 0.1
    assert method.ema_alpha() == pytest.approx(0.99)


def test_consistency_weight_ramp():
    from methods.mean_teacher import rampup_weight

    assert rampup_weight(0.0, 0.3) == pytest.approx(np.exp(-5))
    assert rampup_weight(0.15, 0.3) == pytest.approx(np.exp(-5 * 0.25))
    assert rampup_weight(0.5, 0.3) == 1.0


def test_perturbations_keep_images_close_but_not_equal(smoke_splits):
    import torch

    from methods.mean_teacher import MeanTeacherOptions, perturb
    from methods.nets_torch import to_nchw

    images = to_nchw(smoke_splits.train.images[:4, 0].astype(np.float32) / 255, "cpu")
    out = perturb(images, MeanTeacherOptions(), torch.Generator().manual_seed(0))
    assert out.shape == images.shape
    difference = (out - images).abs().mean().item()
    assert 0.005 < difference < 0.15
