import json
import zipfile

import numpy as np
import pytest
import trimesh

from bench.data import cache, sources, splits
from bench.data.spec import COLLECTION_AXES, load_spec
from bench.errors import ConfigError
from tests.helpers import bench


def test_splits_are_disjoint_by_model_and_cover_all(smoke_spec, smoke_car):
    split = splits.split_models(smoke_spec, "car", smoke_car.model_names)
    sets = [set(split[k]) for k in ("train", "val", "test")]
    assert not (sets[0] & sets[1]) and not (sets[0] & sets[2]) and not (sets[1] & sets[2])
    assert set().union(*sets) == set(smoke_car.model_names)
    assert [len(s) for s in sets] == [14, 2, 4]


def test_splits_are_fixed_by_the_dataset_seed(smoke_spec, smoke_car):
    import dataclasses

    again = splits.split_models(smoke_spec, "car", smoke_car.model_names)
    assert again == splits.split_models(smoke_spec, "car", smoke_car.model_names)
    other = dataclasses.replace(smoke_spec, seed=1)
    assert splits.split_models(other, "car", smoke_car.model_names) != again


def by_percent(models, percent, seed):
    return splits.pick_labelled(models, splits.count_for_percent(percent, models), seed, "car")


def test_labelled_subsets_are_nested():
    for seed in range(3):
        previous = set()
        for percent in (1, 5, 10, 25, 100):
            labelled = set(by_percent(504, percent, seed))
            assert previous <= labelled
            previous = labelled
        assert len(by_percent(504, 1, seed)) == 5
        assert len(by_percent(504, 100, seed)) == 504
    assert set(by_percent(504, 10, 0)) != set(by_percent(504, 10, 1))


def test_a_count_of_labelled_models_is_the_same_subset_as_the_percent_it_is(smoke_spec):
    for seed in range(3):
        five = splits.pick_labelled(504, 5, seed, "car")
        np.testing.assert_array_equal(five, by_percent(504, 1, seed))
        assert set(five) <= set(splits.pick_labelled(504, 12, seed, "car"))
    train = smoke_spec.training_models("car")
    asked = splits.labelled_set(splits.LabelRequest(10, 4, labelled_models=3), smoke_spec,
                                "car", train)
    assert (asked.count, asked.percent) == (3, float(f"{300 / train:.4g}"))
    cut = splits.labelled_set(splits.LabelRequest(10, 4, labelled_models=3), smoke_spec,
                              "car", 2)  # models the split could not read are not counted
    assert cut.count == 2 and cut.percent == asked.percent
    by_share = splits.labelled_set(splits.LabelRequest(50, 4), smoke_spec, "car", train)
    assert (by_share.count, by_share.percent) == (splits.count_for_percent(50, train), 50)


def test_a_spec_gives_a_category_a_count_of_its_own(tmp_path):
    spec_text = ('categories = ["car", "chair"]\nmodels_per_category = 40\n'
                 'category_models = {chair = 70}\n')
    (tmp_path / "sized.toml").write_text(spec_text)
    spec = load_spec(str(tmp_path / "sized.toml"))
    assert (spec.models("car"), spec.models("chair")) == (40, 70)
    (tmp_path / "plain.toml").write_text(spec_text.replace("category_models = {chair = 70}\n",
                                                           ""))
    plain = load_spec(str(tmp_path / "plain.toml"))
    assert plain.digest() != spec.digest() and plain.category_models == ()
    for table, message in (("{plane = 5}", "names plane, which is not in categories"),
                           ("{chair = 0}", "must be in \\[1, 1000000\\], got 0 for chair"),
                           ("{chair = 'x'}", "a table of category = model count")):
        (tmp_path / "bad.toml").write_text(spec_text.replace("{chair = 70}", table))
        with pytest.raises(ConfigError, match=message):
            load_spec(str(tmp_path / "bad.toml"))


def test_default_dataset_keeps_five_labelled_models_per_category_at_1_percent():
    spec = load_spec("default")
    train = round(spec.split[0] * spec.models_per_category)
    assert splits.count_for_percent(1, train) >= 5


def test_equal_training_size_across_view_counts(smoke_spec, smoke_car):
    sizes = {}
    for views in (2, 3, 4):
        s = splits.make_splits(smoke_spec, smoke_car, splits.LabelRequest(
            50, views, truncate_to_views=2))
        sizes[views] = s.train.num_images
        assert s.train.images.shape[1] == views
        assert s.val.images.shape[1] == s.test.images.shape[1] == 4  # evaluation unchanged
    assert max(sizes.values()) - min(sizes.values()) <= 3  # up to rounding by one model
    assert sizes[2] == 14 * 2


def test_the_committed_split_manifest_is_checked(smoke_spec, smoke_car, tmp_path, monkeypatch):
    import dataclasses

    spec = dataclasses.replace(smoke_spec, name="tmp_manifest_check")
    monkeypatch.setattr(type(spec), "splits_path", lambda self: tmp_path / "m.json")
    first = splits.manifest_splits(spec, "car", smoke_car.model_names)
    stored = json.loads((tmp_path / "m.json").read_text())
    assert stored["categories"]["car"] == first
    stored["categories"]["car"]["train"].reverse()
    (tmp_path / "m.json").write_text(json.dumps(stored))
    with pytest.raises(ConfigError, match="differs"):
        splits.manifest_splits(spec, "car", smoke_car.model_names)


def test_a_user_spec_named_like_a_shipped_one_keeps_its_manifest_beside_it(tmp_path):
    from bench.paths import SPEC_DIR

    (tmp_path / "smoke.toml").write_text('categories = ["car"]\nmodels_per_category = 6\n')
    spec = load_spec(str(tmp_path / "smoke.toml"))
    assert spec.splits_path() == tmp_path / "smoke.splits.json"
    assert load_spec("smoke").splits_path() == SPEC_DIR / "smoke.splits.json"
    assert spec.digest() == load_spec(str(tmp_path / "smoke.toml")).digest()


def test_rerender_is_bit_identical(smoke_spec, smoke_car, tmp_path):
    folder = cache.render_category(smoke_spec, tmp_path, "car", workers=2, quiet=True)
    again = np.load(folder / "images.npy")
    assert np.array_equal(again, smoke_car.images)
    assert smoke_car.images.shape == (20, 4, 32, 32, 3)
    assert smoke_car.images.std() > 10  # not blank


def test_views_record_the_convention(smoke_car, smoke_spec):
    from bench import geometry

    np.testing.assert_allclose(smoke_car.positions,
                               geometry.camera_position(smoke_car.azimuth, smoke_car.elevation),
                               atol=1e-6)
    low, high = smoke_spec.elevation
    assert smoke_car.elevation.min() >= low and smoke_car.elevation.max() <= high


def test_a_flipped_byte_or_a_corrupt_manifest_is_caught_and_rerendered(smoke_spec, tmp_path):
    folder = cache.render_category(smoke_spec, tmp_path, "chair", workers=1, quiet=True)
    images = folder / "images.npy"
    original = images.read_bytes()
    data = bytearray(original)
    data[len(data) // 2] ^= 0xFF
    images.write_bytes(bytes(data))
    with pytest.raises(cache.CacheError, match="hash does not match"):
        cache.load_category(smoke_spec, tmp_path, "chair")
    cache.render_category(smoke_spec, tmp_path, "chair", workers=1, quiet=True)
    assert images.read_bytes() == original
    (folder / "manifest.json").write_text("{}")  # a manifest that is not one
    with pytest.raises(cache.CacheError, match="not a cache manifest"):
        cache.load_category(smoke_spec, tmp_path, "chair")
    cache.render_category(smoke_spec, tmp_path, "chair", workers=1, quiet=True)
    assert cache.verify(folder)["files"]


def test_an_interrupted_render_leaves_no_finished_looking_cache(smoke_spec, tmp_path,
                                                                monkeypatch):
    def explode(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(cache, "_sha256", explode)  # dies while writing the manifest
    with pytest.raises(KeyboardInterrupt):
        cache.render_category(smoke_spec, tmp_path, "aeroplane", workers=1, quiet=True)
    monkeypatch.undo()
    with pytest.raises(cache.CacheError):
        cache.verify(cache.category_dir(smoke_spec, tmp_path, "aeroplane"))


def _write_meshes(root):
    """A plain layout, a ShapeNet layout and a zip, each with one broken file."""
    box = trimesh.creation.box(extents=(2, 1, 0.5))
    cone = trimesh.creation.cone(radius=0.5, height=2.0)
    plain = root / "plain"
    (plain / "widget").mkdir(parents=True)
    box.export(plain / "widget" / "a.obj")
    cone.export(plain / "widget" / "b.ply")
    box.export(plain / "widget" / "c.stl")
    cone.export(plain / "widget" / "d.glb")
    (plain / "widget" / "broken.off").write_text("OFF\nthis is not a mesh\n")
    shapenet = root / "shapenet"
    for i, mesh in enumerate([box, cone, box]):
        model = shapenet / "02958343" / f"model{i}" / "models"
        model.mkdir(parents=True)
        mesh.export(model / "model_normalized.obj")
    # a textured material without UVs must not crash the renderer
    textured = shapenet / "02958343" / "model_tex" / "models"
    textured.mkdir(parents=True)
    (textured / "model_normalized.obj").write_text(
        "mtllib m.mtl\nv 0 0 0\nv 1 0 0\nv 0 1 0\nv 0 0 1\nusemtl skin\n"
        "f 1 2 3\nf 1 2 4\nf 1 3 4\nf 2 3 4\n")
    (textured / "m.mtl").write_text("newmtl skin\nKd 0.8 0.2 0.2\nmap_Kd missing.png\n")
    broken = shapenet / "02958343" / "model_bad" / "models"
    broken.mkdir(parents=True)
    (broken / "model_normalized.obj").write_text("v 0 0\nf 1 2 9\n")
    with zipfile.ZipFile(root / "meshes.zip", "w") as zf:
        for path in sorted((plain / "widget").iterdir()):
            zf.write(path, f"widget/{path.name}")
    return plain, shapenet, root / "meshes.zip"


@pytest.mark.parametrize("layout", ["plain", "shapenet", "zip"])
def test_importer_renders_real_collections_and_skips_broken_models_if_asked(tmp_path, layout,
                                                                            capsys):
    plain, shapenet, archive = _write_meshes(tmp_path)
    root = {"plain": plain, "shapenet": shapenet, "zip": archive}[layout]
    category = "car" if layout == "shapenet" else "widget"
    spec_file = tmp_path / f"{layout}.toml"
    spec_file.write_text(f'source = "collection"\npath = "{root}"\nup = "y"\n'
                         f'categories = ["{category}"]\nmodels_per_category = 10\nviews = 2\n'
                         f'image_size = 32\nsplit = [0.5, 0.25, 0.25]\n')
    spec = load_spec(str(spec_file))
    found = sources.discover(str(root), "y")
    assert category in found
    with pytest.raises(ConfigError, match="1 of .* meshes cannot be rendered"):
        cache.render_category(spec, tmp_path / "cache", category, workers=1, quiet=True)
    assert not (tmp_path / "cache").exists()  # refused before anything was written
    folder = cache.render_category(spec, tmp_path / "cache", category, workers=1, quiet=True,
                                   skip_bad=True)
    assert "left out 1 of" in capsys.readouterr().err
    manifest = json.loads((folder / "manifest.json").read_text())
    assert manifest["skipped_models"] == 1
    assert manifest["models"] == len(found[category]) - 1
    images = np.load(folder / "images.npy")
    assert images.std() > 5


def test_normalisation_puts_models_in_the_unit_sphere():
    mesh = trimesh.creation.box(extents=(10, 4, 2))
    mesh.apply_translation((5, 5, 5))
    (out,) = sources.normalize_collection([mesh], *COLLECTION_AXES["y"])
    radius = np.linalg.norm(out.vertices, axis=1).max()
    assert radius == pytest.approx(1.0)
    np.testing.assert_allclose(out.bounds.mean(axis=0), 0, atol=1e-9)
    assert out.extents[1] == pytest.approx(2 / np.linalg.norm([10, 4, 2]) * 2, rel=1e-6)


@pytest.mark.parametrize("family", ["aeroplane", "car", "chair", "car_symmetric"])
def test_procedural_families_vary_and_are_deterministic(family):
    from bench.data.procedural import FAMILIES

    make = FAMILIES.load(family)
    a, b = make(1), make(2)
    assert np.array_equal(make(1).vertices, a.vertices)
    assert a.vertices.shape != b.vertices.shape or not np.allclose(a.vertices, b.vertices)
    assert 50 <= len(a.faces) <= 5000


def test_symmetric_cars_are_mirror_symmetric_front_to_back():
    from bench.data import procedural

    mesh = procedural.car_symmetric(3)
    mirrored = mesh.vertices * np.array([1, -1, 1])
    dists = np.linalg.norm(mesh.vertices[:, None] - mirrored[None], axis=-1).min(axis=1)
    assert dists.max() < 1e-6
    regular = procedural.car(3).vertices
    dists = np.linalg.norm(regular[:, None] - regular[None] * np.array([1, -1, 1]), axis=-1)
    assert dists.min(axis=1).max() > 0.01


@pytest.mark.parametrize("spec_text, message", [
    ('categories = ["car"]\nmodels_per_category = 6\nimage_size = 0\n', "image_size"),
    ('categories = ["car"]\nmodels_per_category = 6\nelevation = [40.0, -20.0]\n',
     "elevation"),
    ('categories = ["boat"]\nmodels_per_category = 6\n', "unknown dataset family"),
    ('categories = ["car"]\nmodels_per_category = 6\nviews = 1\n', "views"),
    ('source = "collection"\npath = "/nonexistent/meshes"\ncategories = ["car"]\n'
     'models_per_category = 6\n', "does not exist"),
])
def test_render_rejects_bad_specs_with_exit_2(tmp_path, spec_text, message):
    spec = tmp_path / "bad.toml"
    spec.write_text(spec_text)
    out = bench("render", "--dataset", spec, "--cache-dir", tmp_path / "c")
    assert out.returncode == 2, out.stderr
    assert message in out.stderr


def test_render_rejects_unknown_dataset_and_category(tmp_path):
    out = bench("render", "--dataset", "nope")
    assert out.returncode == 2 and "unknown dataset" in out.stderr
    out = bench("render", "--dataset", "smoke", "--category", "boat")
    assert out.returncode == 2 and "no category" in out.stderr
    empty = tmp_path / "empty"
    empty.mkdir()
    spec = tmp_path / "empty.toml"
    spec.write_text(f'source = "collection"\npath = "{empty}"\ncategories = ["x"]\n'
                    'models_per_category = 6\n')
    out = bench("render", "--dataset", spec, "--cache-dir", tmp_path / "c")
    assert out.returncode == 2 and "no meshes found" in out.stderr


RENDER_ONCE = """
import hashlib, sys
from pathlib import Path
from bench.data import cache
from bench.data.spec import COLLECTION_AXES, load_spec

rendered = cache._render
def counting_render(*args, **kwargs):
    print("RENDERED", flush=True)
    return rendered(*args, **kwargs)
cache._render = counting_render
spec, root = load_spec("smoke"), Path(sys.argv[1])
cache.render_category(spec, root, "chair", workers=1, quiet=True)
loaded = cache.load_category(spec, root, "chair")
print("HASH", hashlib.sha256(loaded.images.tobytes()).hexdigest())
"""


def test_two_processes_on_a_cold_category_render_it_once(tmp_path):
    import subprocess
    import sys

    from tests.helpers import REPO

    processes = [subprocess.Popen([sys.executable, "-c", RENDER_ONCE, str(tmp_path)], cwd=REPO,
                                  stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
                 for _ in range(2)]
    outputs = [p.communicate(timeout=600) for p in processes]
    assert all(p.returncode == 0 for p in processes), [err[-2000:] for _, err in outputs]
    texts = [out for out, _ in outputs]
    assert sum(text.count("RENDERED") for text in texts) == 1
    hashes = {line for text in texts for line in text.splitlines() if line.startswith("HASH")}
    assert len(hashes) == 1  # both read the same verified arrays


def test_an_installed_package_never_gets_a_manifest_written_into_it(tmp_path, monkeypatch):
    from bench import paths

    shipped = paths.SPEC_DIR / "symmetric.splits.json"
    assert splits.may_write_manifest(shipped)  # a source checkout: written on first use
    assert splits.may_write_manifest(tmp_path / "mine.splits.json")
    monkeypatch.setattr(paths, "REPO_ROOT", tmp_path)  # as in site-packages: no pyproject
    assert not splits.may_write_manifest(shipped)
    assert splits.may_write_manifest(tmp_path / "mine.splits.json")  # a user's spec: yes


def test_a_render_in_this_process_leaves_ctrl_c_working(smoke_spec, tmp_path):
    """Only a pool worker ignores SIGINT: a render in bench's own process (--workers 1,
    the smoke profile's) used to leave Ctrl-C ignored for the training after it."""
    import signal

    before = signal.getsignal(signal.SIGINT)
    try:
        cache.render_category(smoke_spec, tmp_path, "octahedron", workers=1, quiet=True)
        assert signal.getsignal(signal.SIGINT) is before
    finally:
        signal.signal(signal.SIGINT, before)
