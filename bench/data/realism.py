"""Realism knobs of a dataset spec: shapes, backgrounds, light, materials and camera.

A spec's ``[realism]`` table sets them (docs/datasets.md). Every range is ``[low, high]``
and is drawn uniformly: scene settings (light, camera, background) once per view, material
settings once per model, each from its own seeded stream, so that a spec renders the same
images on every machine and adding a knob to a spec changes no other knob's draws. The
defaults are the plain renders the first sets were made with: a spec without the table
keeps its digest and its cache.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

BACKGROUNDS = ("plain", "noise", "photo")
SHAPES = ("basic", "varied")
# The kinds of each category's varied shapes (bench/data/shapes.py), in the order its
# models draw from
VARIED_KINDS = {"car": ("saloon", "hatchback", "estate", "suv", "pickup", "van", "coupe"),
                "chair": ("side", "armchair", "stool", "office", "bench"),
                "aeroplane": ("airliner", "propeller", "fighter", "glider")}
# Kinds whose front and back look alike (a shuttle with a cab at each end, a tandem-wing
# aeroplane), so their azimuth is known only up to a half turn. A category draws them only
# where ``realism.kinds`` lists them: sets that list none keep the models they had.
LISTED_ONLY_KINDS = {"car": ("shuttle",), "aeroplane": ("tandem",)}
PHOTO_SUFFIXES = (".jpg", ".jpeg", ".png")


def _range(default: float, help_text: str, low: float, high: float):
    return field(default=(default, default),
                 metadata={"help": help_text, "bounds": (low, high), "kind": ("float", 2)})


def _number(default: float, help_text: str, low: float, high: float):
    return field(default=default, metadata={"help": help_text, "bounds": (low, high),
                                            "kind": "float"})


@dataclass(frozen=True)
class Realism:
    shapes: str = field(default="basic", metadata={
        "help": "'basic': one family per category; 'varied': sub-families per category "
                "(bench/data/shapes.py)", "choices": SHAPES, "kind": "str"})
    kinds: tuple = field(default=(), metadata={
        "help": "with shapes = 'varied', the kinds the models are drawn from, uniformly "
                "over the list (a kind listed twice comes twice as often), e.g. "
                "[\"side\", \"armchair\", \"office\"]; a category none of whose kinds is "
                "listed draws from all of its own except the half-turn-symmetric "
                "'shuttle' and 'tandem', drawn only where listed", "kind": "names"})
    background: str = field(default="plain", metadata={
        "help": "'plain': the spec's background colour; 'noise': procedural colour fields "
                "and clutter; 'photo': random crops of the photographs under `photos`",
        "choices": BACKGROUNDS, "kind": "str"})
    photos: str = field(default="", metadata={
        "help": "folder of .jpg/.png photographs for background = 'photo'", "kind": "str"})
    photo_package: str = field(default="", metadata={
        "help": "the Debian package that installs `photos` (named in the error when they "
                "are missing)", "kind": "str"})
    light_azimuth: tuple = _range(-25.0, "key light azimuth in the camera's frame, degrees",
                                  -180.0, 180.0)
    light_elevation: tuple = _range(30.0, "key light elevation in the camera's frame, degrees",
                                    -89.0, 89.0)
    light_intensity: tuple = _range(2.5, "key light intensity (pyrender units)", 0.0, 20.0)
    light_tint: float = _number(0.0, "largest departure of each of the light's colour "
                                     "channels from white", 0.0, 1.0)
    ambient: tuple = _range(0.45, "ambient light, grey level", 0.0, 1.0)
    part_colours: float = _number(0.0, "chance that each connected part of a model gets a "
                                       "colour of its own", 0.0, 1.0)
    albedo_jitter: float = _number(0.0, "spread of each face's brightness about its part's "
                                        "(a mottled texture), as a fraction", 0.0, 0.9)
    metallic: tuple = _range(0.2, "metallic factor per model (specular sheen)", 0.0, 1.0)
    roughness: tuple = _range(0.8, "roughness factor per model (lower: sharper highlights)",
                              0.0, 1.0)
    distance: tuple = _range(1.0, "camera distance as a multiple of the plain renders'",
                             0.5, 4.0)
    focal: tuple = _range(1.0, "focal length as a multiple of the plain renders'", 0.25, 4.0)
    shift: float = _number(0.0, "largest principal-point shift, as a fraction of half the "
                                "image, in each direction", 0.0, 0.5)

    @property
    def plain(self) -> bool:
        return self == Realism()

    def family(self, category: str) -> str:
        """The procedural family that makes ``category``'s models."""
        return category if self.shapes == "basic" else f"{category}_varied"

    def kinds_of(self, category: str) -> tuple:
        """The kinds ``category``'s varied models are drawn from, uniformly, as ``kinds``
        lists them (a kind listed twice is drawn twice as often); () where it lists none of
        the category's, which leaves them all."""
        own = VARIED_KINDS.get(category, ()) + LISTED_ONLY_KINDS.get(category, ())
        return tuple(k for k in self.kinds if k in own)

    def scene_varies(self) -> bool:
        """Whether any per-view draw differs from the plain renders'."""
        plain = Realism()
        return any(getattr(self, name) != getattr(plain, name) for name in SCENE_KNOBS)


SCENE_KNOBS = ("background", "light_azimuth", "light_elevation", "light_intensity",
               "light_tint", "ambient", "distance", "focal", "shift")
KNOBS = {f.name: f for f in dataclasses.fields(Realism)}


def from_table(table, fail) -> Realism:
    """A Realism from a spec's ``[realism]`` table; ``fail`` raises with a message."""
    from bench.config import is_kind

    if not isinstance(table, dict):
        fail(f"realism takes a [realism] table, got {table!r}")
    unknown = sorted(set(table) - set(KNOBS))
    if unknown:
        fail(f"unknown [realism] keys {', '.join(unknown)}; known: {', '.join(KNOBS)}")
    values = {}
    for name, value in table.items():
        meta = KNOBS[name].metadata
        if meta["kind"] == ("float", 2):
            if not (isinstance(value, list) and len(value) == 2
                    and all(is_kind("float", v, finite=True) for v in value)):
                fail(f"realism.{name} takes [low, high], two finite numbers, got {value!r}")
            value = (float(value[0]), float(value[1]))
        elif meta["kind"] == "names":
            if not (isinstance(value, list) and value and all(isinstance(v, str) for v in value)):
                fail(f"realism.{name} takes a list of kind names, got {value!r}")
            value = tuple(value)
        elif not is_kind(meta["kind"], value, finite=True):
            word = "a string" if meta["kind"] == "str" else "a finite number"
            fail(f"realism.{name} takes {word}, got {value!r}")
        values[name] = float(value) if meta["kind"] == "float" else value
    realism = Realism(**values)
    check(realism, fail)
    return realism


def check(realism: Realism, fail) -> None:
    """Every knob in its bounds, ranges not inverted, the object kept in view, the
    photographs there and readable; ``fail`` raises with a message."""
    for name, knob in KNOBS.items():
        value, meta = getattr(realism, name), knob.metadata
        if "choices" in meta and value not in meta["choices"]:
            fail(f"realism.{name} must be one of {', '.join(meta['choices'])}, got {value!r}")
        if "bounds" not in meta:
            continue
        low, high = meta["bounds"]
        pair = value if isinstance(value, tuple) else (value, value)
        if pair[0] > pair[1]:
            fail(f"realism.{name} range is inverted: [{pair[0]}, {pair[1]}]")
        if not low <= pair[0] <= pair[1] <= high:
            shown = list(value) if isinstance(value, tuple) else value
            fail(f"realism.{name} must lie in [{low}, {high}], got {shown}")
    known = [kind for table in (VARIED_KINDS, LISTED_ONLY_KINDS) for kinds in table.values()
             for kind in kinds]
    unknown = [kind for kind in realism.kinds if kind not in known]
    if unknown:
        fail(f"realism.kinds has {unknown[0]!r}, not a kind; the kinds are {', '.join(known)}")
    if realism.kinds and realism.shapes != "varied":
        fail("realism.kinds is for shapes = 'varied'")
    extent = largest_extent(realism)
    if extent > 1.0:
        fail(f"the object can leave the image: at distance {realism.distance[0]}, focal "
             f"{realism.focal[1]} and shift {realism.shift} it reaches {extent:.2f} of the "
             f"half-image; raise distance, or lower focal or shift")
    if realism.background == "photo":
        photo_files(realism, fail)
    elif realism.photos or realism.photo_package:
        fail("realism.photos and photo_package are for background = 'photo'")


# The plain renders' camera: at this distance from the unit-sphere model, with a field of
# view that leaves a margin around the sphere.
CAMERA_DISTANCE = 2.6
FOV_MARGIN = 1.08
PLAIN_HALF_FOV = math.asin(1.0 / CAMERA_DISTANCE) * FOV_MARGIN


def half_fov(focal: float) -> float:
    """The vertical half field of view (radians) at ``focal`` times the plain focal length."""
    return math.atan(math.tan(PLAIN_HALF_FOV) / focal)


def largest_extent(realism: Realism) -> float:
    """How far from the image centre the unit sphere can reach, in half-images, at the
    knobs' worst case (nearest camera, longest focal length, largest shift)."""
    angular = math.asin(min(1.0, 1.0 / (CAMERA_DISTANCE * realism.distance[0])))
    return math.tan(angular) / math.tan(half_fov(realism.focal[1])) + realism.shift


def photo_files(realism: Realism, fail) -> list[Path]:
    """The photographs of background = 'photo', each opened once; ``fail`` raises."""
    from PIL import Image, UnidentifiedImageError

    install = (f"; install them with: apt-get install -y {realism.photo_package}"
               if realism.photo_package else "")
    if not realism.photos:
        fail("background = 'photo' needs realism.photos, a folder of photographs")
    folder = Path(realism.photos)
    found = sorted(p for p in folder.iterdir() if p.suffix.lower() in PHOTO_SUFFIXES) \
        if folder.is_dir() else []
    if not found:
        fail(f"no .jpg or .png photographs in {folder}{install}")
    for path in found:
        try:
            with Image.open(path) as image:
                image.verify()
        except (OSError, UnidentifiedImageError, SyntaxError) as err:
            fail(f"photograph {path} cannot be read: {type(err).__name__}: {err}")
    return found


# --- draws ------------------------------------------------------------------------------

def draw_scenes(realism: Realism, seed_words: list[int], shape: tuple[int, int]) -> dict:
    """Per-view scene settings, arrays of ``shape`` (models, views) from a stream of their
    own: light, camera and a background seed for each view."""
    rng = np.random.default_rng([*seed_words, 2])

    def uniform(pair, *extra):
        return rng.uniform(pair[0], pair[1], size=(*shape, *extra))

    return {"light_azimuth": uniform(realism.light_azimuth),
            "light_elevation": uniform(realism.light_elevation),
            "light_intensity": uniform(realism.light_intensity),
            "light_colour": 1.0 - uniform((0.0, realism.light_tint), 3),
            "ambient": uniform(realism.ambient),
            "distance": uniform(realism.distance), "focal": uniform(realism.focal),
            "shift": uniform((-realism.shift, realism.shift), 2),
            "background_seed": rng.integers(0, 2**31, size=shape)}


def views_of(scenes: dict, model: int) -> dict:
    """One model's row of :func:`draw_scenes`."""
    return {key: value[model] for key, value in scenes.items()}


def dress(meshes, realism: Realism, rng: np.random.Generator):
    """``meshes`` with the material knobs applied (copies), and the pyrender material
    factors (metallic, roughness) drawn for the model, or None for pyrender's own."""
    import trimesh

    if realism.part_colours or realism.albedo_jitter:
        dressed = []
        for mesh in meshes:
            parts = mesh.split(only_watertight=False) if realism.part_colours else [mesh]
            for part in parts:
                colours = np.array(part.visual.face_colors, dtype=np.float64)
                if rng.random() < realism.part_colours:
                    colours[:, :3] = rng.uniform(30, 240, size=3)
                if realism.albedo_jitter:
                    gain = 1 + rng.uniform(-1, 1, size=(len(colours), 1)) * realism.albedo_jitter
                    colours[:, :3] *= gain
                part = part.copy()
                part.visual = trimesh.visual.ColorVisuals(
                    part, face_colors=np.clip(colours, 0, 255).astype(np.uint8))
                dressed.append(part)
        # one mesh again: the renderer draws and lights each mesh on its own
        meshes = [trimesh.util.concatenate(dressed)]
    plain = Realism()
    if (realism.metallic, realism.roughness) == (plain.metallic, plain.roughness):
        return meshes, None
    return meshes, (rng.uniform(*realism.metallic), rng.uniform(*realism.roughness))


def background(realism: Realism, side: int, seed: int, colour, photos=()) -> np.ndarray:
    """A (side, side, 3) float background in [0, 1] for one view."""
    if realism.background == "plain":
        return np.broadcast_to(np.asarray(colour, dtype=np.float64), (side, side, 3))
    rng = np.random.default_rng(seed)
    if realism.background == "photo":
        return _photo_crop(photos[rng.integers(len(photos))], side, rng)
    return _clutter(side, rng)


def _clutter(side: int, rng: np.random.Generator) -> np.ndarray:
    """A smooth random colour field with a few random rectangles and pixel noise: busy
    enough that the object's silhouette is not a free segmentation."""
    from PIL import Image, ImageDraw

    coarse = rng.uniform(0, 255, size=(4, 4, 3)).astype(np.uint8)
    image = Image.fromarray(coarse).resize((side, side), Image.BILINEAR)
    draw = ImageDraw.Draw(image)
    for _ in range(int(rng.integers(2, 7))):
        x0, y0 = rng.uniform(-0.2, 1.0, size=2) * side
        w, h = rng.uniform(0.1, 0.6, size=2) * side
        box = [float(x0), float(y0), float(x0 + w), float(y0 + h)]
        fill = tuple(int(c) for c in rng.integers(0, 256, size=3))
        (draw.ellipse if rng.random() < 0.5 else draw.rectangle)(box, fill=fill)
    pixels = np.asarray(image, dtype=np.float64) / 255
    return np.clip(pixels + rng.normal(0, 0.04, size=pixels.shape), 0, 1)


def _photo_crop(photo: np.ndarray, side: int, rng: np.random.Generator) -> np.ndarray:
    """A random square crop of a photograph (H, W, 3 uint8), resized to ``side``."""
    from PIL import Image

    height, width = photo.shape[:2]
    size = int(rng.integers(min(height, width) // 4, min(height, width) + 1))
    top, left = int(rng.integers(0, height - size + 1)), int(rng.integers(0, width - size + 1))
    crop = Image.fromarray(photo[top:top + size, left:left + size]).resize(
        (side, side), Image.BILINEAR)
    pixels = np.asarray(crop, dtype=np.float64) / 255
    return pixels[:, ::-1] if rng.random() < 0.5 else pixels


def load_photos(realism: Realism, longest: int = 512) -> list[np.ndarray]:
    """The photographs as uint8 arrays, shrunk so their longer side is ``longest``."""
    from PIL import Image

    def fail(message):
        raise ValueError(message)

    out = []
    for path in photo_files(realism, fail):
        with Image.open(path) as image:
            image = image.convert("RGB")
            image.thumbnail((longest, longest))
            out.append(np.asarray(image))
    return out
