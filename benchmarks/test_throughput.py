"""Throughput of rendering, training steps and a matmul reference (`make perf`)."""

from __future__ import annotations

import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from stepping import method_and_batch

from bench.registry import METHODS


def _mean(benchmark) -> float:
    return benchmark.stats.stats.mean


@pytest.mark.parametrize("size", [32, 64], ids=["default-32px", "paper-64px"])
def test_render(benchmark, record, size):
    from bench.data import render, sources

    backend = render.pick_backend()
    renderer = render.Renderer(render.RenderSettings(size, backend=backend))
    meshes = sources.load_meshes(("procedural", "car", 0))
    azimuth, elevation = np.linspace(0, 360, 50), np.linspace(-20, 40, 50)
    benchmark.pedantic(renderer.render, args=(meshes, azimuth, elevation), rounds=5,
                       warmup_rounds=1)
    record(f"render {size}px ({backend}, 1 process)", _mean(benchmark),
           images_per_s=50 / _mean(benchmark), note="50 views of a 340-triangle car")


def test_matmul_fp32(benchmark, record):
    import torch

    a, b = torch.randn(1024, 1024), torch.randn(1024, 1024)
    benchmark.pedantic(torch.mm, args=(a, b), rounds=30, warmup_rounds=3)
    record("matmul_fp32", _mean(benchmark), gflops=2 * 1024**3 / _mean(benchmark) / 1e9,
           note="torch.mm 1024x1024")


# (method, settings): eager is the baseline of every ratio; compiled and bf16 are options.
STEP_CASES = [(name, settings) for name in METHODS.names()
              for settings in ([{"compile": "off"}, {"compile": "on"},
                                {"compile": "on", "precision": "bf16"}]
                               if METHODS.load(name).framework == "torch"
                               else [{}, {"precision": "bf16"}])]


def step_label(name: str, settings: dict) -> str:
    extra = [v for k, v in sorted(settings.items()) if v not in ("off", "fp32")]
    return f"train_step[{name}{''.join(', ' + ('compiled' if v == 'on' else v) for v in extra)}]"


@pytest.mark.parametrize("name, settings", STEP_CASES,
                         ids=[step_label(*case)[len("train_step["):-1] for case in STEP_CASES])
def test_train_step(benchmark, record, recorded, default_splits, name, settings, tmp_path):
    tick = time.perf_counter()
    method, batch = method_and_batch(name, default_splits, cache_dir=str(tmp_path), **settings)
    method.train_step(batch)  # compiles (JAX, --compile on) with an empty cache
    first = time.perf_counter() - tick
    for _ in range(2):
        method.train_step(batch)
    benchmark.pedantic(method.train_step, args=(batch,), rounds=15, warmup_rounds=2)
    seconds = _mean(benchmark)
    eager_label = step_label(name, {"compile": "off"})
    eager = [row["seconds"] for row in recorded if row["name"] == eager_label]
    if settings == {"compile": "on"} and eager:  # the verdict --compile auto reads
        from bench.config import cache_dir, resolve
        from bench.sdk import torch_compile

        torch_compile.save_verdict(cache_dir(resolve({})),
                                   torch_compile.verdict_key(name, method.device),
                                   eager[-1], seconds, first)
    flops = method.flops_per_step(batch)
    record(step_label(name, settings), seconds,
           images_per_s=method.images_per_step(batch) / seconds, gflops=flops / seconds / 1e9,
           note=f"{flops / 1e9:.2f} GFLOP/step ({METHODS.load(name).framework}), default "
                f"profile; build and first step {first:.1f} s with empty caches")


def test_cli_help_startup(benchmark, record):
    def run_help():
        subprocess.run([sys.executable, "-m", "bench.cli", "--help"], check=True,
                       capture_output=True)

    benchmark.pedantic(run_help, rounds=5, warmup_rounds=1)
    record("bench --help (new process)", _mean(benchmark), note="includes Python start-up")

# A new process up to the end of ours_jax's first training step on the default profile.
# XLA compilation dominates it, and the persistent cache set by ours_jax skips it on the
# second and later runs of a sweep.
JAX_START_UP = """
import sys
import jax
jax.config.update("jax_compilation_cache_dir", sys.argv[1])
sys.path.insert(0, sys.argv[2])
from stepping import method_and_batch
method, batch = method_and_batch("ours_jax")
method.flops_per_step(batch)
method.train_step(batch)
"""


def test_ours_jax_start_up(benchmark, record, default_splits, tmp_path):
    command = [sys.executable, "-c", JAX_START_UP, str(tmp_path / "xla"),
               str(Path(__file__).parent)]
    tick = time.perf_counter()
    subprocess.run(command, check=True, capture_output=True)  # fills the cache
    cold = time.perf_counter() - tick
    benchmark.pedantic(subprocess.run, args=(command,),
                       kwargs=dict(check=True, capture_output=True), rounds=2)
    note = "new process to the end of the first training step"
    record("ours_jax start-up, empty XLA cache", cold, note=note)
    record("ours_jax start-up, warm XLA cache", _mean(benchmark), note=note)
