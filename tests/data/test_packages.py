"""The package source: model files that Debian packages install, read through assimp,
turned into the procedural frame and de-duplicated. The real packages are not installed
here, so the tests write tiny AC3D and 3DS files of their own."""

import json
import struct

import numpy as np
import pytest
from PIL import Image

from bench.data import cache, packages, sources
from bench.data.contact import THUMB
from bench.data.spec import load_spec
from bench.errors import ConfigError
from tests.helpers import bench


def _box(low, high):
    corners = np.array([[x, y, z] for x in (low[0], high[0]) for y in (low[1], high[1])
                        for z in (low[2], high[2])], float)
    faces = [(0, 1, 3), (0, 3, 2), (4, 6, 7), (4, 7, 5), (0, 4, 5), (0, 5, 1), (2, 3, 7),
             (2, 7, 6), (0, 2, 6), (0, 6, 4), (1, 5, 7), (1, 7, 3)]
    return corners, np.array(faces)


def _aeroplane(span=10.0, scale=1.0, shift=(0.0, 0.0, 0.0)):
    """FlightGear's axes: nose at -x, fin up +y, wings along z (the fuselage is 8 long)."""
    parts = [_box((-4, -0.5, -0.5), (4, 0.5, 0.5)),  # fuselage
             _box((-1, -0.1, -span / 2), (1, 0.1, span / 2)),  # wings
             _box((3, 0.5, -0.1), (4, 2.5, 0.1))]  # fin, at the tail
    vertices, faces, offset = [], [], 0
    for corners, triangles in parts:
        vertices.append(corners)
        faces.append(triangles + offset)
        offset += len(corners)
    return np.concatenate(vertices) * scale + np.array(shift), np.concatenate(faces)


def _write_ac(path, vertices, faces, rgb=(1, 0, 0), line=False):
    lines = ["AC3Db", f'MATERIAL "paint" rgb {rgb[0]} {rgb[1]} {rgb[2]} amb 0.2 0.2 0.2 '
             "emis 0 0 0 spec 0.5 0.5 0.5 shi 10 trans 0", "OBJECT world", "kids 1",
             "OBJECT poly", 'name "body"', f"numvert {len(vertices)}"]
    lines += [" ".join(f"{c:g}" for c in point) for point in vertices]
    lines.append(f"numsurf {len(faces) + line}")
    for triangle in faces:
        lines += ["SURF 0x10", "mat 0", "refs 3"] + [f"{i} 0 0" for i in triangle]
    if line:  # an antenna: a line surface, as AC3D files carry for lights and wires
        lines += ["SURF 0x12", "mat 0", "refs 2", "0 0 0", "1 0 0"]
    lines.append("kids 0")
    path.write_text("\n".join(lines) + "\n")


def _chunk(kind, payload):
    return struct.pack("<HI", kind, 6 + len(payload)) + payload


def _write_3ds(path, vertices, faces):
    points = _chunk(0x4110, struct.pack("<H", len(vertices))
                    + b"".join(struct.pack("<3f", *p) for p in vertices))
    triangles = _chunk(0x4120, struct.pack("<H", len(faces))
                       + b"".join(struct.pack("<4H", *t, 0) for t in faces))
    body = _chunk(0x4000, b"body\0" + _chunk(0x4100, points + triangles))
    path.write_bytes(_chunk(0x4D4D, _chunk(0x0002, struct.pack("<I", 3))
                            + _chunk(0x3D3D, body)))


@pytest.fixture()
def package_root(tmp_path):
    """A fake package tree: three distinct aircraft, a repaint of one, a light to leave out."""
    root = tmp_path / "usr/share/fake-aircraft"
    for folder in ("jet/Models", "glider/Models", "biplane/Models"):
        (root / folder).mkdir(parents=True)
    _write_ac(root / "jet/Models/jet.ac", *_aeroplane(), line=True)
    _write_ac(root / "jet/Models/jet_b.ac", *_aeroplane(scale=3.0, shift=(5, 1, 2)),
              rgb=(0, 0, 1))  # same shape, moved, scaled and repainted
    _write_ac(root / "glider/Models/glider.ac", *_aeroplane(span=30.0))
    _write_3ds(root / "biplane/Models/biplane.3ds", *_aeroplane(span=16.0, scale=0.5))
    _write_ac(root / "jet/Models/light-red-flare.ac", *_box((0, 0, 0), (0.1, 0.1, 0.1)))
    return root


def _spec(tmp_path, root, package="fake-aircraft-data"):
    path = tmp_path / "fake.toml"
    path.write_text(f'''source = "package"
categories = ["aeroplane"]
models_per_category = 100
views = 2
image_size = 16
split = [0.34, 0.33, 0.33]

[[packages]]
package = "{package}"
root = "{root}"
include = ["*/Models/*.ac"]
category = "aeroplane"
up = "+y"
front = "-x"
exclude = ["*/Models/light-*-flare.ac"]

[[packages]]
package = "{package}"
root = "{root}"
include = ["*/Models/*.3ds"]
category = "aeroplane"
up = "-z"  # assimp turns a 3DS file's z-up into y-up; these axes are as it reads them
front = "-x"
''')
    return path


@pytest.mark.parametrize("up, front", [("+y", "-x"), ("+z", "+y"), ("-x", "+z")])
def test_canonical_rotation_is_a_rotation_taking_up_to_z_and_front_to_y(up, front):
    rotation = packages.canonical_rotation(up, front)
    axis = {a: np.eye(3)["xyz".index(a[1])] * (1 if a[0] == "+" else -1)
            for a in packages.SIGNED_AXES}
    np.testing.assert_allclose(rotation @ axis[up], [0, 0, 1])
    np.testing.assert_allclose(rotation @ axis[front], [0, 1, 0])
    assert np.linalg.det(rotation) == pytest.approx(1.0)


def test_ac3d_and_3ds_files_load_in_the_procedural_frame(package_root):
    for path, up in ((package_root / "jet/Models/jet.ac", "+y"),
                     (package_root / "biplane/Models/biplane.3ds", "-z")):
        meshes = sources.load_meshes(("package", str(path), up, "-x"))
        vertices = np.concatenate([m.vertices for m in meshes])
        assert np.linalg.norm(vertices, axis=1).max() == pytest.approx(1.0)
        # the fuselage runs along y, the fin (at the tail, -y) sticks up +z
        fin_top = vertices[vertices[:, 2].argmax()]
        assert fin_top[1] < -0.2 and abs(fin_top[0]) < 0.05
        assert np.ptp(vertices[:, 0]) > np.ptp(vertices[:, 2])  # wings along x
    (jet,) = sources.load_meshes(("package", str(package_root / "jet/Models/jet.ac"),
                                  "+y", "-x"))
    assert tuple(jet.visual.face_colors[0][:3]) == (255, 0, 0)  # the material's colour


def test_models_are_listed_without_excluded_files_and_deduplicated_by_geometry(
        tmp_path, package_root, capsys):
    spec = load_spec(str(_spec(tmp_path, package_root)))
    names = [name for name, _ in cache.model_sources(spec, "aeroplane")[0]]
    assert names == ["fake-aircraft-data/glider/Models/glider",
                     "fake-aircraft-data/jet/Models/jet",
                     "fake-aircraft-data/biplane/Models/biplane"]
    assert "jet_b = fake-aircraft-data/jet/Models/jet" in capsys.readouterr().err


def test_distinct_keeps_the_first_of_each_geometry():
    rng = np.random.default_rng(0)
    shape = rng.normal(size=(500, 3))
    kept, duplicates = packages.distinct([("a", shape), ("b", shape + 1e-4),
                                          ("c", shape * [1.0, 1.5, 1.0])])
    assert kept == ["a", "c"] and duplicates == {"b": "a"}


def test_bench_render_renders_a_package_dataset(tmp_path, package_root):
    spec_file = _spec(tmp_path, package_root)
    done = bench("render", "--dataset", spec_file, "--workers", "1", "--cache-dir",
                 tmp_path / "cache")
    assert done.returncode == 0, done.stderr
    assert "aeroplane: 3 models x 2 views at 16px" in done.stdout
    (folder,) = (tmp_path / "cache").glob("fake-*/aeroplane")
    assert np.load(folder / "images.npy").shape == (3, 2, 16, 16, 3)
    views = np.load(folder / "views.npz")
    assert views["azimuth"].shape == (3, 2)  # the side view is not one of the dataset's
    sheet = Image.open(folder / cache.SIDE_VIEW_SHEET)
    assert sheet.size == (10 * THUMB, THUMB + 14)
    assert np.asarray(sheet)[:THUMB, :3 * THUMB].std() > 5  # the three models, drawn
    manifest = json.loads((tmp_path / "fake.splits.json").read_text())
    assert sum(len(v) for v in manifest["categories"]["aeroplane"].values()) == 3


def test_a_missing_package_stops_with_the_install_command(tmp_path):
    spec_file = _spec(tmp_path, tmp_path / "not-installed", package="no-such-aircraft")
    done = bench("render", "--dataset", spec_file, "--cache-dir", tmp_path / "cache")
    assert done.returncode == 2
    assert done.stderr.strip().endswith("install it with: apt-get install -y no-such-aircraft")
    assert len(done.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "cache").exists() and not (tmp_path / "fake.splits.json").exists()


@pytest.mark.parametrize("table, message", [
    ('package = "p"\nroot = "/x"\ninclude = ["*.ac"]\ncategory = "aeroplane"\nup = "y"',
     "up must be one of"),
    ('package = "p"\nroot = "/x"\ninclude = ["*.ac"]\ncategory = "aeroplane"\n'
     'up = "+y"\nfront = "-y"', "must be different axes"),
    ('package = "p"\nroot = "/x"\ninclude = ["*.ac"]\ncategory = "car"', "category 'car'"),
    ('package = "p"\nroot = "/x"\ncategory = "aeroplane"', "needs include"),
    ('package = "p"\nroot = "/x"\ninclude = "*.ac"\ncategory = "aeroplane"',
     "packages.include takes a list"),
    ('package = "p"\nroot = "/x"\ninclude = ["*.ac"]\ncategory = "aeroplane"\nfoo = 1',
     "unknown keys foo"),
])
def test_bad_package_tables_are_refused(tmp_path, table, message):
    path = tmp_path / "bad.toml"
    path.write_text(f'source = "package"\ncategories = ["aeroplane"]\n'
                    f'models_per_category = 10\n\n[[packages]]\n{table}\n')
    with pytest.raises(ConfigError, match=message):
        load_spec(str(path))


def test_install_refuses_without_root(monkeypatch, tmp_path):
    monkeypatch.setattr(packages.os, "geteuid", lambda: 1000)
    missing = packages.PackageSource("no-such-aircraft", str(tmp_path), ("*.ac",))
    with pytest.raises(ConfigError, match="sudo apt-get install -y no-such-aircraft"):
        packages.install([missing])


def test_bench_ls_says_which_package_a_dataset_still_needs(tmp_path, package_root):
    from bench.cli.listing import dataset_info, listing_text

    def line(spec_file):
        data = {"methods": [], "families": [], "profiles": {},
                "datasets": [dataset_info(str(spec_file))]}
        return listing_text(data).splitlines()[-2]

    assert "needs" not in line(_spec(tmp_path, package_root))
    missing = line(_spec(tmp_path, tmp_path / "nowhere", package="no-such-aircraft"))
    assert missing.endswith("needs apt-get install -y no-such-aircraft]")
