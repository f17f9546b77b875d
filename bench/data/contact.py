"""Contact sheets: a grid of models x views captioned with azimuth/elevation."""

from __future__ import annotations

import numpy as np
from PIL import Image, ImageDraw

THUMB = 96


def contact_sheet(images, azimuth, elevation, names, rows: int = 8, cols: int = 6) -> Image.Image:
    """PNG-ready image; one row per model (its name on the left), one column per view."""
    rows, cols = min(rows, images.shape[0]), min(cols, images.shape[1])
    label_w, caption_h = 110, 14
    sheet = Image.new("RGB", (label_w + cols * THUMB, rows * (THUMB + caption_h)), "white")
    draw = ImageDraw.Draw(sheet)
    for r in range(rows):
        top = r * (THUMB + caption_h)
        draw.text((4, top + THUMB // 2), str(names[r]), fill="black")
        for c in range(cols):
            thumb = Image.fromarray(np.asarray(images[r, c])).resize((THUMB, THUMB),
                                                                     Image.NEAREST)
            left = label_w + c * THUMB
            sheet.paste(thumb, (left, top))
            draw.text((left + 2, top + THUMB), f"a{azimuth[r, c]:.0f} e{elevation[r, c]:.0f}",
                      fill="black")
    return sheet


def side_view_sheet(images, names, cols: int = 10) -> Image.Image:
    """Every model from one viewpoint, captioned with the end of its name: a model that
    faces another way than the others stands out."""
    rows = -(-len(images) // cols)
    caption_h = 14
    sheet = Image.new("RGB", (cols * THUMB, rows * (THUMB + caption_h)), "white")
    draw = ImageDraw.Draw(sheet)
    for index, (image, name) in enumerate(zip(images, names, strict=True)):
        left, top = (index % cols) * THUMB, (index // cols) * (THUMB + caption_h)
        sheet.paste(Image.fromarray(np.asarray(image)).resize((THUMB, THUMB), Image.NEAREST),
                    (left, top))
        draw.text((left + 2, top + THUMB), str(name).rsplit("/", 1)[-1][:15], fill="black")
    return sheet
