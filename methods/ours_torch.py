"""Ours (Mariotti & Bilen 2020): viewpoint learning through geometry-aware generation.

f_e encodes image I into k points in 3D (a canonical, viewpoint-free shape code); f_v
predicts the camera position of the other view I'; the points are turned into that
camera's frame with R(f_v(I'))ᵀ and f_d decodes them into I'. The reconstruction error
reaches f_v without labels; labelled images add ||f_v(I) - v||².

Loss per step: mean_labelled ||f_v(I) - v||² + w * mean_pairs recon(f_d(...), I'),
where w is the per-batch form of the paper's λ (see bench.config.recon_weight).
"""

from __future__ import annotations

import numpy as np
import torch

from methods import losses_torch
from methods import nets_torch as nets
from methods.base import Batch, Method
from methods.regression import position_loss


class Ours(Method):
    name = "ours"
    framework = "torch"
    supports_unsupervised = True

    def init(self, example: Batch, seed: int) -> None:
        self.device = nets.start(self.run, seed)
        size, width, k = example.pair_source.shape[1], self.run.width, self.run.points
        self.viewpoint = nets.ConvEncoder(size, width, 3)
        self.encoder = nets.ConvEncoder(size, width, 3 * k)
        self.decoder = nets.ConvDecoder(size, width, 3 * k)
        self.networks = torch.nn.ModuleDict(
            {"viewpoint": self.viewpoint, "encoder": self.encoder, "decoder": self.decoder}
        ).to(self.device, memory_format=torch.channels_last)
        self.recon_loss = losses_torch.make_recon_loss(self.run.recon_loss, self.run.vgg_weights)
        if isinstance(self.recon_loss, torch.nn.Module):
            self.recon_loss.to(self.device)
        self.optimizer = torch.optim.Adam(self.networks.parameters(), lr=self.run.lr)

    def reconstruct(self, source: torch.Tensor, camera_positions: torch.Tensor) -> torch.Tensor:
        points = self.encoder(source).view(source.shape[0], -1, 3)
        return self.decoder(nets.rotate_points(points, camera_positions).flatten(1))

    def losses(self, batch: Batch) -> dict[str, torch.Tensor]:
        labelled = nets.to_nchw(batch.images, self.device)
        target_images = nets.to_nchw(batch.pair_target, self.device)
        # One f_v pass over labelled images and pair targets keeps batch-norm statistics
        # shared between the two terms.
        positions = self.viewpoint(torch.cat([labelled, target_images]))
        n = labelled.shape[0]
        supervised = (position_loss(positions[:n], torch.from_numpy(batch.positions)
                                    .to(self.device)) if n else positions.sum() * 0.0)
        reconstruction = self.reconstruct(nets.to_nchw(batch.pair_source, self.device),
                                          positions[n:])
        recon = self.recon_loss(reconstruction, target_images)
        return {"loss": supervised + batch.recon_weight * recon, "supervised": supervised,
                "reconstruction": recon}

    def train_step(self, batch: Batch) -> dict[str, float]:
        self.networks.train()
        losses = self.losses(batch)
        self.optimizer.zero_grad(set_to_none=True)
        losses["loss"].backward()
        self.optimizer.step()
        return {name: value.item() for name, value in losses.items()}

    def set_learning_rate(self, learning_rate: float) -> None:
        nets.set_learning_rate(self.optimizer, learning_rate)

    @torch.no_grad()
    def predict(self, images: np.ndarray) -> np.ndarray:
        self.networks.eval()
        return self.viewpoint(nets.to_nchw(images, self.device)).cpu().numpy()

    @torch.no_grad()
    def synthesize(self, images: np.ndarray, positions: np.ndarray) -> np.ndarray:
        self.networks.eval()
        source = nets.to_nchw(images, self.device)
        cams = torch.from_numpy(np.asarray(positions, np.float32)).to(self.device)
        out = [self.reconstruct(source, cam.expand(len(source), 3)) for cam in cams]
        return torch.stack(out, 1).permute(0, 1, 3, 4, 2).cpu().numpy()

    def state(self):
        return nets.snapshot(self.networks)

    def load_state(self, state) -> None:
        self.networks.load_state_dict(state)

    def gradient_norms(self, batch: Batch) -> dict[str, float]:
        self.networks.train()
        return nets.gradient_norms(self.networks, self.losses(batch)["loss"])

    def flops_per_step(self, batch: Batch) -> float:
        self.networks.train()
        return nets.count_training_flops(lambda: self.losses(batch)["loss"].backward())
