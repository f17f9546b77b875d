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


def side_by_side(target, args: tuple, processes: int) -> int:
    """Run ``target(*args, ready, start, counts)`` in ``processes`` spawned processes at
    once: each builds and warms up, releases ``ready``, waits for ``start``, steps for a
    fixed time and puts its count in ``counts``. The clock starts once every process is
    built and warm; returns the counts' sum."""
    import multiprocessing as mp

    context = mp.get_context("spawn")
    ready, start, counts = context.Semaphore(0), context.Event(), context.Queue()
    workers = [context.Process(target=target, args=(*args, ready, start, counts))
               for _ in range(processes)]
    for worker in workers:
        worker.start()
    for _ in workers:
        ready.acquire()
    start.set()
    total = sum(counts.get() for _ in workers)
    for worker in workers:
        worker.join()
    return total
