"""Diagnostic for issue 14: can f_e -> f_d reproduce an image's colour at all?

Trains only the encoder and decoder of `ours` on car images with the true camera, the
target being the source itself (`same`), another view (`other`), or 32 fixed training
images to overfit (`overfit`), then prints the identity ratio on validation, how well a
linear read-out of f_e(I) predicts the cars' colour, and saves [source, target, decoded]
rows. For example:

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
    if variant == "enc2x2":  # f_e keeps a 2x2 map before its fully connected layer
        encoder = method.networks.encoder
        encoder.features = encoder.features[:-6]  # drop the last block (2 convs, BN, ReLU)
        encoder.fc = torch.nn.Linear(8 * 8 * 2 * 2, encoder.fc.out_features)
    train, rng = prepared.splits.train, np.random.default_rng(0)
    parameters = [*method.networks.encoder.parameters(), *method.networks.decoder.parameters()]
    optimizer = torch.optim.Adam(parameters, 3e-3 if variant == "lr3e-3" else 1e-3)
    started = time.time()
    for step in range(steps):
        models = rng.integers(train.num_models, size=64)
        first = rng.integers(10, size=64)
        second = first if mode == "same" else (first + rng.integers(1, 10, size=64)) % 10
        if mode == "overfit":  # 32 fixed training images, each its own target
            models, first = np.arange(32), np.zeros(32, int)
            second = first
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
    # Does the embedding carry the colour? Least squares from f_e(I) to each image's mean
    # chroma (R - G, B - G over its non-white pixels), fitted on training models and
    # scored on validation ones.
    def chroma_and_codes(viewset):
        images = as_float(viewset.images[:, 0])
        mask = images.min(axis=-1) < 0.9
        chroma = np.stack([((im[..., 0] - im[..., 1])[m].mean(),
                            (im[..., 2] - im[..., 1])[m].mean())
                           for im, m in zip(images, mask, strict=True)])
        method.networks.eval()
        with torch.no_grad():
            codes = method.networks.encoder(method.tensor(images)).numpy()
        return chroma, np.c_[codes, np.ones(len(codes))]

    fit_chroma, fit_design = chroma_and_codes(train)
    chroma, design = chroma_and_codes(val)
    weights = np.linalg.lstsq(fit_design, fit_chroma, rcond=1e-6)[0]
    residual = ((design @ weights - chroma) ** 2).sum(0)
    total = ((chroma - chroma.mean(0)) ** 2).sum(0)
    print("chroma R^2 of a linear read-out of f_e(I) (validation):", 1 - residual / total)
    rows = [[s, t, d] for s, t, d in zip(source[:6], target[:6], decoded[:6], strict=True)]
    plots.image_grid(rows, f"autoencoder_{mode}{variant}{steps}.png")


if __name__ == "__main__":
    main(sys.argv[1], int(sys.argv[2]), sys.argv[3] if len(sys.argv) > 3 else "")
