"""Several seeds in one process (benchmarks/seeds_together.py) against one seed per
process packed two at a time, as `bench sweep --parallel 2 --threads 1` runs cells: seed
steps per second of the whole machine, and the ratio."""

from __future__ import annotations

import time

import pytest
from stepping import side_by_side

SECONDS = 15.0  # each process steps this long once all are built and warm


def _count_steps(method_name: str, seeds: int, threads: int, ready, start, counts) -> None:
    import torch
    from seeds_together import Together, methods_and_batches

    torch.set_num_threads(threads)
    methods, batches = methods_and_batches(method_name, seeds, compile="off", threads=threads)
    if seeds == 1:
        step = lambda: methods[0].train_step(batches[0])  # noqa: E731  the harness's own step
    else:
        together = Together(methods)
        step = lambda: together.train_step(batches)  # noqa: E731
    for _ in range(3):  # allocators and caches warm
        step()
    ready.release()
    start.wait()
    steps, end = 0, time.perf_counter() + SECONDS
    while time.perf_counter() < end:
        step()
        steps += 1
    counts.put(steps * seeds)


def seed_steps_per_second(method_name: str, seeds: int, threads: int, processes: int) -> float:
    """Seed steps per second of ``processes`` processes side by side, each training
    ``seeds`` seeds at ``threads`` threads."""
    return side_by_side(_count_steps, (method_name, seeds, threads), processes) / SECONDS


# (seeds per process, threads per process, processes); the first is what sweeps do now
LAYOUTS = [(1, 1, 2), (2, 1, 2), (4, 1, 2), (8, 1, 2), (2, 2, 1), (4, 2, 1), (8, 2, 1)]


@pytest.mark.parametrize("method_name", ["regression", "fixmatch"])
def test_seeds_in_one_process(benchmark, record, default_splits, method_name):
    from seeds_together import compare

    gaps = compare(method_name)
    rates = {}

    def measure():
        for layout in LAYOUTS:
            rates[layout] = seed_steps_per_second(method_name, *layout)

    benchmark.pedantic(measure, rounds=1, iterations=1)
    packed = rates[LAYOUTS[0]]
    for (seeds, threads, processes), rate in rates.items():
        what = ("one seed" if seeds == 1 else f"{seeds} seeds") + (
            f" in each of {processes} {threads}-thread processes")
        record(f"{method_name} step, {what}", 1 / rate,
               note=f"{rate / packed:.2f}x the packed one-seed processes' seed steps per "
                    f"second; loss gap to seeds trained alone {gaps[0]:.0e} at step 1, "
                    f"{gaps[-1]:.0e} at step {len(gaps)}")
