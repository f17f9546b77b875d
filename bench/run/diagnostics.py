"""Does a decoder generate *conditionally*? Two ratios of reconstruction errors.

For pairs (I, I') of two views of one validation model, the reference error is that of
decoding I' from f_e(I) at the predicted camera f_v(I'):

- ``identity_ratio``: reference error / error when the embedding comes from a view of a
  *different* model (same cameras). About 1: the embedding carries no identity.
- ``pose_ratio``: reference error / error at the camera of a random other view (same
  embeddings). About 1: the decoder ignores the pose.

Lower is better for both. Errors are per-pixel mean squared errors in [0, 1] units.
"""

from __future__ import annotations

import numpy as np

from bench.api import stream
from bench.data.splits import ViewSet
from bench.run.sampling import as_float

DIAGNOSTIC_BATCH = 256


def derangement(n: int, rng: np.random.Generator) -> np.ndarray:
    """A permutation with no fixed point (every item goes somewhere else), n >= 2."""
    return (np.arange(n) + rng.integers(1, n)) % n if n > 1 else np.zeros(1, int)


def _decode_error(method, sources: np.ndarray, cameras: np.ndarray, targets: np.ndarray):
    errors = []
    for start in range(0, len(sources), DIAGNOSTIC_BATCH):
        part = slice(start, start + DIAGNOSTIC_BATCH)
        decoded = method.decode(sources[part], cameras[part])
        errors.append(((decoded - targets[part]) ** 2).mean(axis=(1, 2, 3)))
    return float(np.concatenate(errors).mean())


def decoder_ratios(method, viewset: ViewSet, seed: int) -> dict[str, float]:
    """identity_ratio, pose_ratio and the three mean errors, on one pair per model."""
    rng = stream(seed, "diagnostics")
    models, views = viewset.images.shape[:2]
    first = rng.integers(views, size=models)
    second = (first + rng.integers(1, views, size=models)) % views  # always another view
    index = np.arange(models)
    sources = as_float(viewset.images[index, first])
    targets = as_float(viewset.images[index, second])
    cameras = method.predict(targets).astype(np.float32)
    cameras /= np.maximum(np.linalg.norm(cameras, axis=-1, keepdims=True), 1e-7)
    other_model = derangement(models, rng)  # a different model's view as the source
    other_view = rng.permutation(models)  # the camera of some other validation view
    random_cameras = viewset.positions[other_view, rng.integers(views, size=models)]
    same = _decode_error(method, sources, cameras, targets)
    swapped = _decode_error(method, sources[other_model], cameras, targets)
    turned = _decode_error(method, sources, random_cameras.astype(np.float32), targets)
    return {"identity_ratio": same / max(swapped, 1e-12),
            "pose_ratio": same / max(turned, 1e-12), "recon_error": same,
            "recon_error_other_model": swapped, "recon_error_random_camera": turned}
