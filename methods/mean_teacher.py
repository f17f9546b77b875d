"""Mean Teacher (Tarvainen & Valpola 2017) adapted to camera-position regression.

The student learns from labels plus a consistency term: the MSE between its normalised
prediction and the teacher's on the same images under independent viewpoint-preserving
perturbations. That perturbation is part of the method (its options below), drawn from the
clean labelled and unlabelled images, so it applies in every arm and is never stacked on
the shared --augment one; --augment light adds the shared one to the supervised term's
images only. The teacher is an exponential moving average of the
student, with the reference warm-up alpha_eff = min(1 - 1/(step + 1), alpha); it is what
gets evaluated. Ramp-ups are counted in steps, so they last as long whatever the step cap
and however early the validation plateau ends a run.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import torch

from bench.sdk import Perturbation, check_ranges, ema_rate, sigmoid_rampup
from bench.sdk import nets_torch as nets
from bench.sdk.torch_base import TorchMethod, ema_copy, ema_update


@dataclass(frozen=True)
class MeanTeacherOptions:
    consistency: float = field(default=1.0, metadata={
        "help": "weight of the consistency MSE once ramped up (tuned on validation: "
                "reports/archive/tuning.md)"})
    rampup_steps: int = field(default=500, metadata={
        "help": "steps over which the consistency weight ramps up, exp(-5(1-t)^2), and the "
                "EMA uses ema_rampup"})
    ema_rampup: float = field(default=0.99, metadata={"help": "EMA alpha during the ramp-up"})
    ema: float = field(default=0.99, metadata={
        "help": "EMA alpha after the ramp-up (tuned on validation: reports/archive/mt_tuning.md)"})
    noise: float = field(default=0.03, metadata={"help": "std of additive pixel noise"})
    jitter: float = field(default=0.1, metadata={"help": "max brightness / per-channel gain"})
    scale: float = field(default=0.05, metadata={"help": "max relative zoom in or out"})

    def __post_init__(self):
        check_ranges(self, {
            "consistency": (lambda v: 0 <= v < math.inf, ">= 0"),
            "rampup_steps": (lambda v: v >= 0, ">= 0"),
            "ema_rampup": (lambda v: 0 <= v < 1, "in [0, 1)"),
            "ema": (lambda v: 0 <= v < 1, "in [0, 1)"),
            "noise": (lambda v: 0 <= v <= 1, "in [0, 1] (pixels are in [0, 1])"),
            "jitter": (lambda v: 0 <= v < 1, "in [0, 1)"),
            "scale": (lambda v: 0 <= v < 0.5, "in [0, 0.5) (a zoom keeps the object)")})


class MeanTeacher(TorchMethod):
    name = "mean_teacher"
    report_order = 10
    needs = ("unlabelled",)
    Options = MeanTeacherOptions

    def build(self, data):
        self.perturbation = Perturbation(self.options.noise, self.options.jitter,
                                         self.options.scale)
        student = nets.ConvEncoder(data.image_size, self.run.width, 3)
        return {"student": student, "teacher": ema_copy(student)}

    def losses(self, batch):
        student, teacher = self.networks.student, self.networks.teacher
        labelled = self.tensor(batch.labelled.images)
        # Consistency on labelled and unlabelled images alike, from their clean copies.
        pool = np.concatenate([batch.labelled.clean, batch.unlabelled.clean])
        student_view = self.tensor(self.perturb(pool, self.perturbation))
        teacher_view = self.tensor(self.perturb(pool, self.perturbation))
        student_out = student(torch.cat([labelled, student_view]))
        supervised = nets.position_loss(student_out[: len(labelled)],
                                        self.tensor(batch.labelled.positions))
        with torch.no_grad():
            teacher.train()
            teacher_out = teacher(teacher_view)
        consistency = ((nets.unit(student_out[len(labelled):]) - nets.unit(teacher_out)) ** 2
                       ).sum(dim=-1).mean()
        weight = self.options.consistency * sigmoid_rampup(self.step, self.options.rampup_steps)
        return {"loss": supervised + weight * consistency, "supervised": supervised,
                "consistency": consistency}

    def ema_alpha(self) -> float:
        ramping = self.step < self.options.rampup_steps
        return ema_rate(self.step, self.options.ema_rampup if ramping else self.options.ema)

    def after_step(self, batch):
        ema_update(self.networks.teacher, self.networks.student, self.ema_alpha())

    def predict_positions(self, images):
        return self.networks.teacher(images)
