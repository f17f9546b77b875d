"""The paper's method in PyTorch: gradient paths, rotations, losses, outputs."""

import dataclasses
import os

import numpy as np
import pytest
import torch

from bench.errors import ConfigError
from bench.sdk import losses_torch
from bench.sdk import nets_torch as nets
from tests.helpers import make_method


@pytest.fixture()
def ours(smoke_splits):
    return make_method("ours", smoke_splits)


def without_labels(batch):
    """The batch with no labelled images, as in unsupervised mode."""
    labelled = batch.labelled
    empty = dataclasses.replace(labelled, images=labelled.images[:0],
                                clean=labelled.clean[:0], positions=labelled.positions[:0])
    return dataclasses.replace(batch, labelled=empty)


def viewpoint_grad_from_reconstruction(smoke_splits, lam):
    """Gradient reaching f_v from the reconstruction term alone (no labels in the batch)."""
    method, batch = make_method("ours", smoke_splits, lam=lam)
    unlabelled = without_labels(batch)
    method.networks.train()
    method.optimizer.zero_grad(set_to_none=True)
    method.losses(unlabelled)["loss"].backward()
    grads = [p.grad for p in method.networks.viewpoint.parameters()]
    return sum(0.0 if g is None else g.abs().sum().item() for g in grads)


def test_lambda_zero_gives_fv_no_gradient_from_reconstruction(smoke_splits):
    assert viewpoint_grad_from_reconstruction(smoke_splits, "0") == 0.0


def test_lambda_positive_sends_reconstruction_gradient_into_fv(smoke_splits):
    assert viewpoint_grad_from_reconstruction(smoke_splits, "auto") > 0.0


def test_the_method_derives_its_loss_weight_from_the_data(smoke_splits):
    from methods.ours_options import recon_weight

    method, _ = make_method("ours", smoke_splits, lam="2*auto")
    data = method.data
    assert data.labelled_images > 0 and data.unlabelled_images > 0
    assert method.run_metrics()["recon_weight"] == pytest.approx(
        recon_weight("2*auto", data.labelled_images, data.unlabelled_images))


def test_rotating_by_r_then_r_transpose_gives_the_embedding_back():
    torch.manual_seed(0)
    points = torch.randn(5, 16, 3, dtype=torch.float64)
    cams = torch.randn(5, 3, dtype=torch.float64)
    rotated = nets.rotate_points(points, cams)  # R(v)ᵀ x
    rotation = nets.torch_look_at_rotation(cams)
    back = torch.einsum("bij,bkj->bki", rotation, rotated)  # R(v) (R(v)ᵀ x)
    torch.testing.assert_close(back, points)
    assert not torch.allclose(rotated, points)
    # norms are preserved: a rotation, not a scaling
    torch.testing.assert_close(rotated.norm(dim=-1), points.norm(dim=-1))


def test_unsupervised_batches_train_on_reconstruction_only(ours):
    method, batch = ours
    losses = method.train_step(without_labels(batch))
    assert losses["supervised"] == 0.0 and losses["reconstruction"] > 0


def test_novel_views_decode_every_requested_view(ours, smoke_splits):
    method, batch = ours
    from bench import geometry

    for _ in range(10):  # untrained batch-norm statistics decode everything to grey
        method.train_step(batch)
    cams = geometry.camera_position(np.arange(0, 360, 30), np.full(12, 20.0)).astype(np.float32)
    out = method.decode(batch.pairs.source[:3], cams[:3])
    assert out.shape == (3, 32, 32, 3) and out.min() >= 0 and out.max() <= 1
    turned = method.decode(batch.pairs.source[:3], cams[6:9])
    assert not np.allclose(out, turned)  # a different viewpoint decodes differently
    from bench.run.novel_views import novel_view_rows

    rows = novel_view_rows(method, smoke_splits.test, models=2)
    assert len(rows) == 2 and len(rows[0]) == 13 and rows[0][5].shape == (32, 32, 3)


def test_ssim_is_zero_for_identical_images_and_grows_with_noise():
    images = torch.rand(2, 3, 32, 32)
    assert losses_torch.ssim_loss(images, images).item() == pytest.approx(0.0, abs=1e-5)
    noisy = (images + 0.2 * torch.randn_like(images)).clamp(0, 1)
    assert losses_torch.ssim_loss(noisy, images).item() > 0.05


def test_perceptual_loss_loads_user_weights_and_gives_gradients(tmp_path):
    torch.manual_seed(0)
    # a torchvision-layout VGG16 state dict, made here (nothing is downloaded)
    reference = losses_torch.vgg16_relu2_2()
    state = {f"features.{k}": v for k, v in reference.state_dict().items()}
    state["classifier.0.weight"] = torch.zeros(2, 2)  # the rest of VGG16 is ignored
    path = tmp_path / "vgg16.pth"
    torch.save(state, path)
    loss = losses_torch.Perceptual(str(path))
    for (name, param), ref in zip(loss.features.state_dict().items(),
                                  reference.state_dict().values(), strict=True):
        torch.testing.assert_close(param, ref, msg=name)
    target = torch.rand(2, 3, 32, 32)
    image = torch.rand(2, 3, 32, 32, requires_grad=True)
    value = loss(image, target)
    value.backward()
    assert value.item() > 0 and image.grad.abs().sum() > 0
    assert loss(target, target).item() == pytest.approx(0.0, abs=1e-7)
    assert not any(p.requires_grad for p in loss.features.parameters())


def test_perceptual_loss_without_weights_says_what_to_provide(tmp_path, monkeypatch):
    monkeypatch.setenv("TORCH_HOME", str(tmp_path))
    with pytest.raises(ConfigError, match="vgg_weights=FILE"):
        losses_torch.Perceptual("")
    (tmp_path / "text.pth").write_text("root:x:0:0:root:/root:/bin/bash\n")
    with pytest.raises(ConfigError, match="not a torch weights file"):
        losses_torch.Perceptual(str(tmp_path / "text.pth"))
    from tests.helpers import bench

    # TORCH_HOME last, so a hub cache of the caller's cannot satisfy the loader
    out = bench("run", "--method", "ours", "--profile", "smoke", "--set",
                "recon_loss=perceptual", "--set", f"vgg_weights={tmp_path / 'none.pth'}",
                env={**os.environ, "TORCH_HOME": str(tmp_path)})
    assert out.returncode == 2 and "vgg16-397923af.pth" in out.stderr


@pytest.fixture(scope="module")
def ours_run():
    """One finished smoke run of ours, trained by `bench run` (the summary it prints)."""
    import json

    from tests.helpers import bench

    out = bench("run", "--method", "ours", "--profile", "smoke", "--labels", "50", "--json",
                "--quiet")
    assert out.returncode == 0, out.stderr[-2000:]
    return json.loads(out.stdout.splitlines()[-1])


def test_bench_synth_rebuilds_a_run(ours_run, tmp_path, capsys):
    from PIL import Image

    from bench.cli import main

    target = tmp_path / "grid.png"
    assert main(["synth", "--run", ours_run["run_id"], "--out", str(target)]) == 0
    assert Image.open(target).size == (13 * 32 * 3, 4 * 32 * 3)
    assert main(["synth", "--run", "nope"]) == 2 and "no run" in capsys.readouterr().err


class Payload:
    """Unpickling this writes a file: what a malicious state artifact would do."""

    def __init__(self, marker):
        self.marker = str(marker)

    def __reduce__(self):
        return (open, (self.marker, "w"))


@pytest.mark.parametrize("kind", ["pickle", "npz with an object array", "truncated npz"])
def test_bench_synth_refuses_a_state_artifact_that_needs_pickle_or_is_cut(ours_run, tmp_path,
                                                                         kind, capsys):
    import pickle

    from bench import tracking
    from bench.cli import main

    # A run of its own, with the trained run's config and a planted state file.
    store = tracking.client(ours_run["tracking_uri"])
    trained = store.get_run(ours_run["run_id"])
    planted_run = store.create_run(trained.info.experiment_id).info.run_id
    store.log_artifact(planted_run, store.download_artifacts(trained.info.run_id,
                                                             "config.json", str(tmp_path)))
    marker = tmp_path / "payload-ran"
    planted = tmp_path / "planted" / tracking.STATE_FILE
    planted.parent.mkdir()
    if kind == "pickle":
        planted.write_bytes(pickle.dumps(Payload(marker)))
    elif kind == "truncated npz":
        np.savez(planted, weights=np.zeros(1000))
        planted.write_bytes(planted.read_bytes()[:500])
    else:
        np.savez(planted, weights=np.array([Payload(marker)], dtype=object))
    store.log_artifact(planted_run, str(planted))
    assert main(["synth", "--run", planted_run, "--out", str(tmp_path / "grid.png")]) == 2
    assert "refused" in capsys.readouterr().err
    assert not marker.exists() and not (tmp_path / "grid.png").exists()


def coloured_squares(count: int, seed: int = 0):
    """White 32 px images, each with one centred square of its own random colour."""
    colours = np.random.default_rng(seed).uniform(0.1, 0.8, size=(count, 3))
    images = np.ones((count, 3, 32, 32), np.float32)
    images[:, :, 8:24, 8:24] = colours[:, :, None, None]
    return torch.from_numpy(images), colours


def test_the_decoder_learns_each_images_colour():
    # Issue 14: the decoder painted every car the same grey. Codes that tell eight squares
    # apart must be decoded into each square's own colour, judged on its chroma.
    torch.manual_seed(0)
    images, colours = coloured_squares(8)
    codes = torch.randn(8, 24)
    decoder = nets.ConvDecoder(32, 8, 24)
    optimizer = torch.optim.Adam(decoder.parameters(), 3e-3)
    for _ in range(100):  # the decoder before the fix reached R² 0.42 here, 0.80 at 300
        loss = ((decoder(codes) - images) ** 2).mean()
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
    decoder.eval()
    with torch.no_grad():
        square = decoder(codes)[:, :, 8:24, 8:24].mean((2, 3)).numpy()
    wanted = colours - colours.mean(1, keepdims=True)
    got = square - square.mean(1, keepdims=True)
    r2 = 1 - ((wanted - got) ** 2).sum() / (wanted**2).sum()
    assert r2 > 0.9, r2


def test_bench_synth_refuses_a_state_of_another_network_in_one_line(ours_run, tmp_path,
                                                                    capsys):
    from bench import tracking
    from bench.cli import main
    from bench.run import mlflow_run

    store = tracking.client(ours_run["tracking_uri"])
    trained = store.get_run(ours_run["run_id"])
    planted_run = store.create_run(trained.info.experiment_id).info.run_id
    store.log_artifact(planted_run, store.download_artifacts(trained.info.run_id,
                                                             "config.json", str(tmp_path)))
    state = mlflow_run.load_state(store.download_artifacts(trained.info.run_id,
                                                         tracking.STATE_FILE, str(tmp_path)))
    first = sorted(state)[0]
    state[first] = np.zeros((*np.shape(state[first]), 2), np.float32)  # another width
    planted = tmp_path / "planted" / tracking.STATE_FILE
    planted.parent.mkdir()
    mlflow_run.save_state(state, planted)
    store.log_artifact(planted_run, str(planted))
    assert main(["synth", "--run", planted_run, "--out", str(tmp_path / "grid.png")]) == 2
    err = capsys.readouterr().err
    assert f"does not fit the network its config.json describes (first misfit: {first})" in err
    assert len(err.strip().splitlines()) == 1 and not (tmp_path / "grid.png").exists()
