"""Viewpoint-preserving image perturbations, shared by the sampler and the methods.

A small zoom about the image centre, a brightness and per-channel gain, pixel noise and,
in the strong one, a grey square cut out: none of them moves the camera, so a perturbed
image keeps its label (flips and rotations would not). `--augment light` applies WEAK to
every image a network is trained on (bench/api.py says which fields), never to a
reconstruction target; a method draws its own views with ``Method.perturb``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

AUGMENTATIONS = ("none", "light")


@dataclass(frozen=True)
class Perturbation:
    noise: float = 0.03  # std of additive pixel noise
    jitter: float = 0.1  # max brightness and per-channel gain change
    scale: float = 0.05  # max relative zoom in or out
    cutout: float = 0.0  # side of one grey square cut out, as a share of the image side


WEAK = Perturbation()  # also what --augment light applies
# Photometric changes, noise and cutout that leave the viewpoint alone: FixMatch's "strong"
# view, kept within what a 32-pixel render survives.
STRONG = Perturbation(noise=0.06, jitter=0.3, scale=0.1, cutout=0.4)
NAMED = {"weak": WEAK, "strong": STRONG}


def named(how: str | Perturbation) -> Perturbation:
    """A Perturbation, or one of NAMED by name."""
    if isinstance(how, Perturbation):
        return how
    if how not in NAMED:
        raise ValueError(f"unknown perturbation {how!r}; known: {', '.join(NAMED)}")
    return NAMED[how]


def perturbation_option(default: str, help: str):
    """A method option (a field of its Options) that names one of NAMED. Its choices are
    field metadata, which bench.config checks when it builds the options, so a bad name is
    refused with the other bad input, before a run starts, and ``bench ls --options``
    lists them."""
    return field(default=default, metadata={"help": f"{help}: {' | '.join(NAMED)}",
                                            "choices": tuple(NAMED)})


def cut_out(images: np.ndarray, side: float, rng: np.random.Generator) -> np.ndarray:
    """Each image with one grey (0.5) square of ``side`` times its size, centred anywhere
    inside the image (so it may be clipped by the border)."""
    n, h, w, _ = images.shape
    half = side * np.array([h, w]) / 2
    centres = rng.uniform(0, 1, (n, 2)) * np.array([h, w])
    rows, cols = np.arange(h)[None, :] + 0.5, np.arange(w)[None, :] + 0.5
    inside = ((np.abs(rows - centres[:, :1]) < half[0])[:, :, None]
              & (np.abs(cols - centres[:, 1:]) < half[1])[:, None, :])
    return np.where(inside[..., None], np.float32(0.5), images)


def zoom(images: np.ndarray, scales: np.ndarray) -> np.ndarray:
    """Bilinear zoom of NHWC images about their centres, by 1/scale (borders repeat).
    Output pixel centre u samples the input at c + scale (u - c).

    Bilinear interpolation is separable, so it is two batched matrix products with
    per-image (size x size) interpolation matrices, much cheaper than gathering the four
    neighbours of every pixel (Mean Teacher perturbs two batches a step)."""
    n, h, w, channels = images.shape

    def interpolation(size: int) -> np.ndarray:
        centre = (size - 1) / 2
        coords = centre + scales[:, None] * (np.arange(size) - centre)[None]  # (n, size)
        coords = np.clip(coords, 0, size - 1)
        low = np.minimum(np.floor(coords).astype(np.int64), size - 2)
        above = (coords - low).astype(np.float32)
        matrix = np.zeros((n, size, size), np.float32)
        batch, rows = np.arange(n)[:, None], np.arange(size)[None, :]
        matrix[batch, rows, low] = 1 - above
        matrix[batch, rows, low + 1] += above
        return matrix

    rows = np.matmul(interpolation(h), images.reshape(n, h, w * channels))
    return np.matmul(interpolation(w)[:, None], rows.reshape(n, h, w, channels))


def perturb(images: np.ndarray, rng: np.random.Generator,
            how: Perturbation = WEAK) -> np.ndarray:
    """Float32 NHWC images in [0, 1] -> independently perturbed copies, clipped to [0, 1]."""
    n = images.shape[0]
    if n == 0:
        return images
    out = zoom(images, 1 + how.scale * rng.uniform(-1, 1, n))
    gain = (1 + how.jitter * rng.uniform(-1, 1, (n, 1, 1, 1))
            + how.jitter * rng.uniform(-1, 1, (n, 1, 1, 3)))
    out = out * gain + how.noise * rng.standard_normal(images.shape)
    if how.cutout > 0:  # drawn last, so the weak perturbation's draws are unchanged by it
        out = cut_out(out, how.cutout, rng)
    return np.clip(out, 0, 1).astype(np.float32)
