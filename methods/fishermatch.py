"""FisherMatch (Yin, Cai, Wang & Chen, CVPR 2022) on the harness's look-at cameras.

The network predicts the 9 parameters A of a matrix Fisher distribution over the camera's
rotation (methods/matrix_fisher.py); the in-plane angle is 0 in these renders, so the
camera position is the mode's third column, and that is what gets scored. Labelled
images train the negative log-likelihood of their look-at rotation. An EMA teacher
predicts a distribution on a weak view of each unlabelled image; where its entropy is
below a threshold (FisherMatch's filter: a distribution is its own confidence), the
student's distribution on a strong view of the same image is trained towards it with the
cross-entropy between the two. Both views keep the camera where it is (bench/augment.py).
The teacher is evaluated, as Mean Teacher's is, and gives each test image's entropy.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import torch

from bench.sdk import check_ranges, ema_rate, perturbation_option, torch_look_at_rotation
from bench.sdk import nets_torch as nets
from bench.sdk.torch_base import TorchMethod, ema_copy, ema_update
from methods import matrix_fisher as fisher


@dataclass(frozen=True)
class FisherMatchOptions:
    threshold: float = field(default=-5.3, metadata={
        "help": "entropy (nats, relative to the uniform distribution on SO(3): 0 is "
                "uniform) below which the teacher's distribution on an unlabelled image "
                "is a pseudo-label (FisherMatch's ModelNet setting; about 10 degrees of "
                "spread per axis)"})
    weight: float = field(default=1.0, metadata={
        "help": "weight of the unlabelled cross-entropy (FisherMatch's lambda)"})
    ema: float = field(default=0.99, metadata={
        "help": "EMA rate of the teacher after its warm-up min(1 - 1/(step + 1), ema) "
                "(FisherMatch uses 0.999; Mean Teacher's tuning here chose 0.99)"})
    ratio: int = field(default=1, metadata={
        "help": "unlabelled images per labelled image in a step (FisherMatch uses 4)"})
    strong: str = perturbation_option("strong", "perturbation of the student's view")

    def __post_init__(self):
        check_ranges(self, {"threshold": (math.isfinite, "a finite number"),
                            "weight": (lambda v: 0 <= v < math.inf, ">= 0"),
                            "ema": (lambda v: 0 <= v < 1, "in [0, 1)"),
                            "ratio": (lambda v: 1 <= v <= 64, "in [1, 64]")})


class FisherMatch(TorchMethod):
    name = "fishermatch"
    report_order = 17
    needs = ("unlabelled",)
    has_uncertainty = True
    Options = FisherMatchOptions

    def build(self, data):
        student = nets.ConvEncoder(data.image_size, self.run.width, 9)
        return {"student": student, "teacher": ema_copy(student)}

    def unlabelled_per_step(self, batch_size):
        return self.options.ratio * batch_size

    def losses(self, batch):
        student, teacher = self.networks.student, self.networks.teacher
        clean = batch.unlabelled.clean
        with torch.no_grad():
            teacher.train()
            target = fisher.summarise(self.fisher_parameters(teacher, self.perturb(clean, "weak")))
            kept = (target.entropy < self.options.threshold).float()
        n = len(batch.labelled.images)
        out = self.fisher_parameters(student, np.concatenate(
            [batch.labelled.images, self.perturb(clean, self.options.strong)]))
        truth = torch_look_at_rotation(self.tensor(batch.labelled.positions).float())
        supervised = fisher.negative_log_likelihood(out[:n], truth).mean()
        # FisherMatch's mean over every unlabelled image, the filtered ones counting 0
        unlabelled = (fisher.cross_entropy(target.mean, out[n:]) * kept).mean()
        return {"loss": supervised + self.options.weight * unlabelled,
                "supervised": supervised, "unlabelled": unlabelled, "mask_rate": kept.mean()}

    def fisher_parameters(self, network, images) -> torch.Tensor:
        """The (N, 3, 3) matrix Fisher parameters a network gives for images."""
        images = images if isinstance(images, torch.Tensor) else self.tensor(images)
        return network(images).float().reshape(-1, 3, 3)

    def after_step(self, batch):
        ema_update(self.networks.teacher, self.networks.student,
                   ema_rate(self.step, self.options.ema))

    def positions_and_uncertainty(self, images):
        summary = fisher.summarise(self.fisher_parameters(self.networks.teacher, images))
        return summary.mode[..., 2], summary.entropy

    def predict_positions(self, images):
        return self.positions_and_uncertainty(images)[0]
