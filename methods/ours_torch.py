"""Ours (Mariotti & Bilen 2020): viewpoint learning through geometry-aware generation.

f_e encodes image I into k points in 3D (a canonical, viewpoint-free shape code); f_v
predicts the camera position of the other view I'; the points are turned into that
camera's frame with R(f_v(I'))ᵀ and f_d decodes them into I'. The reconstruction error
reaches f_v without labels; labelled images add ||f_v(I) - v||².

Loss per step: mean_labelled ||f_v(I) - v||² + w * mean_pairs recon(f_d(...), I'), where
w is the per-batch form of the paper's λ (methods/ours_options.py).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from bench.sdk import losses_torch
from bench.sdk import nets_torch as nets
from bench.sdk.torch_base import TorchMethod
from methods.ours_options import OursOptions, recon_weight


@dataclass(frozen=True)
class OursTorchOptions(OursOptions):
    """The options of ours; the perceptual loss's weights file is checked here, when the
    options are made, so a missing or wrong file refuses the run before it is stored."""

    def __post_init__(self):
        super().__post_init__()
        if self.recon_loss == "perceptual":
            losses_torch.find_vgg_weights(self.vgg_weights)


class Ours(TorchMethod):
    name = "ours"
    learning_rate = 3e-3  # best of the tuning trials, on validation (reports/archive/tuning.md)
    report_order = 20
    supports_unsupervised = True
    has_decoder = True
    needs = ("pairs",)
    Options = OursTorchOptions

    def build(self, data):
        size, width, k = data.image_size, self.run.width, self.options.points
        networks = {"viewpoint": nets.ConvEncoder(size, width, 3),
                    "encoder": nets.ConvEncoder(size, width, 3 * k),
                    "decoder": nets.ConvDecoder(size, width, 3 * k,
                                                self.options.colour_offset)}
        self.recon_loss = losses_torch.make_recon_loss(self.options.recon_loss,
                                                       self.options.vgg_weights, self.device)
        self.recon_weight = recon_weight(self.options.lam, data.labelled_images,
                                         data.unlabelled_images)
        return networks

    def reconstruct(self, source: torch.Tensor, camera_positions: torch.Tensor) -> torch.Tensor:
        points = self.networks.encoder(source).view(source.shape[0], -1, 3)
        return self.networks.decoder(nets.rotate_points(points, camera_positions).flatten(1))

    def losses(self, batch):
        labelled, pairs = self.tensor(batch.labelled.images), batch.pairs
        # One f_v pass over labelled images and pair targets keeps batch-norm statistics
        # shared between the two terms. f_v sees I' as given to networks (perturbed under
        # --augment light); the reconstruction target is the clean I'.
        positions = self.networks.viewpoint(torch.cat([labelled,
                                                       self.tensor(pairs.target_input)]))
        n = labelled.shape[0]
        supervised = (nets.position_loss(positions[:n], self.tensor(batch.labelled.positions))
                      if n else positions.sum() * 0.0)
        reconstruction = self.reconstruct(self.tensor(pairs.source), positions[n:])
        recon = self.recon_loss(reconstruction, self.tensor(pairs.target))
        return {"loss": supervised + self.recon_weight * recon, "supervised": supervised,
                "reconstruction": recon}

    def predict_positions(self, images):
        return self.networks.viewpoint(images)

    def run_metrics(self):
        return {"recon_weight": self.recon_weight}

    @torch.no_grad()
    def decode(self, images, positions):
        self.networks.eval()
        cams = self.tensor(np.asarray(positions, np.float32))
        with self.eager(), self.autocast:
            decoded = self.reconstruct(self.tensor(images), cams)
        return decoded.float().permute(0, 2, 3, 1).cpu().numpy()
