"""K seeds of one cell trained in one process, as one grouped network: the measurement
behind the decision in docs/protocol.md (several seeds in one process, or not).

K copies of the encoder become one network whose convolutions have ``groups=K`` (seed k's
channels see only seed k's), whose batch norms are per channel (so per seed) and whose
last layer is a batched matrix product; one Adam over it is K Adams, since Adam works
element by element. The batches of the K seeds are stacked along the channels, so every
seed keeps its own images, draws and perturbations. The steps below mirror
methods/regression.py and methods/fixmatch.py loss for loss; ``compare`` checks that K
grouped seeds give each seed's own losses, step by step, within float tolerance.
"""

from __future__ import annotations

import math

import numpy as np
import torch
from torch import nn

from bench.sdk import nets_torch as nets


class GroupedEncoder(nn.Module):
    """K ConvEncoders as one network: input (B, 3K, H, W), output (B, K, outputs)."""

    def __init__(self, encoders: list[nets.ConvEncoder]):
        super().__init__()
        self.seeds = len(encoders)
        layers = []
        for parts in zip(*(e.features for e in encoders), strict=True):
            first = parts[0]
            if isinstance(first, nn.Conv2d):
                layer = nn.Conv2d(first.in_channels * self.seeds,
                                  first.out_channels * self.seeds, first.kernel_size,
                                  first.stride, first.padding, bias=False, groups=self.seeds)
                layer.weight.data = torch.cat([p.weight.data for p in parts])
            elif isinstance(first, nn.BatchNorm2d):
                layer = nn.BatchNorm2d(first.num_features * self.seeds, first.eps,
                                       first.momentum)
                for name in ("weight", "bias"):
                    getattr(layer, name).data = torch.cat([getattr(p, name).data
                                                           for p in parts])
                for name in ("running_mean", "running_var"):
                    setattr(layer, name, torch.cat([getattr(p, name) for p in parts]))
            else:
                layer = first
            layers.append(layer)
        self.features = nn.Sequential(*layers)
        self.weight = nn.Parameter(torch.stack([e.fc.weight.data for e in encoders]))
        self.bias = nn.Parameter(torch.stack([e.fc.bias.data for e in encoders]))

    def forward(self, images: torch.Tensor) -> torch.Tensor:
        features = self.features(images)
        features = features.reshape(len(features), self.seeds, -1)
        return torch.einsum("bki,koi->bko", features, self.weight) + self.bias


def stacked(arrays: list[np.ndarray]) -> torch.Tensor:
    """The K seeds' NHWC batches as one (B, 3K, H, W) channels_last tensor."""
    return nets.to_nchw(np.concatenate(arrays, axis=-1), torch.device("cpu"))


class Together:
    """K built methods (regression or fixmatch) trained as one grouped network; their own
    networks stay untouched, their random streams draw the perturbations."""

    def __init__(self, methods: list):
        self.methods = methods
        self.net = GroupedEncoder([m.networks.viewpoint for m in methods]).to(
            memory_format=torch.channels_last)
        first = methods[0]
        self.optimizer = torch.optim.Adam(self.net.parameters(), lr=first.run.lr)
        self.fixmatch = first.name == "fixmatch"

    def losses(self, batches: list) -> torch.Tensor:
        positions = torch.stack([torch.from_numpy(b.labelled.positions) for b in batches], 1)
        labelled = [b.labelled.images for b in batches]
        if not self.fixmatch:
            out = self.net(stacked(labelled))
            return ((out - positions) ** 2).sum(-1).mean(0)
        options = self.methods[0].options
        cleans = [b.unlabelled.clean for b in batches]
        with torch.no_grad():
            weak = self.net(stacked([np.concatenate([m.perturb(c, "weak"), m.perturb(c, "weak")])
                                     for m, c in zip(self.methods, cleans, strict=True)]))
            first, second = nets.unit(weak).chunk(2)
            agree = (first * second).sum(-1) >= math.cos(math.radians(options.tau))
            pseudo = nets.unit(first + second)
        strong = [m.perturb(c, options.strong) for m, c in zip(self.methods, cleans,
                                                               strict=True)]
        out = self.net(torch.cat([stacked(labelled), stacked(strong)]))
        n = len(labelled[0])
        supervised = ((out[:n] - positions) ** 2).sum(-1).mean(0)
        errors = ((nets.unit(out[n:]) - pseudo) ** 2).sum(-1)
        return supervised + options.weight * (errors * agree).sum(0) / len(errors)

    def train_step(self, batches: list) -> list[float]:
        self.net.train()
        losses = self.losses(batches)
        self.optimizer.zero_grad(set_to_none=True)
        losses.sum().backward()
        self.optimizer.step()
        for method in self.methods:
            method.step += 1
        return losses.tolist()


def methods_and_batches(method_name: str, seeds: int, **settings) -> tuple[list, list]:
    """``seeds`` methods built as a sweep's seeds 0..K-1 are, each with its own batch."""
    from bench.config import resolve
    from bench.run import loop

    built, batches = [], []
    splits = None
    for seed in range(seeds):
        cfg = resolve({"method": method_name, "labels": 10, "seed": seed, "label_seed": 0,
                       **settings})
        splits = splits or loop.prepare(cfg, True).splits
        method = loop.build_method(cfg, splits)
        built.append(method)
        batches.append(loop.sampler_for(method, splits, cfg).next(0.5))
    return built, batches


def compare(method_name: str, seeds: int = 3, steps: int = 5) -> list[float]:
    """Per step, the largest gap between a seed's loss trained alone and trained grouped,
    over ``steps`` steps on fixed batches. The first step's is float32 rounding (the
    grouped convolutions sum in another order); Adam's early steps, which divide by tiny
    second moments, then amplify it, as another thread count does."""
    alone, batches = methods_and_batches(method_name, seeds, compile="off", threads=1)
    twins, _ = methods_and_batches(method_name, seeds, compile="off", threads=1)
    together = Together(twins)
    gaps = []
    for _ in range(steps):
        grouped = together.train_step(batches)
        gaps.append(max(abs(method.train_step(batch)["loss"] - value)
                        for method, batch, value in zip(alone, batches, grouped, strict=True)))
    return gaps
