import json

import numpy as np
import pytest

from bench import geometry
from tests.helpers import bench


def write(path, header, rows):
    path.write_text("\n".join([",".join(header), *(",".join(map(str, r)) for r in rows)]) + "\n")
    return path


def test_scores_angles_and_vectors_the_same(tmp_path):
    rng = np.random.default_rng(0)
    gt_az, gt_el = rng.uniform(0, 360, 50), rng.uniform(-20, 40, 50)
    pred_az, pred_el = gt_az + rng.normal(0, 25, 50), gt_el + rng.normal(0, 10, 50)
    expected = geometry.summarize(geometry.viewpoint_error_deg(
        geometry.camera_position(gt_az, gt_el), geometry.camera_position(pred_az, pred_el)))
    columns = zip(gt_az, gt_el, pred_az, pred_el, strict=True)
    angles = write(tmp_path / "a.csv", ["gt_azimuth", "gt_elevation", "pred_azimuth",
                                        "pred_elevation"], columns)
    vectors = write(tmp_path / "v.csv", ["gt_azimuth", "gt_elevation", "pred_x", "pred_y",
                                         "pred_z"],
                    [(a, e, *(3 * geometry.camera_position(pa, pe))) for a, e, pa, pe in
                     zip(gt_az, gt_el, pred_az, pred_el, strict=True)])
    for file in (angles, vectors):
        out = bench("score", file, "--json")
        assert out.returncode == 0, out.stderr
        got = json.loads(out.stdout.strip().splitlines()[-1])
        assert got["n"] == 50
        assert got["acc30"] == pytest.approx(expected["acc30"])
        assert got["mederr"] == pytest.approx(expected["mederr"], abs=1e-9)


def test_a_flipped_car_scores_180(tmp_path):
    file = write(tmp_path / "f.csv", ["gt_azimuth", "gt_elevation", "pred_azimuth",
                                      "pred_elevation"], [(10, 0, 190, 0)])
    got = json.loads(bench("score", file, "--json").stdout.splitlines()[-1])
    assert got == {"n": 1, "acc30": 0.0, "mederr": pytest.approx(180.0)}


@pytest.mark.parametrize("header, rows, message", [
    (["gt_azimuth", "pred_azimuth", "pred_elevation"], [(1, 2, 3)], "gt_elevation"),
    (["gt_azimuth", "gt_elevation"], [(1, 2)], "needs columns"),
    (["gt_azimuth", "gt_elevation", "pred_azimuth", "pred_elevation"], [(1, 2, 3, 4),
                                                                        (1, "x", 3, 4)],
     "row 3: column 'gt_elevation'"),
    (["gt_azimuth", "gt_elevation", "pred_azimuth", "pred_elevation"], [(1, 2, "nan", 4)],
     "not finite"),
    (["gt_azimuth", "gt_elevation", "pred_azimuth", "pred_elevation"], [], "no prediction"),
])
def test_bad_files_exit_2_naming_the_problem(tmp_path, header, rows, message):
    out = bench("score", write(tmp_path / "bad.csv", header, rows))
    assert out.returncode == 2
    assert message in out.stderr


def test_missing_file_exits_2(tmp_path):
    out = bench("score", tmp_path / "nope.csv")
    assert out.returncode == 2 and "cannot read" in out.stderr


def test_a_header_that_names_a_column_twice_is_refused(tmp_path):
    from bench.errors import ConfigError
    from bench.report.score import score_file

    file = write(tmp_path / "twice.csv", ["gt_azimuth", "gt_elevation", "pred_azimuth",
                                          "pred_elevation", "gt_azimuth"], [(10, 0, 10, 0, 190)])
    with pytest.raises(ConfigError, match="'gt_azimuth' appears more than once"):
        score_file(str(file))


def test_huge_vectors_are_directions_and_endless_input_is_bounded(tmp_path, monkeypatch):
    from bench.errors import ConfigError
    from bench.report import score

    position = geometry.camera_position(np.array([30.0]), np.array([10.0]))[0]
    file = write(tmp_path / "huge.csv", ["gt_azimuth", "gt_elevation", "pred_x", "pred_y",
                                         "pred_z"], [(30, 10, *(1e308 * position / np.abs(
                                             position).max()))])
    with np.errstate(all="raise"):  # no overflow on the way
        got = score.score_file(str(file))
    assert got["n"] == 1 and got["mederr"] == pytest.approx(0.0, abs=1e-5)
    monkeypatch.setattr(score, "MAX_BYTES", 1000)
    with pytest.raises(ConfigError, match="larger than"):
        score.score_file("/dev/zero")
