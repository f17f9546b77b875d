"""A sheet of the realism knobs, one row each: the same models and views rendered with
every knob plain but one, then with the chosen set's knobs together.

    python scripts/knob_sheet.py [--dataset paper-hard-4] [--out docs/realism_knobs.png]

A row whose knob needs photographs that are not installed is left out and named.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
from pathlib import Path

import numpy as np
from PIL import Image, ImageDraw

from bench.data import realism, render
from bench.data.procedural import FAMILIES
from bench.data.spec import load_spec
from bench.errors import ConfigError

REPO = Path(__file__).resolve().parents[1]
VIEWS = [(30.0, 20.0), (120.0, 10.0), (210.0, 30.0), (300.0, 0.0)]
MODELS = [("car", 3), ("chair", 4), ("aeroplane", 5)]
THUMB, LABEL_W = 80, 150


def rows_for(chosen: realism.Realism) -> list[tuple[str, realism.Realism]]:
    """(label, knobs) per row: each group of the chosen set's knobs alone, then all."""
    plain = realism.Realism()
    groups = {
        "plain": {},
        "shapes": {"shapes": "varied"},
        "background: noise": {"background": "noise"},
        "background: photo": {"background": "photo", "photos": chosen.photos or
                              "/usr/share/backgrounds/mate/nature",
                              "photo_package": "mate-backgrounds"},
        "light": {k: getattr(chosen, k) for k in ("light_azimuth", "light_elevation",
                                                  "light_intensity", "light_tint", "ambient")},
        "materials": {k: getattr(chosen, k) for k in ("part_colours", "albedo_jitter",
                                                      "metallic", "roughness")},
        "camera": {k: getattr(chosen, k) for k in ("distance", "focal", "shift")},
    }
    rows = [(label, dataclasses.replace(plain, **knobs)) for label, knobs in groups.items()]
    return rows + [("all (the set)", chosen)]


def render_row(knobs: realism.Realism, size: int) -> list[np.ndarray]:
    renderer = render.Renderer(render.RenderSettings(size, backend=render.pick_backend(),
                                                     realism=knobs))
    images = []
    try:
        for index, (category, model_id) in enumerate(MODELS):
            meshes = [FAMILIES.load(knobs.family(category))(model_id)]
            meshes, material = realism.dress(meshes, knobs, np.random.default_rng([index, 3]))
            scenes = (realism.views_of(realism.draw_scenes(knobs, [index], (1, len(VIEWS))), 0)
                      if knobs.scene_varies() else None)
            azimuths, elevations = zip(*VIEWS, strict=True)
            images += list(renderer.render(meshes, azimuths, elevations, scenes, material))
    finally:
        renderer.close()
    return images


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--dataset", default="paper-hard-4")
    parser.add_argument("--out", default=str(REPO / "docs" / "realism_knobs.png"))
    parser.add_argument("--size", type=int, default=64)
    args = parser.parse_args(argv)
    chosen = load_spec(args.dataset).realism
    rows = []
    for label, knobs in rows_for(chosen):
        try:
            realism.check(knobs, lambda message: (_ for _ in ()).throw(ConfigError(message)))
        except ConfigError as err:
            print(f"left out {label!r}: {err}", file=sys.stderr)
            continue
        rows.append((label, render_row(knobs, args.size)))
    columns = len(rows[0][1])
    sheet = Image.new("RGB", (LABEL_W + columns * THUMB, len(rows) * THUMB), "white")
    draw = ImageDraw.Draw(sheet)
    for r, (label, images) in enumerate(rows):
        draw.text((4, r * THUMB + THUMB // 2 - 6), label, fill="black")
        for c, image in enumerate(images):
            sheet.paste(Image.fromarray(image).resize((THUMB, THUMB), Image.NEAREST),
                        (LABEL_W + c * THUMB, r * THUMB))
    sheet.save(args.out)
    print(f"wrote {args.out}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
