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

import numpy as np
import torch
from torch.nn import functional as F

from methods import nets_torch as nets
from methods.base import Batch, Method
from methods.regression import position_loss


@dataclass(frozen=True)
class MeanTeacherConfig:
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


def perturb(images: torch.Tensor, options: MeanTeacherConfig, generator) -> torch.Tensor:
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


class MeanTeacher(Method):
    name = "mean_teacher"
    framework = "torch"
    Config = MeanTeacherConfig

    def init(self, example: Batch, seed: int) -> None:
        self.device = nets.start(self.run, seed)
        self.generator = torch.Generator(device=self.device).manual_seed(seed)
        size = example.images.shape[1]
        self.student = nets.ConvEncoder(size, self.run.width, 3).to(self.device)
        self.student = self.student.to(memory_format=torch.channels_last)
        self.teacher = copy.deepcopy(self.student)
        for parameter in self.teacher.parameters():
            parameter.requires_grad_(False)
        self.optimizer = torch.optim.Adam(self.student.parameters(), lr=self.run.lr)
        self.steps = 0
        self.last_progress = 0.0

    def ema_alpha(self) -> float:
        ramping = self.last_progress < self.options.rampup
        alpha = self.options.ema_rampup if ramping else self.options.ema
        return min(1.0 - 1.0 / (self.steps + 1), alpha)

    @torch.no_grad()
    def update_teacher(self) -> None:
        alpha = self.ema_alpha()
        for t, s in zip(self.teacher.parameters(), self.student.parameters(), strict=True):
            t.mul_(alpha).add_(s, alpha=1 - alpha)
        for t, s in zip(self.teacher.buffers(), self.student.buffers(), strict=True):
            t.copy_(s)  # batch-norm statistics follow the student

    def losses(self, batch: Batch) -> dict[str, torch.Tensor]:
        labelled = nets.to_nchw(batch.images, self.device)
        target = torch.from_numpy(batch.positions).to(self.device)
        # Consistency on labelled and unlabelled images alike.
        pool = torch.cat([labelled, nets.to_nchw(batch.pair_source, self.device)])
        student_view = perturb(pool, self.options, self.generator)
        teacher_view = perturb(pool, self.options, self.generator)
        student_out = self.student(torch.cat([labelled, student_view]))
        supervised = position_loss(student_out[: len(labelled)], target)
        with torch.no_grad():
            self.teacher.train()
            teacher_out = self.teacher(teacher_view)
        consistency = ((nets.unit(student_out[len(labelled):]) - nets.unit(teacher_out)) ** 2
                       ).sum(dim=-1).mean()
        weight = self.options.consistency * rampup_weight(batch.progress, self.options.rampup)
        return {"loss": supervised + weight * consistency, "supervised": supervised,
                "consistency": consistency}

    def train_step(self, batch: Batch) -> dict[str, float]:
        self.student.train()
        self.last_progress = batch.progress
        losses = self.losses(batch)
        self.optimizer.zero_grad(set_to_none=True)
        losses["loss"].backward()
        self.optimizer.step()
        self.steps += 1
        self.update_teacher()
        return {name: value.item() for name, value in losses.items()}

    def set_learning_rate(self, learning_rate: float) -> None:
        nets.set_learning_rate(self.optimizer, learning_rate)

    @torch.no_grad()
    def predict(self, images: np.ndarray) -> np.ndarray:
        self.teacher.eval()
        return self.teacher(nets.to_nchw(images, self.device)).cpu().numpy()

    def state(self):
        return {"teacher": nets.snapshot(self.teacher), "student": nets.snapshot(self.student)}

    def load_state(self, state) -> None:
        self.teacher.load_state_dict(state["teacher"])
        self.student.load_state_dict(state["student"])

    def images_per_step(self, batch: Batch) -> int:
        return len(batch.images) + len(batch.pair_source)  # pair targets go unused

    def gradient_norms(self, batch: Batch) -> dict[str, float]:
        self.student.train()
        return nets.gradient_norms(self.student, self.losses(batch)["loss"])

    def flops_per_step(self, batch: Batch) -> float:
        self.student.train()
        return nets.count_training_flops(lambda: self.losses(batch)["loss"].backward())
