"""PyTorch building blocks shared by the torch methods (the paper's §4.2 design)."""

from __future__ import annotations

import numpy as np
import torch
from torch import nn
from torch.nn import functional as F

from bench.geometry import torch_look_at_rotation

BLOCKS = 5
COLOUR_HIDDEN_PER_WIDTH = 8  # the decoder's colour offset: 64 hidden units at width 8


def conv_bn_relu(cin: int, cout: int, stride: int = 1) -> list[nn.Module]:
    return [nn.Conv2d(cin, cout, 3, stride, 1, bias=False), nn.BatchNorm2d(cout),
            nn.ReLU(inplace=True)]


class ConvEncoder(nn.Module):
    """Five blocks of two 3x3 convolutions (the second with stride 2), channels C, 2C, ...,
    then one fully connected layer to ``outputs`` numbers."""

    def __init__(self, image_size: int, width: int, outputs: int):
        super().__init__()
        layers, cin = [], 3
        for block in range(BLOCKS):
            cout = width * 2**block
            layers += conv_bn_relu(cin, cout) + conv_bn_relu(cout, cout, stride=2)
            cin = cout
        self.features = nn.Sequential(*layers)
        side = image_size // 2**BLOCKS
        self.fc = nn.Linear(cin * side * side, outputs)

    def forward(self, images: torch.Tensor) -> torch.Tensor:
        return self.fc(torch.flatten(self.features(images), 1))


class ConvDecoder(nn.Module):
    """The mirror of :class:`ConvEncoder`: a fully connected layer to a small feature map,
    then five blocks of (2x nearest upsampling, two 3x3 convolutions), then RGB; plus an
    image-wide colour offset, a two-layer perceptron from the code to three logits added to
    every pixel before the sigmoid.

    Why the offset: at width 8 the convolution stack alone never learned the cars' colour,
    not even when handed it as an input (issue 14; the probe is
    `git show 609d8c0:scripts/probes/decoder_colour.py`). A single offset per image is
    what colour needs here, and the sigmoid confines it to the
    object: on the white background the logits are saturated, so the offset barely moves
    those pixels. It reads only the code, so f_d still sees nothing but R(v')ᵀ f_e(I)."""

    def __init__(self, image_size: int, width: int, inputs: int, colour_offset: bool = True):
        super().__init__()
        self.side = image_size // 2**BLOCKS
        self.channels = width * 2 ** (BLOCKS - 1)
        self.fc = nn.Linear(inputs, self.channels * self.side * self.side)
        layers, cin = [], self.channels
        for block in reversed(range(BLOCKS)):
            cout = width * 2 ** max(block - 1, 0)
            layers += [nn.Upsample(scale_factor=2, mode="nearest")]
            layers += conv_bn_relu(cin, cin) + conv_bn_relu(cin, cout)
            cin = cout
        self.features = nn.Sequential(*layers)
        self.to_rgb = nn.Conv2d(cin, 3, 3, 1, 1)
        hidden = COLOUR_HIDDEN_PER_WIDTH * width
        self.colour = (nn.Sequential(nn.Linear(inputs, hidden), nn.ReLU(),
                                     nn.Linear(hidden, 3)) if colour_offset else None)

    def forward(self, code: torch.Tensor) -> torch.Tensor:
        x = F.relu(self.fc(code)).view(-1, self.channels, self.side, self.side)
        logits = self.to_rgb(self.features(x))
        if self.colour is not None:
            logits = logits + self.colour(code)[:, :, None, None]
        return torch.sigmoid(logits)


def to_nchw(images: np.ndarray, device) -> torch.Tensor:
    """NHWC numpy -> NCHW tensor whose memory stays NHWC (channels_last, fast on CPU)."""
    dtype = np.float64 if images.dtype == np.float64 else np.float32  # float64: parity tests
    tensor = torch.from_numpy(np.ascontiguousarray(images, dtype=dtype)).to(device)
    return tensor.permute(0, 3, 1, 2)


def position_loss(predicted: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """Per-batch mean of the squared distance between camera positions."""
    return ((predicted - target) ** 2).sum(dim=-1).mean()


def unit(positions: torch.Tensor) -> torch.Tensor:
    return positions / positions.norm(dim=-1, keepdim=True).clamp_min(1e-7)


def rotate_points(points: torch.Tensor, camera_positions: torch.Tensor) -> torch.Tensor:
    """Object-frame points (B, k, 3) into the frame of a camera at each position: R(v)ᵀ x."""
    rotation = torch_look_at_rotation(camera_positions)  # (B, 3, 3) camera -> object
    return torch.einsum("bji,bkj->bki", rotation, points)
