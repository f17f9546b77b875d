"""A report's tables and figures, from made-up runs: golden text, arm names,
headers, per-seed and per-model tables."""

from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from bench.errors import ConfigError
from tests.conftest import GOLDEN
from tests.report_data import NO_CURVES, assert_markdown_tables, report_frame, report_records


def test_table_text_matches_the_golden_file(golden):
    from bench.report.tables import markdown_table

    golden(GOLDEN / "table1.md", markdown_table(report_frame()))


def test_a_one_seed_cell_shows_its_value_without_a_spread():
    from bench.report.tables import markdown_table

    frame = report_frame()
    one_seed = frame[(frame.method == "ours") & (frame.labels == 10)].index[1:]
    text = markdown_table(frame.drop(one_seed))
    ours_10 = next(line for line in text.splitlines() if line.startswith("| ours | 10 "))
    assert "(1)" in ours_10 and "± 0.0" not in ours_10 and "[" not in ours_10


def test_figures_work_when_a_category_has_one_method(tmp_path):
    from bench.report.figures import write_figures

    frame = report_frame()
    frame = frame[(frame.category == "car") | (frame.method == "regression")]
    written, _ = write_figures(frame, NO_CURVES, tmp_path, "partial")
    assert list(written) == ["partial_vs_labels.png"]  # no store: no artifacts to copy
    assert (tmp_path / "partial_vs_labels.png").stat().st_size > 1000


def test_methods_follow_the_registry_order_and_categories_the_spec_order():
    from bench.report.tables import markdown_table

    frame = report_frame()
    frame.loc[frame.method == "ours", "method"] = "mean_teacher"
    rows = [line.split(" | ")[0] for line in markdown_table(frame).splitlines()[2:]]
    assert rows[:2] == ["| regression", "| mean_teacher"]  # baselines first (report_order)
    header = markdown_table(frame, categories=["chair", "car"]).splitlines()[0]
    assert header.index("chair Acc@30") < header.index("car Acc@30")


def test_the_preset_of_a_sweep_made_before_the_preset_tag_is_read_from_its_command():
    from bench.report.records import legacy_preset

    assert legacy_preset("bench sweep --seeds 3 table1 --category car", "x") == "table1"
    assert legacy_preset("bench sweep table3 ; bench sweep table3 --seeds 5", "x") == "table3"
    assert legacy_preset("?", "lambda") == "lambda"


def test_stopping_rule_in_words_for_new_and_old_runs():
    from bench.report.records import stopping_rule

    new = dict(max_steps="5000", patience="4", eval_every="100", min_delta="1.0",
               lr_drops="1", lr_drop_factor="0.1")
    assert stopping_rule(new) == ("cap 5000 steps; plateau = 4 evaluations (every 100 steps) "
                                  "without a val Acc@30 gain over 1 points; 1 learning-rate "
                                  "cut(s) x0.1, then stop")
    old = {k: new[k] for k in ("max_steps", "patience", "eval_every")}
    assert stopping_rule(old).endswith("gain over 0 points; stop at the first plateau")


def test_the_header_names_each_validation_set_and_selection_the_runs_used():
    from bench.report.build import protocol_line

    frame = pd.DataFrame(dict(val_labels=["budget", "full", "30", "full"],
                              select=["best", "best", "last", "best"]))
    assert protocol_line(frame) == (
        "- validation: 30 labelled validation images (`--val-labels 30`); as many labelled "
        "validation images as labelled training images (`--val-labels budget`); the whole "
        "validation split; selection: the checkpoint with the best validation Acc@30 is "
        "tested; no early stopping; the last state is tested (`--select last`)")


def test_compute_table_counts_stopping_reasons(golden):
    from bench.report.tables import compute_table

    frame = report_frame()
    frame.loc[0, "stopped_by"] = "step_cap"
    text = compute_table(frame)
    golden(GOLDEN / "compute.md", text)
    # 12 runs of 100-102 s: 20 min in all; seeds 1 and 2 made a cut
    assert "| regression | 12 | 101 | 20 | 1100 | 5000 | 11 | 1 | 8 |" in text
    frame.loc[frame.method == "regression", "lam"] = ""  # λ is not a regression setting
    frame.loc[(frame.method == "ours") & (frame.labels == 1), ["lam", "steps"]] = ["0", 700]
    by_arm = compute_table(frame)
    arms = [line.split(" | ")[:2] for line in by_arm.splitlines()[2:]]
    assert arms == [["| regression", "12"], ["| ours [lam=0]", "6"], ["| ours [lam=auto]", "6"]]
    assert "| ours [lam=0] | 6 | 101 | 10 | 700 |" in by_arm


def test_the_summary_is_two_markdown_tables_and_a_pointer(tmp_path):
    from bench.report.build import build_report

    text = build_report(report_records(), tmp_path)["summary"]
    assert_markdown_tables(text, results=2 * 2, verdicts=2 * 2)
    assert text.startswith("### viewbench: `ci`") and f"`{tmp_path / 'ci.md'}`" in text


def test_options_that_vary_name_the_arms_and_an_older_run_shows_default():
    from bench.report.records import varying_options

    # the first run predates colour_offset: it ran at the default of its day, which a
    # report names as such rather than import the method to look the default up
    frame = pd.DataFrame({"method": ["ours", "ours", "ours", "regression", "gone", "gone"],
                          "options": [{"points": "64"},
                                      {"points": "64", "colour_offset": "False"},
                                      {"points": "64", "colour_offset": "True"}, {},
                                      {}, {"width": "2"}]})
    assert varying_options(frame) == ["colour_offset=default", "colour_offset=False",
                                      "colour_offset=True", "", "width=default", "width=2"]


class RunNamingStore:
    """A tracking store where every run has every artifact, whose bytes name the run."""

    def download_artifacts(self, run_id, artifact, folder):
        path = Path(folder) / artifact
        path.write_text(run_id)
        return str(path)

    def get_metric_history(self, run_id, metric):
        return []


def test_each_arm_gets_its_own_azimuth_and_novel_view_figures(tmp_path):
    from bench.report.figures import write_figures

    frame = report_frame()
    frame = pd.concat([frame.assign(augment="none"),
                       frame.assign(augment="light", run_id=frame.run_id + "aug")])
    frame["identity_ratio"] = np.where(frame.method == "ours", 0.6, np.nan)

    written, _ = write_figures(frame, NO_CURVES, tmp_path, "arms", RunNamingStore())
    azimuth = sorted(f for f in written if "_azimuth_" in f)
    novel = sorted(f for f in written if "_novel_views_" in f)
    # 2 methods x 2 augment arms x 2 categories x 2 label percents; novel views: ours only
    assert len(azimuth) == 16 and len(novel) == 4
    assert "arms_azimuth_ours_augment_light_chair_1.png" in azimuth
    assert "arms_novel_views_ours_augment_none_car_10.png" in novel
    for figure in azimuth + novel:  # each file holds its own arm's run, at the lowest seed
        run_id = (tmp_path / figure).read_text()
        assert run_id.endswith("aug") == ("augment_light" in figure)
        assert run_id.removesuffix("aug").endswith("0")
    assert "seed 0" in written["arms_azimuth_regression_augment_none_car_10.png"]


class LaterSeedsStore(RunNamingStore):
    """A store of a sweep resumed from run records: it holds seeds 1-2 of ours, no
    regression run."""

    def download_artifacts(self, run_id, artifact, folder):
        if not run_id.startswith("ours") or run_id.endswith("0"):
            raise OSError(f"no run {run_id}")
        return super().download_artifacts(run_id, artifact, folder)


def test_a_resumed_sweeps_report_keeps_the_figures_an_earlier_store_made(tmp_path):
    from bench.report.figures import write_figures

    frame = report_frame().assign(identity_ratio=lambda f: np.where(f.method == "ours", 0.6,
                                                                    np.nan))
    earlier, recorded = write_figures(frame, NO_CURVES, tmp_path, "r", RunNamingStore())
    made = {f: (tmp_path / f).read_text() for f in recorded}
    lost = "r_azimuth_ours_car_1.png"  # the earlier report lost one (or never made it)
    del recorded[lost]
    (tmp_path / lost).unlink()
    views = "r_novel_views_ours_chair_10.png"  # made when the cell had one seed
    recorded[views] = recorded[views].replace("(n = 3)", "(n = 1)")
    written, kept = write_figures(frame, NO_CURVES, tmp_path, "r", LaterSeedsStore(),
                                  recorded)
    # regression's runs are all in the earlier store: its figures stay, seed 0
    assert written["r_azimuth_regression_car_1.png"].endswith("seed 0.")
    assert (tmp_path / "r_azimuth_regression_car_1.png").read_text() == "regression1.0car0"
    # so do ours', whose seed 0 this store lacks; the lost one comes from seed 1
    assert {f: (tmp_path / f).read_text() for f in recorded} == {
        f: made[f] for f in recorded}
    assert (tmp_path / lost).read_text() == "ours1.0car1" and "seed 1" in kept[lost]
    assert set(kept) == set(made) and {f: earlier[f] for f in recorded} == {
        f: written[f] for f in recorded}  # the identity ratio is of the seeds there are now


def test_a_grid_of_model_counts_draws_every_count_and_captions_it_as_a_count(tmp_path):
    from bench.report.figures import azimuth_figures, novel_view_figures

    frame = report_frame().assign(arm=lambda f: f.method)
    frame["identity_ratio"] = np.where(frame.method == "ours", 0.6, np.nan)
    # 5 and 50 labelled models: a different percent of each category, none of them 1 or 10
    frame["labelled_models"] = frame.labels.map({10.0: 50.0, 1.0: 5.0})
    frame["labels"] = frame.labels * frame.category.map({"car": 0.19, "chair": 0.11})
    azimuth = azimuth_figures(frame, RunNamingStore(), tmp_path, "counts")
    assert len(azimuth) == 2 * 2 * 2  # methods x categories x counts
    # ... and its files are named by the count, not by the percent
    assert azimuth["counts_azimuth_ours_chair_5models.png"] == (
        "ours, chair, 5 labelled models (0.11%), seed 0.")
    novel = novel_view_figures(frame, RunNamingStore(), tmp_path, "counts")
    assert [caption.split(", seed")[0] for caption in novel.values()] == [
        "ours, car, 50 labelled models (1.9%)", "ours, chair, 50 labelled models (1.1%)"]
    assert list(novel) == ["counts_novel_views_ours_car_50models.png",
                           "counts_novel_views_ours_chair_50models.png"]


class StoreWithoutSeedZero(RunNamingStore):
    """A store that lost the runs of seed 0 (a sweep resumed from another store's records)."""

    def download_artifacts(self, run_id, artifact, folder):
        if run_id.endswith("0"):
            raise OSError(f"no run {run_id}")
        return super().download_artifacts(run_id, artifact, folder)


def test_per_run_figures_fall_back_to_the_lowest_seed_the_store_still_holds(tmp_path):
    from bench.report.figures import azimuth_figures, novel_view_figures

    frame = report_frame().assign(arm=lambda f: f.method)
    frame["identity_ratio"] = np.where(frame.method == "ours", 0.6, np.nan)
    azimuth = azimuth_figures(frame, StoreWithoutSeedZero(), tmp_path, "resumed")
    assert len(azimuth) == 2 * 2 * 2  # methods x categories x label percents
    assert azimuth["resumed_azimuth_ours_car_1.png"] == "ours, car, 1% labels, seed 1."
    assert (tmp_path / "resumed_azimuth_ours_car_1.png").read_text() == "ours1.0car1"
    novel = novel_view_figures(frame, StoreWithoutSeedZero(), tmp_path, "resumed")
    assert (tmp_path / "resumed_novel_views_ours_chair_10.png").read_text() == "ours10.0chair1"
    assert all(", seed 1:" in caption for caption in novel.values())


class CurveStore:
    """A tracking store whose runs logged val Acc@30 every 100 steps up to 100 x (seed + 2),
    the last step twice (training, then the restored best state)."""

    def get_metric_history(self, run_id, metric):
        from mlflow.entities import Metric

        steps = range(100, 100 * (int(run_id[-1]) + 3), 100)
        history = [Metric(metric, float(step), index, step) for index, step in enumerate(steps)]
        return history + [Metric(metric, -1.0, len(history), steps[-1])]


def test_validation_curves_end_where_half_of_an_arms_runs_have_stopped():
    from bench.report.figures import validation_curves
    from bench.report.records import curves_from_store

    frame = report_frame().assign(arm=lambda f: f.method)  # seeds 0, 1, 2 stop at 200, 300, 400
    curves = validation_curves(frame, curves_from_store(CurveStore(), frame))
    per_cell = curves.groupby(["arm", "category", "labels"])
    assert len(per_cell) == 8 and (per_cell.step.max() == 300).all()
    # steps 100-200 keep all three runs, step 300 the two that got there
    assert per_cell.step.value_counts().unstack().iloc[0].to_dict() == {100: 3, 200: 3, 300: 2}
    assert (curves.val_acc30 == curves.step).all()  # the restored state's repeat is dropped
    assert set(curves.labels) == {"10%", "1%"}
    # a grid of model counts: one panel per count, not one per category's own percent
    counts = frame.assign(labelled_models=frame.labels.map({10.0: 50.0, 1.0: 5.0}),
                          labels=frame.labels * frame.category.map({"car": 1.0, "chair": 0.5}))
    curves = validation_curves(counts, curves_from_store(CurveStore(), counts))
    assert set(curves.labels) == {"50 labelled models", "5 labelled models"}


def test_a_lambda_sweep_draws_lambda_on_the_x_axis_and_few_per_run_figures(tmp_path):
    from PIL import Image

    from bench.report.figures import write_figures

    frame = report_frame()
    frame = frame[frame.category == "car"]
    regression = frame[frame.method == "regression"].assign(lam="")
    ours = frame[frame.method == "ours"]
    lambdas = ["0", "0.1*auto", "0.3*auto", "auto", "3*auto", "10*auto"]
    frame = pd.concat([regression, *[ours.assign(lam=lam, run_id=ours.run_id + lam,
                                                 test_acc30=ours.test_acc30 + k)
                                     for k, lam in enumerate(lambdas)]])
    frame["identity_ratio"] = np.where(frame.method == "ours", 0.6, np.nan)

    written, _ = write_figures(frame, NO_CURVES, tmp_path, "lam", RunNamingStore())
    assert "lam_vs_lam.png" in written and "lam_vs_labels.png" not in written
    # two label percents side by side, two metrics stacked
    width, height = Image.open(tmp_path / "lam_vs_lam.png").size
    assert width > height
    azimuth = sorted(f for f in written if "_azimuth_" in f)
    # of six λ only the ends and auto, beside regression, at both label percents
    assert azimuth == sorted(f"lam_azimuth_{arm}_car_{x}.png" for x in (1, 10) for arm in (
        "regression", "ours_lam_0", "ours_lam_auto", "ours_lam_10_auto"))
    assert sorted(f for f in written if "_novel_views_" in f) == sorted(
        f"lam_novel_views_ours_lam_{v}_car_10.png" for v in ("0", "auto", "10_auto"))


def test_the_per_seed_table_shows_every_run_so_a_reader_can_recompute_the_means():
    from bench.report.tables import per_seed_table

    frame = report_frame()
    lines = per_seed_table(frame).splitlines()
    assert lines[0] == "| Arm | Category | Labels | seed 0 | seed 1 | seed 2 |"
    rows = {tuple(c.strip() for c in line.strip("|").split("|")[:3]): line
            for line in lines[2:]}
    assert len(rows) == len(frame) // 3  # an arm per method, category and label percent
    for _, run in frame.iterrows():
        cells = rows[(run.method, run.category, f"{run.labels:g}")].strip("|").split("|")
        assert cells[3 + run.seed].strip() == f"{run.test_acc30:.1f} / {run.test_mederr:.1f}"


def test_a_report_can_cover_part_of_a_sweep():
    from bench.report.records import parse_where, select_runs

    frame = report_frame()
    where = parse_where(["labels=10", "category=car", "category=chair", "method=ours"])
    assert where == {"labels": {"10"}, "category": {"car", "chair"}, "method": {"ours"}}
    kept = select_runs(frame, where)
    assert len(kept) == 6 and set(kept.method) == {"ours"} and set(kept.labels) == {10.0}
    assert select_runs(frame, parse_where(["labels=10.0"])).equals(
        select_runs(frame, parse_where(["labels=10"])))
    for bad in (["lr=1"], ["labels"], ["labels="]):
        with pytest.raises(ConfigError, match="--where takes SETTING=VALUE"):
            parse_where(bad)


def test_a_report_over_two_datasets_keeps_their_categories_apart():
    from bench.report.records import parse_where, select_runs
    from bench.report.tables import markdown_table
    from bench.verdicts.arms import by_dataset

    one = report_frame().assign(dataset="default")
    assert by_dataset(one).equals(one)  # one dataset: the categories keep their names
    two = pd.concat([one, one.assign(dataset="real", cell=one.cell + "r",
                                     run_id=one.run_id + "r", test_acc30=one.test_acc30 - 30)])
    relabelled = by_dataset(two)
    assert set(relabelled.category) == {"car@default", "chair@default", "car@real",
                                        "chair@real"}
    header = markdown_table(relabelled).splitlines()[0]
    assert "car@real Acc@30" in header and "car@default Acc@30" in header
    kept = select_runs(two, parse_where(["dataset=real"]))
    assert set(kept.dataset) == {"real"} and len(kept) == len(one)


def test_full_supervision_lists_each_test_model_and_flags_one_turned_round():
    from bench.geometry import azimuth_error
    from bench.report.tables import facing_table

    np.testing.assert_allclose(azimuth_error([350.0, 10.0, 0.0], [10.0, 350.0, 180.0]),
                               [20.0, 20.0, 180.0])
    frame = report_frame()
    assert facing_table(frame) is None  # no per-model errors read
    frame["test_azimuth_by_model"] = None
    for index in frame.index:
        frame.at[index, "test_azimuth_by_model"] = {"a": 5.0 + frame.seed[index], "b": 170.0}
    assert facing_table(frame) is None  # no run at 100% labels
    full = frame[frame.labels == 10].assign(labels=100.0)
    lines = facing_table(full).strip().splitlines()
    assert lines[2] == "| regression | car | b **turned round?** | 170.0 | 3 |"
    assert lines[3] == "| regression | car | a | 6.0 | 3 |"  # the mean over seeds 0, 1, 2
    assert len(lines) == 2 + 2 * 2 * 2  # two models of two methods in two categories


def test_label_percents_are_given_as_model_counts():
    from bench.report.tables import labelled_table

    frame = report_frame().assign(val_labels="budget")
    assert labelled_table(frame) is None  # runs without a dataset input
    frame["labelled_models"] = frame.labels.map({10.0: 50.0, 1.0: 5.0})
    frame["val_images"] = frame.labelled_models * 10
    lines = labelled_table(frame).strip().splitlines()
    assert lines[2:4] == ["| car | 1 | budget | 5 | 50 |", "| car | 10 | budget | 50 | 500 |"]
    assert len(lines) == 2 + 2 * 2
    frame.loc[frame.labels == 1, "labelled_models"] = np.nan  # logged before the sizes
    assert labelled_table(frame).strip().endswith("12 of the 24 runs were logged before runs "
                                                  "recorded these sizes, so they are not "
                                                  "counted here.")


def test_a_grid_of_model_counts_has_one_row_per_count_not_per_category_percent():
    from bench.report.tables import markdown_table

    frame = report_frame()
    frame = frame[frame.labels == 10].copy()
    # 10 labelled models are a different percent of each category's training models
    frame["labels"] = frame.category.map({"car": 0.39, "chair": 0.21})
    frame["labelled_models"] = 10.0
    lines = markdown_table(frame).strip().splitlines()
    assert lines[0].startswith("| Method | Labelled models | car Acc@30")
    rows = lines[2:]
    assert len(rows) == frame.method.nunique()
    assert all(row.startswith(("| regression | 10 |", "| ours | 10 |")) for row in rows)
    assert all("–" not in row for row in rows)  # each row has both categories


def test_two_schedules_of_one_method_are_two_rows_not_one_pooled():
    """A sweep of learning-rate schedules: each is a row of its own (the calibration
    report once pooled a constant rate's seeds with a cosine decay's in one cell)."""
    from bench.report.tables import markdown_table

    frame = report_frame()
    frame = frame[frame.labels == 10].copy()
    frame["schedule"] = np.where(frame.seed % 2 == 0, "constant", "cosine/2000")
    lines = markdown_table(frame).strip().splitlines()
    assert lines[0].startswith("| Method | Schedule | car Acc@30")
    rows = lines[2:]
    assert len(rows) == 2 * frame.method.nunique()
    assert sorted(row.split(" | ")[1] for row in rows if row.startswith("| regression")) \
        == ["constant", "cosine/2000"]
    seeds = frame[(frame.method == "regression") & (frame.category == "car")].seed
    counts = {row.split(" | ")[1]: row.split(" | ")[2].rsplit("(", 1)[1].rstrip(")")
              for row in rows if row.startswith("| regression")}
    assert counts == {"constant": str((seeds % 2 == 0).sum()),
                      "cosine/2000": str((seeds % 2 == 1).sum())}


def test_a_report_from_records_shows_the_recorded_figures_it_finds_and_forgets_none(tmp_path):
    from bench.report.figures import write_figures

    recorded = {"r_azimuth_ours_car_1.png": "ours, car, 1% labels, seed 0."}
    written, kept = write_figures(report_frame(), NO_CURVES, tmp_path, "r", None, recorded)
    # written into a folder without the file: not shown, and still listed for the records
    assert "r_azimuth_ours_car_1.png" not in written and kept == recorded
    (tmp_path / "r_azimuth_ours_car_1.png").write_bytes(b"png")
    written, kept = write_figures(report_frame(), NO_CURVES, tmp_path, "r", None, recorded)
    assert written["r_azimuth_ours_car_1.png"] == recorded["r_azimuth_ours_car_1.png"]
    assert kept == recorded
