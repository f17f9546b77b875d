"""Figures shared by runs and reports (seaborn/matplotlib, headless)."""

from __future__ import annotations

import numpy as np


def pyplot():
    """matplotlib's pyplot on the headless Agg backend."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def azimuth_scatter(true_azimuth, predicted_azimuth, true_elevation, title: str, path) -> None:
    """The paper's figure: predicted vs true azimuth, coloured by true elevation."""
    plt = pyplot()
    import seaborn as sns

    fig, ax = plt.subplots(figsize=(4.2, 3.6), dpi=120)
    points = sns.scatterplot(x=np.asarray(true_azimuth), y=np.asarray(predicted_azimuth),
                             hue=np.asarray(true_elevation), palette="viridis", s=6,
                             linewidth=0, ax=ax, legend=False)
    norm = plt.Normalize(np.min(true_elevation), np.max(true_elevation))
    mappable = plt.cm.ScalarMappable(cmap="viridis", norm=norm)
    fig.colorbar(mappable, ax=points, label="true elevation (°)")
    ax.set(xlim=(0, 360), ylim=(0, 360), xlabel="true azimuth (°)",
           ylabel="predicted azimuth (°)", title=title)
    ax.set_xticks(range(0, 361, 90))
    ax.set_yticks(range(0, 361, 90))
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def image_grid(rows, path, scale: int = 3) -> None:
    """Save rows of equally sized HWC float images in [0, 1] as one PNG."""
    from PIL import Image

    rows = [np.concatenate(list(row), axis=1) for row in rows]
    grid = np.concatenate(rows, axis=0)
    image = Image.fromarray(np.clip(grid * 255 + 0.5, 0, 255).astype(np.uint8))
    image.resize((image.width * scale, image.height * scale), Image.NEAREST).save(path)
