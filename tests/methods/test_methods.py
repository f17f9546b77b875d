"""Every registered method, checked the same way: bench.sdk.testing's contract, then learning."""

import dataclasses

import numpy as np
import pytest

from bench.registry import METHODS
from bench.sdk.testing import check_method
from tests.helpers import make_method

# The contract builds a method five times; each build of ours_jax compiles its XLA step
# anew (most of a minute in all), so make test leaves it to make test-all and CI.
SLOW_TO_BUILD = {"ours_jax"}


@pytest.mark.parametrize("name", [pytest.param(n, marks=pytest.mark.slow)
                                  if n in SLOW_TO_BUILD else n for n in METHODS.names()])
def test_every_method_meets_the_contract(name, smoke_splits):
    losses = check_method(METHODS.load(name), smoke_splits)
    assert losses["loss"] > 0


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
    method.step = method.options.rampup_steps - 1
    assert method.ema_alpha() == pytest.approx(0.99)
    method.step = 10_000  # past the ramp-up and the 1 - 1/(step + 1) warm-up
    assert method.ema_alpha() == pytest.approx(0.999)


def test_rampups_and_the_ema_warm_up():
    from bench.teacher import ema_rate, linear_rampup, sigmoid_rampup

    assert sigmoid_rampup(0, 500) == pytest.approx(np.exp(-5))
    assert sigmoid_rampup(250, 500) == pytest.approx(np.exp(-5 * 0.25))
    assert sigmoid_rampup(500, 500) == 1.0
    assert sigmoid_rampup(0, 0) == linear_rampup(0, 0) == 1.0  # no ramp-up
    assert linear_rampup(100, 400) == 0.25
    assert ema_rate(1, 0.99) == 0.5 and ema_rate(10_000, 0.99) == 0.99


def test_ema_copy_is_left_alone_by_the_optimiser_and_follows_the_student_buffers():
    import torch

    from bench.sdk.nets_torch import ConvEncoder
    from bench.sdk.torch_base import ema_copy, ema_update

    torch.manual_seed(0)
    student = ConvEncoder(32, 2, 3)
    teacher = ema_copy(student)
    assert not any(p.requires_grad for p in teacher.parameters())
    before = [p.clone() for p in teacher.parameters()]
    student(torch.rand(4, 3, 32, 32)).sum().backward()  # moves the running statistics
    with torch.no_grad():
        for p in student.parameters():
            p.add_(1.0)
    ema_update(teacher, student, 0.75)
    for b, s, t in zip(before, student.parameters(), teacher.parameters(), strict=True):
        torch.testing.assert_close(t, 0.75 * b + 0.25 * s)
    for s, t in zip(student.buffers(), teacher.buffers(), strict=True):
        assert torch.equal(s, t)
    assert not torch.equal(student.features[1].running_mean, torch.zeros(2))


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
    from bench.run.sampling import BatchSampler

    needs = ("unlabelled", "pairs")
    plain = BatchSampler(smoke_splits, 8, 0, needs).next(0.0)
    light = BatchSampler(smoke_splits, 8, 0, needs, augment="light").next(0.0)
    assert plain.pairs.target_input is plain.pairs.target
    assert plain.labelled.clean is plain.labelled.images
    np.testing.assert_array_equal(light.labelled.positions, plain.labelled.positions)
    # every clean field is the unperturbed image, under light too
    for part, clean, given in (("labelled", "clean", "images"),
                               ("unlabelled", "clean", "images"),
                               ("pairs", "source_clean", "source"), ("pairs", "target", "target")):
        np.testing.assert_array_equal(getattr(getattr(light, part), clean),
                                      getattr(getattr(plain, part), given))
    for part, name in (("labelled", "images"), ("unlabelled", "images"), ("pairs", "source"),
                       ("pairs", "target_input")):
        assert not np.allclose(getattr(getattr(light, part), name),
                               getattr(getattr(plain, part), name)), name
    assert np.abs(light.pairs.target_input - plain.pairs.target).mean() < 0.15


def test_a_batch_holds_only_the_parts_a_method_needs_and_the_draws_do_not_depend_on_them(
        smoke_splits):
    from bench.run.sampling import BatchSampler

    only = BatchSampler(smoke_splits, 8, 0, ("unlabelled",)).next(0.0)
    both = BatchSampler(smoke_splits, 8, 0, ("unlabelled", "pairs")).next(0.0)
    assert only.pairs is None and both.unlabelled is not None
    np.testing.assert_array_equal(only.unlabelled.images, both.unlabelled.images)
    np.testing.assert_array_equal(both.pairs.source, both.unlabelled.images)
    assert not np.allclose(both.pairs.target, both.pairs.source)  # another view
    bare = BatchSampler(smoke_splits, 8, 0)
    first = bare.next(0.0)
    assert first.unlabelled is None and first.pairs is None
    wide = BatchSampler(smoke_splits, 8, 0, ("unlabelled",), unlabelled_per_step=24)
    assert wide.next(0.0).unlabelled.images.shape[0] == 24
    with pytest.raises(ValueError, match="unknown batch parts"):
        BatchSampler(smoke_splits, 8, 0, ("everything",))


# --- the contract kit itself ------------------------------------------------------------

class _DrawsOutsideItsStreams:
    """A regression whose loss draws from numpy's global generator: calling losses()
    again (gradient norms, FLOPs) changes what training does next."""

    def losses(self, batch):
        import torch

        losses = super().losses(batch)
        noise = float(np.random.normal())
        return {**losses, "loss": losses["loss"] * (1 + 0.1 * torch.tensor(noise) ** 2)}


class _DeadParameter:
    """A regression with a network the loss never reaches."""

    def build(self, data):
        from bench.sdk import nets_torch as nets

        return {**super().build(data), "unused": nets.ConvEncoder(data.image_size, 4, 3)}


def test_the_contract_kit_renders_its_own_smoke_data_when_given_none(smoke_car):
    from methods.regression import Regression

    assert np.isfinite(check_method(Regression)["loss"])  # smoke_car: already in the cache


class _LateOption:
    """Reads a perturbation's name from a plain text option, so a bad one fails at step 1."""

    @dataclasses.dataclass(frozen=True)
    class Options:
        view: str = "weak"

    def losses(self, batch):
        self.perturb(batch.labelled.clean, self.options.view)
        return super().losses(batch)


class _AscendsItsLoss:
    """Reports its loss but follows the gradient of its negative (a sign error)."""

    def losses(self, batch):
        losses = super().losses(batch)
        return {**losses, "loss": 2 * losses["loss"].detach() - losses["loss"]}


@pytest.mark.parametrize("flaw,message", [
    (_DrawsOutsideItsStreams, "called again"), (_DeadParameter, "without a gradient"),
    (_LateOption, "accepted when the options were built"),
    (_AscendsItsLoss, "did not lower its loss")])
def test_the_contract_kit_catches_a_broken_method(flaw, message, smoke_splits):
    from methods.regression import Regression

    broken = type("Broken", (flaw, Regression), {"name": "broken"})
    with pytest.raises(AssertionError, match=message):
        check_method(broken, smoke_splits)


# --- FixMatch specifics -----------------------------------------------------------------

@pytest.mark.parametrize("tau,kept", [(180.0, 1.0), (1e-6, 0.0)])
def test_fixmatch_trains_only_on_images_whose_two_weak_views_agree(tau, kept, smoke_splits):
    method, batch = make_method("fixmatch", smoke_splits, method_options=(("tau", tau),))
    assert len(batch.unlabelled.clean) == len(batch.labelled.images)  # ratio 1
    losses = method.losses(batch)
    assert losses["mask_rate"].item() == kept
    assert (losses["unlabelled"].item() > 0) == bool(kept)


def test_fixmatch_ratio_sets_the_unlabelled_batch_and_bad_options_are_refused(smoke_splits):
    from bench.errors import ConfigError

    _, batch = make_method("fixmatch", smoke_splits, method_options=(("ratio", 3),))
    assert len(batch.unlabelled.images) == 3 * len(batch.labelled.images)
    with pytest.raises(ConfigError, match="tau"):
        make_method("fixmatch", smoke_splits, method_options=(("tau", 0.0),))


# --- FisherMatch specifics --------------------------------------------------------------

@pytest.mark.parametrize("threshold,kept", [(1.0, 1.0), (-1e9, 0.0)])
def test_fishermatch_keeps_the_teachers_distributions_below_its_entropy_threshold(
        threshold, kept, smoke_splits):
    # entropies relative to the uniform distribution are at most 0: 1 keeps every image
    method, batch = make_method("fishermatch", smoke_splits,
                                method_options=(("threshold", threshold),))
    losses = method.losses(batch)
    assert losses["mask_rate"].item() == kept
    assert (losses["unlabelled"].item() != 0) == bool(kept)


def test_fishermatch_predicts_unit_positions_and_an_entropy_in_one_pass(smoke_splits):
    method, batch = make_method("fishermatch", smoke_splits)
    images = smoke_splits.test.images[:, :2].reshape(-1, *smoke_splits.test.images.shape[2:])
    images = images[:5].astype(np.float32) / 255
    positions, entropy = method.predict_with_uncertainty(images)
    assert positions.shape == (5, 3) and entropy.shape == (5,)
    np.testing.assert_allclose(np.linalg.norm(positions, axis=1), 1.0, atol=1e-5)
    np.testing.assert_allclose(method.predict(images), positions, atol=1e-6)
    assert np.isfinite(entropy).all() and (entropy <= 1e-6).all()


def test_the_strong_perturbation_cuts_out_a_square_and_stays_in_range(smoke_splits):
    from bench.augment import NAMED, cut_out, perturb

    images = smoke_splits.train.images[:6, 0].astype(np.float32) / 255
    strong = perturb(images, np.random.default_rng(0), NAMED["strong"])
    assert strong.shape == images.shape and 0 <= strong.min() and strong.max() <= 1
    assert np.abs(strong - images).mean() > np.abs(
        perturb(images, np.random.default_rng(0), NAMED["weak"]) - images).mean()
    square = cut_out(np.zeros((1, 10, 10, 3), np.float32), 0.4, np.random.default_rng(1))
    grey = (square[0, ..., 0] == 0.5)
    assert 0 < grey.sum() <= 16 and grey.any(axis=0).sum() <= 4  # at most a 4x4 square
