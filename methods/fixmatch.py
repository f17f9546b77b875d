"""FixMatch (Sohn et al. 2020) adapted to camera-position regression.

An unlabelled image's pseudo-label is the model's own prediction on weak views of it:
two weak views are predicted, and the image is kept only where the two agree within tau
degrees (the regression stand-in for FixMatch's confidence threshold); the label is their
normalised mean. A strong view of the same image is then trained towards it. Both kinds of
view leave the camera where it is (bench/augment.py: zoom, gain, noise, cutout; never a
flip or a rotation), so the pseudo-label holds for the strong view too.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import torch

from bench.sdk import check_ranges, perturbation_option
from bench.sdk import nets_torch as nets
from bench.sdk.torch_base import TorchMethod


@dataclass(frozen=True)
class FixMatchOptions:
    tau: float = field(default=10.0, metadata={
        "help": "degrees within which the two weak views' predictions must agree for an "
                "image to get a pseudo-label (chosen from 10, 20 and 40 on the validation "
                "split: reports/archive/fixmatch_tuning.md)"})
    weight: float = field(default=0.3, metadata={
        "help": "weight of the unlabelled loss (chosen from 0.3, 1 and 3 on a budgeted "
                "validation set, car 1%: reports/archive/tuning.md)"})
    ratio: int = field(default=1, metadata={
        "help": "unlabelled images per labelled image in a step (FixMatch's mu)"})
    strong: str = perturbation_option(
        "strong", "perturbation of the view trained on the pseudo-label")

    def __post_init__(self):
        check_ranges(self, {"tau": (lambda v: 0 < v <= 180, "in (0, 180] degrees"),
                            "weight": (lambda v: 0 <= v < math.inf, "a finite number >= 0"),
                            "ratio": (lambda v: v >= 1, "at least 1")})


class FixMatch(TorchMethod):
    name = "fixmatch"
    report_order = 15
    needs = ("unlabelled",)
    Options = FixMatchOptions

    def build(self, data):
        return {"viewpoint": nets.ConvEncoder(data.image_size, self.run.width, 3)}

    def unlabelled_per_step(self, batch_size):
        return self.options.ratio * batch_size

    def losses(self, batch):
        net, clean = self.networks.viewpoint, batch.unlabelled.clean
        with torch.no_grad():  # the pseudo-labels: two weak views, in training mode
            weak = self.tensor(np.concatenate([self.perturb(clean, "weak"),
                                               self.perturb(clean, "weak")]))
            first, second = nets.unit(net(weak)).float().chunk(2)
            agree = (first * second).sum(-1) >= math.cos(math.radians(self.options.tau))
            pseudo = nets.unit(first + second)
        labelled = self.tensor(batch.labelled.images)
        out = net(torch.cat([labelled, self.tensor(self.perturb(clean, self.options.strong))]))
        n = len(labelled)
        supervised = (nets.position_loss(out[:n], self.tensor(batch.labelled.positions)) if n
                      else out.sum() * 0.0)
        errors = ((nets.unit(out[n:]) - pseudo) ** 2).sum(-1)
        unlabelled = (errors * agree).sum() / len(errors)  # FixMatch's mean over all of U
        return {"loss": supervised + self.options.weight * unlabelled,
                "supervised": supervised, "unlabelled": unlabelled,
                "mask_rate": agree.float().mean()}

    def predict_positions(self, images):
        return self.networks.viewpoint(images)
