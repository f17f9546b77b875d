"""One convolution's forward and backward pass in JAX and in PyTorch (`make perf`).

These are the layers of the default profile's encoder, at 128 images (f_v's batch in
ours). The ratios in reports/benchmarks.md show where ours_jax loses its time on a CPU.
"""

from __future__ import annotations

import numpy as np
import pytest

BATCH = 128
LAYERS = {  # name: (image side, input channels, output channels, stride)
    "32px-3to8-s1": (32, 3, 8, 1),
    "32px-8to8-s1": (32, 8, 8, 1),
    "32px-8to8-s2": (32, 8, 8, 2),
    "16px-16to16-s1": (16, 16, 16, 1),
    "8px-32to32-s2": (8, 32, 32, 2),
}


def jax_step(images: np.ndarray, kernel: np.ndarray, stride: int):
    import jax

    def loss(x, w):
        y = jax.lax.conv_general_dilated(x, w, (stride, stride), ((1, 1), (1, 1)),
                                         dimension_numbers=("NHWC", "HWIO", "NHWC"))
        return (y * y).sum()

    grad = jax.jit(jax.grad(loss, argnums=(0, 1)))
    x, w = jax.numpy.asarray(images), jax.numpy.asarray(kernel)
    return lambda: jax.block_until_ready(grad(x, w))


def torch_step(images: np.ndarray, kernel: np.ndarray, stride: int):
    import torch

    x = torch.from_numpy(images).permute(0, 3, 1, 2).requires_grad_()  # channels_last
    w = torch.from_numpy(kernel).permute(3, 2, 0, 1).contiguous(
        memory_format=torch.channels_last).requires_grad_()

    def step():
        x.grad = w.grad = None
        y = torch.nn.functional.conv2d(x, w, stride=stride, padding=1)
        (y * y).sum().backward()

    return step


@pytest.mark.parametrize("framework", ["torch", "jax"])
@pytest.mark.parametrize("layer", LAYERS)
def test_conv_layer(benchmark, record, layer, framework):
    side, cin, cout, stride = LAYERS[layer]
    rng = np.random.default_rng(0)
    images = rng.random((BATCH, side, side, cin), dtype=np.float32)
    kernel = (rng.random((3, 3, cin, cout), dtype=np.float32) - 0.5) * 0.1
    step = (jax_step if framework == "jax" else torch_step)(images, kernel, stride)
    step()  # compile (JAX)
    benchmark.pedantic(step, rounds=20, warmup_rounds=2)
    record(f"conv {layer} [{framework}]", benchmark.stats.stats.mean,
           images_per_s=BATCH / benchmark.stats.stats.mean,
           note="3x3 convolution, forward and backward (input and kernel gradients)")
