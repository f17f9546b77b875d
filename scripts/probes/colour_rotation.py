"""Diagnostic for issue 14: does rotating the embedding stop f_e -> f_d carrying colour?

Trains ours' f_e and f_d alone (no f_v: the true camera of the target view is used, so
this is ours with a perfect viewpoint network) on car pairs (I, I') of the default
profile, then reports on validation models the identity ratio and how much of the
targets' chroma (R - G, B - G over object pixels) the decoded images reproduce (R²).

    .venv/bin/python scripts/probes/colour_rotation.py VARIANT [STEPS]

VARIANT is a "+"-joined set of:
  rot      the paper's design: f_d(R(v')ᵀ f_e(I))
  norot    f_d(f_e(I)): no rotation (f_d cannot know the target view)
  norm     f_d also gets each rotated point's norm (rotation-invariant by construction)
  dec4     f_d starts from a 4x4 map instead of 1x1 (its first two blocks dropped)
  fgw      the L2 weighs object pixels 4x
  lr3      Adam at 3e-3 instead of 1e-3
  leak     f_d also gets the unrotated f_e(I) (a diagnostic: breaks the method)
  oracle   f_d also gets the target's true chroma (a diagnostic: can f_d paint colour?)
  loud     the oracle's chroma scaled 5x (does its share of f_d's input matter?)
  wide     f_d 4x as wide
  camera   f_d gets the target camera position instead of any embedding (with oracle:
           can f_d alone draw a pose in a given colour?)
  nooffset f_d without its image-wide colour offset (f_d as it was before issue 14's fix;
           the numbers in the variants above were measured that way)
"""

import sys
import time

import numpy as np
import torch
from torch import nn

from bench import runner
from bench.config import resolve
from bench.sampling import as_float
from methods import nets_torch as nets

POINTS = 64


def build(variant: set[str], width: int):
    encoder = nets.ConvEncoder(32, width, 3 * POINTS)
    extra = (POINTS if "norm" in variant else 0) + (3 * POINTS if "leak" in variant else 0) \
        + (2 if "oracle" in variant else 0)
    inputs = (3 if "camera" in variant else 3 * POINTS) + extra
    decoder = nets.ConvDecoder(32, 4 * width if "wide" in variant else width, inputs,
                               colour_offset="nooffset" not in variant)
    if "dec4" in variant:
        decoder.side, decoder.channels = 4, 4 * width
        decoder.fc = nn.Linear(inputs, decoder.channels * 16)
        decoder.features = decoder.features[14:]  # drop two (upsample, conv, conv) blocks

    def decode(source, cameras, target_chroma=None):
        canonical = encoder(source).view(source.shape[0], POINTS, 3)
        points = canonical if "norot" in variant else nets.rotate_points(canonical, cameras)
        code = [cameras if "camera" in variant else points.flatten(1)] \
            + ([points.norm(dim=-1)] if "norm" in variant else []) \
            + ([canonical.flatten(1)] if "leak" in variant else []) \
            + ([(20 if "loud" in variant else 4) * target_chroma] if "oracle" in variant
               else [])
        return decoder(torch.cat(code, 1))

    return encoder, decoder, decode


def chroma(images: np.ndarray, mask: np.ndarray) -> np.ndarray:
    return np.array([[(im[..., 0] - im[..., 1])[m].mean(), (im[..., 2] - im[..., 1])[m].mean()]
                     for im, m in zip(images, mask, strict=True)])


def torch_chroma(images: torch.Tensor) -> torch.Tensor:
    """Mean (R - G, B - G) over object pixels of NCHW images: the oracle variant's input."""
    mask = (images.amin(1) < 0.9).float()
    diff = torch.stack([images[:, 0] - images[:, 1], images[:, 2] - images[:, 1]], 1)
    return (diff * mask[:, None]).sum((2, 3)) / mask.sum((1, 2)).clamp_min(1)[:, None]


def tensor(images):
    """uint8 NHWC images as the float NCHW batch the networks take."""
    return nets.to_nchw(as_float(images), "cpu")


def car_splits():
    """One thread, seed 0, and the default profile's car data (as ours at 10%, seed 0)."""
    torch.set_num_threads(1)
    torch.manual_seed(0)
    prepared = runner.prepare(resolve({"method": "ours", "labels": 10, "seed": 0}),
                              render_quiet=True)
    return prepared, prepared.splits.train, prepared.splits.val


def main(variant_text: str, steps: int) -> None:
    variant = set(variant_text.split("+"))
    prepared, train, val = car_splits()

    encoder, decoder, decode = build(variant, prepared.cfg.width)
    optimizer = torch.optim.Adam([*encoder.parameters(), *decoder.parameters()],
                                 3e-3 if "lr3" in variant else 1e-3)
    rng, views, started = np.random.default_rng(0), train.images.shape[1], time.time()
    for step in range(steps):
        models = rng.integers(train.num_models, size=64)
        first = rng.integers(views, size=64)
        second = (first + rng.integers(1, views, size=64)) % views
        target = tensor(train.images[models, second])
        cameras = torch.from_numpy(train.positions[models, second].astype(np.float32))
        error = (decode(tensor(train.images[models, first]), cameras, torch_chroma(target))
                 - target) ** 2
        if "fgw" in variant:
            error = error * (1 + 3 * (target.amin(1, keepdim=True) < 0.9).float())
        loss = error.mean()
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
        if step % 500 == 0:
            print(step, round(loss.item(), 5), f"{time.time() - started:.0f}s", flush=True)
    n = val.num_models
    target = tensor(val.images[:, 3])
    cameras = torch.from_numpy(val.positions[:, 3].astype(np.float32))
    truth = target.permute(0, 2, 3, 1).numpy()
    mask = truth.min(-1) < 0.9
    wanted = chroma(truth, mask)
    with torch.no_grad():
        code = encoder(tensor(val.images[:, 0]))
    print(f"embedding: mean |value| {code.abs().mean():.3f}, spread over models "
          f"{code.std(0).mean():.3f}")
    for mode in ("eval", "train"):  # batch norm on running vs batch statistics
        encoder.train(mode == "train")
        decoder.train(mode == "train")
        with torch.no_grad():
            decoded = decode(tensor(val.images[:, 0]), cameras, torch_chroma(target))
            shuffled = decode(tensor(val.images[np.roll(np.arange(n), 1), 0]), cameras,
                              torch_chroma(target))
        same = ((decoded - target) ** 2).mean().item()
        other = ((shuffled - target) ** 2).mean().item()
        got = chroma(decoded.permute(0, 2, 3, 1).numpy(), mask)
        r2 = 1 - ((wanted - got) ** 2).sum(0) / ((wanted - wanted.mean(0)) ** 2).sum(0)
        corr = [np.corrcoef(wanted[:, i], got[:, i])[0, 1] for i in range(2)]
        print(f"{variant_text} [{mode}]: val L2 {same:.4f}, identity ratio {same / other:.3f}, "
              f"chroma R² (R-G, B-G) {r2.round(3)}, corr {np.round(corr, 3)}, "
              f"{time.time() - started:.0f}s")
    from bench import plots
    rows = [[t, d] for t, d in zip(truth[:8], decoded.permute(0, 2, 3, 1).numpy()[:8],
                                   strict=True)]
    plots.image_grid(rows, f"/tmp/probe/colour_{variant_text}.png")

if __name__ == "__main__":
    main(sys.argv[1], int(sys.argv[2]) if len(sys.argv) > 2 else 1500)
