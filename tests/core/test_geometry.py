import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from bench import geometry


def random_rotations(n, seed=0):
    return Rotation.random(n, random_state=seed)


def test_camera_position_convention():
    np.testing.assert_allclose(geometry.camera_position(0, 0), [0, 1, 0], atol=1e-12)
    np.testing.assert_allclose(geometry.camera_position(90, 0), [1, 0, 0], atol=1e-12)
    np.testing.assert_allclose(geometry.camera_position(0, 90), [0, 0, 1], atol=1e-12)


def test_angles_round_trip():
    rng = np.random.default_rng(0)
    az, el = rng.uniform(0, 360, 500), rng.uniform(-89, 89, 500)
    back_az, back_el = geometry.angles_from_position(geometry.camera_position(az, el))
    np.testing.assert_allclose(back_el, el, atol=1e-9)
    np.testing.assert_allclose((back_az - az + 180) % 360 - 180, 0, atol=1e-9)


def test_look_at_is_a_rotation_whose_z_axis_is_the_camera_position():
    rng = np.random.default_rng(1)
    p = geometry.camera_position(rng.uniform(0, 360, 200), rng.uniform(-80, 80, 200))
    r = geometry.look_at_rotation(p, rng.uniform(-180, 180, 200))
    np.testing.assert_allclose(r.transpose(0, 2, 1) @ r, np.broadcast_to(np.eye(3), r.shape),
                               atol=1e-12)
    np.testing.assert_allclose(np.linalg.det(r), 1.0, atol=1e-12)
    np.testing.assert_allclose(r[..., 2], p, atol=1e-12)
    # up stays up: the camera's y axis has a non-negative z component
    assert (geometry.look_at_rotation(p)[..., 2, 1] >= 0).all()


@pytest.mark.parametrize("pole", [90.0, -90.0])
def test_the_metric_stays_defined_at_and_near_the_poles(pole):
    near = pole - np.sign(pole) * 1e-6
    error = geometry.geodesic_error_deg
    rotation = geometry.rotation_from_angles
    for azimuth in (0.0, 37.0, 200.0):
        for truth, prediction in ((pole, pole), (near, pole), (near, near)):
            r = rotation(azimuth, truth)
            np.testing.assert_allclose(r.T @ r, np.eye(3), atol=1e-9)  # a rotation
            assert error(r, rotation(azimuth, prediction)) < 1e-3
    # at the pole a change of azimuth only rolls the camera: the error is that angle
    assert error(rotation(10.0, pole), rotation(40.0, pole)) == pytest.approx(30.0)
    # a predicted vector straight up or down is a frame too
    straight = np.array([0.0, 0.0, np.sign(pole)])
    assert geometry.viewpoint_error_deg(straight, straight) == pytest.approx(0.0)


def test_geodesic_error_matches_scipy_on_random_rotations():
    a, b = random_rotations(1000, 0), random_rotations(1000, 1)
    expected = np.rad2deg((a.inv() * b).magnitude())
    got = geometry.geodesic_error_deg(a.as_matrix(), b.as_matrix())
    np.testing.assert_allclose(got, expected, atol=1e-6)


def test_a_170_degree_error_is_scored_as_170_not_10():
    base = random_rotations(1, 3).as_matrix()[0]
    turned = base @ Rotation.from_rotvec(np.deg2rad(170) * np.array([0, 0.6, 0.8])).as_matrix()
    assert geometry.geodesic_error_deg(base, turned) == pytest.approx(170.0, abs=1e-6)
    # the asin(|sin θ|) shortcut would fold it onto 10°
    assert np.rad2deg(np.arcsin(abs(np.sin(np.deg2rad(170))))) == pytest.approx(10.0)


def test_the_error_is_not_the_spectral_norm_divided_by_sqrt2():
    turned = Rotation.from_euler("z", 90, degrees=True).as_matrix()
    assert geometry.geodesic_error_deg(np.eye(3), turned) == pytest.approx(90.0)
    frobenius = np.linalg.norm(np.eye(3) - turned, "fro") / np.sqrt(2)
    spectral = np.linalg.norm(np.eye(3) - turned, 2) / np.sqrt(2)
    # ||I - R||_F / √2 = 2 sin(θ/2) is the chord of θ; the spectral norm gives a smaller
    # chord, and a θ/√2 report is what a spectral norm used as Frobenius produces.
    assert 2 * np.rad2deg(np.arcsin(frobenius / 2)) == pytest.approx(90.0)
    assert 2 * np.rad2deg(np.arcsin(spectral / 2)) < 90.0 - 20


def test_viewpoint_error_of_opposite_azimuth():
    err = geometry.viewpoint_error_deg(geometry.camera_position(0, 0),
                                       geometry.camera_position(180, 0))
    assert err == pytest.approx(180.0)


def test_summarize():
    out = geometry.summarize([0, 10, 30, 31, 170])
    assert out == {"n": 5, "acc30": 60.0, "mederr": 30.0}
    with pytest.raises(ValueError):
        geometry.summarize([])


def test_alignment_recovers_a_rotation():
    rng = np.random.default_rng(2)
    truth = geometry.camera_position(rng.uniform(0, 360, 300), rng.uniform(-20, 40, 300))
    rotation = random_rotations(1, 5).as_matrix()[0]
    predicted = truth @ rotation.T
    fitted = geometry.align_rotation(predicted, truth)
    np.testing.assert_allclose(predicted @ fitted.T, truth, atol=1e-8)


ELEVATIONS = np.linspace(-89.0, 89.0, 41)


def _positions():
    rng = np.random.default_rng(4)
    az = rng.uniform(0, 360, ELEVATIONS.size)
    return (geometry.camera_position(az, ELEVATIONS) * rng.uniform(0.3, 2.0, (41, 1))
            ).astype(np.float32)


def test_torch_twin_matches_numpy_and_has_finite_gradients():
    torch = pytest.importorskip("torch")
    p = _positions()
    ref = geometry.look_at_rotation(p)
    tensor = torch.tensor(p, requires_grad=True)
    got = geometry.torch_look_at_rotation(tensor)
    np.testing.assert_allclose(got.detach().numpy(), ref, atol=1e-5)
    got.square().mul(torch.arange(9.0).view(3, 3)).sum().backward()
    assert torch.isfinite(tensor.grad).all() and tensor.grad.abs().sum() > 0
    other = geometry.look_at_rotation(p[::-1].copy())
    # arccos is ill-conditioned near 180°, so the metric twins are compared in float64
    err = geometry.torch_geodesic_error_deg(torch.tensor(ref), torch.tensor(other))
    np.testing.assert_allclose(err.numpy(), geometry.geodesic_error_deg(ref, other), atol=1e-5)


def test_jax_twin_matches_numpy_and_has_finite_gradients():
    jax = pytest.importorskip("jax")
    import jax.numpy as jnp

    p = _positions()
    ref = geometry.look_at_rotation(p)
    got = geometry.jax_look_at_rotation(jnp.asarray(p))
    np.testing.assert_allclose(np.asarray(got), ref, atol=1e-5)
    grad = jax.grad(lambda x: (geometry.jax_look_at_rotation(x) ** 2 *
                               jnp.arange(9.0).reshape(3, 3)).sum())(jnp.asarray(p))
    assert np.isfinite(np.asarray(grad)).all() and np.abs(np.asarray(grad)).sum() > 0
    other = geometry.look_at_rotation(p[::-1].copy())
    with jax.enable_x64(True):
        err = geometry.jax_geodesic_error_deg(jnp.asarray(ref), jnp.asarray(other))
        np.testing.assert_allclose(np.asarray(err), geometry.geodesic_error_deg(ref, other),
                                   atol=1e-5)


def test_selective_summary_keeps_the_surest_images_and_scores_the_ranking():
    errors = np.array([10.0, 50.0, 20.0, 90.0, 5.0, 40.0, 25.0, 120.0])
    sure_first = np.array([0.2, 0.9, 0.3, 0.8, 0.1, 0.6, 0.4, 0.7])  # every error is less sure
    out = geometry.selective_summary(errors, sure_first)
    assert out["acc30_surest25"] == 100.0 and out["mederr_surest25"] == 7.5  # 5° and 10°
    assert out["acc30_surest50"] == 100.0 and out["acc30_surest75"] == pytest.approx(400 / 6)
    assert out["uncertainty_auroc"] == 1.0
    assert geometry.selective_summary(errors, -sure_first)["uncertainty_auroc"] == 0.0
    assert geometry.selective_summary(errors, np.zeros(8))["uncertainty_auroc"] == 0.5  # ties
    assert np.isnan(geometry.selective_summary(errors[[0, 2]], sure_first[[0, 2]])[
        "uncertainty_auroc"])  # no error above 30°: nothing to rank
