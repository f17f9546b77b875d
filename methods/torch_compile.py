"""torch.compile for the torch methods' training step (``--compile``).

Only the networks' training forward (and so its backward) is compiled: evaluation and
decoding run eagerly, so switching batch norm to eval mode or a short last evaluation
batch never triggers a recompilation. Inductor's caches live under the rendered-data
cache folder, so the second cell of a sweep loads the compiled kernels instead of
building them again. Without a C++ compiler inductor cannot build CPU kernels: the run
says so in one line and stays eager.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import sys
from pathlib import Path

import torch

# The user's own folder, read before inductor runs: once it has, it writes its default
# back into the variable, which then no longer tells a user's choice from its own.
USER_CACHE = os.environ.get("TORCHINDUCTOR_CACHE_DIR")


def missing_compiler(device: torch.device) -> str | None:
    """Why compiling cannot work here, or None."""
    if device.type == "cpu":
        from torch._inductor import config

        compiler = os.environ.get("CXX") or config.cpp.cxx[-1] or "g++"
        if shutil.which(compiler) is None:
            return f"no C++ compiler ({compiler}) found"
    return None


def compile_networks(networks: torch.nn.ModuleDict, device: torch.device,
                     cache: Path) -> bool:
    """Compile every network in place; False (and a notice) where it cannot be done."""
    reason = missing_compiler(device)
    if reason:
        print(f"viewbench: --compile: {reason}; running eagerly", file=sys.stderr)
        return False
    if USER_CACHE is None:  # inductor reads it when it first writes a kernel
        os.environ["TORCHINDUCTOR_CACHE_DIR"] = str(cache / "inductor")
    for network in networks.values():
        network.compile(dynamic=False)
    return True


def eager() -> contextlib.AbstractContextManager:
    """Run compiled networks as plain eager modules inside this block."""
    return torch.compiler.set_stance("force_eager")
