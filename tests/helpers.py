"""Small helpers for tests that drive the command line."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def make_method(name, splits, seed=0, **overrides):
    """A registered method built for ``splits`` on the smoke profile, and one batch."""
    from bench.config import resolve
    from bench.registry import METHODS
    from bench.runner import build_method
    from bench.sampling import BatchSampler

    cfg = resolve({"method": name, "profile": "smoke", "seed": seed, **overrides})
    method = build_method(cfg, splits)
    sampler = BatchSampler(splits, cfg.batch_size, seed,
                           draw_pairs=METHODS.load(name).uses_pairs)
    return method, sampler.next(0.5)


def bench(*args, env=None, timeout=600):
    """Run ``bench`` in a subprocess; returns the CompletedProcess (text)."""
    return subprocess.run([sys.executable, "-m", "bench.cli", *map(str, args)],
                          capture_output=True, text=True, cwd=REPO, env=env, timeout=timeout)
