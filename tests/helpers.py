"""Small helpers for tests that drive the command line."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def bench(*args, env=None, timeout=600):
    """Run ``bench`` in a subprocess; returns the CompletedProcess (text)."""
    return subprocess.run([sys.executable, "-m", "bench.cli", *map(str, args)],
                          capture_output=True, text=True, cwd=REPO, env=env, timeout=timeout)
