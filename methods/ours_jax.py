"""Ours in JAX/Flax (flax.nnx + optax): the same model, loss and outputs as ours_torch.

The model is one nnx module and the training step one jitted function over (model,
optimizer, batch), as in Flax's own examples; bench/sdk/jax_base.py holds that plumbing.
Networks and initialisation mirror the PyTorch ones so that weights can be copied across
(tests/test_parity.py). The perceptual loss is PyTorch-only: its VGG16 weights come as a
PyTorch file, and this method never imports torch.
"""

from __future__ import annotations

from dataclasses import dataclass

import jax.numpy as jnp
import numpy as np
from flax import nnx

from bench.sdk import check_ranges
from bench.sdk import nets_jax as nets
from bench.sdk.jax_base import JaxMethod
from methods.ours_options import OursOptions, recon_weight


class OursModel(nnx.Module):
    """f_v, f_e and f_d."""

    def __init__(self, image_size: int, width: int, points: int, rngs: nnx.Rngs,
                 dtype=None, colour_offset: bool = True):
        self.viewpoint = nets.ConvEncoder(image_size, width, 3, rngs, dtype)
        self.encoder = nets.ConvEncoder(image_size, width, 3 * points, rngs, dtype)
        self.decoder = nets.ConvDecoder(image_size, width, 3 * points, rngs, dtype,
                                        colour_offset)

    def reconstruct(self, source, camera_positions):
        code = self.encoder(source).reshape(source.shape[0], -1, 3)
        return self.decoder(nets.rotate_points(code, camera_positions)
                            .reshape(source.shape[0], -1))


def ours_losses(model, images, positions, source, target_input, target, weight, recon_fn):
    """The loss of methods/ours_torch.py: a shared f_v pass, then both terms."""
    predicted = model.viewpoint(jnp.concatenate([images, target_input]))
    n = images.shape[0]
    supervised = nets.position_loss(predicted[:n], positions) if n else jnp.zeros(())
    recon = recon_fn(model.reconstruct(source, predicted[n:]), target)
    return supervised + weight * recon, {"supervised": supervised, "reconstruction": recon}


@dataclass(frozen=True)
class OursJaxOptions(OursOptions):
    """The options of ours; the perceptual loss is PyTorch-only (its weights are a PyTorch
    file and this method never imports torch)."""

    def __post_init__(self):
        super().__post_init__()
        check_ranges(self, {"recon_loss": (
            lambda v: v in nets.RECON_LOSSES, f"one of {', '.join(nets.RECON_LOSSES)} (the "
            "perceptual loss is PyTorch-only: use --method ours)")})


class OursJax(JaxMethod):
    name = "ours_jax"
    learning_rate = 3e-3  # as ours (reports/archive/tuning.md)
    report_order = 21
    supports_unsupervised = True
    has_decoder = True
    needs = ("pairs",)
    Options = OursJaxOptions

    def build(self, data, rngs, dtype):
        self.recon_fn = nets.RECON_LOSSES[self.options.recon_loss]
        self.recon_weight = recon_weight(self.options.lam, data.labelled_images,
                                         data.unlabelled_images)
        self._decode = nnx.jit(lambda model, images, cams: model.reconstruct(images, cams))
        return OursModel(data.image_size, self.run.width, self.options.points, rngs, dtype,
                         self.options.colour_offset)

    def inputs(self, batch):
        pairs = batch.pairs
        return (batch.labelled.images, batch.labelled.positions, pairs.source,
                pairs.target_input, pairs.target, np.float32(self.recon_weight))

    def losses(self, model, *inputs):
        return ours_losses(model, *inputs, self.recon_fn)

    def predict_positions(self, model, images):
        return model.viewpoint(images)

    def run_metrics(self) -> dict[str, float]:
        return {"recon_weight": self.recon_weight}

    def decode(self, images: np.ndarray, positions: np.ndarray) -> np.ndarray:
        self.model.eval()
        return np.asarray(self._decode(self.model, images, np.asarray(positions, np.float32)))
