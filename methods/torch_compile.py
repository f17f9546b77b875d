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

_SET_BY_US: set[str] = set()  # cache folders this process chose (not the user's)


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
    # Inductor reads this when it first writes a kernel, and then writes its default back
    # into it: only a folder the user chose wins over ours.
    from torch._inductor.runtime.cache_dir_utils import default_cache_dir

    current = os.environ.get("TORCHINDUCTOR_CACHE_DIR")
    if current is None or current in _SET_BY_US or current == os.path.abspath(
            default_cache_dir()):
        os.environ["TORCHINDUCTOR_CACHE_DIR"] = str(cache / "inductor")
        _SET_BY_US.add(os.environ["TORCHINDUCTOR_CACHE_DIR"])
    for network in networks.values():
        network.compile(dynamic=False)
    return True


def eager() -> contextlib.AbstractContextManager:
    """Run compiled networks as plain eager modules inside this block."""
    return torch.compiler.set_stance("force_eager")
