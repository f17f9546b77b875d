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


def test_mean_teacher_ramps_up_over_steps_not_over_the_step_cap(smoke_splits):
    method, batch = make_method("mean_teacher", smoke_splits, max_steps=100_000,
                                method_options=(("ema", 0.999),))
    method.steps = method.options.rampup_steps - 1
    assert method.ema_alpha() == pytest.approx(0.99)
    method.steps = 10_000  # past the ramp-up and the 1 - 1/(step + 1) warm-up
    assert method.ema_alpha() == pytest.approx(0.999)


def test_consistency_weight_ramp():
    from methods.mean_teacher import rampup_weight

    assert rampup_weight(0, 500) == pytest.approx(np.exp(-5))
    assert rampup_weight(250, 500) == pytest.approx(np.exp(-5 * 0.25))
    assert rampup_weight(500, 500) == 1.0
    assert rampup_weight(0, 0) == 1.0  # no ramp-up


def test_perturbations_keep_images_close_keep_the_silhouette_and_differ_per_draw(
        smoke_splits):
    from bench.augment import perturb, zoom

    images = smoke_splits.train.images[:4, 0].astype(np.float32) / 255
    rng = np.random.default_rng(0)
    first, second = perturb(images, rng), perturb(images, rng)
    assert first.shape == images.shape and first.dtype == np.float32
    assert 0.005 < np.abs(first - images).mean() < 0.15
    assert np.abs(first - second).mean() > 0.005
    assert 0 <= first.min() and first.max() <= 1
    assert np.allclose(zoom(images, np.ones(4)), images)  # scale 1 is the identity
    # Zooming in by 2 about the centre: the output's middle pixel pair spans the input's.
    ramp = np.tile(np.arange(8.0)[None, :, None], (8, 1, 3))[None]
    assert np.allclose(zoom(ramp, np.array([0.5]))[0, 0, :, 0],
                       3.5 + 0.5 * (np.arange(8) - 3.5))


def test_augment_light_perturbs_network_inputs_but_never_the_reconstruction_target(
        smoke_splits):
    from bench.sampling import BatchSampler

    plain = BatchSampler(smoke_splits, 8, 0).next(0.0)
    light = BatchSampler(smoke_splits, 8, 0, augment="light").next(0.0)
    assert plain.pair_target_input is plain.pair_target
    np.testing.assert_array_equal(light.positions, plain.positions)  # same draws
    np.testing.assert_array_equal(light.pair_target, plain.pair_target)  # clean target
    for name in ("images", "pair_source", "pair_target_input"):
        assert not np.allclose(getattr(light, name), getattr(plain, name)), name
    assert np.abs(light.pair_target_input - plain.pair_target).mean() < 0.15
