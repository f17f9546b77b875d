"""The learning rate over a run: a constant one, or a cosine decay to 0 at the last step,
either after a linear warm-up. The stopping rule's cuts multiply whatever this gives."""

from __future__ import annotations

import math

from bench.config import RunConfig


def scheduled(cfg: RunConfig) -> bool:
    """Whether the run's learning rate changes step by step (not only at cuts)."""
    return cfg.lr_schedule != "constant" or cfg.warmup_steps > 0


def lr_factor(cfg: RunConfig, step: int) -> float:
    """What the base learning rate is multiplied by at ``step`` (1..max_steps)."""
    if step <= cfg.warmup_steps:
        return step / cfg.warmup_steps
    if cfg.lr_schedule == "constant":
        return 1.0
    decay_steps = max(1, cfg.max_steps - cfg.warmup_steps)
    progress = min(1.0, (step - cfg.warmup_steps) / decay_steps)
    return 0.5 * (1.0 + math.cos(math.pi * progress))


def schedule_name(params: dict) -> str:
    """The schedule as run records name it, from a run's parameters: constant, or a decay
    with the step count it decays over (it is part of the schedule: "cosine/2000"),
    either with its warm-up ("cosine+warmup200/2000"); a run from before schedules,
    constant."""
    schedule = params.get("lr_schedule", "constant")
    warmup = int(params.get("warmup_steps", 0))
    name = f"{schedule}+warmup{warmup}" if warmup else schedule
    return name if schedule == "constant" else f"{name}/{int(params['max_steps'])}"
