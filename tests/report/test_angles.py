"""Angle errors the report reads from each run's predictions: flips, the short way round,
mirror folds, per-model errors."""

from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from bench import geometry
from tests.report_data import two_methods


def test_a_half_turn_in_azimuth_is_all_flip_and_forgiven_when_folded():
    azimuth = np.linspace(0, 350, 36)
    truth = geometry.camera_position(azimuth, np.full(36, 20.0))
    flipped = geometry.camera_position(azimuth + 180, np.full(36, 20.0))
    result = geometry.flip_summary(truth, flipped)
    assert result == {"flip_share": 100.0, "acc30_folded": 100.0}
    assert geometry.summarize(geometry.viewpoint_error_deg(truth, flipped))["acc30"] == 0.0
    # A 90° error is neither a flip nor forgiven.
    quarter = geometry.camera_position(azimuth + 90, np.full(36, 20.0))
    assert geometry.flip_summary(truth, quarter) == {"flip_share": 0.0, "acc30_folded": 0.0}


def test_angle_errors_go_the_short_way_round_and_find_side_views():
    truth_az = np.array([350.0, 10.0, 0.0, 180.0])
    truth_el = np.array([10.0, 10.0, 30.0, -20.0])
    # 20° the short way (a naive difference says 340°), 20°, a side view, a side view
    predicted_az = np.array([10.0, 350.0, 90.0, 270.0])
    predicted_el = np.array([10.0, 20.0, 0.0, -20.0])
    found = geometry.angle_summary(truth_az, truth_el, predicted_az, predicted_el)
    assert found == {"azimuth_mederr": 55.0, "elevation_mederr": 5.0, "quarter_share": 50.0}
    same = geometry.angle_summary(truth_az, truth_el, truth_az + 720.0, truth_el)
    assert same["azimuth_mederr"] == 0.0 and same["quarter_share"] == 0.0


@pytest.mark.parametrize("mirrored, forgiven", [(lambda a: 180.0 - a, "acc30_mirror_y"),
                                               (lambda a: -a, "acc30_mirror_x")])
def test_a_mirror_fold_is_forgiven_by_its_own_plane_only(mirrored, forgiven):
    azimuth, elevation = np.arange(0.0, 360.0, 10.0), np.full(36, 20.0)
    plain = geometry.summarize(geometry.viewpoint_error_deg(
        geometry.camera_position(azimuth, elevation),
        geometry.camera_position(mirrored(azimuth), elevation)))["acc30"]
    assert 0.0 < plain < 50.0  # right only near the plane itself
    found = geometry.mirror_summary(azimuth, elevation, mirrored(azimuth), elevation)
    other = ({"acc30_mirror_y", "acc30_mirror_x"} - {forgiven}).pop()
    assert found[forgiven] == 100.0
    assert found[other] == pytest.approx(plain)  # the other plane forgives nothing more
    # A half turn is neither mirror: forgiven by the flip column, not by these.
    turned = geometry.mirror_summary(azimuth, elevation, azimuth + 180.0, elevation)
    assert max(turned.values()) < 50.0


def test_the_report_reads_angle_errors_from_each_runs_predictions(tmp_path):
    from bench.report.records import with_angle_errors
    from bench.report.tables import angles_table, mirrors_table
    from tests.report_data import report_frame

    frame = report_frame()

    class Store:  # regression predicts every azimuth 90° off, ours exactly; run 0 has none
        def download_artifacts(self, run_id, artifact, folder):
            if run_id.endswith("car0"):
                raise OSError("no artifact")
            azimuth = np.arange(0, 360, 10.0)
            shift = 90.0 if run_id.startswith("regression") else 0.0
            path = Path(folder) / artifact
            pd.DataFrame({"gt_azimuth": azimuth, "gt_elevation": 5.0,
                          "pred_azimuth": (azimuth + shift) % 360, "pred_elevation": 5.0}
                         ).to_csv(path, index=False)
            return str(path)

    frame = with_angle_errors(Store(), frame)
    read = frame.test_azimuth_mederr.notna()
    assert (~read).sum() == 4 and frame.run_id[~read].str.endswith("car0").all()
    assert set(frame.loc[read & (frame.method == "ours"), "test_quarter_share"]) == {0.0}
    assert set(frame.loc[read & (frame.method == "regression"), "test_azimuth_mederr"]) == {
        90.0}
    assert set(frame.loc[read & (frame.method == "ours"), "test_acc30_mirror_x"]) == {100.0}
    gains = mirrors_table(frame.assign(test_acc30=100.0)).splitlines()
    assert "| ours | car | 10 | 100.0 ± 0.0 (2) | 0.0 ± 0.0 (2) | 0.0 ± 0.0 (2) |" in gains
    table = angles_table(frame)
    assert "| regression | car | 10 | 90.0 ± 0.0 (2) | 0.0 ± 0.0 (2) | 100.0 ± 0.0 (2) |" \
        in table


def test_flip_table_keeps_augmented_and_plain_runs_apart():
    from bench.report.tables import flips_table

    frame = two_methods([5.0, 6.0, 5.5]).assign(augment="none", options="",
                                                 test_flip_share=10.0)
    light = frame.assign(augment="light", test_flip_share=2.0)
    both = pd.concat([frame, light]).assign(test_acc30_folded=lambda f: f.test_acc30 + 4)
    lines = flips_table(both).splitlines()
    assert lines[0].startswith("| Method | Category | Labels | Augment |")
    assert "| regression | car | 10 | none | 10.0 ± 0.0 (3) |" in lines[2]
    assert "| regression | car | 10 | light | 2.0 ± 0.0 (3) |" in lines[3]
    assert all(line.endswith("4.0 ± 0.0 (3) |") for line in lines[2:])
