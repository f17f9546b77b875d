"""What every teacher-student method needs, whatever its framework: the ramp-up of an
unlabelled loss and the rate of an exponential-moving-average (EMA) teacher.

Both count optimiser steps (``Method.step``), not the share of the step budget, so a
ramp-up lasts as long whatever the step cap and however early a validation plateau ends
a run. The EMA copies themselves are framework code: ``bench.sdk.torch_base.ema_copy``
and ``ema_update`` for torch, ``bench.sdk.jax_base.ema_copy`` and ``ema_update`` for
flax.nnx.
"""

from __future__ import annotations

import math


def sigmoid_rampup(step: int, steps: int) -> float:
    """exp(-5 (1 - t)^2) at t = step / steps, then 1 (Laine & Aila's ramp-up, which Mean
    Teacher uses); 1 from the start when ``steps`` is 0."""
    if step >= steps:
        return 1.0
    return math.exp(-5.0 * (1.0 - step / steps) ** 2)


def linear_rampup(step: int, steps: int) -> float:
    """step / steps, then 1; 1 from the start when ``steps`` is 0."""
    return 1.0 if step >= steps else step / steps


def ema_rate(step: int, alpha: float) -> float:
    """The EMA rate after ``step`` steps: min(1 - 1/(step + 1), alpha), Mean Teacher's
    warm-up, so that the first steps' teacher is close to the student rather than to its
    random initialisation."""
    return min(1.0 - 1.0 / (step + 1), alpha)
