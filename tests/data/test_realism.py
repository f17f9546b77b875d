"""The realism knobs of a dataset spec and the varied shape families."""

from __future__ import annotations

import numpy as np
import pytest
from PIL import Image

from bench.data import cache, realism
from bench.data.procedural import FAMILIES
from bench.data.spec import load_spec
from bench.errors import ConfigError
from tests.helpers import bench

PLAIN = 'categories = ["car"]\nmodels_per_category = 10\nviews = 3\n'


@pytest.mark.parametrize("family, kinds", [("car_varied", 7),
                                           ("chair_varied", 5), ("aeroplane_varied", 4)])
def test_varied_families_are_deterministic_and_hold_every_kind(family, kinds):
    from bench.data import shapes

    make = FAMILIES.load(family)
    first = make(4)
    assert np.array_equal(make(4).vertices, first.vertices)
    assert np.linalg.norm(first.vertices, axis=1).max() == pytest.approx(1.0)
    # the kind is the family's first draw, so the ids' kinds can be counted without meshes
    category = family.removesuffix("_varied")
    names = {"car": shapes.CAR_KINDS, "chair": shapes.CHAIR_KINDS,
             "aeroplane": shapes.AEROPLANE_KINDS}[category]
    drawn = {shapes.kind_of(family, i, names) for i in range(60)}
    assert len(names) == kinds and drawn == set(names)
    sizes = {len(make(i).faces) for i in range(12)}
    assert len(sizes) >= 3  # kinds differ in their parts, not only in proportions


def test_kinds_narrow_a_categorys_models_to_the_listed_ones(tmp_path):
    """realism.kinds: the chairs drawn only from the listed kinds; other categories, with
    none of their kinds listed, keep all of theirs; a spec without it keeps its sources."""
    (tmp_path / "narrow.toml").write_text(
        'categories = ["chair", "car"]\nmodels_per_category = 40\nviews = 3\n[realism]\n'
        'shapes = "varied"\nkinds = ["side", "armchair", "office"]\n')
    (tmp_path / "wide.toml").write_text(
        'categories = ["chair"]\nmodels_per_category = 40\nviews = 3\n[realism]\n'
        'shapes = "varied"\n')
    narrow, wide = (load_spec(str(tmp_path / f"{n}.toml")) for n in ("narrow", "wide"))
    assert narrow.realism.kinds_of("chair") == ("side", "armchair", "office")
    assert narrow.realism.kinds_of("car") == ()  # all of its own
    weighted = realism.Realism(shapes="varied", kinds=("side", "stool", "side", "van"))
    assert weighted.kinds_of("chair") == ("side", "stool", "side")  # side twice as often
    sources = cache.model_sources(narrow, "chair")[0]
    assert all(source[3] == ("side", "armchair", "office") for _, source in sources)
    assert all(len(source) == 3 for _, source in cache.model_sources(wide, "chair")[0])
    assert all(len(source) == 3 for _, source in cache.model_sources(narrow, "car")[0])
    from bench.data import shapes

    # the first draw picks the kind, so both specs' models share every later draw: a
    # model of a listed kind in both is the same mesh
    listed, every = ("side", "armchair", "office"), realism.VARIED_KINDS["chair"]
    narrow_kind = [shapes.kind_of("chair_varied", i, listed) for i in range(40)]
    wide_kind = [shapes.kind_of("chair_varied", i, every) for i in range(40)]
    assert set(narrow_kind) == set(listed)
    same = next(i for i in range(40) if wide_kind[i] == narrow_kind[i])
    assert np.array_equal(shapes.chair_varied(same, listed).vertices,
                          shapes.chair_varied(same).vertices)
    assert narrow.digest() != wide.digest()


def _coloured_points(mesh) -> set:
    """Each face corner with its face's colour, rounded: the shape and paint, whichever
    way a flat part happens to be split into triangles."""
    corners = np.round(mesh.triangles, 4).reshape(-1, 3).tolist()
    colours = np.repeat(mesh.visual.face_colors[:, :3], 3, axis=0).tolist()
    return {(*corner, *colour) for corner, colour in zip(corners, colours, strict=True)}


@pytest.mark.parametrize("family, kind", [("car_varied", "shuttle"),
                                          ("aeroplane_varied", "tandem")])
def test_a_listed_only_kind_is_alike_after_a_half_turn_and_drawn_only_where_listed(family,
                                                                                     kind):
    make = FAMILIES.load(family)
    half_turn = np.diag([-1.0, -1.0, 1.0, 1.0])  # about the vertical, through the centre
    for model_id in range(3):
        mesh = make(model_id, (kind,))
        turned = mesh.copy()
        turned.apply_transform(half_turn)
        assert _coloured_points(turned) == _coloured_points(mesh)
    other = make(0, realism.VARIED_KINDS[family.removesuffix("_varied")][:1])
    turned = other.copy()
    turned.apply_transform(half_turn)
    assert _coloured_points(turned) != _coloured_points(other)  # the test can tell
    category = family.removesuffix("_varied")
    assert kind not in realism.VARIED_KINDS[category]  # unlisted sets keep their models
    assert realism.Realism(shapes="varied", kinds=(kind, "side")).kinds_of(category) == (kind,)


def test_a_spec_without_knobs_keeps_its_digest(tmp_path):
    specs = []
    for folder, extra in (("a", ""), ("b", "[realism]\n"), ("c", '[realism]\nshapes = "varied"\n')):
        (tmp_path / folder).mkdir()
        (tmp_path / folder / "set.toml").write_text(PLAIN + extra)  # one name: it is hashed
        specs.append(load_spec(str(tmp_path / folder / "set.toml")))
    a, b, c = specs
    assert a.realism.plain and b.realism.plain and not c.realism.plain
    assert a.digest() == b.digest() != c.digest()


def _render(spec, tmp_path, folder):
    return np.load(cache.render_category(spec, tmp_path / folder, "car", quiet=True)
                   / "images.npy")


KNOBS = ('background = "noise"\nlight_azimuth = [-80.0, 80.0]\nlight_intensity = [1.0, 4.0]\n'
         'light_tint = 0.3\nambient = [0.1, 0.5]\npart_colours = 0.5\nalbedo_jitter = 0.2\n'
         'metallic = [0.0, 0.6]\nroughness = [0.3, 0.9]\ndistance = [1.0, 1.5]\n'
         'focal = [0.8, 1.0]\nshift = 0.05\n')


def test_knobs_change_the_images_and_render_the_same_bytes_twice(tmp_path):
    (tmp_path / "plain.toml").write_text(PLAIN)
    (tmp_path / "knobs.toml").write_text(PLAIN + "[realism]\n" + KNOBS)
    plain = _render(load_spec(str(tmp_path / "plain.toml")), tmp_path, "p")
    spec = load_spec(str(tmp_path / "knobs.toml"))
    first, again = _render(spec, tmp_path, "k1"), _render(spec, tmp_path, "k2")
    assert np.array_equal(first, again)
    assert first.shape == plain.shape == (10, 3, 32, 32, 3)
    # the plain set's corners are its white background; the clutter's vary
    corners = first[:, :, [0, 0, -1, -1], [0, -1, 0, -1]]
    assert (plain[:, :, 0, 0] == 255).all() and corners.std() > 20
    assert np.abs(first.astype(int) - plain).mean() > 20


def test_a_photo_background_crops_the_photographs(tmp_path):
    photos = tmp_path / "photos"
    photos.mkdir()
    rng = np.random.default_rng(0)
    for index in range(2):
        pixels = np.zeros((120, 160, 3), np.uint8)
        pixels[..., index] = 200  # one red photograph, one green
        pixels[:60] += rng.integers(0, 40, size=(60, 160, 3), dtype=np.uint8)
        Image.fromarray(pixels).save(photos / f"p{index}.png")
    (tmp_path / "photo.toml").write_text(
        PLAIN + f'[realism]\nbackground = "photo"\nphotos = "{photos}"\n')
    images = _render(load_spec(str(tmp_path / "photo.toml")), tmp_path, "c")
    corners = images[:, :, 0, 0].reshape(-1, 3).astype(int)
    red = (corners[:, 0] > 150) & (corners[:, 1] < 60)
    green = (corners[:, 1] > 150) & (corners[:, 0] < 60)
    assert (red | green).all() and red.any() and green.any()


@pytest.mark.parametrize("table, message", [
    ('shapes = "wild"', "realism.shapes must be one of basic, varied"),
    ("ambient = [0.5, 0.2]", "realism.ambient range is inverted"),
    ("light_intensity = [1.0, 50.0]", "realism.light_intensity must lie in [0.0, 20.0]"),
    ("shift = 0.6", "realism.shift must lie in"),
    ('focal = "long"', "realism.focal takes [low, high]"),
    ("glare = 1.0", "unknown [realism] keys glare"),
    ("focal = [1.0, 1.3]", "the object can leave the image"),
    ('background = "photo"\nphotos = "/nonexistent"\nphoto_package = "mate-backgrounds"',
     "install them with: apt-get install -y mate-backgrounds"),
    ('photos = "/tmp"', "are for background = 'photo'"),
    ('shapes = "varied"\nkinds = ["side", "sofa"]', "realism.kinds has 'sofa', not a kind"),
    ('kinds = ["side"]', "realism.kinds is for shapes = 'varied'"),
    ('shapes = "varied"\nkinds = []', "realism.kinds takes a list of kind names"),
])
def test_a_bad_knob_is_refused_with_one_line_before_anything_is_written(tmp_path, table,
                                                                        message):
    (tmp_path / "bad.toml").write_text(PLAIN + "[realism]\n" + table + "\n")
    out = bench("render", "--dataset", tmp_path / "bad.toml", "--cache-dir", tmp_path / "c")
    assert out.returncode == 2, out.stderr
    assert message in out.stderr and len(out.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "c").exists() and not (tmp_path / "bad.splits.json").exists()


def test_an_unreadable_photograph_is_named(tmp_path):
    photos = tmp_path / "photos"
    photos.mkdir()
    (photos / "broken.jpg").write_bytes(b"not a jpeg")
    (tmp_path / "bad.toml").write_text(
        PLAIN + f'[realism]\nbackground = "photo"\nphotos = "{photos}"\n')
    with pytest.raises(ConfigError, match="broken.jpg cannot be read"):
        load_spec(str(tmp_path / "bad.toml"))


def test_varied_shapes_are_refused_for_a_collection(tmp_path):
    (tmp_path / "bad.toml").write_text(f'source = "collection"\npath = "{tmp_path}"\n'
                                       f'categories = ["car"]\nmodels_per_category = 6\n'
                                       f'[realism]\nshapes = "varied"\n')
    with pytest.raises(ConfigError, match="for procedural sets"):
        load_spec(str(tmp_path / "bad.toml"))


def test_the_keep_in_view_bound_is_the_projected_sphere():
    plain = realism.Realism()
    assert realism.largest_extent(plain) == pytest.approx(
        np.tan(np.arcsin(1 / 2.6)) / np.tan(np.arcsin(1 / 2.6) * 1.08))
    nearer = realism.Realism(distance=(0.8, 1.0))
    assert realism.largest_extent(nearer) > 1.0


def _kind_sheet_script():
    import importlib.util
    from pathlib import Path

    path = Path(__file__).resolve().parents[2] / "scripts" / "kind_sheet.py"
    module_spec = importlib.util.spec_from_file_location("kind_sheet", path)
    module = importlib.util.module_from_spec(module_spec)
    module_spec.loader.exec_module(module)
    return module


def test_the_kind_sheet_shows_one_model_of_each_listed_kind_and_refuses_an_unrendered_set(
        tmp_path, capsys):
    from bench.data import shapes

    (tmp_path / "kinds.toml").write_text(
        'categories = ["car"]\nmodels_per_category = 30\nviews = 3\n[realism]\n'
        'shapes = "varied"\nkinds = ["van", "shuttle", "van"]\n')
    script, spec = _kind_sheet_script(), load_spec(str(tmp_path / "kinds.toml"))
    rows = script.first_of_each_kind(spec, "car")
    assert [kind for _, kind in rows] == ["van", "shuttle"]
    assert all(shapes.kind_of("car_varied", i, ("van", "shuttle", "van")) == kind
               for i, kind in rows)
    code = script.main(["--dataset", str(tmp_path / "kinds.toml"),
                        "--cache-dir", str(tmp_path / "cache")])
    error = capsys.readouterr().err
    assert code == 2 and "is not rendered" in error and len(error.strip().splitlines()) == 1
    assert not (tmp_path / "cache").exists() and not list(tmp_path.glob("*.png"))
