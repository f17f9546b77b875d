"""Diagnostic for issue 14: can f_e -> f_d reproduce an image's colour at all?

Trains only the encoder and decoder of `ours` on car images with the true camera, the
target being the source itself (`same`) or another view (`other`), then prints the identity
ratio on validation and saves [source, target, decoded] rows. For example:

    .venv/bin/python scripts/probes/autoencoder_colour.py same 1500 [nobn|nobn_enc]
"""

import sys
import time

import numpy as np
import torch

from bench import plots, runner
from bench.config import resolve
from bench.sampling import as_float


def strip_batch_norm(network: torch.nn.Module) -> None:
    for i, layer in enumerate(network.features):
        if isinstance(layer, torch.nn.BatchNorm2d):
            network.features[i] = torch.nn.Identity()


def main(mode: str, steps: int, variant: str = "") -> None:
    torch.set_num_threads(1)
    cfg = resolve({"method": "ours", "labels": 10, "seed": 0, "threads": 1})
    prepared = runner.prepare(cfg, render_quiet=True)
    method = prepared.build_method()
    if variant == "nobn":
        strip_batch_norm(method.networks.decoder)
    if variant == "nobn_enc":
        strip_batch_norm(method.networks.encoder)
    train, rng = prepared.splits.train, np.random.default_rng(0)
    parameters = [*method.networks.encoder.parameters(), *method.networks.decoder.parameters()]
    optimizer = torch.optim.Adam(parameters, 1e-3)
    started = time.time()
    for step in range(steps):
        models = rng.integers(train.num_models, size=64)
        first = rng.integers(10, size=64)
        second = first if mode == "same" else (first + rng.integers(1, 10, size=64)) % 10
        source = method.tensor(as_float(train.images[models, first]))
        target = method.tensor(as_float(train.images[models, second]))
        cameras = method.tensor(train.positions[models, second].astype(np.float32))
        method.networks.train()
        loss = ((method.reconstruct(source, cameras) - target) ** 2).mean()
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
        if step % 200 == 0:
            print(step, round(loss.item(), 5), f"{time.time() - started:.0f}s", flush=True)
    val, n = prepared.splits.val, 64
    view = 0 if mode == "same" else 3
    source, target = as_float(val.images[:n, 0]), as_float(val.images[:n, view])
    cameras = val.positions[:n, view].astype(np.float32)
    decoded = method.decode(source, cameras)
    same = ((decoded - target) ** 2).mean()
    other = ((method.decode(source[np.roll(np.arange(n), 1)], cameras) - target) ** 2).mean()
    print("identity ratio", same / other, same, other)
    rows = [[s, t, d] for s, t, d in zip(source[:6], target[:6], decoded[:6], strict=True)]
    plots.image_grid(rows, f"autoencoder_{mode}{variant}{steps}.png")


if __name__ == "__main__":
    main(sys.argv[1], int(sys.argv[2]), sys.argv[3] if len(sys.argv) > 3 else "")
