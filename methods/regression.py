"""Supervised regression: f_v trained on labelled images with ||f_v(I) - v||²."""

from __future__ import annotations

from bench.sdk import nets_torch as nets
from bench.sdk.torch_base import TorchMethod


class Regression(TorchMethod):
    name = "regression"
    report_order = 0

    def build(self, data):
        return {"viewpoint": nets.ConvEncoder(data.image_size, self.run.width, 3)}

    def losses(self, batch):
        labelled = batch.labelled
        predicted = self.networks.viewpoint(self.tensor(labelled.images))
        loss = nets.position_loss(predicted, self.tensor(labelled.positions))
        return {"loss": loss, "supervised": loss}

    def predict_positions(self, images):
        return self.networks.viewpoint(images)
