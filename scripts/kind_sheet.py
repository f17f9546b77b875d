"""A contact sheet of a varied set's kinds: for each category, the first model of every
kind it draws, in six of its rendered views, read from the render cache.

    python scripts/kind_sheet.py --dataset paper-hard-8 [--category car] [--out FILE]

The set must be rendered first (`bench render --dataset NAME`). The default file is
docs/kinds_<dataset>_<category>.png.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from bench.data import cache, realism, shapes
from bench.data.contact import contact_sheet
from bench.data.spec import load_spec
from bench.errors import ConfigError

REPO = Path(__file__).resolve().parents[1]


def first_of_each_kind(spec, category: str) -> list[tuple[int, str]]:
    """(model index, kind) for the first model of each kind, in the kinds' order."""
    kinds = spec.realism.kinds_of(category) or realism.VARIED_KINDS[category]
    found: dict[str, int] = {}
    for index in range(spec.models(category)):
        found.setdefault(shapes.kind_of(f"{category}_varied", index, kinds), index)
        if len(found) == len(set(kinds)):
            break
    return [(found[kind], kind) for kind in dict.fromkeys(kinds)]


def sheet(spec, category: str, cache_dir: Path):
    folder = cache.category_dir(spec, cache_dir, category)
    if not (folder / "images.npy").is_file():
        raise ConfigError(f"{folder} is not rendered; run `bench render --dataset "
                          f"{spec.name} --category {category}` first")
    images = np.load(folder / "images.npy", mmap_mode="r")
    views = np.load(folder / "views.npz")
    rows = first_of_each_kind(spec, category)
    picked = [index for index, _ in rows]
    names = [f"{views['model_names'][i]}\n{kind}" for i, kind in rows]
    return contact_sheet(images[picked], views["azimuth"][picked], views["elevation"][picked],
                         names, rows=len(rows))


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--dataset", required=True, help="a varied set's name or spec path")
    parser.add_argument("--category", help="one category (default: each of the set's)")
    parser.add_argument("--out", help="the PNG to write (with --category only)")
    parser.add_argument("--cache-dir", default=str(REPO / ".cache"), help="render cache")
    args = parser.parse_args(argv)
    try:
        spec = load_spec(args.dataset)
        if spec.realism.shapes != "varied":
            raise ConfigError(f"{spec.name} has no varied shapes, so no kinds")
        if args.out and not args.category:
            raise ConfigError("--out names one file: give --category too")
        categories = [args.category] if args.category else list(spec.categories)
        if args.category and args.category not in spec.categories:
            raise ConfigError(f"{spec.name} has no category {args.category!r}")
        for category in categories:
            out = Path(args.out or REPO / "docs" / f"kinds_{spec.name}_{category}.png")
            sheet(spec, category, Path(args.cache_dir)).save(out)
            print(out)
    except ConfigError as error:
        print(f"kind_sheet: {error}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
