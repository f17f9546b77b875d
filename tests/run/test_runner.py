"""The runner and `bench run`: determinism, the test split, failures, tracking."""

import json

import numpy as np
import pytest

from bench.config import resolve
from bench.run import evaluation, loop
from tests.helpers import bench, learning_rates_set


def smoke_cfg(**overrides):
    return resolve({"profile": "smoke", "category": "car", "labels": 50, **overrides})


@pytest.mark.parametrize("method", ["regression", "ours"])
def test_same_seed_same_numbers(method):
    results = [loop.train(loop.prepare(smoke_cfg(method=method), True), progress=False)
               for _ in range(2)]
    assert results[0].test.acc30 == results[1].test.acc30
    assert results[0].test.mederr == results[1].test.mederr
    np.testing.assert_array_equal(results[0].test.predicted, results[1].test.predicted)
    other = loop.train(loop.prepare(smoke_cfg(method=method, seed=1), True), progress=False)
    assert not np.array_equal(other.test.predicted, results[0].test.predicted)


def test_method_code_never_sees_test_images(monkeypatch):
    prepared = loop.prepare(smoke_cfg(method="regression", max_steps=9), True)
    test_images = prepared.splits.test.images.reshape(-1, 32, 32, 3).astype(np.float32) / 255
    calls = {"train": 0, "predict_test": 0}
    cls = prepared.method_cls
    original_step, original_predict = cls.train_step, cls.predict

    def spy_step(self, batch):
        parts = [batch.labelled, batch.unlabelled, batch.pairs]
        for images in (value for part in parts if part is not None
                       for value in vars(part).values() if value.ndim == 4):
            assert not any((img == test_images).all(axis=(1, 2, 3)).any() for img in images)
        calls["train"] += 1
        return original_step(self, batch)

    def spy_predict(self, images):
        if any((img == test_images).all(axis=(1, 2, 3)).any() for img in images[:1]):
            calls["predict_test"] += 1
        return original_predict(self, images)

    monkeypatch.setattr(cls, "train_step", spy_step)
    monkeypatch.setattr(cls, "predict", spy_predict)
    result = loop.train(prepared, progress=False)
    assert calls["train"] == 9
    assert calls["predict_test"] == 1  # scored exactly once, at the end
    assert result.steps == 9


def test_early_stopping_restores_the_best_validation_state():
    cfg = smoke_cfg(method="regression", max_steps=60, eval_every=2, patience=2, lr=0.05)
    result = loop.train(loop.prepare(cfg, True), progress=False)
    best = max(result.history, key=lambda h: (h["val_acc30"], -h["val_mederr"]))
    assert result.val.acc30 == pytest.approx(best["val_acc30"])
    assert result.val.mederr == pytest.approx(best["val_mederr"])
    if result.stopped_by == "early_stopping":
        assert result.steps < 60


@pytest.mark.parametrize("lr_drops", [0, 2])
def test_plateaus_cut_the_learning_rate_then_stop(monkeypatch, lr_drops):
    prepared = loop.prepare(smoke_cfg(method="regression", max_steps=200, eval_every=1,
                                        patience=1, lr_drops=lr_drops, lr_drop_factor=0.5,
                                        lr=0.01), True)
    cuts = learning_rates_set(monkeypatch, prepared.method_cls)
    result = loop.train(prepared, progress=False)
    assert result.stopped_by == "early_stopping"  # patience 1 on a tiny val split
    assert cuts == pytest.approx([0.01 * 0.5**k for k in range(1, lr_drops + 1)])
    assert result.lr_cuts == lr_drops
    logged = [h["lr"] for h in result.history]
    assert logged[0] == 0.01 and sorted(set(logged), reverse=True) == pytest.approx(
        [0.01, *cuts])


def test_gains_below_min_delta_do_not_reset_patience():
    # No gain can exceed 200 points: the first evaluation sets the level, `patience` more
    # end the run, however validation moves.
    cfg = smoke_cfg(method="regression", max_steps=200, eval_every=2, patience=3, lr_drops=0,
                    min_delta=200.0)
    result = loop.train(loop.prepare(cfg, True), progress=False)
    assert result.stopped_by == "early_stopping" and result.steps == 2 * (1 + 3)


def test_bench_run_json_and_mlflow_artifacts():
    out = bench("run", "--method", "ours", "--profile", "smoke", "--labels", "25", "--json",
                "--quiet")
    assert out.returncode == 0, out.stderr[-2000:]
    summary = json.loads(out.stdout.strip().splitlines()[-1])
    expected = {"method", "framework", "category", "labels", "views", "options", "seed", "profile",
                "val", "test", "epochs", "steps", "wall_s", "train_images_per_s", "run_id",
                "tracking_uri"}
    assert expected <= set(summary)
    assert set(summary["test"]) == {"acc30", "mederr", "flip_share", "acc30_folded"}
    assert summary["framework"] == "torch"
    assert summary["options"] == {"lam": "auto", "points": 8, "recon_loss": "l2",
                                  "vgg_weights": "", "colour_offset": True}
    assert "test Acc@30" in out.stderr and out.stdout.count("\n") == 1  # one JSON line

    from bench import tracking

    store = tracking.client(summary["tracking_uri"])
    run = store.get_run(summary["run_id"])
    assert run.info.status == "FINISHED"
    assert run.data.tags["method"] == "ours" and run.data.tags["profile"] == "smoke"
    assert len(run.data.tags["dataset_hash"]) == 64 and "git_commit" in run.data.tags
    params = run.data.params
    assert params["width"] == "4" and params["method_options.recon_loss"] == "l2"
    assert params["method_options.points"] == "8"  # resolved options, not only those set
    assert run.data.metrics["recon_weight"] > 1
    for metric in ("test_acc30", "test_mederr", "wall_s", "train_images_per_s", "train_flops",
                   "val_acc30"):
        assert metric in run.data.metrics
    names = {a.path for a in store.list_artifacts(summary["run_id"])}
    assert {"config.json", "predictions.csv", "azimuth_scatter.png", "contact_sheet.png",
            "novel_views.png", "state.npz"} <= names


def test_a_nan_loss_ends_the_run_failed_with_a_one_line_error():
    out = bench("run", "--method", "regression", "--profile", "smoke", "--labels", "50",
                "--lr", "1e30", "--quiet")
    assert out.returncode == 1
    assert out.stderr.strip().splitlines()[-1].startswith("bench: failed: NonFiniteLoss")
    from bench import tracking

    store = tracking.client(tracking.tracking_uri())
    runs = store.search_runs([store.get_experiment_by_name("viewbench").experiment_id],
                             "attributes.status = 'FAILED'", max_results=5)
    assert any("non-finite" in r.data.tags.get("failure_reason", "") for r in runs)


def test_unsupervised_mode_aligns_and_says_so():
    out = bench("run", "--method", "ours", "--profile", "smoke", "--labels", "0",
                "--category", "octahedron", "--quiet", "--json")
    assert out.returncode == 0, out.stderr[-2000:]
    assert "aligned to truth by a rotation fitted on val" in out.stderr
    assert json.loads(out.stdout)["aligned"] is True


def test_semi_supervised_runs_are_never_aligned():
    result = loop.train(loop.prepare(smoke_cfg(method="ours"), True), progress=False)
    assert result.aligned is False


# the JAX run compiles its step from scratch in a fresh process: make test-all and CI run it
@pytest.mark.parametrize("method, absent", [
    pytest.param("ours_jax", "torch", marks=pytest.mark.slow), ("ours", "jax"),
    ("regression", "jax")])
def test_a_run_never_imports_the_other_framework(method, absent):
    import subprocess
    import sys

    from tests.helpers import REPO

    code = (f"import sys; from bench.cli import main; rc = main(['run', '--method', '{method}',"
            f" '--profile', 'smoke', '--labels', '50', '--quiet']);"
            f"print('RC', rc, 'LOADED', '{absent}' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         cwd=REPO, timeout=600)
    assert "RC 0 LOADED False" in out.stdout, out.stderr[-2000:]


def test_select_last_trains_every_step_cuts_nothing_and_tests_the_last_state(monkeypatch):
    # The settings that stop test_gains_below_min_delta's run after 8 steps, fixed-length.
    cfg = smoke_cfg(method="regression", max_steps=30, eval_every=2, patience=1, lr_drops=1,
                    min_delta=200.0, select="last")
    prepared = loop.prepare(cfg, True)
    monkeypatch.setattr(prepared.method_cls, "load_state",
                        lambda self, state: pytest.fail("select last restored a state"))
    result = loop.train(prepared, progress=False)
    assert result.steps == 30 and result.stopped_by == "step_cap" and result.lr_cuts == 0
    assert {h["lr"] for h in result.history} == {cfg.lr}
    assert result.val.acc30 == pytest.approx(result.history[-1]["val_acc30"])  # the last


def test_the_label_seed_picks_the_labelled_and_validation_models_apart_from_the_seed():
    def splits(**settings):
        return loop.prepare(smoke_cfg(method="regression", labels=10, **settings),
                              True).splits

    full, budget = splits(seed=3, val_labels="full"), splits(seed=3)
    assert budget.val.num_images == splits(seed=3, val_labels="budget").val.num_images
    # smoke car: 1 labelled model x 4 views -> one validation model of 4 views
    assert budget.labelled.count == 1 and budget.val.num_images == 4 < full.val.num_images
    assert set(budget.val.model_names) <= set(full.val.model_names)
    assert budget.test.model_names == full.test.model_names  # the test split stays whole
    apart = splits(seed=0, label_seed=3, val_labels="budget")
    np.testing.assert_array_equal(apart.labelled.indices, budget.labelled.indices)
    assert apart.val.model_names == budget.val.model_names
    other = [splits(seed=3, label_seed=s, val_labels="budget") for s in range(4)]
    assert len({tuple(o.labelled.indices) for o in other}) > 1
    assert len({tuple(o.val.model_names) for o in other}) > 1
    assert splits(seed=3, val_labels="8").val.num_images == 8


@pytest.mark.parametrize("setting, message", [
    ({"val_labels": "some"}, "--val-labels must be"), ({"val_labels": "0"}, "--val-labels"),
    ({"select": "first"}, "--select must be"), ({"label_seed": -2}, "--label-seed")])
def test_protocol_settings_are_checked_before_anything_runs(setting, message):
    from bench.errors import ConfigError

    with pytest.raises(ConfigError, match=message):
        loop.prepare(smoke_cfg(method="regression", **setting), True)


@pytest.mark.parametrize("method", ["regression", "ours_jax"])
def test_cuda_on_a_machine_without_one_is_refused_before_a_run_is_stored(method, new_store,
                                                                         monkeypatch, capsys):
    from bench import tracking
    from bench.cli import main

    if loop.sees_a_gpu(loop.METHODS.load(method).framework):
        pytest.skip("this machine has a GPU")
    monkeypatch.setenv("MLFLOW_TRACKING_URI", new_store)
    assert main(["run", "--method", method, "--profile", "smoke", "--device", "cuda"]) == 2
    err = capsys.readouterr().err
    assert "sees no CUDA device on this machine" in err and len(err.strip().splitlines()) == 1
    store = tracking.client(new_store)
    experiment = store.get_experiment_by_name("viewbench")
    assert experiment is None or not store.search_runs([experiment.experiment_id])


@pytest.mark.parametrize("bad", [np.nan, np.inf, 0.0])
def test_a_prediction_with_no_direction_fails_the_evaluation_saying_so(bad):
    from bench.data.splits import ViewSet

    class Constant:
        name, has_uncertainty = "constant", False

        def predict(self, images):
            out = np.ones((len(images), 3))
            out[1] = bad
            return out

    viewset = ViewSet(["m0"], np.zeros((1, 4, 8, 8, 3), dtype=np.uint8), np.zeros((1, 4)),
                      np.zeros((1, 4)), np.tile([0.0, 0.0, 1.0], (1, 4, 1)))
    with pytest.raises(FloatingPointError, match="constant predicted 1 of 4 camera positions "
                                                 "that are not finite or are zero"):
        evaluation.evaluate(Constant(), viewset)
