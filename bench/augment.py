"""Viewpoint-preserving image perturbations, shared by the sampler and Mean Teacher.

A small zoom about the image centre, a brightness and per-channel gain, and pixel noise:
none of them moves the camera, so a perturbed image keeps its label. `--augment light`
applies them to every image a network is trained on (labelled images, f_e's source and
f_v's view of the pair target), never to a reconstruction target; Mean Teacher also
draws its two consistency views with them.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

AUGMENTATIONS = ("none", "light")


@dataclass(frozen=True)
class Perturbation:
    noise: float = 0.03  # std of additive pixel noise
    jitter: float = 0.1  # max brightness and per-channel gain change
    scale: float = 0.05  # max relative zoom in or out


LIGHT = Perturbation()


def zoom(images: np.ndarray, scales: np.ndarray) -> np.ndarray:
    """Bilinear zoom of NHWC images about their centres, by 1/scale (borders repeat).
    Output pixel centre u samples the input at c + scale (u - c).

    Bilinear interpolation is separable, so it is two batched matrix products with
    per-image (size x size) interpolation matrices: ten times faster than gathering the
    four neighbours of every pixel (Mean Teacher perturbs two batches a step)."""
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
            how: Perturbation = LIGHT) -> np.ndarray:
    """Float32 NHWC images in [0, 1] -> independently perturbed copies, clipped to [0, 1]."""
    n = images.shape[0]
    if n == 0:
        return images
    out = zoom(images, 1 + how.scale * rng.uniform(-1, 1, n))
    gain = (1 + how.jitter * rng.uniform(-1, 1, (n, 1, 1, 1))
            + how.jitter * rng.uniform(-1, 1, (n, 1, 1, 3)))
    out = out * gain + how.noise * rng.standard_normal(images.shape)
    return np.clip(out, 0, 1).astype(np.float32)
