"""Supervised regression: f_v trained on labelled images with ||f_v(I) - v||²."""

from __future__ import annotations

import numpy as np
import torch

from methods import nets_torch as nets
from methods.base import Batch, Method


def position_loss(predicted: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """Per-batch mean of the squared distance between camera positions."""
    return ((predicted - target) ** 2).sum(dim=-1).mean()


class Regression(Method):
    name = "regression"
    framework = "torch"
    uses_pairs = False

    def init(self, example: Batch, seed: int) -> None:
        self.device = nets.start(self.run, seed)
        size = example.images.shape[1]
        self.model = nets.ConvEncoder(size, self.run.width, 3).to(self.device)
        self.model = self.model.to(memory_format=torch.channels_last)
        self.optimizer = torch.optim.Adam(self.model.parameters(), lr=self.run.lr)

    def _loss(self, batch: Batch) -> torch.Tensor:
        images = nets.to_nchw(batch.images, self.device)
        target = torch.from_numpy(batch.positions).to(self.device)
        return position_loss(self.model(images), target)

    def train_step(self, batch: Batch) -> dict[str, float]:
        self.model.train()
        loss = self._loss(batch)
        self.optimizer.zero_grad(set_to_none=True)
        loss.backward()
        self.optimizer.step()
        return {"loss": loss.item(), "supervised": loss.item()}

    def set_learning_rate(self, learning_rate: float) -> None:
        nets.set_learning_rate(self.optimizer, learning_rate)

    @torch.no_grad()
    def predict(self, images: np.ndarray) -> np.ndarray:
        self.model.eval()
        return self.model(nets.to_nchw(images, self.device)).cpu().numpy()

    def state(self):
        return nets.snapshot(self.model)

    def load_state(self, state) -> None:
        self.model.load_state_dict(state)

    def gradient_norms(self, batch: Batch) -> dict[str, float]:
        self.model.train()
        return nets.gradient_norms(self.model, self._loss(batch))

    def flops_per_step(self, batch: Batch) -> float:
        self.model.train()
        return nets.count_training_flops(lambda: self._loss(batch).backward())
