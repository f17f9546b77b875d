"""Bad input anywhere: exit 2, one line naming the problem, nothing written anywhere."""

import hashlib
import os
import shutil
import sqlite3
import zipfile
from contextlib import closing
from pathlib import Path

import pytest

from bench.cli import main
from tests.helpers import REPO, bench

RUN = ["run", "--profile", "smoke", "--quiet"]
# A tetrahedron as OBJ text; VERTEX is the first vertex.
TETRAHEDRON = "v {vertex}\nv 1 0 0\nv 0 1 0\nv 0 0 1\nf 1 2 3\nf 1 2 4\nf 1 3 4\nf 2 3 4\n"
# The same in AC3D, stretched along x by SCALE (so no two are one geometry).
TETRAHEDRON_AC = "AC3Db\nOBJECT poly\nnumvert 4\n0 0 0\n{scale} 0 0\n0 1 0\n0 0 1\nnumsurf 4\n" + \
    "".join(f"SURF 0x10\nrefs 3\n{a} 0 0\n{b} 0 0\n{c} 0 0\n"
            for a, b, c in [(0, 1, 2), (0, 1, 3), (0, 2, 3), (1, 2, 3)]) + "kids 0\n"
# name -> (TOML text, what the error says)
CONFIG_FILES = {
    "labels_text": ('labels = "ten"\n', "labels takes a number, got 'ten'"),
    "lr_text": ('lr = "fast"\n', "lr takes a number"),
    "profile_list": ('profile = ["smoke"]\n', "profile takes a name"),
    "steps_fraction": ("max_steps = 2.5\n", "max_steps takes an integer, got 2.5"),
    "method_number": ("method = 3\n", "method must be a method name or a [method] table"),
    "not_utf8": (b"lr = 0.1 # \xff\n", "cannot read config file"),
}
SPEC = 'name = "user"\ncategories = ["car"]\nmodels_per_category = 10\n'
COLLECTION = 'name = "mine"\nsource = "collection"\ncategories = ["widget"]\n' \
             'models_per_category = 10\nviews = 2\nimage_size = 16\n'
PACKAGE = 'name = "planes"\nsource = "package"\ncategories = ["aeroplane"]\n' \
          'models_per_category = 10\nviews = 2\nimage_size = 16\n'
PLANES = '\n[[packages]]\npackage = "fake-planes"\nroot = "{root}"\ninclude = ["*.ac"]\n' \
         'category = "aeroplane"\n'
SPEC_FILES = {
    "few_models": (SPEC.replace("10", "3"), "leaves a split empty"),
    "thin_split": (SPEC + "split = [0.96, 0.02, 0.02]\n", "leaves a split empty"),
    "no_categories": (SPEC.replace('["car"]', "[]"), "categories takes a list of one or more"),
    "views_text": (SPEC + 'views = "ten"\n', "views takes an integer"),
    "azimuth_one": (SPEC + "azimuth = [0.0]\n", "azimuth takes a list of 2 finite numbers"),
    "elevation_three": (SPEC + "elevation = [0.0, 1.0, 2.0]\n", "elevation takes a list of 2"),
    "azimuth_inf": (SPEC + "azimuth = [0, inf]\n", "azimuth takes a list of 2 finite"),
    "seed_negative": (SPEC + "seed = -1\n", "seed must be >= 0"),
    "size_fraction": (SPEC + "image_size = 16.5\n", "image_size takes an integer"),
    "size_huge": (SPEC + "image_size = 100000\n", "image_size must be in [8, 1024]"),
    "up_x": (COLLECTION + 'path = "meshes"\nup = "x"\n', "up must be one of y, z"),
    "path_file": (COLLECTION + 'path = "bad.csv"\n', "path must be a folder or a .zip"),
    "nan_mesh": (COLLECTION + 'path = "meshes"\n', "1 of 6 meshes cannot be rendered"),
    "flat_mesh": (COLLECTION + 'path = "flat"\n', "m5.obj: no surface"),
    "not_a_zip": (COLLECTION + 'path = "bad.zip"\n', "cannot be read: BadZipFile"),
    "azimuth_huge": (SPEC + "azimuth = [-1e308, 1e308]\n", "azimuth range must lie in"),
    "models_huge": (SPEC.replace("10", "1000000000000"), "models_per_category must be in"),
    "huge_mesh": (COLLECTION + 'path = "huge"\n', "m5.obj: vertex coordinates beyond ±1e+12"),
    "package_no_tables": (PACKAGE, "a package source needs one or more [[packages]] tables"),
    "package_front_up": (PACKAGE + PLANES.format(root="planes") + 'up = "+y"\nfront = "-y"\n',
                         "must be different axes"),
    "package_missing": (PACKAGE + PLANES.format(root="nowhere"),
                        "install it with: apt-get install -y fake-planes"),
    "package_bad_mesh": (PACKAGE + PLANES.format(root="planes"),
                         "planes/m5.ac: ValueError: assimp cannot read it"),
}
SWEEP = ["sweep", "smoke", "--seeds", "1"]
GRID = '[[grid]]\nmethod = ["regression"]\ncategory = ["car"]\nprofile = ["smoke"]\n'
SWEEP_FILES = {  # fuzz item 11: a sweep file that would run something other than it says
    "sweep_labels_true": (GRID + "labels = [true]\n", "grid axis labels takes numbers, got True"),
    "sweep_labels_text": (GRID + 'labels = ["50"]\nseeds = {"50" = 1}\n',
                    "grid axis labels takes numbers, got '50'"),
    "sweep_count_zero": (GRID + "labelled_models = [0]\n", "labelled_models are counts of at "
                                                     "least 1"),
    "sweep_count_half": (GRID + "labelled_models = [1.5]\n",
                   "grid axis labelled_models takes whole numbers, got 1.5"),
    "sweep_seeds_fraction": (GRID + 'labels = [50]\nseeds = {"50" = 2.7}\n',
                       "is a whole number of seeds in [1, 10000], got 2.7"),
    "sweep_seeds_true": (GRID + 'labels = [50]\nseeds = {"50" = true}\n',
                   "is a whole number of seeds in [1, 10000], got True"),
    "sweep_seeds_billion": (GRID + 'labels = [50]\nseeds = {"50" = 1000000000}\n',
                      "in [1, 10000], got 1000000000"),
    "sweep_seeds_unlisted": (GRID + 'labels = [50]\nseeds = {"10" = 2}\n',
                       "seeds names labels 10, which the grid does not list"),
    "sweep_trials_unlisted": (GRID + 'labels = [50]\n[grid.trials]\nfixmatch = [{augment = '
                        '"light"}]\n', "trials for fixmatch, which the grid's method axis"),
    "sweep_questions_twice": (GRID + 'labels = [50]\n[[question]]\nname = "q"\n[[question]]\n'
                        'name = "q"\n', "two questions are named 'q'"),
    "sweep_delta_nan": (GRID + 'labels = [50]\n[[question]]\nname = "q"\ndelta = nan\n',
                  "finite delta > 0"),
    "sweep_margin_inf": (GRID + 'labels = [50]\n[[question]]\nname = "q"\nmargin = inf\n',
                   "finite delta > 0 and margin > 0"),
    "sweep_name_number": (GRID + 'labels = [50]\n[[question]]\nname = 3\n',
                    "a question's name is a string, got 3"),
    "sweep_about_number": ("about = 3\n" + GRID + "labels = [50]\n", "about is a string"),
    # fuzz item 13: a type the grid could not use, once a crash with exit 1
    "sweep_method_number": (GRID.replace('["regression"]', "[1]") + "labels = [50]\n",
                            "grid axis method takes method names, got [1]"),
    "sweep_trials_empty": (GRID + "labels = [50]\n[grid.trials]\nregression = []\n",
                           "each method's trials are a non-empty array of tables"),
    "sweep_axis_empty": (GRID + "labels = [50]\naugment = []\n",
                         "grid axis augment is a non-empty array, got []"),
    "sweep_defaults_text": (GRID + 'labels = [50]\ndefaults = "x"\n',
                            "a grid's defaults is a table, got 'x'"),
    "sweep_settings_text": (GRID + 'labels = [50]\nsettings = ["x"]\n',
                            "grid axis settings takes tables of run settings"),
    "sweep_default_text": (GRID + 'labels = [50]\ndefaults = {max_steps = "abc"}\n',
                           "max_steps takes whole numbers, got 'abc'"),
    # fuzz item 5: what needs the dataset, checked from its spec before anything renders
    "sweep_labels_zero": (GRID + "labels = [0]\n", "--labels 0 (unsupervised) is not "
                                                   "supported by regression"),
    "sweep_where_unknown": (GRID + 'labels = [50]\n[[question]]\nname = "q"\n'
                            'where = {colour = ["red"]}\n', "no run setting 'colour'"),
    "sweep_truncate_views": (GRID + "labels = [50]\ntruncate_to_views = [30]\n",
                             "truncate_to_views must be in [1, views], got 30 with 4 views"),
    "sweep_batch_huge": (GRID + "labels = [50]\nbatch_size = [999]\n",
                         "--batch-size 999 exceeds the"),
}
BAD_INPUTS = [
    (RUN + ["--lr", "-1"], "--lr must be"),
    (RUN + ["--truncate-to-views", "7"], "truncate_to_views must be in [1, views], got 7 "
                                         "with 4 views"),  # fuzz case 103: before rendering
    (RUN + ["--warmup-steps", "5000"], "--warmup-steps must be under --max-steps"),
    (RUN + ["--lr-schedule", "step"], "--lr-schedule must be one of constant, cosine"),
    (RUN + ["--lr", "0"], "--lr must be"),
    (RUN + ["--batch-size", "0"], "--batch-size"),
    (RUN + ["--width", "0"], "--width"),
    (RUN + ["--eval-every", "0"], "--eval-every"),
    (RUN + ["--max-steps", "0"], "--max-steps"),
    (RUN + ["--threads", "-1"], "--threads"),
    (RUN + ["--workers", "0"], "--workers"),
    (RUN + ["--min-delta", "-1"], "--min-delta"),
    (RUN + ["--seed", "-3"], "--seed"),
    (RUN + ["--seed", "4294967296"], "--seed must be >= 0 and < 2**32"),
    (RUN + ["--label-seed", "4294967296"], "--label-seed must be"),
    (RUN + ["--lam", "inf"], "lam must be a finite number"),
    (RUN + ["--lam", "1e309"], "lam must be a finite number"),
    (RUN + ["--set", "points=NaN"], "points takes an integer, got nan"),
    (RUN + ["--set", "points=1e400"], "points takes an integer, got inf"),
    (RUN + ["--labels", "150"], "--labels"),
    (RUN + ["--views", "1"], "--views"),
    (RUN + ["--lr-drop-factor", "1.5"], "--lr-drop-factor"),
    (RUN + ["--device", "tpu"], "--device"),
    (RUN + ["--precision", "fp8"], "--precision must be"),
    (RUN + ["--compile", "yes"], "--compile must be"),
    (SWEEP + ["--precision", "half"], "--precision must be"),
    (RUN + ["--profile", "huge"], "unknown profile"),
    (RUN + ["--method", "ourz"], "did you mean 'ours'"),
    (RUN + ["--category", "boat"], "no category 'boat'"),
    (RUN + ["--dataset", "nope"], "nope"),
    (RUN + ["--config", "missing.toml"], "cannot read config file"),
    (RUN + ["--method", "mean_teacher", "--set", "consistency=abc"], "takes a number"),
    (RUN + ["--set", "points=0"], "points must be"),
    (RUN + ["--set", "points=2.5"], "takes an integer"),
    (RUN + ["--set", "recon_loss=fancy"], "recon_loss must be"),
    (RUN + ["--set", "nonsense=1"], "unknown option 'nonsense'"),
    (RUN + ["--set", "no_equals_sign"], "name=value"),
    (RUN + ["--lam", "lots"], "lam must be"),
    (RUN + ["--method", "ours_jax", "--set", "recon_loss=perceptual"], "PyTorch-only"),
    (SWEEP + ["--lr", "-1"], "--lr must be"),
    (SWEEP + ["--set", "points=-1"], "points must be"),
    (SWEEP + ["--parallel", "0"], "--parallel"),
    (SWEEP + ["--executor", "slurm"], "--executor"),
    (["sweep", "table9"], "unknown sweep preset"),
    (["sweep", "smoke", "--seeds", "0"], "--seeds"),
    (["sweep", "smoke", "--labels-list", "3"], "leaves no cells"),
    (["sweep", "real_aeroplane", "--labels-list", "5"], "--labels leaves no cells in preset"),
    (["render", "--dataset", "nope"], "nope"),
    (["render", "--dataset", "smoke", "--category", "boat"], "no category 'boat'"),
    (["render", "--dataset", "smoke", "--workers", "0"], "--workers"),
    (["report", "no_such_sweep"], "no finished runs"),
    (["report", "x", "--experiment", "nope"], "no experiment"),
    (["score", "missing.csv"], "cannot read"),
    (["score", "{tmp}/bad.csv"], "missing column"),
    (["synth", "--run", "nope"], "no run"),
    (RUN + ["--val-labels", "lots"], "--val-labels must be"),
    (RUN + ["--val-labels", "0"], "--val-labels must be"),
    (RUN + ["--select", "first"], "--select must be"),
    (RUN + ["--label-seed", "-2"], "--label-seed"),
    (RUN + ["--method", "fixmatch", "--set", "tau=0"], "tau must be in (0, 180]"),
    (RUN + ["--method", "fixmatch", "--set", "strong=flip"], "strong must be one of weak, strong"),
    (["sweep", "smoke", "--label-seeds", "0"], "--label-seeds"),
    # the rounds' flags: bounded, and refused where they mean nothing
    (["sweep", "smoke", "--until-decided", "--seeds", "0"], "--seeds must be in [1, 10000]"),
    (["sweep", "smoke", "--max-seeds", "-5"], "--max-seeds must be in [1, 10000]"),
    (["sweep", "smoke", "--round", "0"], "--round must be in [1, 10000]"),
    (["sweep", "smoke", "--seeds", "1000000000"], "--seeds must be in [1, 10000]"),
    (["sweep", "smoke", "--max-seeds", "8"], "--max-seeds is for --until-decided's rounds"),
    (["sweep", "smoke", "--until-decided", "--max-seeds", "1000000000"], "--max-seeds must"),
    (["report", "x", "--where", "lr=1"], "--where takes SETTING=VALUE"),
    (["report", "x", "--where", "labels"], "--where takes SETTING=VALUE"),
    (["report", "x", "--as", "../escape"], "--as must be 1-100 letters"),
    (SWEEP + ["--name", "../../evil"], "--name must be 1-100 letters"),
    (SWEEP + ["--name", "it's"], "--name must be 1-100 letters"),
    (SWEEP + ["--name", ""], "--name must be 1-100 letters"),
    (SWEEP + ["--methods", ""], "--methods takes a comma-separated list with no empty"),
    (SWEEP + ["--methods", "regression,"], "--methods takes a comma-separated list"),
    (SWEEP + ["--labels-list", ""], "--labels-list takes a comma-separated list"),
    (["report", "../../evil", "--out", "{tmp}/a/b"], "the sweep name must be 1-100"),
    (["report", "it's"], "the sweep name must be 1-100"),
    (RUN + ["--experiment", ""], "--experiment must be 1-100 letters"),
    (["report", "x", "--experiment", "a/b"], "--experiment must be 1-100 letters"),
    (["render", "--dataset", "{tmp}/escape.toml"], "dataset ../escape: name must be"),
    (["report", "x", "--against", "a/b"], "--against must be 1-100 letters"),
    (["ui", "--tracking-uri", "sqlite:///{tmp}/nowhere/mlflow.db"], "no tracking store at"),
    (["ui", "--sweep", "../x"], "--sweep must be 1-100 letters"),
    (["ui", "--port", "70000"], "--port must be in [0, 65535]"),
    (["ui", "--port", "-1"], "--port must be in [0, 65535]"),
    # file contents: config files, dataset specs, stores, CSVs, weights, meshes
    *((RUN + ["--config", f"{{tmp}}/{name}.toml"], message) for name, (_, message) in
      CONFIG_FILES.items()),
    *((["render", "--workers", "1", "--dataset", f"{{tmp}}/{name}.toml"], message)
      for name, (_, message) in SPEC_FILES.items()),
    (["report", "x", "--tracking-uri", "sqlite:///{tmp}/other.db"], "is not an MLflow store"),
    (["report", "x", "--tracking-uri", "sqlite:///{tmp}/garbage.db"], "is not an MLflow store"),
    (["report", "x", "--tracking-uri", "sqlite:///{tmp}/none/mlflow.db"], "no tracking store"),
    (["report", "x", "--tracking-uri", "sqlite:///"], "no tracking store at sqlite:///"),
    (["report", "x", "--tracking-uri", "sqlite:///{tmp}/store/old.db"],
     "has MLflow schema revision 0a1b"),
    (["synth", "--run", "x", "--tracking-uri", "sqlite:///{tmp}/none.db"], "no tracking store"),
    (["synth", "--run", "x", "--out", "{tmp}/grid.txt"], "--out must be an image file"),
    (["synth", "--run", "x", "--out", "{tmp}"], "--out must be an image file"),
    (["score", "{tmp}/elevation.csv"], "'gt_elevation' must be in [-90, 90], got 120"),
    (["score", "{tmp}/underscore.csv"], "column 'gt_azimuth' is not a number: '1_0'"),
    (RUN + ["--set", "recon_loss=perceptual", "--set", "vgg_weights={tmp}/bad.csv"],
     "is not a torch weights file"),
    (RUN + ["--set", "recon_loss=perceptual", "--set", "vgg_weights={tmp}/other.zip"],
     "is not a torch weights file"),
    (RUN + ["--print-config", "--lr", "-1"], "--lr must be"),
    (RUN + ["--seed", "1.5"], "invalid int value: '1.5'"),
    (["render", "--backend", "bogus"], "invalid choice: 'bogus'"),
    (["report", "x", "--tracking-uri", "http://127.0.0.1:9"], "does not answer within"),
    (RUN + ["--tracking-uri", "http://127.0.0.1:9"], "does not answer within"),
    (RUN + ["--batch-size", "100000"], "exceeds the 56 training images"),
    (RUN + ["--width", "1099511627776"], "--width must be in [1, 1024]"),
    (RUN + ["--threads", "18446744073709551616"], "--threads must be in [0, 1024]"),
    (RUN + ["--set", "points=1000000000000"], "points must be in [1, 4096]"),
    (RUN + ["--method", "mean_teacher", "--set", "scale=50"], "scale must be in [0, 0.5)"),
    (RUN + ["--method", "mean_teacher", "--set", "ema=5"], "ema must be in [0, 1)"),
    (RUN + ["--method", "mean_teacher", "--set", "noise=1e308"], "noise must be in [0, 1]"),
    (RUN + ["--method", "fishermatch", "--set", "ratio=100"], "ratio must be in [1, 64]"),
    (RUN + ["--method", "fishermatch", "--set", "ema=1"], "ema must be in [0, 1)"),
    (["report", "x", "--from", "{tmp}/planes"], "not a sweep's run records"),
    # a sweep resumed from records that have gone since (a removed worktree)
    (["report", "resumed"], "not a sweep's run records"),
    (["report", "x", "--from", "{tmp}/planes", "--against", "y"], "--against reads the "
                                                                  "tracking store"),
    (["sweep", "{tmp}/missing.toml"], "no sweep file"),
    (["sweep", "{tmp}/bad.csv.toml"], "not a readable sweep file"),
    (["sweep", "{tmp}/paper3.toml"], "paper_labels is one of the paper's label percents"),
    (["index", "--out", "{tmp}/nowhere"], "no reports folder"),
    (["report", "x", "--out", "/"], "not into the filesystem root or a system folder"),
    (["report", "x", "--out", "/usr/share/x"], "not into the filesystem root"),
    (["report", "x", "--out", "{tmp}/bad.csv"], "bad.csv is not a folder"),
    # a source checkout's code and shipped data are not an output folder (fuzz item 11:
    # cases 121, 429)
    (["report", "x", "--out", str(REPO / "bench" / "reports")], "package's own folders"),
    (["report", "x", "--out", str(REPO / "methods")], "package's own folders"),
    (["index", "--out", str(REPO / "sweeps")], "package's own folders"),
    (["render", "--workers", "1", "--dataset", "{tmp}/utf16.toml"], "cannot read dataset spec"),
    *((["sweep", f"{{tmp}}/{name}.toml"], message) for name, (_, message) in SWEEP_FILES.items()),
]


def snapshot(folder: Path) -> dict[str, str]:
    """Every file below ``folder`` with a hash of its bytes."""
    return {str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(folder.rglob("*")) if p.is_file()}


@pytest.fixture(scope="session")
def store_template(tmp_path_factory):
    """A store that already holds an experiment, and the files the cases read: made once
    (creating an MLflow store takes seconds), copied for every case."""
    from bench import tracking
    from bench.sweep.claims import SweepStore

    root = tmp_path_factory.mktemp("bad_input_template")
    uri = f"sqlite:///{root / 'store' / 'mlflow.db'}"
    tracking.experiment_id(tracking.client(uri), "viewbench", uri)
    SweepStore(uri, "viewbench", "resumed", "resumed", "bench sweep resumed").carry(
        root / "gone" / "resumed", {})
    (root / "bad.csv").write_text("gt_azimuth,pred_azimuth\n1,2\n")
    (root / "bad.csv.toml").write_text("gt_azimuth,pred_azimuth\n1,2\n")
    (root / "paper3.toml").write_text('paper_labels = 3\n[[grid]]\nmethod = ["regression"]\n'
                                      'labels = [1]\ncategory = ["car"]\n')
    (root / "escape.toml").write_text('name = "../escape"\ncategories = ["car"]\n'
                                      'models_per_category = 6\n')
    (root / "elevation.csv").write_text("gt_azimuth,gt_elevation,pred_azimuth,pred_elevation\n"
                                        "0,120,0,90\n")
    (root / "underscore.csv").write_text("gt_azimuth,gt_elevation,pred_azimuth,"
                                         "pred_elevation\n1_0,5,1_2,6\n")
    names = [*CONFIG_FILES, *SPEC_FILES, *SWEEP_FILES]
    assert len(set(names)) == len(names), "two cases would write one file"
    for name, (text, _) in {**CONFIG_FILES, **SPEC_FILES, **SWEEP_FILES}.items():
        path = root / f"{name}.toml"
        path.write_bytes(text) if isinstance(text, bytes) else path.write_text(text)
    widgets = root / "meshes" / "widget"
    widgets.mkdir(parents=True)
    for i in range(6):  # the last one has a NaN vertex
        (widgets / f"m{i}.obj").write_text(TETRAHEDRON.format(
            vertex="nan 0 0" if i == 5 else f"0 0 {i * 0.1}"))
    for folder, last in (("flat", TETRAHEDRON.replace("1 0 0", "0 0 0").replace(
            "0 1 0", "0 0 0").replace("0 0 1", "0 0 0").format(vertex="0 0 0")),
                         ("huge", TETRAHEDRON.format(vertex="1e308 0 0"))):
        shapes = root / folder / "widget"  # six meshes; the last one flat or huge
        shapes.mkdir(parents=True)
        for i in range(5):
            (shapes / f"m{i}.obj").write_text(TETRAHEDRON.format(vertex=f"0 0 {i * 0.1}"))
        (shapes / "m5.obj").write_text(last)
    planes = root / "planes"  # six AC3D files; the last one is not AC3D
    planes.mkdir()
    for i in range(5):
        (planes / f"m{i}.ac").write_text(TETRAHEDRON_AC.format(scale=1 + i))
    (planes / "m5.ac").write_text("not a model\n")
    (root / "other.db").touch()
    with closing(sqlite3.connect(root / "other.db")) as db:  # a sqlite file, not MLflow's
        db.execute("CREATE TABLE notes (text)")
        db.commit()
    # fuzz case 105: another application's database in WAL mode with an experiments and a
    # runs table (its -wal and -shm files go when it is closed; the header keeps the mode)
    with closing(sqlite3.connect(root / "wal.db")) as db:
        db.execute("PRAGMA journal_mode=WAL")
        db.execute("CREATE TABLE experiments (name)")
        db.execute("CREATE TABLE runs (name)")
        db.commit()
    (root / "garbage.db").write_bytes(bytes(range(256)) * 20)
    shutil.copy(root / "store" / "mlflow.db", root / "store" / "old.db")
    with closing(sqlite3.connect(root / "store" / "old.db")) as db:  # an older schema
        db.execute("UPDATE alembic_version SET version_num = '0a1b'")
        db.commit()
    (root / "bad.zip").write_text("not a zip archive\n")
    with zipfile.ZipFile(root / "other.zip", "w") as archive:  # a zip, not torch.save's
        archive.writestr("notes/readme.txt", "hello")
    (root / "utf16.toml").write_text(SPEC, encoding="utf-16")
    return root


@pytest.fixture()
def written_store(store_template, tmp_path, monkeypatch):
    """A fresh copy of the template store for one case, with an empty cache: a case that
    rendered anything before it failed would show in the snapshot."""
    folder = tmp_path / "written"
    shutil.copytree(store_template, folder)
    monkeypatch.setenv("MLFLOW_TRACKING_URI", f"sqlite:///{folder / 'store' / 'mlflow.db'}")
    monkeypatch.setenv("VIEWBENCH_CACHE", str(folder / "cache"))
    return folder


@pytest.mark.parametrize("argv, message", BAD_INPUTS, ids=[" ".join(a) for a, _ in BAD_INPUTS])
def test_bad_input_exits_2_with_one_line_and_writes_nothing(argv, message, written_store,
                                                           capsys, monkeypatch):
    monkeypatch.chdir(written_store)
    before = snapshot(written_store)
    argv = [a.replace("{tmp}", str(written_store)) for a in argv]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert message in err, err
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err
    assert snapshot(written_store) == before  # store and cache untouched, nothing added


@pytest.mark.parametrize("stem", ["it's", "a b", "caf\u00e9", ".hidden"])
def test_a_sweep_file_whose_stem_cannot_name_a_sweep_is_refused(stem, written_store, capsys,
                                                               monkeypatch):
    monkeypatch.chdir(written_store)
    odd = written_store / "odd"
    odd.mkdir()
    (odd / f"{stem}.toml").write_text((REPO / "sweeps" / "smoke.toml").read_text())
    before = snapshot(written_store)
    assert main(["sweep", str(odd / f"{stem}.toml"), "--seeds", "1"]) == 2
    err = capsys.readouterr().err
    assert "a sweep's name (its file's stem, unless --name gives one)" in err, err
    assert len(err.strip().splitlines()) == 1 and snapshot(written_store) == before


def test_there_are_at_least_thirty_bad_inputs_over_eight_commands():
    assert len(BAD_INPUTS) >= 30
    assert {argv[0] for argv, _ in BAD_INPUTS} == {"run", "sweep", "render", "report", "score",
                                                   "synth", "ui", "index"}


# Stores and caches a run cannot use, each from an EMPTY cache: refused before anything is
# rendered, so the cache folder is never even made. (setting, value, what the error says)
BAD_PLACES = [
    ("MLFLOW_TRACKING_URI", "sqlite:///{tmp}/other.db", "is not an MLflow store"),
    ("MLFLOW_TRACKING_URI", "sqlite:///{tmp}/garbage.db", "is not an MLflow store"),
    ("MLFLOW_TRACKING_URI", "sqlite:///{tmp}/wal.db", "has no alembic_version table"),
    ("MLFLOW_TRACKING_URI", "sqlite:///{tmp}/bad.csv", "is not an MLflow store"),
    ("MLFLOW_TRACKING_URI", "sqlite:///", "names no file"),
    ("MLFLOW_TRACKING_URI", "sqlite:////", "names no file"),
    ("MLFLOW_TRACKING_URI", "sqlite:///{tmp}", "names no file"),
    ("MLFLOW_TRACKING_URI", "sqlite:///{tmp}/bad.csv/mlflow.db", "bad.csv is not a folder"),
    ("MLFLOW_TRACKING_URI", "sqlite:////dev/null", "is not a regular file"),
    ("MLFLOW_TRACKING_URI", "file://{tmp}/mlruns", "is not one bench logs to"),
    ("MLFLOW_TRACKING_URI", "{tmp}/mlruns", "is not one bench logs to"),
    ("MLFLOW_TRACKING_URI", "sqlite:///{tmp}/deleted/mlflow.db", "is deleted; restore it"),
    ("MLFLOW_TRACKING_URI", "sqlite:///{tmp}/old/mlflow.db", "has MLflow schema revision 0a1b"),
    ("MLFLOW_TRACKING_URI", "postgresql+nodriver://u@127.0.0.1:1/db", "cannot be opened"),
    ("MLFLOW_TRACKING_URI", "databricks", "needs Databricks credentials"),
    ("VIEWBENCH_CACHE", "{tmp}/bad.csv", "bad.csv is not a folder"),
    ("VIEWBENCH_CACHE", "/dev/null", "/dev/null is not a folder"),
    ("VIEWBENCH_CACHE", "{tmp}/bad.csv/inside", "bad.csv is not a folder"),
    # used only with a server, yet checked beside a local store as well
    ("VIEWBENCH_SERVER_TIMEOUT", "abc", "must be a positive number of seconds, got 'abc'"),
]


@pytest.mark.parametrize("command", [RUN, SWEEP], ids=["run", "sweep"])
@pytest.mark.parametrize("setting, value, message", BAD_PLACES,
                         ids=[f"{s}={v}" for s, v, _ in BAD_PLACES])
def test_a_store_or_cache_a_run_cannot_use_is_refused_before_anything_is_rendered(
        command, setting, value, message, store_template, tmp_path, capsys, monkeypatch):
    folder = tmp_path / "places"
    folder.mkdir()
    for name in ("other.db", "wal.db", "garbage.db", "bad.csv"):
        shutil.copy(store_template / name, folder / name)
    shutil.copytree(store_template / "store", folder / "deleted")
    with closing(sqlite3.connect(folder / "deleted" / "mlflow.db")) as db:
        db.execute("UPDATE experiments SET lifecycle_stage = 'deleted' WHERE name = 'viewbench'")
        db.commit()
    shutil.copytree(store_template / "store", folder / "old")
    with closing(sqlite3.connect(folder / "old" / "mlflow.db")) as db:  # another revision
        db.execute("UPDATE alembic_version SET version_num = '0a1b'")
        db.commit()
    monkeypatch.chdir(folder)
    monkeypatch.setenv("MLFLOW_TRACKING_URI", f"sqlite:///{folder / 'store.db'}")
    monkeypatch.setenv("VIEWBENCH_CACHE", str(folder / "cache"))
    monkeypatch.setenv(setting, value.replace("{tmp}", str(folder)))
    before = snapshot(folder)
    assert main(command) == 2
    err = capsys.readouterr().err
    assert message in err, err
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err
    assert snapshot(folder) == before and not (folder / "cache").exists()
    assert sorted(p.name for p in folder.iterdir()) == ["bad.csv", "deleted", "garbage.db",
                                                       "old", "other.db", "wal.db"]


def test_a_report_never_goes_into_the_installed_package(tmp_path, monkeypatch):
    from bench import paths
    from bench.errors import ConfigError

    paths.check_output_folder(tmp_path / "reports", "--out")  # a source checkout: fine
    monkeypatch.setattr(paths, "REPO_ROOT", tmp_path)  # as in site-packages: no pyproject
    with pytest.raises(ConfigError, match="not into the installed package"):
        paths.check_output_folder(tmp_path / "reports", "--out")


def test_a_store_another_process_keeps_locked_is_refused_before_rendering(
        store_template, tmp_path, capsys, monkeypatch):
    from bench import tracking

    shutil.copytree(store_template / "store", tmp_path / "store")
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("MLFLOW_TRACKING_URI", f"sqlite:///{tmp_path / 'store' / 'mlflow.db'}")
    monkeypatch.setenv("VIEWBENCH_CACHE", str(tmp_path / "cache"))
    monkeypatch.setattr(tracking, "LOCK_WAIT_S", 0.2)
    with closing(sqlite3.connect(tmp_path / "store" / "mlflow.db",
                                 isolation_level=None)) as other:
        other.execute("BEGIN EXCLUSIVE")  # another program in the middle of a write
        assert main(RUN) == 2
        other.execute("ROLLBACK")
    err = capsys.readouterr().err
    assert "is locked by another process" in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "cache").exists()


@pytest.mark.parametrize("command", [
    ["report", "fifo", "--from", "{records}", "--out", "{tmp}/out"],
    ["index", "--out", "{tmp}/reports"],
    ["sweep", "smoke", "--name", "fifo", "--resume-from", "{records}", "--seeds", "1"]],
    ids=["report --from", "index", "sweep --resume-from"])
def test_a_fifo_among_run_records_is_refused_not_waited_on(command, tmp_path, store_env):
    """A named pipe where a records file should be used to block the read for ever (fuzz
    cases 340, 411 and 531)."""
    records = tmp_path / "reports" / "data" / "fifo"
    records.mkdir(parents=True)
    (records / "meta.json").write_text("{}")
    os.mkfifo(records / "runs.csv")
    (tmp_path / "reports" / "README.md").write_text("")
    argv = [a.replace("{records}", str(records)).replace("{tmp}", str(tmp_path))
            for a in command]
    env = {**store_env, "VIEWBENCH_CACHE": str(tmp_path / "cache")}
    done = bench(*argv, env=env, timeout=120)
    assert done.returncode == 2, done.stderr
    assert done.stderr.strip().splitlines() == [
        f"bench: error: {records / 'runs.csv'}: not a regular file, so not run records"]


def _rows(edit):
    """A runs.csv edit: ``edit(frame)`` on the rows, written back as records.write would."""
    def apply(folder):
        import pandas as pd

        path = folder / "runs.csv"
        frame = pd.read_csv(path, dtype=str, keep_default_na=False)
        edit(frame)
        frame.to_csv(path, index=False)
    return apply


def _meta(key, value):
    def apply(folder):
        import json

        meta = json.loads((folder / "meta.json").read_text())
        meta[key] = value
        (folder / "meta.json").write_text(json.dumps(meta))
    return apply


def _table(name, column, value):
    def apply(folder):
        import pandas as pd

        path = folder / name
        frame = pd.read_csv(path, dtype=str, keep_default_na=False)
        frame.loc[0, column] = value
        frame.to_csv(path, index=False)
    return apply


def _twice(folder):
    path = folder / "runs.csv"
    header, *rows = path.read_text().splitlines()
    path.write_text("\n".join([header, *rows, *rows]) + "\n")


QUESTION = {"name": "q", "text": "", "where": [], "alpha": 7, "delta": 3.0, "margin": 3.0}
CORRUPT_RECORDS = {  # the fuzz cases of ../shared/reliability/fuzz-cases.md they stand for
    "an empty Acc@30 (350, 402, 502, 529)": (
        _rows(lambda f: f.loc.__setitem__((0, "test_acc30"), "")),
        "test_acc30 of cell"),
    "an infinite MedErr (328, 403, 510)": (
        _rows(lambda f: f.loc.__setitem__((0, "test_mederr"), "inf")),
        "not in [0, 180]"),
    "Acc@30 of 250 (338, 410)": (
        _rows(lambda f: f.loc.__setitem__((0, "test_acc30"), "250")), "not in [0, 100]"),
    "Acc@30 of -50 (338, 410)": (
        _rows(lambda f: f.loc.__setitem__((0, "test_acc30"), "-50")), "not in [0, 100]"),
    "every row twice (329, 404, 507)": (_twice, "each finished cell is one row"),
    "an infinite wall time": (_rows(lambda f: f.loc.__setitem__((0, "wall_s"), "inf")),
                              "wall_s of cell"),
    "labels of 1e308 (417)": (
        _rows(lambda f: f.loc.__setitem__((0, "labels"), "1e308")), "a label percent"),
    "views of -4 (418)": (_rows(lambda f: f.loc.__setitem__((0, "views"), "-4")),
                          "not a view count"),
    "commands as one string (409)": (_meta("commands", "bench sweep x"),
                                     "commands is 'bench sweep x', not a list"),
    "a question's alpha of 7 (414)": (_meta("questions", [QUESTION]),
                                      "question 'q' has alpha 7, not in (0, 1)"),
    "figures as a list (408)": (_meta("figures", []), "figures is [], not a table"),
    "HTML in a method name (431)": (
        _rows(lambda f: f.loc.__setitem__((0, "method"), "<img src=x onerror=alert(1)>")),
        "method of cell"),
    "a bar in a category (433)": (
        _rows(lambda f: f.loc.__setitem__((0, "category"), "car|chair")),
        "a name without any of"),
    "a script in the sweep's name": (_meta("sweep", "<script>x</script>"), "is no name"),
    "a question without where (334, 407, 506, 530)": (
        _meta("questions", [{**QUESTION, "alpha": 0.05, "where": None}]), "has where None"),
    "a question's where of 5 (335)": (
        _meta("questions", [{**QUESTION, "alpha": 0.05, "where": 5}]), "has where 5"),
    "a round plan of words (443)": (_meta("round_plan", {"first": "x"}),
                                    "round_plan is {'first': 'x'}"),
    "questions as a table (412)": (_meta("questions", {}), "questions is {}, not a list"),
    "rounds of 5 (413)": (_meta("rounds", 5), "rounds is 5, not a list"),
    "a question's delta that is a word (511)": (
        _meta("questions", [{**QUESTION, "alpha": 0.05, "delta": "big"}]),
        "a question's delta is a number, got 'big'"),
    "reports as a list (533)": (_meta("reports", []), "reports is [], not a table"),
    "a curve step that is a word (415)": (_table("curves.csv", "step", "x"),
                                          "curves.csv: step of cell"),
    "a model's error that is infinite": (_table("by_model.csv", "azimuth_error", "inf"),
                                         "by_model.csv: azimuth_error of cell"),
}
READERS = {"report --from": ["report", "tuning_fishermatch", "--from", "{records}", "--out",
                             "{tmp}/out"],
           "plan --from": ["plan", "tuning_fishermatch", "--from", "{records}"],
           "index": ["index", "--out", "{tmp}/reports"]}


@pytest.mark.parametrize("reader", READERS)
@pytest.mark.parametrize("corruption", CORRUPT_RECORDS)
def test_corrupt_run_records_are_refused_by_every_reader(corruption, reader, tmp_path,
                                                         capsys, monkeypatch):
    """Records checked once, where they are read (bench/report/checked.py), for every
    reader: one line, exit 2, nothing written and the records left as they were."""
    from tests.helpers import REPO

    records = tmp_path / "reports" / "data" / "tuning_fishermatch"
    shutil.copytree(REPO / "reports" / "data" / "tuning_fishermatch", records)
    (tmp_path / "reports" / "README.md").write_text("")
    corrupt, message = CORRUPT_RECORDS[corruption]
    corrupt(records)
    monkeypatch.chdir(tmp_path)
    before = snapshot(tmp_path)
    argv = [a.replace("{records}", str(records)).replace("{tmp}", str(tmp_path))
            for a in READERS[reader]]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert message in err, err
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err
    assert snapshot(tmp_path) == before


LEGACY_FILES = {  # fuzz cases 523-526: the index's own inputs
    "legacy.toml in UTF-16 (523)": (lambda r: (r / "legacy.toml").write_text(
        '[[report]]\nfile = "x.md"\n', encoding="utf-16"), "not a UTF-8 list"),
    "a [[report]] without its keys (524)": (lambda r: (r / "legacy.toml").write_text(
        '[[report]]\nfile = "x.md"\n'), "one lacks question, commands"),
    "report = a string (525)": (lambda r: (r / "legacy.toml").write_text('report = "x"\n'),
                          "each [[report]] table has"),
    "README.md a folder (526)": (lambda r: (r / "README.md").mkdir(), "README.md is not a file"),
}


@pytest.mark.parametrize("case", LEGACY_FILES)
def test_the_index_refuses_its_bad_inputs_before_writing(case, tmp_path, capsys):
    reports = tmp_path / "reports"
    reports.mkdir()
    shutil.copy(REPO / "reports" / "legacy.toml", reports / "legacy.toml")
    edit, message = LEGACY_FILES[case]
    edit(reports)
    before = snapshot(tmp_path)
    assert main(["index", "--out", str(reports)]) == 2
    err = capsys.readouterr().err
    assert message in err and len(err.strip().splitlines()) == 1, err
    assert snapshot(tmp_path) == before


def test_the_index_refuses_a_reports_folder_on_a_read_only_mount(tmp_path, capsys):
    """Fuzz case 527: on a read-only file system the index failed with exit 1 as it wrote
    its temporary file. It needs a mount, which root in a container may make; where mounts
    are not allowed there is nothing to test."""
    import subprocess

    mount = tmp_path / "ro"
    mount.mkdir()
    made = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=1m", "tmpfs", str(mount)],
                          capture_output=True)
    if made.returncode != 0:
        pytest.skip("no mounts here")
    try:
        (mount / "reports").mkdir()
        shutil.copy(REPO / "reports" / "legacy.toml", mount / "reports" / "legacy.toml")
        subprocess.run(["mount", "-o", "remount,ro", str(mount)], check=True)
        assert main(["index", "--out", str(mount / "reports")]) == 2
        err = capsys.readouterr().err
        assert "is not writable" in err and len(err.strip().splitlines()) == 1, err
    finally:
        subprocess.run(["umount", str(mount)], check=True)
