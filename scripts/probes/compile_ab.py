"""A/B of one torch method's training step, eager against compiled, in one process.

    .venv/bin/python scripts/probes/compile_ab.py METHOD THREADS

Both copies train on the same batch in alternating blocks of 10 steps (6 blocks each),
so machine noise hits both alike; prints the median ms per step and the speed-up. Used
to decide where `--compile auto` compiles (methods/torch_base.py).
"""

import statistics
import sys
import time

from bench import runner
from bench.config import resolve
from bench.registry import METHODS
from bench.runner import build_method
from bench.sampling import BatchSampler


def main(name: str, threads: int) -> None:
    splits = runner.prepare(resolve({"method": "regression", "labels": 10}), True).splits
    methods = {mode: build_method(resolve({"method": name, "labels": 10, "compile": mode,
                                           "threads": threads}), splits)
               for mode in ("off", "on")}
    batch = BatchSampler(splits, 64, 0, draw_pairs=METHODS.load(name).uses_pairs).next(0.5)
    for method in methods.values():
        for _ in range(3):  # compile and warm up
            method.train_step(batch)
    ms = {mode: [] for mode in methods}
    for _ in range(6):
        for mode, method in methods.items():
            tick = time.perf_counter()
            for _ in range(10):
                method.train_step(batch)
            ms[mode].append((time.perf_counter() - tick) * 100)
    eager, compiled = (statistics.median(ms[m]) for m in ("off", "on"))
    print(f"{name}, {threads} thread(s): eager {eager:.1f} ms, compiled {compiled:.1f} ms, "
          f"speed-up {eager / compiled:.2f}")


if __name__ == "__main__":
    main(sys.argv[1], int(sys.argv[2]))
