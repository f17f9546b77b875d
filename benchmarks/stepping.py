"""A method built on the default profile (car, 10% labels) and one batch to step it with:
the set-up that every step benchmark shares, in this process or in a fresh one."""

from __future__ import annotations


def method_and_batch(method_name: str, splits=None, **settings):
    """``(method, batch)``; ``splits`` are rendered here when not given (a new process)."""
    from bench import runner
    from bench.config import resolve
    from bench.registry import METHODS
    from bench.sampling import BatchSampler

    cfg = resolve({"method": method_name, "labels": 10, **settings})
    if splits is None:
        splits = runner.prepare(cfg, True).splits
    method = runner.build_method(cfg, splits)
    sampler = BatchSampler(splits, cfg.batch_size, 0,
                           draw_pairs=METHODS.load(method_name).uses_pairs)
    return method, sampler.next(0.5)
