"""Mean Teacher (Tarvainen & Valpola 2017) adapted to camera-position regression.

The student learns from labels plus a consistency term: the MSE between its normalised
prediction and the teacher's on the same images under independent viewpoint-preserving
perturbations. The teacher is an exponential moving average of the student, with the
reference warm-up alpha_eff = min(1 - 1/(step + 1), alpha); it is what gets evaluated.
"""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass, field

import torch
from torch.nn import functional as F

from methods import nets_torch as nets
from methods.torch_base import TorchMethod


@dataclass(frozen=True)
class MeanTeacherOptions:
    consistency: float = field(default=10.0, metadata={
        "help": "weight of the consistency MSE once ramped up"})
    rampup: float = field(default=0.3, metadata={
        "help": "share of the step budget over which the weight ramps up, exp(-5(1-t)^2)"})
    ema_rampup: float = field(default=0.99, metadata={"help": "EMA alpha during the ramp-up"})
    ema: float = field(default=0.999, metadata={"help": "EMA alpha after the ramp-up"})
    noise: float = field(default=0.03, metadata={"help": "std of additive pixel noise"})
    jitter: float = field(default=0.1, metadata={"help": "max brightness / per-channel gain"})
    scale: float = field(default=0.05, metadata={"help": "max relative zoom in or out"})


def rampup_weight(progress: float, rampup: float) -> float:
    if rampup <= 0 or progress >= rampup:
        return 1.0
    t = progress / rampup
    return math.exp(-5.0 * (1.0 - t) ** 2)


def perturb(images: torch.Tensor, options: MeanTeacherOptions, generator) -> torch.Tensor:
    """Noise, colour jitter and a small zoom: none of them changes the viewpoint."""
    n = images.shape[0]

    def uniform(*shape):
        return torch.rand(*shape, generator=generator, device=images.device) * 2 - 1

    scale = 1 + options.scale * uniform(n)
    theta = torch.zeros(n, 2, 3, device=images.device)
    theta[:, 0, 0] = theta[:, 1, 1] = scale
    grid = F.affine_grid(theta, list(images.shape), align_corners=False)
    out = F.grid_sample(images, grid, padding_mode="border", align_corners=False)
    gain = 1 + options.jitter * uniform(n, 1, 1, 1) + options.jitter * uniform(n, 3, 1, 1)
    noise = options.noise * torch.randn(images.shape, generator=generator, device=images.device)
    return (out * gain + noise).clamp(0, 1)


class MeanTeacher(TorchMethod):
    name = "mean_teacher"
    report_order = 10
    Options = MeanTeacherOptions

    def build(self, data):
        self.generator = torch.Generator(device=self.device).manual_seed(data.seed)
        self.steps, self.last_progress = 0, 0.0
        student = nets.ConvEncoder(data.image_size, self.run.width, 3)
        teacher = copy.deepcopy(student)
        for parameter in teacher.parameters():
            parameter.requires_grad_(False)  # so the optimiser leaves the teacher alone
        return {"student": student, "teacher": teacher}

    def ema_alpha(self) -> float:
        ramping = self.last_progress < self.options.rampup
        alpha = self.options.ema_rampup if ramping else self.options.ema
        return min(1.0 - 1.0 / (self.steps + 1), alpha)

    def losses(self, batch):
        student, teacher = self.networks.student, self.networks.teacher
        labelled = self.tensor(batch.images)
        # Consistency on labelled and unlabelled images alike.
        pool = torch.cat([labelled, self.tensor(batch.pair_source)])
        student_view = perturb(pool, self.options, self.generator)
        teacher_view = perturb(pool, self.options, self.generator)
        student_out = student(torch.cat([labelled, student_view]))
        supervised = nets.position_loss(student_out[: len(labelled)],
                                        self.tensor(batch.positions))
        with torch.no_grad():
            teacher.train()
            teacher_out = teacher(teacher_view)
        consistency = ((nets.unit(student_out[len(labelled):]) - nets.unit(teacher_out)) ** 2
                       ).sum(dim=-1).mean()
        weight = self.options.consistency * rampup_weight(batch.progress, self.options.rampup)
        return {"loss": supervised + weight * consistency, "supervised": supervised,
                "consistency": consistency}

    @torch.no_grad()
    def after_step(self, batch):
        self.last_progress = batch.progress
        self.steps += 1
        alpha = self.ema_alpha()
        teacher, student = self.networks.teacher, self.networks.student
        for t, s in zip(teacher.parameters(), student.parameters(), strict=True):
            t.mul_(alpha).add_(s, alpha=1 - alpha)
        for t, s in zip(teacher.buffers(), student.buffers(), strict=True):
            t.copy_(s)  # batch-norm statistics follow the student

    def predict_positions(self, images):
        return self.networks.teacher(images)

    def images_per_step(self, batch):
        return len(batch.images) + len(batch.pair_source)  # pair targets go unused
