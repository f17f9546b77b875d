"""A method built on the default profile (car, 10% labels) and one batch to step it with:
the set-up that every step benchmark shares, in this process or in a fresh one."""

from __future__ import annotations


def method_and_batch(method_name: str, splits=None, **settings):
    """``(method, batch)``; ``splits`` are rendered here when not given (a new process)."""
    from bench.config import resolve
    from bench.run import loop

    cfg = resolve({"method": method_name, "labels": 10, **settings})
    if splits is None:
        splits = loop.prepare(cfg, True).splits
    method = loop.build_method(cfg, splits)
    return method, loop.sampler_for(method, splits, cfg).next(0.5)
