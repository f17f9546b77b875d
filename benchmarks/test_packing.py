"""What packing cells one per core buys: the machine's ceiling, and a sweep's gain."""

from __future__ import annotations

import os
import subprocess
import sys
import time

import pytest
from stepping import method_and_batch, side_by_side

SECONDS = 20.0  # each process steps this long once all are built and warm


def _count_steps(method_name: str, ready, start, counts) -> None:
    import torch

    torch.set_num_threads(1)
    method, batch = method_and_batch(method_name, compile="off", threads=1)
    for _ in range(3):  # allocators and caches warm
        method.train_step(batch)
    ready.release()
    start.wait()
    steps, end = 0, time.perf_counter() + SECONDS
    while time.perf_counter() < end:
        method.train_step(batch)
        steps += 1
    counts.put(steps)


def steps_per_second(method_name: str, processes: int) -> float:
    """Training steps per second of ``processes`` one-thread processes side by side."""
    return side_by_side(_count_steps, (method_name,), processes) / SECONDS


@pytest.mark.parametrize("processes", [1, 2], ids=["alone", "side-by-side"])
def test_core_scaling(benchmark, record, default_splits, processes):
    """The most `--parallel auto` can gain on this machine, whatever the harness does:
    eager ours steps of two one-thread processes at once, against one alone (2.0 would be
    perfect; shared caches and memory bandwidth take the rest)."""
    rates = []
    benchmark.pedantic(lambda: rates.append(steps_per_second("ours", processes)), rounds=1,
                       iterations=1)
    record(f"ours step, {processes} one-thread process{'es' if processes > 1 else ''}",
           1 / rates[0], note=f"eager, default profile; time per step over all processes, "
                              f"{SECONDS:g} s of stepping")


# Four regression cells, one after another with both cores, then packed one per core:
# what `bench sweep --parallel auto` buys over `--parallel 1`. Long enough (1500 steps,
# no early stop, so both do the same work) that per-cell start-up does not decide it.
SWEEP = ["sweep", "table1", "--category", "car", "--methods", "regression", "--labels-list",
         "10", "--seeds", "4", "--max-steps", "1500", "--patience", "1000"]


@pytest.mark.parametrize("parallel", ["1", "auto"], ids=["sequential", "packed"])
def test_sweep_packing(benchmark, record, default_splits, tmp_path, parallel):
    env = {**os.environ, "MLFLOW_TRACKING_URI": f"sqlite:///{tmp_path / 'mlflow.db'}"}

    def sweep():
        subprocess.run([sys.executable, "-m", "bench.cli", *SWEEP, "--parallel", parallel,
                        "--name", f"perf_{parallel}"], check=True, capture_output=True, env=env)

    benchmark.pedantic(sweep, rounds=1, iterations=1)  # one round: a second would resume
    record(f"sweep of 4 regression cells, --parallel {parallel}",
           benchmark.stats.stats.mean, note="1500 steps each, default profile, car 10%")
