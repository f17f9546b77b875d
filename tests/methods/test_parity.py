"""PyTorch <-> JAX parity for 'ours': same weights, same outputs, same step.

One tolerance, PARITY_ATOL, absolute, for every comparison. In float32 the networks
agree to ~1e-8 with running batch-norm statistics (evaluation mode). With batch
statistics (training mode) the two convolution libraries' rounding differences are
amplified by up to 1/sqrt(var + eps) per batch-norm layer, reaching ~1e-3 after ten
layers at batch 64; in float64 the same comparison agrees to ~1e-12, so that gap is
rounding, not a difference in the method. Training-mode outputs, the loss and one Adam
step are therefore compared in float64, against the same tolerance.
"""

import dataclasses

import numpy as np
import pytest

from bench.api import Batch, DataInfo, Labelled, Pairs
from bench.config import method_options, resolve
from bench.run.sampling import BatchSampler

PARITY_ATOL = 1e-5


def _close(a, b):
    np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=0, atol=PARITY_ATOL)


def make_pair(smoke_splits, double: bool, colour_offset: bool = True):
    import optax
    from flax import nnx

    from methods.ours_jax import OursJax
    from methods.ours_torch import Ours
    from tests.methods.convert import copy_ours

    cfg = resolve({"method": "ours", "profile": "smoke", "width": 4,
                   "method_options": (("colour_offset", colour_offset),)})
    options = method_options(Ours.Options, cfg)
    batch = BatchSampler(smoke_splits, 16, 0, needs=("pairs",)).next(0.5)
    data = DataInfo(labelled_images=30, unlabelled_images=70, image_size=32, seed=0)
    torch_method = Ours(cfg, options, data)
    jax_method = OursJax(cfg, options, dataclasses.replace(data, seed=1))  # overwritten below
    if double:
        torch_method.networks.double()
    copy_ours(torch_method, jax_method)
    jax_method.optimizer = nnx.Optimizer(jax_method.model, optax.adam(cfg.lr), wrt=nnx.Param)
    return torch_method, jax_method, batch


def _torch_outputs(torch_method, images, codes, dtype):
    import torch

    from bench.sdk.nets_torch import to_nchw

    x = to_nchw(images, "cpu").to(dtype)
    networks = torch_method.networks
    with torch.no_grad():
        return (networks.viewpoint(x).numpy(), networks.encoder(x).numpy(),
                networks.decoder(torch.from_numpy(codes).to(dtype)).permute(0, 2, 3, 1).numpy())


def _jax_outputs(jax_method, images, codes):
    model = jax_method.model
    return model.viewpoint(images), model.encoder(images), model.decoder(codes)


@pytest.mark.parametrize("colour_offset", [True, False])
def test_networks_agree_in_float32_with_running_statistics(smoke_splits, colour_offset):
    import torch

    torch_method, jax_method, batch = make_pair(smoke_splits, False, colour_offset)
    torch_method.networks.eval()
    jax_method.model.eval()
    codes = np.random.default_rng(0).normal(size=(16, 24)).astype(np.float32)
    for t, j in zip(_torch_outputs(torch_method, batch.pairs.source, codes, torch.float32),
                    _jax_outputs(jax_method, batch.pairs.source, codes), strict=True):
        _close(j, t)


@pytest.mark.slow  # float64 steps of both frameworks, compiled for a minute or more
def test_training_mode_loss_and_one_adam_step_agree_in_float64(smoke_splits):
    import jax
    import torch

    from bench.sdk import nets_jax
    from methods.ours_jax import ours_losses
    from tests.methods.convert import copy_ours

    with jax.enable_x64(True):
        torch_method, jax_method, batch = make_pair(smoke_splits, double=True)
        as64 = {"images": batch.labelled.images, "positions": batch.labelled.positions,
                "pair_source": batch.pairs.source, "pair_target": batch.pairs.target}
        as64 = {k: v.astype(np.float64) for k, v in as64.items()}
        # f_v's view of I' differs from the reconstruction target (as under --augment
        # light), so a method that mixed the two up would disagree with the other.
        as64["pair_target_input"] = 0.9 * as64["pair_target"] + 0.05
        batch64 = Batch(Labelled(as64["images"], as64["images"], as64["positions"]), 0.5,
                        pairs=Pairs(as64["pair_source"], as64["pair_source"],
                                    as64["pair_target_input"], as64["pair_target"]))
        torch_method.networks.train()
        jax_method.model.train()
        codes = np.random.default_rng(0).normal(size=(16, 24))
        for t, j in zip(_torch_outputs(torch_method, batch64.pairs.source, codes,
                                       torch.float64),
                        _jax_outputs(jax_method, batch64.pairs.source, codes), strict=True):
            _close(j, t)
        copy_ours(torch_method, jax_method)  # undo the running-statistics updates above

        t_losses = torch_method.losses(batch64)
        j_loss, j_parts = ours_losses(
            jax_method.model, *(as64[k] for k in ("images", "positions", "pair_source",
                                                 "pair_target_input", "pair_target")),
            torch_method.recon_weight, nets_jax.l2)
        _close(j_loss, t_losses["loss"].item())
        _close(j_parts["reconstruction"], t_losses["reconstruction"].item())
        _close(j_parts["supervised"], t_losses["supervised"].item())

        # One step from the same state: the torch method's own step, and the jitted JAX one.
        copy_ours(torch_method, jax_method)
        torch_method.train_step(batch64)
        jax_method.train_step(batch64)
        # Copy the stepped torch weights into a third model and compare every leaf,
        # parameters and running statistics, with the stepped JAX model.
        _, reference, _ = make_pair(smoke_splits, double=True)
        copy_ours(torch_method, reference)
        from flax import nnx

        stepped = nnx.to_flat_state(nnx.state(jax_method.model))
        expected = dict(nnx.to_flat_state(nnx.state(reference.model)))
        assert len(stepped) == len(expected) > 50
        moved = 0
        for path, leaf in stepped:
            _close(leaf[...], expected[path][...])
            moved += path[-1] == "kernel"
        assert moved > 20


def test_jax_and_torch_inits_share_distributions():
    """Same initialisation bounds: the spread of every layer's weights matches."""
    import torch
    from flax import nnx

    from bench.sdk import nets_jax, nets_torch

    torch.manual_seed(0)
    t_net = nets_torch.ConvEncoder(32, 8, 3)
    j_net = nets_jax.ConvEncoder(32, 8, 3, nnx.Rngs(0))
    t_convs = [m.weight for m in t_net.features if isinstance(m, torch.nn.Conv2d)]
    for t_w, layer in zip(t_convs, j_net.layers, strict=True):
        j_w = np.asarray(layer.conv.kernel[...])
        assert t_w.shape[0] == j_w.shape[-1]
        assert abs(t_w.detach().abs().max().item() - np.abs(j_w).max()) < 0.1 * np.abs(j_w).max()
        assert abs(t_w.detach().std().item() - j_w.std()) < 0.15 * j_w.std()


@pytest.mark.parametrize("stride", [1, 2])
@pytest.mark.parametrize("side", [32, 5])
def test_patch_convolution_equals_xla_convolution(stride, side):
    import jax.numpy as jnp
    from flax import nnx

    from bench.sdk import nets_jax

    settings = dict(strides=stride, padding=nets_jax.PAD, use_bias=True)
    reference = nnx.Conv(4, 6, (3, 3), rngs=nnx.Rngs(0), **settings)
    patches = nets_jax.PatchConv(4, 6, (3, 3), rngs=nnx.Rngs(1), **settings)
    patches.kernel.set_value(reference.kernel[...])
    patches.bias.set_value(reference.bias[...])
    x = jnp.asarray(np.random.default_rng(0).random((3, side, side, 4), dtype=np.float32))
    want = reference(x)
    assert patches(x).shape == want.shape  # odd sides included
    np.testing.assert_allclose(patches(x), want, rtol=1e-5, atol=1e-5)


def test_ssim_losses_agree_and_do_not_forgive_a_shifted_image():
    import jax.numpy as jnp
    import torch

    from bench.sdk import losses_torch, nets_jax

    rng = np.random.default_rng(0)
    target = rng.uniform(size=(4, 16, 16, 3)).astype(np.float32)  # NHWC, as JAX takes it
    shifted = np.roll(target, 2, axis=2)
    for reconstruction in (target, shifted):
        in_torch = losses_torch.ssim_loss(torch.from_numpy(reconstruction).permute(0, 3, 1, 2),
                                          torch.from_numpy(target).permute(0, 3, 1, 2))
        _close(in_torch.item(), nets_jax.ssim_loss(jnp.asarray(reconstruction),
                                                   jnp.asarray(target)))
    assert in_torch.item() > 0.5  # uniform noise moved two pixels: little structure left
