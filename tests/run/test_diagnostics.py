"""The decoder ratios separate a conditional decoder from one that ignores its input."""

import numpy as np
import pytest

from bench import geometry
from bench.data.splits import ViewSet
from bench.run.diagnostics import decoder_ratios, derangement

AZIMUTHS = np.array([0.0, 90.0, 180.0, 270.0])
SIZE = 8


def bar(azimuth: float) -> np.ndarray:
    """A pose-dependent pattern: a vertical bar whose column encodes the azimuth."""
    mask = np.zeros((SIZE, SIZE, 1), np.float32)
    column = int(azimuth // 90) * 2
    mask[:, column:column + 2] = 1
    return mask


def toy_viewset(models: int = 12) -> ViewSet:
    colours = np.random.default_rng(0).uniform(0.2, 1.0, size=(models, 3)).astype(np.float32)
    images = np.stack([[colour * bar(a) for a in AZIMUTHS] for colour in colours])
    positions = geometry.camera_position(AZIMUTHS, np.zeros(4))
    return ViewSet([f"m{i}" for i in range(models)], (images * 255).round().astype(np.uint8),
                   np.tile(AZIMUTHS, (models, 1)), np.zeros((models, 4)),
                   np.tile(positions, (models, 1, 1)))


class Oracle:
    """Reads the pose off the bar and the identity off the colour: a working decoder."""

    has_decoder = True
    keep_pose, keep_identity = True, True

    def predict(self, images):
        columns = images.max(axis=(1, 3)).argmax(axis=1)
        return geometry.camera_position(AZIMUTHS[columns // 2], np.zeros(len(images)))

    def decode(self, images, positions):
        azimuth, _ = geometry.angles_from_position(positions)
        colours = images.reshape(len(images), -1, 3).max(axis=1)
        if not self.keep_identity:
            colours = np.full_like(colours, 0.6)
        if not self.keep_pose:
            azimuth = np.zeros_like(azimuth)
        return np.stack([c * bar(round(a) % 360) for c, a in zip(colours, azimuth, strict=True)])


class IgnoresIdentity(Oracle):
    keep_identity = False


class IgnoresPose(Oracle):
    keep_pose = False


class IgnoresEverything(Oracle):
    keep_pose = keep_identity = False


def test_a_working_decoder_scores_far_below_one():
    ratios = decoder_ratios(Oracle(), toy_viewset(), seed=0)
    assert ratios["identity_ratio"] < 0.05 and ratios["pose_ratio"] < 0.05


@pytest.mark.parametrize("toy, identity_one, pose_one", [
    (IgnoresIdentity, True, False), (IgnoresPose, False, True), (IgnoresEverything, True, True)])
def test_a_decoder_that_ignores_its_input_scores_about_one(toy, identity_one, pose_one):
    ratios = decoder_ratios(toy(), toy_viewset(), seed=0)
    assert (abs(ratios["identity_ratio"] - 1) < 1e-6) == identity_one, ratios
    assert (abs(ratios["pose_ratio"] - 1) < 1e-6) == pose_one, ratios
    # the term a toy keeps still lowers its ratio (less when the other is already wrong)
    assert identity_one or ratios["identity_ratio"] < 0.99
    assert pose_one or ratios["pose_ratio"] < 0.5


def test_derangement_moves_every_item():
    rng = np.random.default_rng(0)
    for n in (2, 3, 10):
        order = derangement(n, rng)
        assert sorted(order) == list(range(n)) and (order != np.arange(n)).all()
