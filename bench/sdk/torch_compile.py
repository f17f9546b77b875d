"""torch.compile for the torch methods' training step (``--compile``).

Only the networks' training forward (and so its backward) is compiled: evaluation and
decoding run eagerly, so switching batch norm to eval mode or a short last evaluation
batch never triggers a recompilation. Inductor's caches live under the rendered-data
cache folder, so the second cell of a sweep loads the compiled kernels instead of
building them again. Without a C++ compiler inductor cannot build CPU kernels: the run
says so in one line and stays eager.

``--compile auto`` decides from this machine: it compiles only where a verdict measured
here (by the step benchmarks, `make compile-verdicts`, stored beside the kernels and keyed
by the method, the CPU's kind, the thread count and torch's version) says a compiled
step is faster by enough to earn its compile time back within the run's steps.
Without a verdict it runs eagerly, and the run's tags say why.
"""

from __future__ import annotations

import contextlib
import json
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


VERDICTS_FILE = "compile_verdicts.json"  # under the cache folder's inductor/


def verdict_key(method: str, device: torch.device) -> str:
    """The kind of machine a verdict holds for: a compiled step's gain hangs on the CPU's
    vector units (AMX or not), the thread count and the torch release."""
    if device.type == "cpu":
        flags = Path("/proc/cpuinfo").read_text() if Path("/proc/cpuinfo").exists() else ""
        where = (f"cpu-{torch.backends.cpu.get_cpu_capability()}"
                 f"{'-amx' if 'amx_tile' in flags else ''}-{torch.get_num_threads()}threads")
    else:
        where = torch.cuda.get_device_name(device)
    return f"{method}|{where}|torch-{torch.__version__}"


def verdicts_path(cache: Path) -> Path:
    return Path(cache) / "inductor" / VERDICTS_FILE


def save_verdict(cache: Path, key: str, eager_s: float, compiled_s: float,
                 compile_s: float) -> None:
    """Record one measurement: the seconds of an eager and of a compiled step, and of
    the first compiled step with empty kernel caches."""
    path = verdicts_path(cache)
    path.parent.mkdir(parents=True, exist_ok=True)
    verdicts = json.loads(path.read_text()) if path.exists() else {}
    verdicts[key] = {"eager_step_s": eager_s, "compiled_step_s": compiled_s,
                     "compile_s": compile_s}
    tmp = path.with_suffix(".tmp")
    tmp.write_text(json.dumps(verdicts, indent=1, sort_keys=True))
    tmp.replace(path)


def auto_compiles(cache: Path, key: str, steps: int) -> tuple[bool, str]:
    """--compile auto: whether to compile, and why, from this machine's verdict."""
    path = verdicts_path(cache)
    try:
        verdict = json.loads(path.read_text()).get(key) if path.exists() else None
    except (OSError, ValueError):
        verdict = None
    if verdict is None:
        return False, ("auto: eager, no compiled step measured on this kind of machine "
                       "(make compile-verdicts)")
    gain = verdict["eager_step_s"] / verdict["compiled_step_s"]
    saved = steps * (verdict["eager_step_s"] - verdict["compiled_step_s"])
    if saved > verdict["compile_s"]:
        return True, f"auto: compiled, a compiled step measured {gain:.2f}x here"
    return False, (f"auto: eager, a compiled step measured {gain:.2f}x here, too little to "
                   f"earn back its {verdict['compile_s']:.0f} s compile in {steps} steps")
