"""SSIM's local statistics, written once for PyTorch tensors and JAX arrays alike: each
framework brings its own per-channel Gaussian blur, and the arithmetic here is shared."""

from __future__ import annotations

import numpy as np

WINDOW = 7  # pixels on a side; the window's sigma is 1.5, the usual SSIM setting
C1, C2 = 0.01**2, 0.03**2  # stabilisers for images in [0, 1]


def gaussian_window(size: int = WINDOW, sigma: float = 1.5) -> np.ndarray:
    """``size × size`` float32 weights that sum to 1."""
    x = np.arange(size, dtype=np.float32) - size // 2
    g = np.exp(-(x**2) / (2 * sigma**2))
    g /= g.sum()
    return np.outer(g, g).astype(np.float32)


def one_minus_ssim(blur, reconstruction, target):
    """1 − mean SSIM; ``blur`` is a Gaussian-window mean over each channel, keeping size."""
    mu_x, mu_y = blur(reconstruction), blur(target)
    var_x = blur(reconstruction**2) - mu_x**2
    var_y = blur(target**2) - mu_y**2
    cov = blur(reconstruction * target) - mu_x * mu_y
    ssim = ((2 * mu_x * mu_y + C1) * (2 * cov + C2)) / ((mu_x**2 + mu_y**2 + C1) *
                                                        (var_x + var_y + C2))
    return 1 - ssim.mean()
