"""Reconstruction losses for 'ours' in PyTorch: l2, ssim and perceptual (VGG16).

Every loss is a per-batch mean (over images and pixels), so that its weight reads the
same at any image size. Pretrained VGG16 weights are never downloaded: ``perceptual``
loads them from ``--vgg-weights`` or the torch hub cache and says what to provide.
"""

from __future__ import annotations

import os
import zipfile
from pathlib import Path

import torch
from torch import nn
from torch.nn import functional as F

from bench.errors import ConfigError
from bench.sdk import ssim

VGG_FILE = "vgg16-397923af.pth"  # torchvision's name for the ImageNet VGG16 weights
# torchvision's VGG16 `features` up to relu2_2 (index 8), the layer Johnson et al. use
# for their feature reconstruction loss; integers are conv widths, "M" a max-pool.
VGG_LAYERS = [64, 64, "M", 128, 128]
IMAGENET_MEAN = (0.485, 0.456, 0.406)
IMAGENET_STD = (0.229, 0.224, 0.225)


def l2(reconstruction: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    return ((reconstruction - target) ** 2).mean()


def ssim_loss(reconstruction: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """1 - mean SSIM, with a 7x7 Gaussian window per channel (bench/sdk/ssim.py)."""
    window = torch.from_numpy(ssim.gaussian_window()).expand(3, 1, ssim.WINDOW, ssim.WINDOW)
    window = window.contiguous().to(target)

    def blur(x):
        return F.conv2d(x, window, padding=ssim.WINDOW // 2, groups=3)

    return ssim.one_minus_ssim(blur, reconstruction, target)


def vgg16_relu2_2() -> nn.Sequential:
    layers, cin = [], 3
    for item in VGG_LAYERS:
        if item == "M":
            layers.append(nn.MaxPool2d(2, 2))
        else:
            layers += [nn.Conv2d(cin, item, 3, padding=1), nn.ReLU(inplace=False)]
            cin = item
    return nn.Sequential(*layers)


def find_vgg_weights(path: str = "") -> Path:
    """The VGG16 weights file: ``path``, else the torch hub cache's copy. A missing file,
    or one that is neither of torch.save's formats (a zip, or a pickle from before torch
    1.6), is a ConfigError, so a run is refused before it is stored."""
    candidates = [Path(path)] if path else []
    hub = Path(os.environ.get("TORCH_HOME", Path.home() / ".cache" / "torch"))
    candidates.append(hub / "hub" / "checkpoints" / VGG_FILE)
    for candidate in candidates:
        if candidate.is_file():
            with open(candidate, "rb") as handle:
                start = handle.read(2)
            if not (_is_torch_zip(candidate) or start[:1] == PICKLE_PROTOCOL_BYTE):
                raise ConfigError(f"vgg_weights {candidate} is not a torch weights file")
            return candidate
    raise ConfigError(
        f"the perceptual loss needs ImageNet VGG16 weights ({VGG_FILE}, torchvision's "
        f"state dict); none at {', '.join(map(str, candidates))}. Pass --set vgg_weights=FILE "
        f"or put the file in the torch hub cache; this harness never downloads it")


PICKLE_PROTOCOL_BYTE = b"\x80"  # how a pickle of protocol 2 or later starts


def _is_torch_zip(path: Path) -> bool:
    """A zip as torch.save writes one: a folder holding data.pkl (any other zip is not)."""
    if not zipfile.is_zipfile(path):
        return False
    try:
        with zipfile.ZipFile(path) as archive:
            return any(name.endswith("/data.pkl") for name in archive.namelist())
    except zipfile.BadZipFile:
        return False


class Perceptual(nn.Module):
    """Feature reconstruction loss on VGG16 relu2_2 (Johnson et al. 2016), frozen."""

    def __init__(self, weights_path: str = ""):
        super().__init__()
        self.features = vgg16_relu2_2()
        state = torch.load(find_vgg_weights(weights_path), map_location="cpu",
                           weights_only=True)
        wanted = {k.removeprefix("features."): v for k, v in state.items()
                  if k.startswith("features.")}
        own = self.features.state_dict()
        missing = [k for k in own if k not in wanted]
        if missing:
            raise ValueError(f"VGG16 weights lack {', '.join(missing)}")
        self.features.load_state_dict({k: wanted[k] for k in own})
        for parameter in self.features.parameters():
            parameter.requires_grad_(False)
        self.register_buffer("mean", torch.tensor(IMAGENET_MEAN).view(1, 3, 1, 1))
        self.register_buffer("std", torch.tensor(IMAGENET_STD).view(1, 3, 1, 1))

    def forward(self, reconstruction: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
        a = self.features((reconstruction - self.mean) / self.std)
        b = self.features((target - self.mean) / self.std)
        return ((a - b) ** 2).mean()


def make_recon_loss(name: str, vgg_weights: str = "", device="cpu"):
    if name == "l2":
        return l2
    if name == "ssim":
        return ssim_loss
    if name == "perceptual":
        return Perceptual(vgg_weights).to(device)
    raise ValueError(f"unknown reconstruction loss {name!r}")
