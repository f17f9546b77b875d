"""flax.nnx building blocks that mirror bench/sdk/nets_torch.py layer for layer.

Parity choices: NHWC activations; explicit (1, 1) padding (Flax "SAME" pads stride-2
convolutions asymmetrically, PyTorch pads both sides); PyTorch's default uniform
initialisation bounds 1/sqrt(fan_in); flattening in PyTorch's (C, H, W) order; and a
batch norm that updates running statistics like PyTorch (momentum 0.1, unbiased
variance), which Flax's own BatchNorm does not.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from flax import nnx

from bench.geometry import jax_look_at_rotation
from bench.sdk import ssim

BLOCKS = 5
COLOUR_HIDDEN_PER_WIDTH = 8  # as in nets_torch
PAD = ((1, 1), (1, 1))


def at_least_fp32(x):
    """bf16 (--precision bf16) up to fp32; fp32 and the parity tests' fp64 unchanged."""
    return x.astype(jnp.promote_types(x.dtype, jnp.float32))


def torch_uniform(fan_in: int):
    bound = 1.0 / fan_in**0.5

    def init(key, shape, dtype=jnp.float32):
        return jax.random.uniform(key, shape, dtype, -bound, bound)

    return init


class PatchConv(nnx.Conv):
    """A 3x3 convolution computed as (image patches) @ (kernel as a matrix): the same
    numbers as nnx.Conv and the same parameters, but faster in XLA's CPU backend for the
    layers :func:`lowered_as_patches` names. The patches are nine strided slices of the
    padded input; XLA's own conv_general_dilated_patches measured slower still."""

    def __call__(self, x):
        kernel = self.kernel[...]
        if self.dtype is not None:
            x, kernel = x.astype(self.dtype), kernel.astype(self.dtype)
        stride = self.strides if isinstance(self.strides, int) else self.strides[0]
        padded = jnp.pad(x, ((0, 0), *PAD, (0, 0)))
        rows, cols = (x.shape[1] - 1) // stride + 1, (x.shape[2] - 1) // stride + 1
        patches = jnp.concatenate(
            [padded[:, i:i + stride * (rows - 1) + 1:stride, j:j + stride * (cols - 1) + 1:stride]
             for i in range(3) for j in range(3)], axis=-1)  # features: (row, col, channel)
        y = patches @ kernel.reshape(-1, kernel.shape[-1])
        return y if self.bias is None else y + self.bias[...].astype(y.dtype)


def lowered_as_patches(stride: int) -> bool:
    """Where patches + matmul measured faster than XLA's convolution, forward and
    backward: the stride-2 layers only (the per-layer numbers are in reports/benchmarks.md;
    the probe that measured them is `git show 609d8c0:scripts/probes/jax_patch_conv.py`)."""
    return stride == 2


def conv(cin: int, cout: int, stride: int, rngs: nnx.Rngs, bias: bool = False,
         dtype=None) -> nnx.Conv:
    """``dtype`` is the computation's (bf16 for --precision bf16); weights stay fp32."""
    fan_in = cin * 9
    kind = PatchConv if lowered_as_patches(stride) else nnx.Conv
    return kind(cin, cout, (3, 3), strides=stride, padding=PAD, use_bias=bias,
                kernel_init=torch_uniform(fan_in), bias_init=torch_uniform(fan_in),
                dtype=dtype, rngs=rngs)


def linear(cin: int, cout: int, rngs: nnx.Rngs, dtype=None) -> nnx.Linear:
    return nnx.Linear(cin, cout, kernel_init=torch_uniform(cin),
                      bias_init=torch_uniform(cin), dtype=dtype, rngs=rngs)


class BatchNorm(nnx.Module):
    """Batch norm over N, H, W with PyTorch's running-statistics update."""

    def __init__(self, features: int, momentum: float = 0.1, epsilon: float = 1e-5):
        self.scale = nnx.Param(jnp.ones(features))
        self.bias = nnx.Param(jnp.zeros(features))
        self.mean = nnx.BatchStat(jnp.zeros(features))
        self.var = nnx.BatchStat(jnp.ones(features))
        self.momentum, self.epsilon = momentum, epsilon
        self.use_running_average = False  # nnx's .eval() / .train() switch this

    def __call__(self, x):
        dtype, x = x.dtype, at_least_fp32(x)  # statistics in fp32 at least, as torch autocast
        if self.use_running_average:
            mean, var = self.mean[...], self.var[...]
        else:
            mean, var = x.mean(axis=(0, 1, 2)), x.var(axis=(0, 1, 2))
            count = x.shape[0] * x.shape[1] * x.shape[2]
            unbiased = var * count / max(count - 1, 1)
            m = self.momentum
            self.mean[...] = (1 - m) * self.mean[...] + m * jax.lax.stop_gradient(mean)
            self.var[...] = (1 - m) * self.var[...] + m * jax.lax.stop_gradient(unbiased)
        out = (x - mean) / jnp.sqrt(var + self.epsilon) * self.scale[...] + self.bias[...]
        return out.astype(dtype)


class ConvBnRelu(nnx.Module):
    def __init__(self, cin: int, cout: int, stride: int, rngs: nnx.Rngs, dtype=None):
        self.conv = conv(cin, cout, stride, rngs, dtype=dtype)
        self.norm = BatchNorm(cout)

    def __call__(self, x):
        return jax.nn.relu(self.norm(self.conv(x)))


class ConvEncoder(nnx.Module):
    def __init__(self, image_size: int, width: int, outputs: int, rngs: nnx.Rngs,
                 dtype=None):
        layers, cin = [], 3
        for block in range(BLOCKS):
            cout = width * 2**block
            layers += [ConvBnRelu(cin, cout, 1, rngs, dtype),
                       ConvBnRelu(cout, cout, 2, rngs, dtype)]
            cin = cout
        self.layers = nnx.List(layers)
        side = image_size // 2**BLOCKS
        self.fc = linear(cin * side * side, outputs, rngs, dtype)

    def __call__(self, images):
        x = images
        for layer in self.layers:
            x = layer(x)
        code = self.fc(x.transpose(0, 3, 1, 2).reshape(x.shape[0], -1))  # torch's order
        return at_least_fp32(code)


class ConvDecoder(nnx.Module):
    def __init__(self, image_size: int, width: int, inputs: int, rngs: nnx.Rngs,
                 dtype=None, colour_offset: bool = True):
        self.side = image_size // 2**BLOCKS
        self.channels = width * 2 ** (BLOCKS - 1)
        self.fc = linear(inputs, self.channels * self.side * self.side, rngs, dtype)
        layers, cin = [], self.channels
        for block in reversed(range(BLOCKS)):
            cout = width * 2 ** max(block - 1, 0)
            layers += [ConvBnRelu(cin, cin, 1, rngs, dtype),
                       ConvBnRelu(cin, cout, 1, rngs, dtype)]
            cin = cout
        self.layers = nnx.List(layers)
        self.to_rgb = conv(cin, 3, 1, rngs, bias=True, dtype=dtype)
        self.colour_offset = colour_offset  # the image-wide colour offset of nets_torch
        if colour_offset:
            hidden = COLOUR_HIDDEN_PER_WIDTH * width
            self.colour_in = linear(inputs, hidden, rngs, dtype)
            self.colour_out = linear(hidden, 3, rngs, dtype)

    def __call__(self, code):
        x = jax.nn.relu(self.fc(code)).reshape(-1, self.channels, self.side, self.side)
        x = x.transpose(0, 2, 3, 1)
        for i, layer in enumerate(self.layers):
            if i % 2 == 0:  # nearest 2x upsampling opens each block
                x = jnp.repeat(jnp.repeat(x, 2, axis=1), 2, axis=2)
            x = layer(x)
        logits = self.to_rgb(x)
        if self.colour_offset:
            logits = logits + self.colour_out(jax.nn.relu(self.colour_in(code)))[:, None, None]
        return jax.nn.sigmoid(at_least_fp32(logits))


def unit(positions):
    return positions / jnp.maximum(jnp.linalg.norm(positions, axis=-1, keepdims=True), 1e-7)


def rotate_points(points, camera_positions):
    """Object-frame points (B, k, 3) into each camera's frame: R(v)ᵀ x."""
    rotation = jax_look_at_rotation(camera_positions)
    return jnp.einsum("bji,bkj->bki", rotation, points)


def position_loss(predicted, target):
    return ((predicted - target) ** 2).sum(axis=-1).mean()


def l2(reconstruction, target):
    return ((reconstruction - target) ** 2).mean()


def ssim_loss(reconstruction, target):
    """1 - mean SSIM with a 7x7 Gaussian window, as bench/sdk/losses_torch.py."""
    window = jnp.tile(jnp.asarray(ssim.gaussian_window())[:, :, None, None], (1, 1, 1, 3))
    pad = ssim.WINDOW // 2

    def blur(img):
        return jax.lax.conv_general_dilated(img, window, (1, 1), ((pad, pad), (pad, pad)),
                                            dimension_numbers=("NHWC", "HWIO", "NHWC"),
                                            feature_group_count=3)

    return ssim.one_minus_ssim(blur, reconstruction, target)


RECON_LOSSES = {"l2": l2, "ssim": ssim_loss}
